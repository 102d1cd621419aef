description: "Controller task: a rigid atom 'hand' (4 atoms, actuated) pushes a free rigid 'puck' (4 atoms) on a table to a target at (6, 4, 0); damping stands in for table friction. A robotics scene for controllers (see docs/controllers.md)."
tau: 0.01
steps: 2000
components:
  - name: hand
    block: {counts: [2, 2, 1], start: [-4.5, -0.5, 0], spacing: 1.0}
    bonds: rigid
    damping: 0.05
    actuators: {body: all}      # one force 3-vector: the total force on the hand, spread over its atoms
  - name: puck
    block: {counts: [2, 2, 1], start: [-0.5, -0.5, 0], spacing: 1.0}
    bonds: rigid
    damping: 0.02
collide: all
