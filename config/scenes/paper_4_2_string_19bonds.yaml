description: "Section 4.2, Figure 7: nineteen bonds per atom (every pair); 20 atoms 1 apart, end atoms kicked along y and z"
tau: 0.01
steps: 1000
components:
  - name: string
    string: {count: 20, start: [-9, 0, 0], step: [1, 0, 0]}
    atom_velocities: {0: [0, 10, 0], -1: [0, 0, 10]}
    bonds: rigid
