description: "Stiff case for the speed/accuracy study: a 3x3x3 block packed 1 apart (face diagonals overlap by 0.59, deep), bonded to its 6 neighbours, hit by an atom at speed 8"
tau: 0.01
steps: 300
components:
  - name: block
    block: {counts: [3, 3, 3], start: [0, 0, 0], spacing: 1.0}
    bonds: {within: 1.05}        # the 54 lattice edges, rest length = 1 (their initial distance)
    self_collision: except_bonded   # every unbonded pair closer than 2 pushes: deep overlaps at t = 0
  - name: ball
    positions: [[-4, 1.3, 0.8]]
    velocity: [8, 0, 0]
collide: all
