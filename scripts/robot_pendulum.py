#!/usr/bin/env python3
"""A limp one-link pendulum built from a URDF (a rod on a continuous joint), released from 0.2 rad without
damping: its period against rigid-body theory from its own atoms, 2 pi sqrt(I / (g |sum r_perp|)), I and
r_perp (the atoms' offsets from the axis) at the start (docs/robots.md).

    .venv/bin/python scripts/robot_pendulum.py [--scale 40] [--bond-reach 3] [--tau 0.01] [--dt 0.01]
"""
from __future__ import annotations

import argparse
import math
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

URDF = """<?xml version="1.0"?>
<robot name="one">
  <link name="base"><collision><geometry><box size="0.1 0.1 0.1"/></geometry></collision></link>
  <link name="rod"><collision><origin xyz="0 0 -0.2"/><geometry><box size="0.05 0.05 0.4"/></geometry></collision>
  </link>
  <joint name="hinge" type="continuous"><parent link="base"/><child link="rod"/><origin xyz="0.075 0 0"/>
    <axis xyz="1 0 0"/></joint>
</robot>
"""


def period_error(scale: float, reach: float, tau: float, dt: float, periods: float = 3.5) -> dict:
    """The pendulum's measured period against theory, and its amplitude after `periods` periods."""
    from atom_previz.engine import World, load_scene
    from atom_previz.engine.joints import JointReader, moment_of_inertia

    folder = Path(tempfile.mkdtemp())
    (folder / "one.urdf").write_text(URDF)
    (folder / "one.yaml").write_text(f"tau: {tau}\ndt: {dt}\ngravity: [0, 0, -9.81]\ncomponents:\n  - name: p\n"
                                     f"    urdf: {{file: one.urdf, scale: {scale}, hold: false, bond_reach: {reach},"
                                     " initial: {hinge: 0.2}}\n    damping: 0.0\n")
    model = load_scene(folder / "one.yaml")
    joint = model.joints[0]
    rod = np.asarray(model.x0)[joint.child]
    inertia = moment_of_inertia(rod, joint.axis, joint.point)
    d = rod - joint.point
    perp = d - np.outer(d @ joint.axis, joint.axis)
    theory = 2 * math.pi * math.sqrt(inertia / (np.linalg.norm(model.gravity) * np.linalg.norm(perp.sum(axis=0))))
    world, reader = World(model), JointReader.of(model)
    q, t = [reader.positions(world.state.x)[0]], [world.state.time]
    for _ in range(int(periods * theory / model.dt)):
        world.step(1)
        q.append(reader.positions(world.state.x)[0])
        t.append(world.state.time)
    q, t = np.array(q), np.array(t)
    c = q - q[len(q) // 2:].mean()
    down = [t[i] - c[i] * (t[i + 1] - t[i]) / (c[i + 1] - c[i]) for i in range(len(c) - 1) if c[i] > 0 >= c[i + 1]]
    measured = float(np.diff(down).mean()) if len(down) > 1 else math.nan
    return {"atoms": len(rod), "theory": theory, "measured": measured, "error": measured / theory - 1,
            "amplitude": float(np.abs(c[len(c) // 2:]).max())}


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--scale", type=float, default=40.0)
    p.add_argument("--bond-reach", type=float, default=3.0)
    p.add_argument("--tau", type=float, default=0.01)
    p.add_argument("--dt", type=float, default=0.01)
    a = p.parse_args()
    r = period_error(a.scale, a.bond_reach, a.tau, a.dt)
    print(f"scale {a.scale:g}, bond_reach {a.bond_reach:g}, tau {a.tau:g}, dt {a.dt:g}: {r['atoms']} atoms in the rod, "
          f"period {r['measured']:.4f} against {r['theory']:.4f} ({100 * r['error']:+.2f} %), amplitude "
          f"{r['amplitude']:.3f} rad (released at 0.2)")
    return 0


if __name__ == "__main__":
    from atom_previz.engine.jit import prepare_cache

    prepare_cache()
    sys.exit(main())
