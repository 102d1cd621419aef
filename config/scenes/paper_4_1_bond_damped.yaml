description: "Section 4.1, Figure 3: the same bond with 8% damping on both atoms; converges to distance 2"
tau: 0.01
steps: 1000
atoms:
  positions: [[0, -2, 0], [0, 2, 0]]
bonds: [[0, 1, 2.0]]
damping: 0.08
