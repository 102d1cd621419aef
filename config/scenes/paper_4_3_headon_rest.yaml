description: "Section 4.3, Figure 8: head-on collision with an atom at rest; full momentum transfer"
tau: 0.01
steps: 1000
atoms:
  positions: [[0, -2, 0], [0, 2, 0]]
  velocities: [[0, 1, 0], [0, 0, 0]]
collisions: [[0, 1]]
