"""Momentum is conserved to round-off in every scene without damping, gravity or external force."""
import numpy as np
import pytest

from atom_previz.engine import INTEGRATORS, SimulationError, World, load_scene, packaged_scenes

FREE = [n for n in sorted(packaged_scenes())
        if not load_scene(n).damping.any() and not load_scene(n).gravity.any()]


def test_there_are_free_scenes():
    assert len(FREE) >= 12


@pytest.mark.parametrize("integrator", INTEGRATORS)
@pytest.mark.parametrize("name", FREE)
def test_momentum_conserved(name, integrator):
    m = load_scene(name)
    w = World(m, integrator=integrator)
    p0 = w.momentum()
    scale = np.abs(m.v0).sum() + 1.0
    steps = min(m.steps, 1000)
    try:
        w.step(steps)
    except SimulationError:  # explicit Euler gains energy until it runs away: check the last good state
        assert integrator == "euler"
        steps = w.state.step
    assert np.abs(w.momentum() - p0).max() < 1e-12 * scale * max(1, steps / 100) + 1e-12


def test_damping_and_gravity_change_momentum_as_they_should():
    m = load_scene("paper_4_3_headon_rest").replace(gravity=np.array([0.0, 0.0, -9.81]))
    w = World(m)
    w.step(100)
    # gravity adds g t per atom; the collision adds nothing in total
    np.testing.assert_allclose(w.momentum(), m.v0.sum(axis=0) + [0, 0, -9.81 * 2 * 1.0], atol=1e-9)


def test_external_force_is_an_acceleration():
    m = load_scene("paper_4_1_bond")
    w = World(m)
    w.control.set_atoms([0, 1], [0.0, 0.0, 2.0])
    w.step(50)
    np.testing.assert_allclose(w.momentum(), [0, 0, 2 * 2.0 * 0.5], atol=1e-9)
