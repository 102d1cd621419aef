name: gripper_lift
description: "Robotics: a two-finger gripper (one finger part used twice, mirrored by pose) closes on a soft ball on a floor plane and lifts it under gravity (docs/tutorial.md)."
tau: 0.01
steps: 800
gravity: [0, 0, -9.81]
components:
  - {name: gripper, use: ../parts/gripper.yaml, pose: {position: [0, 0, 1]}}
  - name: ball
    shape: {sphere: {radius: 2.9}}    # 19 atoms in three layers (lattice spacing 2)
    pose: {position: [0, 0, 3]}
    bonds: {within: 2.9}
    damping: 0.01
collide: [[gripper, ball]]
planes:
  - {name: floor, point: [0, 0, 0], normal: [0, 0, 1]}
