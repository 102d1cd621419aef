"""Joint motors (atom_previz.engine.motors): internal forces that hold, move and push a robot's joints, measured
on its atoms; checked against a plain reference (test/reference.py), rigid-body theory and the momentum laws."""
from __future__ import annotations

import math

import numpy as np
import pytest

from atom_previz.engine import World, load_scene_text
from atom_previz.engine.joints import moment_of_inertia
from atom_previz.engine.motors import CommandError, Trajectory

import reference

UR5 = "package://example-robot-data/robots/ur_description/urdf/ur5_robot.urdf"

ARM = """<?xml version="1.0"?>
<robot name="arm">
  <link name="base"><collision><geometry><box size="0.1 0.1 0.1"/></geometry></collision></link>
  <link name="upper"><collision><origin xyz="0 0 -0.15"/><geometry><box size="0.06 0.06 0.3"/></geometry></collision>
  </link>
  <link name="lower"><collision><origin xyz="0 0 -0.1"/><geometry><box size="0.06 0.06 0.2"/></geometry></collision>
  </link>
  <joint name="shoulder" type="revolute"><parent link="base"/><child link="upper"/><origin xyz="0.08 0 0"/>
    <axis xyz="1 0 0"/><limit lower="-0.5" upper="0.5" effort="1" velocity="1"/></joint>
  <joint name="elbow" type="revolute"><parent link="upper"/><child link="lower"/><origin xyz="0.07 0 -0.3"/>
    <axis xyz="1 0 0"/><limit lower="-2" upper="2" effort="1" velocity="1"/>MIMIC</joint>
</robot>
"""


def arm(tmp_path, extra: str = "", gravity: float = 9.81, mimic: str = "", tau: float = 0.01):
    (tmp_path / "arm.urdf").write_text(ARM.replace("MIMIC", mimic))
    text = (f"tau: {tau}\ngravity: [0, 0, {-gravity}]\ncomponents:\n  - name: arm\n"
            f"    urdf: {{file: arm.urdf, scale: 40{extra}}}\n    damping: 0.05\n")
    return load_scene_text(text, str(tmp_path / "arm.yaml"))


def ur5(tmp_path, extra: str = "", gravity: float = 9.81, damping: float = 0.05, floor: bool = True):
    text = (f"tau: 0.01\ngravity: [0, 0, {-gravity}]\ncomponents:\n  - name: arm\n    urdf: {{file: {UR5}, "
            f"initial: {{shoulder_lift_joint: -1.2, elbow_joint: 1.0}}{extra}}}\n    damping: {damping}\n")
    if floor:
        text += "planes:\n  - {name: floor, point: [0, 0, -1], normal: [0, 0, 1]}\n"
    return load_scene_text(text, str(tmp_path / "ur5.yaml"))


@pytest.mark.parametrize("base", ["fixed", "floating"])
def test_the_kernel_agrees_with_the_plain_reference(tmp_path, base):
    """Every mode, a mimic joint and a limit stop, at a disturbed state: the same forces, efforts and positions
    (a floating robot's reactions too)."""
    extra = ", fixed_base: false" if base == "floating" else ""
    model = arm(tmp_path, extra, mimic='<mimic joint="shoulder" multiplier="-1" offset="0.1"/>')
    w = World(model)
    m = w.motors
    rng = np.random.default_rng(3)
    x = w.state.x + rng.normal(scale=0.05, size=w.state.x.shape)
    v = rng.normal(scale=0.3, size=w.state.x.shape)
    for mode, value in (("position", 0.3), ("velocity", -0.4), ("effort", 50.0)):
        m.command(["shoulder"], mode, [value])
        m.state.integral[:] = [0.01, -0.02]
        expected = reference.motor_forces(m, x, v, model.dt)
        out = np.zeros_like(x)
        m.forces(x, v, 0.0, model.dt, out)
        np.testing.assert_allclose(out, expected[0], rtol=1e-9, atol=1e-9 * np.abs(expected[0]).max())
        np.testing.assert_allclose(m.efforts, expected[1], rtol=1e-9)
        np.testing.assert_allclose(m.positions, expected[2], atol=1e-12)
    m.limp()
    x = w.state.x.copy()
    x[m.carried(0)] = (x[m.carried(0)] - model.joints[0].point) @ np.array(  # 0.7 rad: beyond the 0.5 limit
        [[1, 0, 0], [0, math.cos(0.7), math.sin(0.7)], [0, -math.sin(0.7), math.cos(0.7)]]) + model.joints[0].point
    expected = reference.motor_forces(m, x, v, model.dt)
    out = np.zeros_like(x)
    m.forces(x, v, 0.0, model.dt, out)
    assert m.positions[0] == pytest.approx(0.7, abs=1e-9) and m.efforts[0] < 0  # the stop pushes it back
    np.testing.assert_allclose(out, expected[0], rtol=1e-9, atol=1e-9 * np.abs(expected[0]).max())


def test_an_effort_is_internal_momentum_and_angular_momentum_are_kept(tmp_path):
    model = ur5(tmp_path, ", fixed_base: false, hold: false", gravity=0.0, damping=0.0, floor=False)
    w = World(model)
    w.motors.command(w.motors.names, "effort", [300.0, -200.0, 100.0, 20.0, -5.0, 2.0])
    w.step(100)
    x, v = w.state.x, w.state.v
    assert np.abs(v.sum(axis=0)).max() < 1e-9
    assert np.abs(np.cross(x - x.mean(axis=0), v).sum(axis=0)).max() < 1e-8
    assert np.abs(w.motors.positions - np.array([j.q0 for j in model.joints])).max() > 0.01  # it did move


def test_a_child_starts_turning_at_effort_over_its_moment_of_inertia(tmp_path):
    """A fixed parent, a limp arm, no gravity: the shoulder's child (and what it carries) accelerates at
    tau / I about the axis, I from its atoms (the rate after a step, exactly: nothing loads the axle yet)."""
    model = arm(tmp_path, ", hold: false", gravity=0.0)
    w = World(model)
    m = w.motors
    inertia = moment_of_inertia(model.x0[m.carried(0)], model.joints[0].axis, model.joints[0].point)
    m.command(["shoulder"], "effort", [100.0])
    w.step(1)
    w.step(1)  # the rate measured at the start of the second step
    assert m.velocities[0] / model.dt == pytest.approx(100.0 / inertia, rel=1e-6)


def test_a_held_ur5_holds_under_gravity_and_reaches_a_step(tmp_path):
    """At scale 40 on a floor under g = 9.81: every joint within 0.02 rad after 3 s of holding; then +0.5 rad on
    the elbow is reached within 0.02 rad in 3 s, the other joints staying within 0.02 (scripts/robot_hold.py
    measures every joint)."""
    model = ur5(tmp_path)
    w = World(model)
    m = w.motors
    w.step(300)
    assert np.abs(m.positions - m.targets).max() < 0.02
    elbow = m.index["elbow_joint"]
    goal = float(m.targets[elbow] + 0.5)
    m.command(["elbow_joint"], "position", [goal])
    others = 0.0
    for _ in range(300):
        w.step(1)
        others = max(others, float(np.abs(np.delete(m.positions - m.targets, elbow)).max()))
    assert abs(m.positions[elbow] - goal) < 0.02
    assert others < 0.02, others  # 0.0016 on 2026-12-21 (scripts/robot_hold.py)


def test_a_position_beyond_a_limit_is_clamped_and_held_there(tmp_path):
    w = World(arm(tmp_path))
    m = w.motors
    assert m.command(["shoulder"], "position", [0.9]) == ["shoulder"]
    assert m.state.goal[0] == 0.5  # moving there at the joint's speed
    w.step(300)
    assert m.positions[0] == pytest.approx(0.5, abs=0.02)


def test_a_pushed_joint_stops_at_its_limit(tmp_path):
    """An effort that would turn the shoulder far past its upper limit (0.5 rad): the stop holds it there."""
    model = arm(tmp_path, ", hold: false", gravity=0.0)
    w = World(model)
    m = w.motors
    m.command(["shoulder"], "effort", [0.3 * m.limits[0]])
    worst = 0.0
    for _ in range(300):
        w.step(1)
        worst = max(worst, float(m.positions[0]))
    assert 0.5 < worst < 0.6 and m.positions[0] == pytest.approx(0.5, abs=0.06), (worst, m.positions[0])


def test_velocity_mode_moves_at_the_commanded_rate(tmp_path):
    w = World(arm(tmp_path))
    m = w.motors
    m.command(["elbow"], "velocity", [0.5])
    w.step(100)
    start = float(m.positions[1])
    w.step(100)
    assert (m.positions[1] - start) / 1.0 == pytest.approx(0.5, abs=0.02)


def test_a_mimic_joint_follows_its_leader(tmp_path):
    w = World(arm(tmp_path, mimic='<mimic joint="shoulder" multiplier="-1" offset="0.1"/>'))
    m = w.motors
    assert m.positions[1] == pytest.approx(0.1, abs=1e-9)  # placed by its leader at the start
    m.command(["shoulder"], "position", [0.3])
    w.step(300)
    assert m.positions[0] == pytest.approx(0.3, abs=0.01)
    assert m.positions[1] == pytest.approx(-0.2, abs=0.02)
    with pytest.raises(CommandError, match="mimics 'shoulder': command its leader"):
        m.command(["elbow"], "position", [0.0])


def test_a_trajectory_is_followed_in_simulation_time(tmp_path):
    t = Trajectory(("shoulder", "elbow"), np.array([1.0, 2.0]), np.array([[0.2, 0.5], [0.4, 1.0]]))
    q, rate = t.sample(1.5, np.zeros(2))
    np.testing.assert_allclose(q, [0.3, 0.75])
    np.testing.assert_allclose(rate, [0.2, 0.5])
    q, rate = t.sample(0.5, np.zeros(2))  # from the start positions toward the first point
    np.testing.assert_allclose(q, [0.1, 0.25])
    cubic = Trajectory(("shoulder",), np.array([1.0]), np.array([[1.0]]), np.array([[0.0]]))
    assert cubic.sample(0.5, np.zeros(1))[0][0] == pytest.approx(0.5)  # Hermite, symmetric about the middle
    assert cubic.sample(0.0, np.zeros(1))[1][0] == pytest.approx(0.0)  # starts at rest
    w = World(arm(tmp_path))
    m = w.motors
    m.follow(t, w.state.time)
    w.step(150)
    assert m.targets[1] == pytest.approx(float(t.sample(w.state.time - w.model.dt, np.zeros(2))[0][1]), abs=1e-9)
    w.step(250)
    assert m.positions == pytest.approx([0.4, 1.0], abs=0.02)
    m.command(["elbow"], "position", [0.0])  # a command takes its joint from the trajectory
    assert m.trajectory is None


@pytest.mark.parametrize("names, mode, values, message", [
    (["nope"], "position", [0.0], "unknown joint 'nope' (joints: shoulder, elbow)"),
    (["shoulder"], "position", [0.0, 1.0], "1 joint name(s) but 2 position value(s)"),
    (["shoulder"], "effort", [math.nan], "effort values must be finite"),
    (["shoulder"], "torque", [1.0], "mode must be one of position, velocity, effort, got 'torque'"),
    (["shoulder", "shoulder"], "position", [0.0, 0.1], "a joint is named twice"),
], ids=["unknown", "lengths", "finite", "mode", "twice"])
def test_bad_commands_are_one_line_and_change_nothing(tmp_path, names, mode, values, message):
    m = World(arm(tmp_path)).motors
    before = (m.modes(), m.targets.copy())
    with pytest.raises(CommandError) as e:
        m.command(names, mode, values)
    assert message in str(e.value) and "\n" not in str(e.value)
    assert m.modes() == before[0] and np.array_equal(m.targets, before[1])


def test_an_effort_beyond_the_limit_is_clamped(tmp_path):
    m = World(arm(tmp_path, ", motors: {max_effort: {elbow: 7}}")).motors
    assert m.command(["elbow"], "effort", [10.0]) == ["elbow"]
    assert m.state.command[1] == 7.0 and m.limits[1] == 7.0


def test_reset_goes_back_to_the_scenes_hold(tmp_path):
    w = World(arm(tmp_path))
    m = w.motors
    m.command(["elbow"], "effort", [5.0])
    w.step(10)
    w.reset()
    assert m.modes() == ["position", "position"] and m.targets == pytest.approx([0.0, 0.0])
