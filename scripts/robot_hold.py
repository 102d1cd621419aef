#!/usr/bin/env python3
"""A held robot from example-robot-data on a floor under gravity: how well its motors hold and reach, and how
much its links bend (docs/robots.md, "Holding and reaching").

For each setting: every joint's error after --seconds of holding; then, from that hold, a step of --step rad
(--slide m for a prismatic joint) on each joint in turn (a fresh world each): the time until it stays within
0.02 of its new target and the largest error of the other joints meanwhile; and, while holding, the links'
bending (the largest RMS distance of a body's atoms from its Kabsch fit) and the axles' wobble (the largest
angle of a child's turn off its axis).

    .venv/bin/python scripts/robot_hold.py [--robot ur5|panda] [--tau 0.01] [--dt 0.01] [--gravity 9.81]
        [--scale 40] [--bond-reach 3] [--bandwidth 10] [--max-velocity 0.5] [--seconds 3] [--step 0.5]
        [--joints all|none|NAME,NAME] [--json]
    .venv/bin/python scripts/robot_hold.py --chart docs/robot_bending.png   (the bending sweep, charted)
"""
from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

ROBOTS = {
    "ur5": ("package://example-robot-data/robots/ur_description/urdf/ur5_robot.urdf",
            {"shoulder_lift_joint": -1.2, "elbow_joint": 1.0}),
    "panda": ("package://example-robot-data/robots/panda_description/urdf/panda.urdf",
              {"panda_joint2": 0.3, "panda_joint4": -1.8, "panda_joint6": 2.0}),
}
TOLERANCE = 0.02  # rad


def scene_text(robot: str, tau: float, dt: float, gravity: float, scale: float, reach: float, bandwidth: float,
               speed: float = 1.0) -> str:
    urdf, initial = ROBOTS[robot]
    init = ", ".join(f"{k}: {v}" for k, v in initial.items())
    motors = f"{{bandwidth: {bandwidth}, max_velocity: {speed}}}"
    return (f"tau: {tau}\ndt: {dt}\ngravity: [0, 0, {-gravity}]\ncomponents:\n  - name: arm\n"
            f"    urdf: {{file: {urdf}, scale: {scale}, bond_reach: {reach}, motors: {motors}, initial: {{{init}}}}}\n"
            "    damping: 0.05\nplanes:\n  - {name: floor, point: [0, 0, -1], normal: [0, 0, 1]}\n")


def wobble(reader, frames) -> float:
    """The largest angle (rad) of a child's rotation relative to its parent off the joint axis."""
    worst = 0.0
    for j, (p, c) in zip(reader.joints, reader.sides):
        r = frames[p][0].T @ frames[c][0]
        a = np.asarray(j.axis)
        # the swing: the angle between the axis and its image under r (a twist leaves it in place)
        worst = max(worst, math.acos(min(1.0, max(-1.0, float(a @ (r @ a))))))
    return worst


def bending(reader, x) -> float:
    """The largest RMS distance (radii) of a body's atoms from their Kabsch fit."""
    from atom_previz.engine.poses import kabsch

    worst = 0.0
    for ref, body in zip(reader.ref, reader.bodies):
        r, t = kabsch(ref, x[body])
        worst = max(worst, float(np.sqrt(((x[body] - ref @ r.T - t) ** 2).sum(axis=1).mean())))
    return worst


def measure(a) -> dict:
    from atom_previz.engine import World, load_scene_text

    text = scene_text(a.robot, a.tau, a.dt, a.gravity, a.scale, a.bond_reach, a.bandwidth, a.max_velocity)
    model = load_scene_text(text, str(ROOT / "robot_hold.yaml"))
    out = {"robot": a.robot, "atoms": model.n_atoms, "tau": a.tau, "dt": a.dt, "gravity": a.gravity,
           "scale": a.scale, "bond_reach": a.bond_reach, "bandwidth": a.bandwidth}
    world = World(model)
    motors = world.motors
    start = time.perf_counter()
    hold_steps = int(round(a.seconds / model.dt))
    world.step(hold_steps)
    out["wall_per_sim_s"] = (time.perf_counter() - start) / a.seconds
    motors.reader.last = motors.positions.copy()
    frames = motors.reader.frames(world.state.x)
    out["hold_error"] = float(np.abs(motors.positions - motors.targets).max())
    out["bending"] = bending(motors.reader, world.state.x)
    out["wobble"] = wobble(motors.reader, frames)
    held = (world.state.x.copy(), world.state.v.copy(), world.state.time, world.state.step,
            [a.copy() for a in motors.state])
    free = [j.name for j in model.joints if j.mimic is None]  # a mimic joint follows its leader
    names = free if a.joints == "all" else [] if a.joints == "none" else a.joints.split(",")
    out["steps"] = {}
    for name in names:
        w = World(model)
        m = w.motors
        w.set_state(held[0], held[1], held[2], held[3])
        for mine, kept in zip(m.state, held[4]):
            mine[:] = kept
        i = m.index[name]
        step = a.step if model.joints[i].type != "prismatic" else a.slide
        goal = float(m.targets[i] + step)
        m.command([name], "position", [goal])
        settled, others, t = None, 0.0, 0.0
        for _ in range(int(round(a.seconds / model.dt))):
            w.step(1)
            t += model.dt
            e = m.positions - m.targets
            e[i] = m.positions[i] - goal
            others = max(others, float(np.abs(np.delete(e, i)).max()) if e.shape[0] > 1 else 0.0)
            if abs(e[i]) > TOLERANCE:
                settled = None
            elif settled is None:
                settled = t
        out["steps"][name] = {"step": step, "reached_in": settled, "others_worst": others}
    return out


SWEEP = ((0.01, 9.81), (0.002, 9.81), (0.01, 2.0), (0.01, 1.0), (0.005, 1.0), (0.01, 0.5), (0.005, 0.5))


def chart(a, out: str) -> None:
    """Hold the robot --seconds at each (tau = dt, g) of SWEEP and chart its links' bending and its axles'
    wobble against g x tau, each point labelled with its wall time per simulated second."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = []
    for tau, g in SWEEP:
        a.tau, a.dt, a.gravity, a.joints = tau, tau, g, "none"
        r = measure(a)
        rows.append((tau, g, r["bending"], math.degrees(r["wobble"]), r["wall_per_sim_s"]))
        print(f"tau {tau:g}, g {g:g}: bending {r['bending']:.3f} radii RMS, wobble "
              f"{math.degrees(r['wobble']):.2f} deg, {r['wall_per_sim_s']:.2f} s wall per simulated s", flush=True)
    fig, ax = plt.subplots(figsize=(7, 4.2))
    gt = np.array([t * g for t, g, *_ in rows])
    ax.loglog(gt, [r[2] for r in rows], "o", color="tab:red", label="links' bending (RMS from rigid)")
    seen = []
    for (tau, g, bend, _, wall), x in zip(rows, gt):
        twin = any(abs(x / other - 1) < 0.05 for other in seen)  # the same g x tau: label on the other side
        seen.append(x)
        ax.annotate(f"tau {tau:g}, g {g:g}\n{wall:.2f} s/s", (x, bend), textcoords="offset points",
                    xytext=(-6, 4) if twin else (6, -14), ha="right" if twin else "left", fontsize=7)
    ax.axhline(0.1, color="grey", lw=0.8, ls="--")
    ax.text(gt.max(), 0.105, "0.1 radii", fontsize=7, color="grey", ha="right")
    ax.set_xlabel("g x tau (gravity times the bonds' time constant)")
    ax.set_ylabel("radii RMS")
    ax.set_title(f"{a.robot} at scale {a.scale:g} held {a.seconds:g} s: bending against g x tau "
                 "(wall time per simulated s)", fontsize=9)
    ax.legend(fontsize=8, loc="upper left")
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    print(f"wrote {out}")


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--robot", choices=sorted(ROBOTS), default="ur5")
    p.add_argument("--tau", type=float, default=0.01)
    p.add_argument("--dt", type=float, default=None, help="default: tau")
    p.add_argument("--gravity", type=float, default=9.81)
    p.add_argument("--scale", type=float, default=40.0)
    p.add_argument("--bond-reach", type=float, default=3.0)
    p.add_argument("--bandwidth", type=float, default=10.0)
    p.add_argument("--max-velocity", type=float, default=0.5)
    p.add_argument("--seconds", type=float, default=3.0)
    p.add_argument("--step", type=float, default=0.5, help="rad, for a revolute joint")
    p.add_argument("--slide", type=float, default=0.02, help="m, for a prismatic joint")
    p.add_argument("--joints", default="all")
    p.add_argument("--json", action="store_true")
    p.add_argument("--chart", metavar="PNG", help="hold at each setting of a sweep of tau and g, and chart it")
    a = p.parse_args()
    a.dt = a.tau if a.dt is None else a.dt
    if a.chart:
        a.seconds = 6.0 if a.seconds == 3.0 else a.seconds
        chart(a, a.chart)
        return 0
    r = measure(a)
    if a.json:
        print(json.dumps(r))
        return 0
    print(f"{r['robot']}: {r['atoms']} atoms, tau {r['tau']:g}, dt {r['dt']:g}, g {r['gravity']:g}, "
          f"scale {r['scale']:g}, bond_reach {r['bond_reach']:g}, bandwidth {r['bandwidth']:g}, max_velocity "
          f"{a.max_velocity:g}: held {a.seconds:g} s: worst joint error "
          f"{r['hold_error']:.4f} rad, bending {r['bending']:.3f} radii RMS, wobble {math.degrees(r['wobble']):.2f} "
          f"deg "
          f"({r['wall_per_sim_s']:.2f} s wall per simulated s)")
    for name, s in r["steps"].items():
        reached = "not within 0.02" if s["reached_in"] is None else f"within 0.02 after {s['reached_in']:.2f} s"
        print(f"  {name} +{s['step']:g}: {reached}, others at most {s['others_worst']:.4f} off")
    return 0


if __name__ == "__main__":
    from atom_previz.engine.jit import prepare_cache

    prepare_cache()
    sys.exit(main())
