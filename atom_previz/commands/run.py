"""`run SCENE`: run a scene headless; print a summary, or the final state with --json."""
from __future__ import annotations

import json
import sys
import time
from pathlib import Path


def add_arguments(p) -> None:
    from atom_previz.engine.model import INTEGRATORS

    p.add_argument("scene", metavar="SCENE", help="a scene file or a packaged scene's name (see `scenes`)")
    p.add_argument("--steps", type=int, help="number of steps (default: the scene's `steps`)")
    p.add_argument("--dt", type=float, help="integration step (default: the scene's `dt`, = tau)")
    p.add_argument("--integrator", choices=INTEGRATORS, help="default: the scene's `integrator`")
    p.add_argument("--json", action="store_true",
                   help='print one JSON object {"time", "steps", "positions", "velocities", "slips"} (and "joints" '
                        '{"names", "positions", "velocities"} when the scene has a robot)')
    p.add_argument("--record", metavar="DIR",
                   help="record a rosbag2 bag (MCAP) into DIR: markers, cloud, poses, /clock, /diagnostics; "
                        "log times = simulation time")
    p.add_argument("--record-rate", type=float, default=30.0, metavar="HZ",
                   help="states written per second of simulation time (default 30)")
    p.add_argument("--save-scene", metavar="PATH",
                   help="write the final state as a scene: PATH (YAML) and its arrays in PATH-stem.*.npz next to "
                        "it; `run PATH` continues the run")
    p.add_argument("--controller", metavar="SCRIPT",
                   help="a scripted controller drives the scene's actuators: a script file or a packaged script's "
                        "name (config/controllers/NAME.yaml, e.g. gripper_lift); recorded commands go on ~/actuators")
    p.add_argument("--record-compression", choices=("none", "zstd", "lz4"), default="none",
                   help="MCAP chunk compression (default none, as rosbag2)")
    p.add_argument("--strict", action="store_true",
                   help="an atom passing through a plane or another atom, or two colliding atoms starting closer "
                        "than 1, is an error (exit 3) instead of a warning")


def main(args) -> int:
    import numpy as np

    from atom_previz.console import fail
    from atom_previz.engine import SceneError, SimulationError, World, load_scene
    from atom_previz.engine.slips import SlipWatch

    if args.steps is not None and args.steps < 0:
        return fail(f"--steps must be >= 0, got {args.steps}")
    if args.dt is not None and not (np.isfinite(args.dt) and args.dt > 0):
        return fail(f"--dt must be a positive finite number, got {args.dt}")
    if args.record is not None and not args.record.strip():
        return fail("--record needs a directory")
    if not (np.isfinite(args.record_rate) and args.record_rate > 0):
        return fail(f"--record-rate must be a positive number of Hz, got {args.record_rate}")
    if args.save_scene is not None and (not args.save_scene.strip() or Path(args.save_scene).is_dir()):
        return fail(f"--save-scene needs a file path (its folder is made if missing), got {args.save_scene!r}")
    if args.save_scene is not None and _file_in_the_way(Path(args.save_scene)):
        return fail(f"--save-scene {args.save_scene}: {_file_in_the_way(Path(args.save_scene))} is a file, "
                    "not a folder")
    try:
        model = load_scene(args.scene)
    except SceneError as e:
        return fail(str(e))
    if args.save_scene is not None and model.joints:  # refused before any work: it would drop them silently
        return fail(f"--save-scene: {model.source} has robot joints (urdf:), which a saved scene cannot hold yet "
                    "(it would continue without them)")
    for line in model.warnings:  # loads, but likely not what was meant (degrees for radians, a 1-atom sphere)
        print(f"atom_previz: warning: {line}", file=sys.stderr)
    world = World(model, integrator=args.integrator, dt=args.dt)
    args._step = world.step
    if args.controller:
        from atom_previz.control.scripted import ScriptedRun, Script, ScriptError

        try:
            runner = ScriptedRun(world, Script.load(args.controller).controller(model))
        except ScriptError as e:
            return fail(f"--controller: {e}")
        args._step = runner.step
    steps = model.steps if args.steps is None else args.steps
    args._watch = SlipWatch(world)  # deep overlaps at the start, then pass-throughs between checks
    if args.strict and args._watch.first is not None:
        return fail(f"{model.source}: {args._watch.first.describe(model)} (--strict)", 3)
    e0 = world.energy()
    p0 = world.momentum()
    if args.record:
        from atom_previz.ros.recording import WorldRecorder

        errors = []

        def on_error(text):  # later I/O errors are reported as they happen; the run goes on without its bag
            errors.append(text)
            if args._recorder is not None:
                print(f"atom_previz: recording error: {text}", file=sys.stderr)

        args._recorder = None
        # run holds each command until the next and never clamps: the bag says so, so verify replays it alike
        args._recorder = WorldRecorder(world, args.record, rate=args.record_rate, compression=args.record_compression,
                                       on_error=on_error, info={"recorded_by": "run", "command_timeout": "0.0",
                                                                "max_force": "0.0"})
        if errors:  # an unusable folder: an error before the first step, not a whole run without its bag
            return fail(f"--record: {errors[0]}")
        if args.controller:
            from std_msgs.msg import Float64MultiArray

            def record_command(f, rec=args._recorder):  # each command as the node would have received it
                rec.record_command("actuators", Float64MultiArray(data=[float(c) for c in f.ravel()]))

            runner.on_command = record_command

            def record_trajectory(names, times, positions, rec=args._recorder):  # as ~/joint_trajectory takes it
                from builtin_interfaces.msg import Duration
                from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

                points = [JointTrajectoryPoint(positions=[float(q) for q in row], time_from_start=Duration(
                    sec=int(t), nanosec=int(round((t - int(t)) * 1e9)))) for t, row in zip(times, positions)]
                rec.record_command("joint_trajectory", JointTrajectory(joint_names=list(names), points=points))

            runner.on_trajectory = record_trajectory
    t0 = time.perf_counter()
    if args.record:
        code = _run_recorded(world, steps, args)
        if code is not None:
            return code
    else:
        try:
            slip = args._watch.advance(args._step, steps, stop=args.strict)
        except SimulationError as e:
            return fail(f"{model.source}: {e}{_slip_before(args._watch, model)}", 3)
        if slip is not None and args.strict:
            return fail(f"{model.source}: {slip.describe(model)} (--strict)", 3)
    wall = time.perf_counter() - t0
    _warn_slips(args._watch, model)
    st = world.state
    if args.save_scene:
        code = _save_scene(world, args.save_scene)
        if code:
            return code
    if args.json:
        out = {"time": st.time, "steps": st.step, "positions": st.x.tolist(), "velocities": st.v.tolist(),
               "slips": args._watch.summary(model)}
        if model.joints:  # a robot's joints, read from its atoms (engine/joints.py)
            from atom_previz.engine.joints import JointReader

            reader = JointReader.of(model)
            out["joints"] = {"names": reader.names, "positions": reader.positions(st.x).tolist(),
                             "velocities": reader.velocities(st.x, st.v).tolist()}
        json.dump(out, sys.stdout)
        sys.stdout.write("\n")
        return 4 if args.record and args._recorder.error else 0
    e1 = world.energy()
    p1 = world.momentum()
    print(f"scene       {model.name}: {model.description}")
    print(f"atoms       {model.n_atoms} in {len(model.components)} component(s), {model.n_bonds} bonds")
    print(f"integrator  {world.integrator}, dt {world.dt:g} (tau {model.tau:g})")
    taken = st.step - model.start_step
    stepping = args._watch.step_seconds or wall
    print(f"ran         {taken} steps to t = {st.time:.6g} in {stepping * 1e3:.1f} ms "
          f"({taken / stepping if stepping > 0 else float('inf'):.0f} steps/s); "
          f"slip checks {args._watch.check_seconds * 1e3:.1f} ms")
    terms = ", ".join(f"{k} {v:.6g}" for k, v in world.energy_terms().items())
    print(f"energy      {e0:.6g} -> {e1:.6g} ({terms})")
    print(f"momentum    {np.round(p0, 6).tolist()} -> {np.round(p1, 6).tolist()}")
    print(f"contacts    {world.contacts()} now; {world.neighbor_builds} neighbour-list builds, "
          f"{world.force_evaluations} force evaluations")
    w = args._watch
    checked = "every step checked" if w.checked == 1.0 else f"{w.checked:.0%} of steps checked for pairs, planes all"
    print(f"slips       {w.count}" + (f": the first at {w.first.describe(model)}" if w.first else " (no atom passed "
                                     "through a plane or another atom; none started closer than 1)")
          + f"; {checked}")
    for c in model.components:
        v = st.v[c.start:c.stop].mean(axis=0)
        x = st.x[c.start:c.stop].mean(axis=0)
        print(f"  {c.name:12s} centroid {np.round(x, 4).tolist()}  mean velocity {np.round(v, 4).tolist()}")
    if args.record:
        return _report_recording(args)
    return 0


def _save_scene(world, path: str) -> int:
    from atom_previz.console import fail
    from atom_previz.engine.scene_files import save_scene

    st = world.state
    try:
        save_scene(world.model, st.x, st.v, path, time=st.time, step=st.step, force=world.control.force)
    except OSError as e:
        return fail(f"--save-scene {path}: cannot write it: {e.strerror or e}")
    return 0


def _warn_slips(watch, model) -> None:
    """One warning line on stderr when atoms passed through a plane or each other (or started deep inside)."""
    if watch.count:
        more = f"; {watch.count} checks found one, the last at {watch.last.describe(model)}" if watch.count > 1 \
            else ""
        print(f"atom_previz: warning: {model.source}: {watch.first.describe(model)}{more} (--strict makes it "
              "an error)", file=sys.stderr)


def _slip_before(watch, model) -> str:
    """The first slip before a blow-up (often its cause), to end the error's one line with."""
    return f"; before it, at {watch.first.describe(model)}" if watch.first is not None else ""


def _file_in_the_way(path: Path) -> Path | None:
    """The first ancestor of path that exists as a file (so its folder cannot be made), or None."""
    for parent in path.resolve().parents:
        if parent.exists():
            return parent if not parent.is_dir() else None
    return None


class _Stop(Exception):
    """SIGTERM (or SIGINT) asked the run to stop; the bag is finished on the way out."""

    def __init__(self, signum):
        super().__init__(signum)
        self.signum = signum


def _run_recorded(world, steps, args):
    """Step the world, writing a state at every record tick; None when it ran to the end."""
    import signal

    from atom_previz.console import fail
    from atom_previz.engine import SimulationError

    stopped = []

    def stop(signum, frame):
        stopped.append(signum)  # acted on between two record ticks: a state is written whole or not at all

    old = {s: signal.signal(s, stop) for s in (signal.SIGINT, signal.SIGTERM)}
    rec = args._recorder
    t0 = time.perf_counter()
    end = world.state.step + steps
    code = None
    try:
        rec.record_state()
        while world.state.step < end:
            if stopped:
                raise _Stop(stopped[0])
            slip = args._watch.advance(args._step, min(end - world.state.step, rec.steps_until_due()),
                                       stop=args.strict)
            if slip is not None and args.strict:
                code = fail(f"{world.model.source}: {slip.describe(world.model)} (--strict)", 3)
                break
            if rec.ok and rec.due():
                wall = time.perf_counter() - t0
                rec.record_state(real_time_factor=world.state.time / wall if wall > 0 else float("inf"))
    except SimulationError as e:
        code = fail(f"{world.model.source}: {e}{_slip_before(args._watch, world.model)}", 3)
    except _Stop as s:
        name = signal.Signals(s.signum).name
        code = 128 + s.signum
        print(f"atom_previz: {name} at step {world.state.step} (t={world.state.time:.6g}); finishing the bag",
              file=sys.stderr)
    finally:
        if rec.ok and rec.last_step != world.state.step:
            rec.record_state()  # the last state reached is always in the bag
        meta = rec.close()  # a second Ctrl-C here is ignored: the bag is finished first
        for s, h in old.items():
            signal.signal(s, h)
        if meta is not None and code is not None:
            print(f"atom_previz: bag {args.record} closed: {meta['message_count']} messages up to "
                  f"t={meta['duration']['nanoseconds'] * 1e-9:.6g}", file=sys.stderr)
    return code


def _report_recording(args) -> int:
    rec = args._recorder
    if rec.error:
        return 4  # the error was reported when it happened; the simulation still ran
    meta = rec.recorder.metadata
    size = sum(f.stat().st_size for f in Path(args.record).iterdir())
    print(f"recorded    {args.record}: {meta['message_count']} messages ({rec.states} states at "
          f"{args.record_rate:g} Hz of sim time), {size / 1e6:.3g} MB")
    return 0
