description: "Section 4.5, Figure 16: a rigid string of 5 hits a rigid string of 10 at rest; textbook: blue 1/3, red -2/3"
tau: 0.01
steps: 1500
components:
  - name: red
    string: {count: 10, start: [-2, 0, 0], step: [-2, 0, 0]}
    bonds: rigid
    self_collision: none
  - name: blue
    string: {count: 5, start: [2, 0, 0], step: [2, 0, 0]}
    velocity: [-1, 0, 0]
    bonds: rigid
    self_collision: none
collide: all
