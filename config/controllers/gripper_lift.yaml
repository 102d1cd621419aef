# The gripper_lift grasp, scripted: close the fingers under the ball, then lift everything by 12.
# Offsets are from each actuator's start centroid; a key names an actuator or a prefix of their names.
kind: scripted
scene: gripper_lift
description: close the fingers' tips under the ball, then lift it
control_dt: 0.05                 # a new command every 0.05 s of simulation time
duration: 8.0
gains: {kp: 60, kd: 15, max_accel: 200}   # per atom: a = kp e - kd v - gravity, |a| <= max_accel
keyframes:
  - {time: 0.5}                                                   # hold still
  - {time: 2.5, offsets: {gripper/finger_left: [4.3, 0, 0], gripper/finger_right: [-4.3, 0, 0]}}   # close
  - {time: 3.0}                                                   # settle the grasp
  - time: 6.0                                                     # lift
    offsets: {gripper: [0, 0, 12], gripper/finger_left: [4.3, 0, 12], gripper/finger_right: [-4.3, 0, 12]}
