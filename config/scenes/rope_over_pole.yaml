description: "Robotics scene: a rope (a string of 30 atoms, each bonded to its next 3) falls across a fixed horizontal pole (a cylinder of fixed atoms turned by its pose) and drapes over it"
tau: 0.01
steps: 1000
gravity: [0, 0, -9.81]
components:
  - name: pole
    shape: {cylinder: {radius: 2, length: 16}, spacing: 1.0}
    pose: {position: [0, 0, 10], rpy: [1.5707963267948966, 0, 0]}   # local z (the axis) -> world y
    fixed: true
  - name: rope
    string: {count: 30, start: [-14.5, 0, 15], step: [1, 0, 0]}
    bonds: {nearest: 3}
    damping: 0.02
collide: all
