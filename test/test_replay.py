"""verify (record/replay.py): a faithful bag replays exactly; a tampered value or a dropped command fails it."""
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("rclpy")

from geometry_msgs.msg import WrenchStamped  # noqa: E402
from std_msgs.msg import Float64MultiArray  # noqa: E402

from atom_previz.engine import World, load_scene  # noqa: E402
from atom_previz.record.replay import Command, replay_bag, run_commands  # noqa: E402
from atom_previz.ros.recording import WorldRecorder  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
SCENE = "paper_4_6_nonrigid_strings"
STEPS = 300
COMMANDS = [Command(20, "wrench", "left", (0.0, 4.0, 0.0)), Command(90, "actuators", data=(0.0, 0.0, 2.0)),
            Command(150, "wrench", "right", (-3.0, 0.0, 1.0)), Command(210, "wrench", "left", (0.0, 0.0, 0.0))]
TIMEOUT, MAX_FORCE = 0.5, 100.0


def _message(c: Command):
    if c.kind == "actuators":
        return Float64MultiArray(data=list(c.data))
    m = WrenchStamped()
    m.header.frame_id = c.frame_id
    m.wrench.force.x, m.wrench.force.y, m.wrench.force.z = c.force
    return m


def record(d, drop=None, tamper=None):
    """Drive the scene with COMMANDS as the node does and record it at 50 Hz; drop: a command index left
    out of the bag (the world still got it); tamper: (step, atom, dx) written into that one recorded state."""
    w = World(load_scene(SCENE))
    rec = WorldRecorder(w, d, rate=50.0, info=dict(command_timeout=TIMEOUT, max_force=MAX_FORCE))
    assert rec.ok, rec.error

    def on_step(world):
        s = world.state.step
        for i, c in enumerate(COMMANDS):
            if c.step == s and i != drop:
                rec.record_command(c.kind, _message(c))
        if rec.due() or s == STEPS:
            if tamper and tamper[0] == s:
                world.state.x[tamper[1], 0] += tamper[2]
                rec.record_state()
                world.state.x[tamper[1], 0] -= tamper[2]
            else:
                rec.record_state()

    run_commands(w, COMMANDS, STEPS, TIMEOUT, MAX_FORCE, on_step=on_step)
    assert rec.close() is not None
    return d


def verify(d):
    return subprocess.run([sys.executable, "-m", "atom_previz", "verify", str(d)], capture_output=True, text=True,
                          timeout=180, cwd=ROOT)


@pytest.fixture(scope="module")
def faithful(tmp_path_factory):
    return record(tmp_path_factory.mktemp("bags") / "faithful")


def test_a_faithful_bag_is_reproduced(faithful):
    rep = replay_bag(faithful)
    assert rep.commands == len(COMMANDS) and rep.states_compared > 20 and rep.exact, rep
    r = verify(faithful)
    assert r.returncode == 0, r.stdout + r.stderr
    assert f"{rep.states_compared}/{rep.states_compared} recorded states reproduced exactly" in r.stdout
    assert "energy at step 300 (replayed)" in r.stdout


def test_one_tampered_value_fails_naming_its_step_and_atom(tmp_path, faithful):
    from atom_previz.record.render import from_bag
    from atom_previz.record.reader import Bag

    step = int(from_bag(Bag(faithful)).steps[20])  # a recorded step after the first command
    assert step > 20
    # the smallest change float32 can hold at that coordinate: one unit in the last place
    x = np.float32(replay_state_x(step, 57))
    d = record(tmp_path / "tampered", tamper=(step, 57, float(np.spacing(x)) * 1.5))
    rep = replay_bag(d)
    assert rep.states_equal == rep.states_compared - 1 and rep.first_mismatch_step == step, rep
    assert rep.first_mismatch.startswith(f"step {step}, atom 57, field x: ")
    r = verify(d)
    assert r.returncode == 1
    assert f"first difference: step {step}, atom 57, field x: recorded " in r.stdout, r.stdout


def replay_state_x(step, atom):
    w = World(load_scene(SCENE))
    run_commands(w, COMMANDS, step, TIMEOUT, MAX_FORCE)
    return w.state.x[atom, 0]


def test_a_dropped_command_fails(tmp_path):
    d = record(tmp_path / "dropped", drop=2)  # the push on `right` at step 150 is not in the bag
    rep = replay_bag(d)
    assert rep.commands == len(COMMANDS) - 1 and not rep.exact
    assert rep.first_mismatch_step is not None and rep.first_mismatch_step > 150
    r = verify(d)
    assert r.returncode == 1 and f"first difference: step {rep.first_mismatch_step}, atom " in r.stdout


def _run(*args):
    return subprocess.run([sys.executable, "-m", "atom_previz", *args], capture_output=True, text=True, timeout=300,
                          cwd=ROOT)


def test_the_tutorials_controlled_run_bag_verifies(tmp_path):
    """run --controller holds each command until the next and never clamps (the gripper asks for up to 200 per
    atom, 2,400 per finger); its bag says so, and verify reproduces every recorded state."""
    r = _run("run", "gripper_lift", "--controller", "gripper_lift", "--record", str(tmp_path / "bag"))
    assert r.returncode == 0, r.stderr
    rep = replay_bag(tmp_path / "bag")
    assert rep.commands > 100 and rep.states_compared > 200 and rep.exact, rep
    assert not rep.notes
    v = _run("verify", str(tmp_path / "bag"))
    assert v.returncode == 0 and f"{rep.states_compared}/{rep.states_compared} recorded states" in v.stdout, v.stdout


def test_a_scripted_controller_bag_verifies_and_one_from_before_the_rules_were_written_too(tmp_path):
    """A pusher script whose servo asks for forces far over the node's clamp: recorded as `run` records it, and as
    `run` recorded before its bags named the command rules (no command_timeout/max_force, no node key)."""
    from atom_previz.control.scripted import Script, ScriptedRun

    (tmp_path / "push.yaml").write_text(
        "kind: scripted\nscene: pusher\ncontrol_dt: 0.03\ngains: {kp: 80, kd: 4, max_accel: 500}\n"
        "keyframes:\n  - {time: 0.2}\n  - {time: 1.5, offsets: {hand: [8, 3, 0]}}\n")
    for name, info in (("now", {"command_timeout": "0.0", "max_force": "0.0"}), ("before", None)):
        model = load_scene("pusher")
        w = World(model)
        rec = WorldRecorder(w, tmp_path / name, rate=40.0, info=info)
        runner = ScriptedRun(w, Script.load(str(tmp_path / "push.yaml")).controller(model),
                             on_command=lambda f, rec=rec: rec.record_command(
                                 "actuators", Float64MultiArray(data=[float(c) for c in f.ravel()])))
        rec.record_state()
        peak = 0.0
        while w.state.step < 200:
            runner.step(rec.steps_until_due())
            peak = max(peak, float(np.abs(w.control.force).max()) * 4)
            rec.maybe_record_state()
        assert rec.close() is not None
        assert peak > 100.0  # the node's default clamp would have cut these
        rep = replay_bag(tmp_path / name)
        assert rep.commands > 20 and rep.states_compared > 30 and rep.exact, (name, rep)
        assert bool(rep.notes) == (name == "before")
        if name == "before":
            assert "recorded by `run`" in rep.notes[0]
