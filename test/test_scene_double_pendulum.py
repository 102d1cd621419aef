"""The packaged double_pendulum scene: example-robot-data's double pendulum from its URDF, limp and undamped,
swings over the top chaotically (two runs a thousandth of a radian apart part a hundred times further) and
keeps its energy."""
import numpy as np

from atom_previz.engine import World, load_scene
from atom_previz.engine.joints import JointReader


def swing(nudge: float = 0.0):
    model = load_scene("double_pendulum")
    world = World(model)
    if nudge:
        x = world.state.x.copy()
        reader = JointReader.of(model)
        joint = model.joints[0]
        c, s = np.cos(nudge), np.sin(nudge)
        r = np.array([[1, 0, 0], [0, c, -s], [0, s, c]]) if abs(joint.axis[0]) > 0.5 else np.eye(3)
        moving = np.setdiff1d(np.arange(model.n_atoms), np.flatnonzero(model.fixed))
        x[moving] = (x[moving] - joint.point) @ r.T + joint.point  # everything below joint1 turned by `nudge`
        world.set_state(x, world.state.v)
        assert abs(reader.positions(x)[0] - 0.6 - nudge) < 1e-9
    reader = JointReader.of(model)
    e0 = world.energy()
    q, energy = [], []
    for _ in range(model.steps // 50):
        world.step(50)
        q.append(reader.positions(world.state.x))
        energy.append(world.energy())
    return np.array(q), np.array(energy), e0, world


def test_the_double_pendulum_swings_limp_and_keeps_its_energy():
    q, energy, e0, world = swing()
    kinetic = world.energy_terms()["kinetic"]
    assert np.ptp(q[:, 0]) > 5.0 and np.ptp(q[:, 1]) > 5.0  # both links swing over the top
    drift = np.abs(energy - e0).max() / abs(e0)
    assert drift < 0.01, drift  # 0.43 % on 2026-12-21, kinetic, bond and gravity energy together
    assert kinetic > 0


def test_two_runs_a_thousandth_of_a_radian_apart_part():
    a, _, _, _ = swing()
    b, _, _, _ = swing(1e-3)
    assert np.abs(a[:5] - b[:5]).max() < 5e-3  # close at first
    assert np.abs(a - b).max() > 0.1  # then a hundred times further apart: chaos (0.12 on 2026-12-21)
