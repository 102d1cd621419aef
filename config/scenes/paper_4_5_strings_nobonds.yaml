description: "Section 4.5, Figure 14: two strings of 5 atoms without bonds; a chain of atom collisions"
tau: 0.01
steps: 1500
components:
  - name: red
    string: {count: 5, start: [-2, 0, 0], step: [-2, 0, 0]}
    bonds: none
    self_collision: all
  - name: blue
    string: {count: 5, start: [2, 0, 0], step: [2, 0, 0]}
    velocity: [-1, 0, 0]
    bonds: none
    self_collision: all
collide: all
