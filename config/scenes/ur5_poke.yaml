name: ur5_poke
description: "Robotics: a held UR5 from its URDF (example-robot-data) presses its wrist into a soft block on the floor, driven by a joint trajectory (config/controllers/ur5_poke.yaml, or ~/joint_trajectory); the soft block gives under it and keeps the dent (its bonds reach only the six nearest atoms), nothing passes through (docs/robots.md)."
tau: 0.005          # with gravity 0.5, the links stay within 0.1 radii RMS of rigid while holding (docs/robots.md)
steps: 1800
gravity: [0, 0, -0.5]
components:
  - name: arm
    urdf:
      file: package://example-robot-data/robots/ur_description/urdf/ur5_robot.urdf
      scale: 40
      initial: {shoulder_lift_joint: -1.2, elbow_joint: 1.0}
    damping: 0.05
  - name: block
    shape: {box: {size: [12, 12, 6]}}
    pose: {position: [22.3, 4.4, 3.2]}
    bonds: {within: 2.1}    # the six nearest neighbours only: soft
    damping: 0.05
collide: [[arm, block]]
planes:
  - {name: floor, point: [0, 0, 0], normal: [0, 0, 1]}
