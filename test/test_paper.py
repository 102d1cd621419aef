"""The paper's Section 4 examples against what the paper states (and textbook physics)."""
import numpy as np
import pytest

import reference
from atom_previz.engine import World, load_scene


def run(name, steps=None, **kw):
    m = load_scene(name)
    w = World(m, **kw)
    w.step(m.steps if steps is None else steps)
    return m, w


def distances(name, steps=None):
    m = load_scene(name)
    w = World(m)
    out = []
    for _ in range(m.steps if steps is None else steps):
        w.step(1)
        out.append(np.linalg.norm(w.state.x[1] - w.state.x[0]))
    return np.array(out)


# --- 4.1 --------------------------------------------------------------------------------------
def test_4_1_bond_without_damping_is_periodic():
    d = distances("paper_4_1_bond", 3000)
    # the atoms swing through the rest length 2 and come back to distance 4, again and again
    back = np.flatnonzero(d > 3.95)
    assert d.min() < 1.0 and d.max() < 4.05
    periods = np.diff(back[np.insert(np.diff(back) > 1, 0, True)])
    assert len(periods) >= 5
    assert periods.std() <= 1.0  # the same period each time (in steps)
    assert d[-200:].max() > 3.9  # no convergence


def test_4_1_bond_with_damping_converges_to_distance_2():
    d = distances("paper_4_1_bond_damped")
    assert abs(d[-1] - 2.0) < 1e-6
    assert d[:100].min() < 1.9 and abs(d[-300:] - 2.0).max() < 1e-3


# --- 4.2 --------------------------------------------------------------------------------------
def deformation(name):
    """Mean over the run of the largest change of any pairwise distance."""
    m = load_scene(name)
    w = World(m)
    d0 = np.linalg.norm(m.x0[:, None] - m.x0[None], axis=-1)
    dev = []
    for _ in range(10):
        w.step(100)
        x = w.state.x
        dev.append(np.abs(np.linalg.norm(x[:, None] - x[None], axis=-1) - d0).max())
    return float(np.mean(dev))


def test_4_2_more_bonds_make_the_string_more_rigid():
    two, eight, nineteen = (deformation(f"paper_4_2_string_{k}bonds") for k in (2, 8, 19))
    assert two > eight > nineteen
    assert nineteen < 0.5  # almost a rigid body: only minute waves


def test_4_2_rigid_string_rotates_about_its_centre():
    m, w = run("paper_4_2_string_19bonds")
    # the centre of mass drifts with the total momentum only; atoms turn about it
    com = w.state.x.mean(axis=0)
    np.testing.assert_allclose(com, m.x0.mean(axis=0) + m.v0.mean(axis=0) * w.state.time, atol=1e-9)
    ang = np.cross(w.state.x - com, w.state.v).sum(axis=0)
    ang0 = np.cross(m.x0 - m.x0.mean(axis=0), m.v0).sum(axis=0)
    np.testing.assert_allclose(ang, ang0, atol=1e-8)  # angular momentum conserved, |L| > 0
    assert np.linalg.norm(ang0) > 10


# --- 4.3 --------------------------------------------------------------------------------------
@pytest.mark.parametrize("name,v_after", [("paper_4_3_headon_rest", [[0, 0, 0], [0, 1, 0]]),
                                           ("paper_4_3_headon_moving", [[0, -0.5, 0], [0, 1, 0]])])
def test_4_3_head_on_collisions_exchange_momentum(name, v_after):
    m, w = run(name)
    # equal masses, elastic: the velocities are exchanged (full transfer when one is at rest)
    np.testing.assert_allclose(w.state.v, v_after, atol=5e-3)
    np.testing.assert_allclose(w.momentum(), m.v0.sum(axis=0), atol=1e-12)
    # the small remainder is the integrator's: it vanishes with dt
    m2, w2 = run(name, steps=10 * m.steps, dt=m.tau / 10)
    np.testing.assert_allclose(w2.state.v, v_after, atol=5e-4)


# --- 4.4 --------------------------------------------------------------------------------------
PAPER_4_4 = {
    "paper_4_4_nonaligned_rest": [[7.5361, 4.3098, 0], [2.4639, -4.3098, 0]],
    "paper_4_4_nonaligned_behind": [[7.1472, 3.669, 0], [7.8527, -1.6691, 0]],
    "paper_4_4_nonaligned_against": [[7.7064, 5.4098, 0], [-2.7063, -5.4098, 0]],
}


@pytest.mark.parametrize("name", sorted(PAPER_4_4))
def test_4_4_final_velocities_match_the_paper(name):
    m, w = run(name)
    np.testing.assert_allclose(w.state.v, PAPER_4_4[name], rtol=0, atol=1e-4)  # measured at most 7.1e-5
    # and they conserve momentum componentwise, energy to the integrator's accuracy
    np.testing.assert_allclose(w.momentum(), m.v0.sum(axis=0), atol=1e-12)
    assert abs(w.kinetic_energy() / (0.5 * (m.v0 ** 2).sum()) - 1) < 5e-3  # the paper's numbers too


@pytest.mark.parametrize("name", sorted(PAPER_4_4))
def test_4_4_printed_eq_1_does_not_reproduce_the_paper(name):
    """Eq. 1 as printed (position with the old velocity) misses the paper's numbers by far;
    Appendix A's order (velocity first) is what the paper ran."""
    m, w = run(name, integrator="euler")
    assert np.abs(w.state.v - np.array(PAPER_4_4[name])).max() > 0.7  # measured 0.73-1.06


def test_symplectic_euler_at_dt_tau_is_the_papers_update():
    for name in ("paper_4_4_nonaligned_behind", "paper_4_2_string_8bonds", "paper_4_1_bond_damped"):
        m = load_scene(name)
        w = World(m)
        pairs = reference.allowed_pairs(m)
        x, v = m.x0.copy(), m.v0.copy()
        for _ in range(200):
            x, v = reference.paper_step(m, x, v, pairs)
        w.step(200)
        np.testing.assert_allclose(w.state.x, x, rtol=0, atol=1e-12)
        np.testing.assert_allclose(w.state.v, v, rtol=0, atol=1e-12)


def test_smaller_dt_converges_to_the_same_motion():
    m = load_scene("paper_4_2_string_2bonds")
    ref = World(m, integrator="rk4", dt=m.tau / 64)
    ref.step(64 * 200)
    errs = []
    for div in (1, 2, 4, 8):
        w = World(m, dt=m.tau / div)
        w.step(200 * div)
        errs.append(np.abs(w.state.x - ref.state.x).max())
    assert all(a > b for a, b in zip(errs, errs[1:]))
    assert errs[0] / errs[-1] > 4  # first order: about 8x from dt to dt/8


# --- 4.5 --------------------------------------------------------------------------------------
def textbook(m1, v1, m2, v2):
    """1-D elastic collision of two bodies."""
    return ((m1 - m2) * v1 + 2 * m2 * v2) / (m1 + m2), ((m2 - m1) * v2 + 2 * m1 * v1) / (m1 + m2)


@pytest.mark.parametrize("name", ["paper_4_5_strings_rigid", "paper_4_5_short_to_long", "paper_4_5_long_to_short"])
def test_4_5_rigid_strings_collide_like_two_bodies(name):
    m, w = run(name)
    red, blue = m.component("red"), m.component("blue")
    v_red, v_blue = textbook(red.count, 0.0, blue.count, -1.0)
    assert abs(w.state.v[red.start:red.stop, 0].mean() - v_red) < 0.01
    assert abs(w.state.v[blue.start:blue.stop, 0].mean() - v_blue) < 0.01
    np.testing.assert_allclose(w.momentum(), m.v0.sum(axis=0), atol=1e-12)


def test_4_5_strings_without_bonds_keep_apart_and_drift():
    m, w = run("paper_4_5_strings_nobonds")
    x = np.sort(w.state.x[:, 0])
    assert np.diff(x).min() > 1.9  # collisions kept all atoms apart
    np.testing.assert_allclose(w.momentum(), m.v0.sum(axis=0), atol=1e-12)
    assert abs(w.energy() - 2.5) < 0.01  # kinetic energy 5 * 1^2 / 2 conserved


def test_4_5_paper_numbers_short_to_long():
    m, w = run("paper_4_5_short_to_long")
    # paper: blue about (0.33, 0, 0), red about (-0.66, 0, 0)
    assert abs(w.state.v[m.component("blue").start:m.component("blue").stop, 0].mean() - 0.33) < 0.01
    assert abs(w.state.v[m.component("red").start:m.component("red").stop, 0].mean() + 0.66) < 0.01


# --- 4.6 --------------------------------------------------------------------------------------
def contact_episodes(min_gap_steps=200):
    """Steps ranges during which the two strings touch, merging breaks shorter than min_gap_steps."""
    m = load_scene("paper_4_6_nonrigid_strings")
    w = World(m)
    a, b = m.component("left"), m.component("right")
    touching = []
    for _ in range(m.steps):
        w.step(1)
        x = w.state.x
        d2 = ((x[a.start:a.stop, None, :] - x[None, b.start:b.stop, :]) ** 2).sum(-1)
        touching.append(bool((d2 < 4.0).any()))
    steps = np.flatnonzero(touching)
    episodes = []
    for s in steps:
        if episodes and s - episodes[-1][1] < min_gap_steps:
            episodes[-1][1] = s
        else:
            episodes.append([s, s])
    return episodes, w


def test_4_6_the_strings_collide_twice():
    episodes, w = contact_episodes()
    assert len(episodes) == 2, episodes
    (s1, e1), (s2, e2) = episodes
    assert 100 < s1 < 300  # the strings start 12 apart at relative speed 6
    assert s2 - e1 >= 200  # apart for at least 2 s before the second collision
    np.testing.assert_allclose(w.momentum(), 0, atol=1e-10)
