"""Component poses (atom_previz.engine.poses): Kabsch against known motions and Horn's method (test/reference.py),
the reflection fix, the degenerate components, and the in-process controller API. No ROS, no stepping."""
import numpy as np
import pytest

from atom_previz.engine import build_model
from atom_previz.engine import poses as P

from reference import best_rotation


def rodrigues(axis, angle):
    """The rotation by angle about axis, written out (independent of engine/poses.py)."""
    k = np.asarray(axis, dtype=np.float64) / np.linalg.norm(axis)
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(angle) * kx + (1 - np.cos(angle)) * kx @ kx


ROTATIONS = [rodrigues([1, 2, 3], 0.7), rodrigues([0.3, -1, 0.2], 2.9), rodrigues([0, 0, 1], np.pi),
             rodrigues([1, 1, 0], np.pi - 1e-9), rodrigues([-2, 0.5, 1], 1e-7), np.eye(3)]


def cloud(rng, n=25):
    return rng.normal(size=(n, 3)) * [3.0, 2.0, 1.5] + [4.0, -1.0, 7.0]


@pytest.mark.parametrize("k", range(len(ROTATIONS)))
def test_kabsch_recovers_a_known_rotation_and_translation(k):
    rng = np.random.default_rng(k)
    r, t = ROTATIONS[k], rng.normal(size=3) * 50.0
    p = cloud(rng)
    got_r, got_t = P.kabsch(p, p @ r.T + t)
    np.testing.assert_allclose(got_r, r, rtol=0, atol=1e-12)
    np.testing.assert_allclose(got_t, t, rtol=0, atol=1e-12)
    q = P.quaternions(r[None])[0]  # and the quaternion round trip, w >= 0
    assert q[3] >= 0 and abs(np.linalg.norm(q) - 1) < 1e-15
    np.testing.assert_allclose(P.rotation_matrices(q[None])[0], r, rtol=0, atol=1e-12)


def scene(blocks):
    """Components from (name, atoms) pairs, written as explicit point lists."""
    return build_model({"components": [{"name": n, "positions": np.asarray(x).tolist()}
                                       for n, x in blocks], "collide": "none"})


def test_component_poses_move_each_component_by_its_own_motion():
    rng = np.random.default_rng(7)
    parts = [(f"c{i}", cloud(rng, 10 + 7 * i) + 30.0 * i) for i in range(len(ROTATIONS))]
    model = scene(parts)
    ts = rng.normal(size=(len(parts), 3)) * 20
    x = np.concatenate([(a - a.mean(0)) @ r.T + a.mean(0) + t for (_, a), r, t in zip(parts, ROTATIONS, ts)])
    poses = P.component_poses(model, x)
    assert poses.names == tuple(n for n, _ in parts)
    for (name, a), r, t, p, rot in zip(parts, ROTATIONS, ts, poses.positions, poses.rotations):
        np.testing.assert_allclose(p, a.mean(0) + t, rtol=0, atol=1e-12)
        np.testing.assert_allclose(rot, r, rtol=0, atol=1e-12)
        assert np.array_equal(poses.pose(name)[1], rot)
    with pytest.raises(KeyError, match="not a component"):
        poses.pose("nope")


def test_kabsch_agrees_with_horn_on_deformed_components():
    """Atoms moved by a rotation and noise: no exact answer, but the best proper rotation is unique; Horn's
    quaternion method (reference.py) finds it independently."""
    rng = np.random.default_rng(3)
    parts = [(f"c{i}", cloud(rng, 12)) for i in range(4)]
    model = scene(parts)
    x = np.concatenate([a @ rodrigues(rng.normal(size=3), 1.0 + i).T + rng.normal(size=a.shape) * 0.3
                        for i, (_, a) in enumerate(parts)])
    poses = P.component_poses(model, x)
    for c, rot in zip(model.components, poses.rotations):
        np.testing.assert_allclose(rot, best_rotation(model.x0[c.start:c.stop], x[c.start:c.stop]), atol=1e-10)


def test_a_mirror_image_gives_the_best_proper_rotation_not_a_reflection():
    rng = np.random.default_rng(11)
    p = cloud(rng)
    mirror = np.diag([1.0, 1.0, -1.0])
    q = p @ (rodrigues([1, -1, 2], 0.4) @ mirror).T
    h = (p - p.mean(0)).T @ (q - q.mean(0))
    u, _, vt = np.linalg.svd(h)
    assert np.linalg.det(vt.T @ u.T) < 0  # without the fix, Kabsch would return a reflection here
    r, _ = P.kabsch(p, q)
    assert abs(np.linalg.det(r) - 1) < 1e-12
    np.testing.assert_allclose(r.T @ r, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(r, best_rotation(p, q), atol=1e-10)


def test_a_flat_component_is_still_determined():
    """Initial atoms in a plane (a 4 x 3 sheet): H has rank 2, the reflection fix picks the rotation."""
    sheet = np.array([[2.0 * i, 2.0 * j, 0.0] for i in range(4) for j in range(3)])
    r = rodrigues([0.2, 1, -0.4], 2.2)
    model = scene([("sheet", sheet)])
    pose = P.component_poses(model, sheet @ r.T + [1, 2, 3])
    assert P.reference(model).kind[0] == P.KIND_KABSCH
    np.testing.assert_allclose(pose.rotations[0], r, rtol=0, atol=1e-12)


def test_degenerate_components():
    """One atom: identity. A line (string, two atoms): the shortest arc from its initial direction to its
    current one, with no twist about it, also when it is turned end for end. Fixed: initial centroid, identity."""
    line = np.array([[2.0 * i, 0.0, 0.0] for i in range(5)])
    model = build_model({"components": [
        {"name": "one", "positions": [[0.0, 0.0, 50.0]]},
        {"name": "string", "positions": line.tolist()},
        {"name": "pair", "positions": [[0.0, 10.0, 0.0], [0.0, 12.0, 0.0]]},
        {"name": "flipped", "positions": (line + [0, 20.0, 0]).tolist()},
        {"name": "floor", "block": {"counts": [3, 3, 2], "start": [0, 0, -20.0], "spacing": 2.0}, "fixed": True},
    ], "collide": "none"})
    ref = P.reference(model)
    assert ref.kind.tolist() == [P.KIND_IDENTITY, P.KIND_LINE, P.KIND_LINE, P.KIND_LINE, P.KIND_IDENTITY]
    x = model.x0.copy()
    x[0] += [3.0, -1.0, 2.0]
    turn = rodrigues([0.3, 0.4, 1.0], 1.1)
    s = model.component("string")
    x[s.start:s.stop] = line @ turn.T + [5, 5, 5]
    pair = model.component("pair")
    x[pair.start:pair.stop] = [[0.0, 10.0, 0.0], [0.0, 10.0, 2.0]]  # from +y to +z
    f = model.component("flipped")
    x[f.start:f.stop] = line[::-1] + [0, 20.0, 0]  # end for end
    poses = P.component_poses(model, x)
    np.testing.assert_array_equal(poses.rotations[0], np.eye(3))
    np.testing.assert_allclose(poses.positions[0], [3.0, -1.0, 52.0], atol=1e-12)
    # the string: its axis goes where the string went; an axis normal to both directions stays put
    u, w = np.array([1.0, 0, 0]), turn @ [1.0, 0, 0]
    rs = poses.rotations[1]
    np.testing.assert_allclose(rs @ u, w, atol=1e-12)
    normal = np.cross(u, w) / np.linalg.norm(np.cross(u, w))
    np.testing.assert_allclose(rs @ normal, normal, atol=1e-12)
    np.testing.assert_allclose(poses.rotations[2], rodrigues([1, 0, 0], np.pi / 2), atol=1e-12)
    rf = poses.rotations[3]
    np.testing.assert_allclose(rf @ u, -u, atol=1e-12)
    assert abs(np.linalg.det(rf) - 1) < 1e-12
    fl = model.component("floor")
    np.testing.assert_array_equal(poses.rotations[4], np.eye(3))
    assert np.array_equal(poses.positions[4], np.add.reduceat(model.x0, [fl.start], axis=0)[-1] / fl.count)
    q = poses.quaternions()
    assert q.shape == (5, 4) and np.all(q[:, 3] >= 0)
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-15)


def test_wrong_positions_shape_is_refused():
    model = scene([("a", [[0.0, 0, 0], [2.0, 0, 0], [0, 2.0, 0]])])
    with pytest.raises(ValueError, match="for a model of 3 atoms"):
        P.component_poses(model, np.zeros((4, 3)))


def test_controllers_read_poses_in_process():
    from atom_previz.control import Env

    model = build_model({"components": [
        {"name": "box", "block": {"counts": [3, 2, 2], "start": [0, 0, 0], "spacing": 2.0}, "bonds": {"within": 2.9},
         "velocity": [1.0, 0.0, 0.0]}], "collide": "none"})
    env = Env(model, control_dt=0.1)
    env.reset()
    env.step(np.zeros((0, 3)))
    p, r = env.poses().pose("box")
    np.testing.assert_allclose(p, model.x0.mean(0) + [env.world.state.time, 0, 0], atol=1e-9)
    np.testing.assert_allclose(r, np.eye(3), atol=1e-9)
