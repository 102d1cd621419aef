description: "Section 4.1, Figure 2: a bond in isolation; two atoms 4 apart, rest length 2, periodic motion"
tau: 0.01
steps: 1000
atoms:
  positions: [[0, -2, 0], [0, 2, 0]]
bonds: [[0, 1, 2.0]]
