# A two-finger gripper: a palm and the finger part used twice; the right finger is the left one turned half a
# turn about z, so both tips point at the centre. Each body has its own actuator(s): a controller servos them.
components:
  - name: palm
    shape: {box: {size: [12, 4, 0]}}         # 7 x 3 atoms: a plate (no gap for the ball to slip into)
    pose: {position: [0, 0, 6]}
    bonds: {within: 3.5}
    damping: 0.05
    actuators: {lift: all}                   # -> NAME/palm/lift
  - {name: finger_left, use: finger.yaml, pose: {position: [-6, 0, 0]}}
  - {name: finger_right, use: finger.yaml, pose: {position: [6, 0, 0], rpy: [0, 0, 3.141592653589793]}}
collide: none                                # the fingers slide under the palm: a mechanism, not a contact
