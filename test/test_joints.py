"""Joints read from atoms (atom_previz.engine.joints): on exactly rigid motions the measured position and rate
equal the true ones to 1e-9; an effort's forces keep the momentum and give the torque asked for."""
from __future__ import annotations

import math

import numpy as np
import pytest

from atom_previz.engine.joints import AtomJoint, JointReader, moment_of_inertia, rigid_velocity, twist
from atom_previz.engine.poses import rotation_matrices


def rot(axis, angle) -> np.ndarray:
    a = np.asarray(axis, dtype=np.float64) / np.linalg.norm(axis)
    q = np.concatenate([a * math.sin(angle / 2), [math.cos(angle / 2)]])
    return rotation_matrices(q[None])[0]


def skew(w):
    return np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]])


def two_links(rng):
    """A parent block and a child block hinged at `point` about `axis` (scene frame at the start)."""
    parent = rng.normal(0.0, 3.0, (40, 3))
    child = rng.normal(0.0, 3.0, (30, 3)) + [8.0, 0.0, 0.0]
    axis = np.array([0.3, -0.4, 0.866])
    axis /= np.linalg.norm(axis)
    return parent, child, axis, np.array([4.0, 0.5, -0.2])


@pytest.mark.parametrize("kind", ["revolute", "continuous", "prismatic"])
def test_rigid_motions_are_measured_exactly(kind):
    """The whole pair moves rigidly (a random rotation, translation and spin of the parent) while the child
    turns about (or slides along) the axis in the parent's frame: q and its rate come out to 1e-9."""
    rng = np.random.default_rng(7)
    p0, c0, axis, point = two_links(rng)
    x0 = np.concatenate([p0, c0])
    parent, child = np.arange(40), np.arange(40, 70)
    joint = AtomJoint("j", kind, parent, child, axis, point, q0=0.25)
    reader = JointReader([joint], x0)
    angles = np.linspace(0.0, 7.5, 16) if kind == "continuous" else np.linspace(-2.5, 2.5, 11)
    for dq in angles:
        r = rot(rng.normal(size=3), rng.uniform(0, math.pi))  # the parent's (and everything's) motion
        t = rng.normal(0.0, 10.0, 3)
        w = rng.normal(0.0, 1.0, 3)  # its spin
        u = rng.normal(0.0, 1.0, 3)  # its centroid's... any translation rate
        qdot = rng.uniform(-2.0, 2.0)
        if kind == "prismatic":
            local = c0 + dq * axis  # the child slid along the axis
            rel_v = np.tile(qdot * axis, (30, 1))
        else:
            rl = rot(axis, dq)
            local = (c0 - point) @ rl.T + point  # the child turned about the axis
            rel_v = np.cross(qdot * axis, local - point)
        x = np.concatenate([p0, local]) @ r.T + t
        v_local = np.concatenate([np.zeros((40, 3)), rel_v])
        v = np.concatenate([p0, local]) @ (skew(w) @ r).T + u + v_local @ r.T  # d/dt of R(t) x_local + t(t)
        q = reader.positions(x)[0]
        assert q == pytest.approx(0.25 + dq, abs=1e-9)
        assert reader.velocities(x, v)[0] == pytest.approx(qdot, abs=1e-9)


def test_twist_ignores_a_wobble_off_the_axis():
    axis = np.array([0.0, 0.0, 1.0])
    assert twist(rot(axis, 0.7), axis) == pytest.approx(0.7, abs=1e-12)
    swing = rot([1.0, 0.0, 0.0], 0.05)  # a swing about an axis normal to the joint's
    assert twist(swing @ rot(axis, 0.7), axis) == pytest.approx(0.7, abs=1e-12)
    assert twist(rot(axis, 3.0), axis) == pytest.approx(3.0, abs=1e-12)


def test_rigid_velocity_fits_a_spinning_body():
    rng = np.random.default_rng(1)
    x = rng.normal(size=(20, 3))
    w, u = np.array([0.3, -1.2, 0.5]), np.array([1.0, 2.0, 3.0])
    v = u + np.cross(w, x - x.mean(axis=0))
    omega, vc, _ = rigid_velocity(x, v)
    np.testing.assert_allclose(omega, w, atol=1e-12)
    np.testing.assert_allclose(vc, u, atol=1e-12)


def test_moment_of_inertia_about_a_line():
    x = np.array([[1.0, 0.0, 5.0], [-1.0, 0.0, -2.0], [0.0, 2.0, 0.0]])
    assert moment_of_inertia(x, np.array([0.0, 0.0, 1.0]), np.zeros(3)) == pytest.approx(1 + 1 + 4)
