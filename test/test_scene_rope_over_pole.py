"""The packaged robotics scene rope_over_pole: a rope falls across a fixed horizontal cylinder and drapes.

One run of the scene (module fixture, sampled every SAMPLE steps) feeds every assertion.
"""
from __future__ import annotations

import numpy as np
import pytest

from atom_previz.engine import World, load_scene
from atom_previz.engine.parts import rpy_matrix

SAMPLE = 10  # steps between samples
RADIUS, LENGTH, CENTRE = 2.0, 16.0, np.array([0.0, 0.0, 10.0])  # the pole's shape and pose in the scene


@pytest.fixture(scope="module")
def run():
    m = load_scene("rope_over_pole")
    pole, rope = (next(c for c in m.components if c.name == n) for n in ("pole", "rope"))
    P, R = slice(pole.start, pole.stop), slice(rope.start, rope.stop)
    w = World(m)
    x0 = w.state.x[P].copy()
    axis = rpy_matrix(np.pi / 2, 0.0, 0.0) @ [0.0, 0.0, 1.0]  # the scene's rpy turns local z
    out = dict(model=m, P=P, R=R, pole_moved=False, pole_speed=0.0, closest=np.inf, inside=np.inf)
    for _ in range(m.steps // SAMPLE):
        w.step(SAMPLE)
        x = w.state.x
        out["pole_moved"] |= x[P].tobytes() != x0.tobytes()
        out["pole_speed"] = max(out["pole_speed"], float(np.abs(w.state.v[P]).max()))
        out["closest"] = min(out["closest"], float(np.linalg.norm(x[R][:, None] - x[P][None], axis=2).min()))
        rel = x[R] - CENTRE
        along = rel @ axis
        radial = np.linalg.norm(rel - along[:, None] * axis, axis=1)
        within = np.abs(along) <= LENGTH / 2
        if within.any():
            out["inside"] = min(out["inside"], float(radial[within].min()))
    out.update(x=w.state.x.copy(), v=w.state.v.copy(), axis=axis)
    return out


def test_the_pole_is_a_fixed_horizontal_cylinder():
    m = load_scene("rope_over_pole")
    pole = next(c for c in m.components if c.name == "pole")
    assert m.fixed[pole.start:pole.stop].all() and m.fixed.sum() == pole.stop - pole.start
    xp = m.x0[pole.start:pole.stop]
    assert np.allclose(xp[:, 1].min(), -LENGTH / 2) and np.allclose(xp[:, 1].max(), LENGTH / 2)  # axis along y
    assert np.allclose(np.hypot(xp[:, 0], xp[:, 2] - CENTRE[2]).max(), RADIUS)
    assert m.n_atoms < 400


def test_the_poles_atoms_never_move(run):
    assert not run["pole_moved"]  # bit for bit at every sample
    assert run["pole_speed"] == 0.0


def test_the_rope_drapes_over_the_pole(run):
    m, x, R, P = run["model"], run["x"], run["R"], run["P"]
    top = float(m.x0[P, 2].max())  # the highest pole atom's centre: the top of the cylinder
    ends = x[[R.start, R.stop - 1]]
    assert (ends[:, 2] < top).all(), ends
    assert ends[0, 0] < -RADIUS and ends[1, 0] > RADIUS  # one end hangs on each side
    middle = x[(R.start + R.stop) // 2]
    assert top < middle[2] < top + 2.0  # the middle rests on the top, one ball above it
    assert np.linalg.norm(run["v"][R], axis=1).max() < 0.05  # and it has come to rest


def test_the_rope_does_not_pass_through_the_pole(run):
    """No rope atom centre ever inside the cylinder (radius 2 about its axis, within its length), and no rope
    atom ever closer than 1.0 to a pole atom (measured: 1.69; the pole's atoms overlap, 1 apart)."""
    assert run["inside"] >= RADIUS, run["inside"]
    assert run["closest"] >= 1.0, run["closest"]
