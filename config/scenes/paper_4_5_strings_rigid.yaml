description: "Section 4.5, Figure 15: two rigid strings of 5 atoms (a bond per pair); behave like two colliding atoms of mass 5"
tau: 0.01
steps: 1500
components:
  - name: red
    string: {count: 5, start: [-2, 0, 0], step: [-2, 0, 0]}
    bonds: rigid
    self_collision: none
  - name: blue
    string: {count: 5, start: [2, 0, 0], step: [2, 0, 0]}
    velocity: [-1, 0, 0]
    bonds: rigid
    self_collision: none
collide: all
