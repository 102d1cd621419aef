description: "Section 4.4, Figure 11: non-aligned collision into a moving atom from behind; paper: v1 = (7.1472, 3.669, 0), v2 = (7.8527, -1.6691, 0)"
tau: 0.01
steps: 300
atoms:
  positions: [[-2, 0.7, 0], [0, -1, 0]]
  velocities: [[10, 0, 0], [5, 2, 0]]
collisions: [[0, 1]]
