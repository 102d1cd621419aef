description: "Section 4.6, Figure 18: non-aligned collision of two non-rigid strings of 70 atoms; they collide twice"
tau: 0.01
steps: 4000
skin: 0.8                 # Verlet-list skin: a speed knob only (results are bit-identical for any skin); 0.8 suits these fast strings
components:
  - name: left            # atoms 1..70 of the paper: c_i = (-6, 0.25 i - 10.75, 0.25 i - 10.75)
    string: {count: 70, start: [-6, -10.5, -10.5], step: [0, 0.25, 0.25]}
    velocity: [3, 0, 0]
    bonds: {nearest: 1}   # rest length = initial distance, sqrt(0.125)
    self_collision: {min_gap: 8}
  - name: right           # atoms 71..140: c_i = (6, 0.25 i - 28.25, 28.25 - 0.25 i)
    string: {count: 70, start: [6, -10.5, 10.5], step: [0, 0.25, -0.25]}
    velocity: [-3, 0, 0]
    bonds: {nearest: 1}
    self_collision: {min_gap: 8}
collide: all
