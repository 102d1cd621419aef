"""Component poses: each component's centroid and the rotation that best maps its initial atoms onto
the current ones (Kabsch), for ~/poses and for controllers in-process. Pure numpy, no per-atom Python.

    poses = component_poses(model, world.state.x)     # Poses(names, positions (C, 3), rotations (C, 3, 3))
    p, R = poses.pose("gripper/finger_left")           # centroid, rotation matrix
    q = poses.quaternions()                            # (C, 4) x, y, z, w with w >= 0 (ROS order)

For a component with initial atoms p_i (relative to their initial centroid) and current atoms q_i
(relative to their current centroid), the rotation R minimises sum |R p_i - q_i|^2 over proper
rotations: H = sum p_i q_i^T = U S V^T, R = V diag(1, 1, d) U^T, d = sign(det(V U^T)) (the reflection
fix: a mirror image gives the best proper rotation, never a reflection). Where the initial atoms do
not fix a rotation:
  - one atom, or every atom fixed (`fixed: true`): the identity (fixed atoms never move, so a fixed
    component's pose is its initial centroid, bit for bit, and the identity, exactly);
  - initial atoms on one line (a string, two atoms): the twist about the line is undetermined; R is
    the shortest-arc rotation from the initial line direction u to the best current one, H^T u
    (the least-squares direction of the current atoms), so a straight string's pose does not spin.
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

# initial second moments: a component whose second-largest moment is below COLLINEAR times its largest
# counts as a line (relative, so it holds at any scale; double round-off on a straight line is ~1e-16)
COLLINEAR = 1e-10

KIND_IDENTITY, KIND_LINE, KIND_KABSCH = 0, 1, 2


class Reference(NamedTuple):
    """What the poses compare against, computed once per model from its initial atoms."""

    starts: np.ndarray  # (C,) int64 first atom of each component (components tile the atoms in order)
    counts: np.ndarray  # (C,) float64 atoms per component
    relative: np.ndarray  # (3, N) initial atoms relative to their component's initial centroid, by coordinate
    relative_sum: np.ndarray  # (C, 3) their sums per component (0 up to round-off)
    kind: np.ndarray  # (C,) int8 KIND_IDENTITY / KIND_LINE / KIND_KABSCH
    axis: np.ndarray  # (C, 3) unit initial line direction (KIND_LINE), else 0


class Poses(NamedTuple):
    """One pose per component, in scene order, in the world frame."""

    names: tuple
    positions: np.ndarray  # (C, 3) centroids
    rotations: np.ndarray  # (C, 3, 3) rotation matrices (current ~ R @ initial, about the centroids)

    def pose(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        """(centroid, rotation matrix) of the named component."""
        try:
            k = self.names.index(name)
        except ValueError:
            raise KeyError(f"{name!r} is not a component (have: {', '.join(self.names)})") from None
        return self.positions[k], self.rotations[k]

    def quaternions(self) -> np.ndarray:
        """(C, 4) unit quaternions x, y, z, w (geometry_msgs order), w >= 0."""
        return quaternions(self.rotations)


def _centroids(xt: np.ndarray, starts: np.ndarray, counts: np.ndarray) -> np.ndarray:
    """(C, 3) from coordinates by row (3, N)."""
    return (np.add.reduceat(xt, starts, axis=1) / counts).T


def _product_sums(at: np.ndarray, bt: np.ndarray, starts: np.ndarray) -> np.ndarray:
    """(C, 3, 3): sum over each component's atoms of a_i b_i^T, from coordinates by row (3, N) (nine
    contiguous products and segment sums: faster than one (N, 3, 3) product here)."""
    out = np.empty((starts.shape[0], 3, 3))
    buf = np.empty(at.shape[1])
    for i in range(3):
        for j in range(3):
            np.multiply(at[i], bt[j], out=buf)
            out[:, i, j] = np.add.reduceat(buf, starts)
    return out


def reference(model) -> Reference:
    """The model's initial atoms as the poses need them (cached on the model)."""
    cached = model._cache.get("poses")
    if cached is not None:
        return cached
    comps = model.components
    starts = np.array([c.start for c in comps], dtype=np.int64)
    stops = np.array([c.stop for c in comps], dtype=np.int64)
    if starts[0] != 0 or stops[-1] != model.n_atoms or np.any(stops[:-1] != starts[1:]) or np.any(stops <= starts):
        raise ValueError("components must tile the atoms in scene order")  # the Model guarantees it
    counts = (stops - starts).astype(np.float64)
    x0t = np.ascontiguousarray(np.asarray(model.x0, dtype=np.float64).T)
    relative = x0t - np.repeat(_centroids(x0t, starts, counts).T, stops - starts, axis=1)
    moment, vectors = np.linalg.eigh(_product_sums(relative, relative, starts))  # ascending eigenvalues
    largest, second = moment[:, 2], moment[:, 1]
    all_fixed = np.logical_and.reduceat(np.asarray(model.fixed, dtype=bool), starts)
    kind = np.full(len(comps), KIND_KABSCH, dtype=np.int8)
    kind[second <= COLLINEAR * largest] = KIND_LINE
    kind[(counts == 1) | (largest <= 0.0) | all_fixed] = KIND_IDENTITY
    axis = np.where((kind == KIND_LINE)[:, None], vectors[:, :, 2], 0.0)
    relative_sum = np.add.reduceat(relative, starts, axis=1).T
    ref = Reference(starts, counts, relative, relative_sum, kind, axis)
    for a in ref:
        a.setflags(write=False)
    model._cache["poses"] = ref
    return ref


def component_poses(model, x: np.ndarray) -> Poses:
    """Each component's centroid and best rotation from its initial atoms (Kabsch), in scene order."""
    ref = reference(model)
    xt = np.ascontiguousarray(np.asarray(x, dtype=np.float64).T)
    if xt.shape != ref.relative.shape:
        raise ValueError(f"positions of shape {tuple(np.shape(x))} for a model of {ref.relative.shape[1]} atoms")
    centroids = _centroids(xt, ref.starts, ref.counts)
    # H = sum p_i (q_i - c)^T = sum p_i q_i^T - (sum p_i) c^T: no (N, 3) copy of the centred atoms
    h = _product_sums(ref.relative, xt, ref.starts) - ref.relative_sum[:, :, None] * centroids[:, None, :]
    rotations = kabsch_rotations(h)
    line = np.flatnonzero(ref.kind == KIND_LINE)
    if line.size:
        u = ref.axis[line]
        rotations[line] = shortest_arc(u, np.einsum("cji,cj->ci", h[line], u))  # towards H^T u
    rotations[ref.kind == KIND_IDENTITY] = np.eye(3)
    return Poses(tuple(c.name for c in model.components), centroids, rotations)


def kabsch_rotations(h: np.ndarray) -> np.ndarray:
    """(C, 3, 3) proper rotations R maximising trace(R H) for each H = sum p_i q_i^T (the reflection fix)."""
    u, _, vt = np.linalg.svd(h)
    d = np.sign(np.linalg.det(u) * np.linalg.det(vt))  # det(V U^T): -1 where the best orthogonal map reflects
    vt = vt.copy()
    vt[:, 2, :] *= d[:, None]
    return np.einsum("cki,cjk->cij", vt, u)  # V diag(1, 1, d) U^T


def kabsch(p: np.ndarray, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """One atom set: (R, t) with q_i ~ R p_i + t in least squares over proper rotations (Kabsch, reflection fix).
    Rank-deficient sets (fewer than three atoms off one line) give one of the equally good rotations."""
    p = np.asarray(p, dtype=np.float64)
    q = np.asarray(q, dtype=np.float64)
    pc, qc = p.mean(axis=0), q.mean(axis=0)
    r = kabsch_rotations(((p - pc).T @ (q - qc))[None])[0]
    return r, qc - r @ pc


def shortest_arc(u: np.ndarray, w: np.ndarray) -> np.ndarray:
    """(C, 3, 3) the rotations taking unit vectors u onto the directions of w by the smallest angle
    (identity where w is 0; half a turn about an axis normal to u where w points against u)."""
    n = np.linalg.norm(w, axis=1)
    ok = n > 0
    wn = np.where(ok[:, None], w / np.where(ok, n, 1.0)[:, None], u)
    c = np.einsum("ci,ci->c", u, wn)
    axis = np.cross(u, wn)
    # against u: any axis normal to u; take u x (the basis vector least along u)
    basis = np.eye(3)[np.argmin(np.abs(u), axis=1)]
    normal = np.cross(u, basis)
    normal /= np.linalg.norm(normal, axis=1)[:, None]
    back = (c < 0) & (np.linalg.norm(axis, axis=1) < 1e-12)
    q = np.concatenate([axis, (1.0 + c)[:, None]], axis=1)  # (x, y, z, w) of twice the half-angle, unnormalised
    q[back] = np.concatenate([normal[back], np.zeros((int(back.sum()), 1))], axis=1)
    q /= np.linalg.norm(q, axis=1)[:, None]
    return rotation_matrices(q)


def rotation_matrices(q: np.ndarray) -> np.ndarray:
    """(C, 3, 3) from unit quaternions (C, 4) in x, y, z, w order."""
    x, y, z, w = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], axis=1),
        np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], axis=1),
        np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], axis=1)], axis=1)


def quaternions(r: np.ndarray) -> np.ndarray:
    """(C, 4) unit quaternions x, y, z, w (w >= 0) of rotation matrices (C, 3, 3), by the largest of the
    four diagonal combinations (Shepperd), so no branch divides by a small number."""
    r = np.asarray(r, dtype=np.float64)
    t = np.stack([1 + r[:, 0, 0] - r[:, 1, 1] - r[:, 2, 2], 1 - r[:, 0, 0] + r[:, 1, 1] - r[:, 2, 2],
                  1 - r[:, 0, 0] - r[:, 1, 1] + r[:, 2, 2], 1 + r[:, 0, 0] + r[:, 1, 1] + r[:, 2, 2]], axis=1)
    k = np.argmax(t, axis=1)
    s = np.sqrt(np.maximum(t[np.arange(len(k)), k], 0.0)) * 2.0  # 4 |q_k|
    zy, xz, yx = r[:, 2, 1] - r[:, 1, 2], r[:, 0, 2] - r[:, 2, 0], r[:, 1, 0] - r[:, 0, 1]
    yz, zx, xy = r[:, 2, 1] + r[:, 1, 2], r[:, 0, 2] + r[:, 2, 0], r[:, 1, 0] + r[:, 0, 1]
    cand = np.stack([
        np.stack([s / 4, xy / s, zx / s, zy / s], axis=1),   # x largest
        np.stack([xy / s, s / 4, yz / s, xz / s], axis=1),   # y largest
        np.stack([zx / s, yz / s, s / 4, yx / s], axis=1),   # z largest
        np.stack([zy / s, xz / s, yx / s, s / 4], axis=1)], axis=1)  # w largest
    q = cand[np.arange(len(k)), k]
    q /= np.linalg.norm(q, axis=1)[:, None]
    q[q[:, 3] < 0] *= -1.0
    return q
