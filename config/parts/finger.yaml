# One gripper finger: a rigid bar and, at its foot, two tip atoms that poke inward (local +x).
# Local frame: the tip atoms at (0, -2, 0) and (0, 2, 0); the bar behind and above them.
components:
  - name: bar
    shape: {box: {size: [2, 4, 4]}}          # 2 x 3 x 3 atoms: x in {-1, 1}, y and z in {-2, 0, 2}
    pose: {position: [-3, 0, 2]}             # placed at x in {-4, -2}, z in {0, 2, 4}
    bonds: {within: 3.5}                     # faces, face and body diagonals: a rigid bar
    damping: 0.05                            # drag on absolute velocity (Eq. 2, rate 0.05 / tau), not friction
    actuators: {drive: all}                  # -> NAME/bar/drive
  - name: tip
    shape: {box: {size: [0, 4, 0]}, spacing: 4}   # 2 atoms, at y = -2 and y = 2
    damping: 0.05
    actuators: {hook: all}                   # -> NAME/tip/hook
links:                                       # each tip atom bonded to three bar atoms: held rigidly
  - [bar, 1, tip, 0]
  - [bar, 3, tip, 0]
  - [bar, 7, tip, 0]
  - [bar, 5, tip, 1]
  - [bar, 3, tip, 1]
  - [bar, 11, tip, 1]
collide: none
