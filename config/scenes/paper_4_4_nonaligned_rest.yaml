description: "Section 4.4, Figure 10: non-aligned collision with an atom at rest; paper: v1 = (7.5361, 4.3098, 0), v2 = (2.4639, -4.3098, 0)"
tau: 0.01
steps: 300
atoms:
  positions: [[-2, 0.7, 0], [1, -0.7, 0]]
  velocities: [[10, 0, 0], [0, 0, 0]]
collisions: [[0, 1]]
