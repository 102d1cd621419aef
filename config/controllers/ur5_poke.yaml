# The ur5_poke press, as one joint trajectory: lower the wrist over the block, press it, lift away.
# Positions (rad) come from the UR5's forward kinematics at scale 40: the wrist_3 frame at z = 12, 7.5, 14.
kind: scripted
scene: ur5_poke
description: lower the wrist onto the soft block, press it, lift away
duration: 9.0
keyframes:
  - {time: 0.5, joints: {shoulder_lift_joint: -1.2, elbow_joint: 1.0, wrist_1_joint: 0.0}}       # hold
  - {time: 3.0, joints: {shoulder_lift_joint: -1.1925, elbow_joint: 1.4275, wrist_1_joint: -0.435}}  # above it
  - {time: 5.0, joints: {shoulder_lift_joint: -1.1096, elbow_joint: 1.5783, wrist_1_joint: -0.6686}}  # pressing
  - {time: 6.0, joints: {shoulder_lift_joint: -1.1096, elbow_joint: 1.5783, wrist_1_joint: -0.6686}}  # held in
  - {time: 8.0, joints: {shoulder_lift_joint: -1.2, elbow_joint: 1.2, wrist_1_joint: -0.2}}       # away
