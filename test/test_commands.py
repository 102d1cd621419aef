"""Force commands -> per-atom forces (atom_previz.control.commands): pure numpy, no ROS."""
import numpy as np
import pytest

from atom_previz.engine import World, build_model
from atom_previz.control.commands import CommandError, Commands


@pytest.fixture
def model():
    return build_model({"components": [
        {"name": "cube", "block": {"counts": [3, 2, 2], "start": [0, 0, 0], "spacing": 2.0},
         "actuators": {"corner": [0], "top": [8, 9, 10, 11]}},
        {"name": "rod", "string": {"count": 4, "start": [20, 0, 0], "step": [0, 0, 1.0]}, "bonds": {"nearest": 1}},
    ], "collide": "none"})


def field(cmd, model, now=0.0):
    """The force field, written into one array per Commands (apply rewrites only on change)."""
    out = cmd.__dict__.setdefault("_field", np.zeros((model.n_atoms, 3)))
    cmd.apply(model.x0, now, out)
    return out.copy()


def test_force_is_spread_evenly_over_the_component(model):
    cmd = Commands(model)
    cmd.set_wrench("cube", [12.0, 0, -6.0], [0, 0, 0], now=0.0)
    f = field(cmd, model)
    np.testing.assert_allclose(f[:12], np.tile([1.0, 0, -0.5], (12, 1)))
    np.testing.assert_array_equal(f[12:], 0.0)


def test_torque_gives_zero_net_force_and_the_torque(model):
    cmd = Commands(model)
    torque = np.array([1.0, -2.0, 3.0])
    cmd.set_wrench("cube", [0, 0, 0], torque, now=0.0)
    f = field(cmd, model)[:12]
    r = model.x0[:12] - model.x0[:12].mean(axis=0)
    np.testing.assert_allclose(f.sum(axis=0), 0.0, atol=1e-12)
    np.testing.assert_allclose(np.cross(r, f).sum(axis=0), torque, atol=1e-12)


def test_torque_about_a_rods_own_axis_is_dropped(model):
    cmd = Commands(model)
    cmd.set_wrench("rod", [0, 0, 0], [1.0, 0.0, 5.0], now=0.0)  # rod along z: only x can turn it
    f = field(cmd, model)[12:]
    r = model.x0[12:] - model.x0[12:].mean(axis=0)
    np.testing.assert_allclose(f.sum(axis=0), 0.0, atol=1e-12)
    np.testing.assert_allclose(np.cross(r, f).sum(axis=0), [1.0, 0.0, 0.0], atol=1e-9)


def test_actuators_in_scene_order_and_wrench_on_an_actuator(model):
    cmd = Commands(model)
    cmd.set_actuators([0, 0, 3.0, 4.0, 0, 0], now=0.0)  # cube/corner, cube/top
    f = field(cmd, model)
    np.testing.assert_allclose(f[0], [0, 0, 3.0])
    np.testing.assert_allclose(f[8:12], np.tile([1.0, 0, 0], (4, 1)))
    assert np.count_nonzero(f.any(axis=1)) == 5
    cmd.set_wrench("cube/top", [0, 8.0, 0], [0, 0, 0], now=0.0)
    f = field(cmd, model)
    np.testing.assert_allclose(f[8:12], np.tile([1.0, 2.0, 0], (4, 1)))


def test_timeout_and_replacement(model):
    cmd = Commands(model, timeout=0.5)
    cmd.set_wrench("cube", [12.0, 0, 0], [0, 0, 0], now=1.0)
    assert cmd.next_expiry() == pytest.approx(1.5)
    assert field(cmd, model, now=1.49)[0, 0] == 1.0
    assert not field(cmd, model, now=1.51).any()
    cmd.set_wrench("cube", [12.0, 0, 0], [0, 0, 0], now=2.0)
    cmd.set_wrench("cube", [0, 24.0, 0], [0, 0, 0], now=2.1)  # replaces
    np.testing.assert_allclose(field(cmd, model, now=2.2)[0], [0, 2.0, 0])
    forever = Commands(model, timeout=0.0)
    forever.set_actuators([1, 0, 0, 0, 0, 0], now=0.0)
    assert field(forever, model, now=1e6)[0, 0] == 1.0


def test_clamp(model):
    cmd = Commands(model, max_force=6.0)
    assert cmd.set_wrench("cube", [0, 0, 120.0], [0, 0, 0], now=0.0)
    np.testing.assert_allclose(field(cmd, model)[0], [0, 0, 0.5])
    assert cmd.set_actuators([30.0, 40.0, 0, 1.0, 0, 0], now=0.0)
    np.testing.assert_allclose(field(cmd, model)[0], [3.6, 4.8, 0.5])
    assert not cmd.set_wrench("rod", [1.0, 0, 0], [0, 0, 0], now=0.0)


@pytest.mark.parametrize("call, words", [
    (lambda c: c.set_wrench("", [1, 0, 0], [0, 0, 0], 0.0), ["header.frame_id", "empty", "cube"]),
    (lambda c: c.set_wrench("arm", [1, 0, 0], [0, 0, 0], 0.0), ["header.frame_id", "'arm'", "rod"]),
    (lambda c: c.set_wrench("cube", [1, float("nan"), 0], [0, 0, 0], 0.0), ["wrench.force.y", "nan"]),
    (lambda c: c.set_wrench("cube", [1, 0, 0], [0, 0, float("-inf")], 0.0), ["wrench.torque.z", "inf"]),
    (lambda c: c.set_actuators([1.0] * 5, 0.0), ["data has 5 values", "expected 6", "cube/corner"]),
    (lambda c: c.set_actuators([0, 0, 0, 0, float("inf"), 0], 0.0), ["data[4]", "cube/top"]),
])
def test_bad_commands_name_the_field_and_change_nothing(model, call, words):
    cmd = Commands(model, wrench_topic="/atom_previz/wrench", actuators_topic="/atom_previz/actuators")
    cmd.set_wrench("rod", [4.0, 0, 0], [0, 0, 0], 0.0)
    before = field(cmd, model)
    with pytest.raises(CommandError) as e:
        call(cmd)
    msg = str(e.value)
    assert "\n" not in msg and msg.startswith("/atom_previz/") and msg.startswith(e.value.topic)
    assert e.value.field and e.value.field.split(".")[0] in msg
    for w in words:
        assert w in msg, msg
    np.testing.assert_array_equal(field(cmd, model), before)


def test_no_actuators_declared():
    m = build_model({"components": [{"name": "s", "string": {"count": 2, "start": [0, 0, 0], "step": [1, 0, 0]}}]})
    with pytest.raises(CommandError, match="declares no actuators"):
        Commands(m).set_actuators([0, 0, 0], 0.0)


def test_commands_drive_the_world(model):
    w = World(model)
    cmd = Commands(model, timeout=0.0)
    cmd.set_wrench("rod", [0, 4.0, 0], [0, 0, 0], now=0.0)
    cmd.apply(w.state.x, w.state.time, w.control.force)
    w.step(100)
    v = w.state.v
    np.testing.assert_allclose(v[12:].mean(axis=0), [0, 1.0 * 100 * model.dt, 0], rtol=1e-9, atol=1e-12)
    np.testing.assert_array_equal(v[:12], 0.0)


def test_actuator_forces_spread_as_the_in_process_control_does(model):
    """One rule (engine.state.spread_force): ~/actuators and Control.set_actuators give the same bits."""
    from atom_previz.engine.state import Control

    forces = np.array([[0.3, -1.7, 2.9], [1e-3, 7.0, -0.1]])
    cmd = Commands(model)
    cmd.set_actuators(forces.ravel(), now=0.0)
    ctl = Control(model.n_atoms)
    ctl.set_actuators(model.actuators, forces)
    np.testing.assert_array_equal(field(cmd, model), ctl.force)
