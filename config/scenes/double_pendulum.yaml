name: double_pendulum
description: "Robotics: example-robot-data's double pendulum from its URDF, limp, released 0.6 and 0.3 rad from upright without damping: it swings chaotically, its energy kept (docs/robots.md)."
tau: 0.001
steps: 20000
gravity: [0, 0, -9.81]
components:
  - name: pendulum
    urdf:
      file: package://example-robot-data/robots/double_pendulum_description/urdf/double_pendulum_simple.urdf
      scale: 100
      hold: false
      initial: {joint1: 0.6, joint2: 0.3}
    damping: 0.0
