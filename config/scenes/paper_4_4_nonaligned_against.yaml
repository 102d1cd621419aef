description: "Section 4.4, Figure 12: non-aligned collision of atoms moving against each other; paper: v1 = (7.7064, 5.4098, 0), v2 = (-2.7063, -5.4098, 0)"
tau: 0.01
steps: 300
atoms:
  positions: [[-2, 0.7, 0], [2, -0.7, 0]]
  velocities: [[10, 0, 0], [-5, 0, 0]]
collisions: [[0, 1]]
