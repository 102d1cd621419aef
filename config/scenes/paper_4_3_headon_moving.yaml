description: "Section 4.3, Figure 9: head-on collision of atoms moving at 1 and -0.5; velocities exchanged"
tau: 0.01
steps: 1000
atoms:
  positions: [[0, -2, 0], [0, 2, 0]]
  velocities: [[0, 1, 0], [0, -0.5, 0]]
collisions: [[0, 1]]
