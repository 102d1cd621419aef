"""Geometry of the modelling layer: poses (URDF rpy), lattice filling of shapes and closed meshes, and the
atoms of the plain `string`, `block` and `positions` components. Pure numpy (trimesh reads meshes).

Conventions (docs/scenes.md):
  * pose: R = Rz(yaw) Ry(pitch) Rx(roll) (URDF), about the component's local origin, then translated.
  * shape / mesh: atom centres on a cubic lattice of `spacing`, centred on the shape's (the mesh's)
    bounding box, kept where they lie inside the shape.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from . import scene_files, validate
from .sizes import MAX_ATOMS
from .validate import Context

SHAPES = ("sphere", "box", "cylinder")
INSIDE = 1e-9  # a lattice point this close outside a shape's surface (relative to its size) still counts


def rpy_matrix(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """R = Rz(yaw) @ Ry(pitch) @ Rx(roll), the URDF convention (radians)."""
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    return np.array([[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                     [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                     [-sp, cp * sr, cp * cr]])


class Pose:
    """A rigid placement x -> R x + t; None for R means the identity (applied exactly)."""

    def __init__(self, rotation: np.ndarray | None = None, translation: np.ndarray | None = None):
        self.rotation = rotation
        self.translation = translation

    @property
    def identity(self) -> bool:
        return self.rotation is None and self.translation is None

    def then(self, outer: "Pose") -> "Pose":
        """This pose followed by `outer` (a child's pose inside its use's pose)."""
        if outer.identity:
            return self
        if self.identity:
            return outer
        r_in = np.eye(3) if self.rotation is None else self.rotation
        t_in = np.zeros(3) if self.translation is None else self.translation
        r_out = np.eye(3) if outer.rotation is None else outer.rotation
        t_out = np.zeros(3) if outer.translation is None else outer.translation
        return Pose(r_out @ r_in, r_out @ t_in + t_out)

    def apply(self, x: np.ndarray) -> np.ndarray:
        if self.rotation is not None:
            x = x @ self.rotation.T
        if self.translation is not None:
            x = x + self.translation
        return x


def _axis(lo: float, hi: float, spacing: float) -> np.ndarray:
    """Lattice coordinates on [lo, hi], symmetric about its middle, `spacing` apart."""
    n = int(math.floor((hi - lo) / spacing * (1 + 1e-12) + 1e-9)) + 1
    return (lo + hi) / 2 + (np.arange(n) - (n - 1) / 2) * spacing


def _lattice(bounds: np.ndarray, spacing: float):
    """The three axes of the lattice centred on bounds ((2, 3): min and max corners)."""
    return [_axis(bounds[0, d], bounds[1, d], spacing) for d in range(3)]


def _columns_to_points(xs, ys, zs, rows_i, rows_j, lo_k, hi_k) -> np.ndarray:
    """Points (xs[i], ys[j], zs[k]) for k in [lo_k, hi_k) of each run, x fastest, then y, then z."""
    counts = np.maximum(hi_k - lo_k, 0)
    total = int(counts.sum())
    i = np.repeat(rows_i, counts)
    j = np.repeat(rows_j, counts)
    k = np.repeat(lo_k - (np.cumsum(counts) - counts), counts) + np.arange(total)
    order = np.lexsort((i, j, k))
    return np.stack([xs[i[order]], ys[j[order]], zs[k[order]]], axis=1)


def shape_extent(kind: str, spec: dict) -> np.ndarray:
    """Bounding box of a shape centred at the origin: (2, 3) min and max corners."""
    if kind == "sphere":
        r = spec["radius"]
        half = np.array([r, r, r])
    elif kind == "box":
        half = np.asarray(spec["size"], dtype=np.float64) / 2
    else:
        r = spec["radius"]
        half = np.array([r, r, spec["length"] / 2])
    return np.stack([-half, half])


def fill_shape(kind: str, spec: dict, spacing: float, max_atoms: int) -> np.ndarray:
    """Lattice points inside a sphere {radius}, box {size} or cylinder {radius, length} (axis z).

    Counts the points column by column (along z) first and raises OverflowError
    (with the count) before allocating more than max_atoms."""
    bounds = shape_extent(kind, spec)
    xs, ys, zs = _lattice(bounds, spacing)
    size = float(np.abs(bounds).max())
    tol = INSIDE * size
    gx, gy = np.meshgrid(xs, ys, indexing="xy")  # (ny, nx)
    if kind == "box":
        half = np.full(gx.shape, bounds[1, 2])
    elif kind == "sphere":
        r = spec["radius"]
        h2 = (r + tol) ** 2 - gx ** 2 - gy ** 2
        half = np.where(h2 >= 0, np.sqrt(np.maximum(h2, 0.0)), -1.0)
    else:
        r = spec["radius"]
        inside = gx ** 2 + gy ** 2 <= (r + tol) ** 2
        half = np.where(inside, bounds[1, 2], -1.0)
    half = np.where(half >= 0, half + tol, -np.inf)
    z0, nz = zs[0], zs.shape[0]
    lo_k = np.clip(np.ceil((-half - z0) / spacing - 1e-9), 0, nz).astype(np.int64)
    hi_k = np.clip(np.floor((half - z0) / spacing + 1e-9) + 1, 0, nz).astype(np.int64)
    lo_k = np.where(np.isfinite(half), lo_k, 0)
    hi_k = np.where(np.isfinite(half), hi_k, 0)
    # the closed-form run can include a point just outside by the rounding of z: drop it exactly
    total = int(np.maximum(hi_k - lo_k, 0).sum())
    if total > max_atoms:
        raise OverflowError(total)
    jj, ii = np.meshgrid(np.arange(ys.shape[0]), np.arange(xs.shape[0]), indexing="ij")
    x = _columns_to_points(xs, ys, zs, ii.ravel(), jj.ravel(), lo_k.ravel(), hi_k.ravel())
    if kind == "sphere":
        x = x[(x ** 2).sum(axis=1) <= (spec["radius"] + tol) ** 2]
    return x


def _edge(ax, ay, bx, by, px, py):
    """The cross product (b - a) x (p - a), computed from the edge's canonical (lexicographic) order so
    the two triangles sharing an edge get exactly opposite values. Returns (e, sign flip, dx, dy of
    the canonical edge) for the tie-break of _sign."""
    swap = (bx < ax) | ((bx == ax) & (by < ay))
    lx = np.where(swap, bx, ax)
    ly = np.where(swap, by, ay)
    dx = np.where(swap, ax, bx) - lx
    dy = np.where(swap, ay, by) - ly
    e = dx * (py - ly) - dy * (px - lx)
    flip = np.where(swap, -1.0, 1.0)
    return e, flip, dx, dy


def _sign(edge, sx: float, sy: float):
    """Sign of an edge function at p + (sx eps, sy eps^2) (simulation of simplicity): never zero,
    so a ray through an edge or a vertex crosses exactly one of the triangles meeting there."""
    e, flip, dx, dy = edge
    tie = np.where(dy != 0, -np.sign(dy) * sx, sy)  # the leading term of e at the moved point
    return flip * np.where(e != 0, np.sign(e), tie)


def fill_triangles(triangles: np.ndarray, spacing: float, max_atoms: int) -> np.ndarray:
    """Lattice points inside a closed triangle mesh ((F, 3, 3) vertices), by ray parity along z.

    The lattice is centred on the mesh's bounding box. Each lattice column (x, y) crosses the
    surface at the z of every triangle whose xy projection holds it; points between the 1st and
    2nd, 3rd and 4th... crossing are inside. A column exactly on a side face is read as moved by
    an infinitesimal step into each of the four xy quadrants, and a point inside for any of them
    counts (points on the surface are kept, as for a shape). Raises OverflowError before
    allocating more than max_atoms points, ValueError if a column crosses an odd number of times."""
    flat = triangles.reshape(-1, 3)
    bounds = np.stack([flat.min(axis=0), flat.max(axis=0)])
    xs, ys, zs = _lattice(bounds, spacing)
    nx, ny, nz = xs.shape[0], ys.shape[0], zs.shape[0]
    a, b, c = triangles[:, 0], triangles[:, 1], triangles[:, 2]
    area = (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0])
    keep = area != 0  # a triangle seen edge-on from z holds no (moved) column
    a, b, c = a[keep], b[keep], c[keep]
    lo = np.minimum(np.minimum(a, b), c)
    hi = np.maximum(np.maximum(a, b), c)
    i0 = np.clip(np.ceil((lo[:, 0] - xs[0]) / spacing - 1e-9), 0, nx).astype(np.int64)
    i1 = np.clip(np.floor((hi[:, 0] - xs[0]) / spacing + 1e-9) + 1, 0, nx).astype(np.int64)
    j0 = np.clip(np.ceil((lo[:, 1] - ys[0]) / spacing - 1e-9), 0, ny).astype(np.int64)
    j1 = np.clip(np.floor((hi[:, 1] - ys[0]) / spacing + 1e-9) + 1, 0, ny).astype(np.int64)
    wi = np.maximum(i1 - i0, 0)
    per = wi * np.maximum(j1 - j0, 0)  # candidate columns of each triangle (its xy bounding box)
    tri = np.repeat(np.arange(per.shape[0]), per)
    local = np.arange(tri.shape[0]) - np.repeat(np.cumsum(per) - per, per)
    ci = i0[tri] + local % np.maximum(wi[tri], 1)
    cj = j0[tri] + local // np.maximum(wi[tri], 1)
    del local
    px, py = xs[ci], ys[cj]
    ta, tb, tc = a[tri], b[tri], c[tri]
    edges = (_edge(tb[:, 0], tb[:, 1], tc[:, 0], tc[:, 1], px, py),  # weight of vertex a
             _edge(tc[:, 0], tc[:, 1], ta[:, 0], ta[:, 1], px, py),
             _edge(ta[:, 0], ta[:, 1], tb[:, 0], tb[:, 1], px, py))
    col_all = (cj * nx + ci).astype(np.int64)
    e0, e1, e2 = (edge[0] * edge[1] for edge in edges)
    wsum = e0 + e1 + e2
    z_all = (e0 * ta[:, 2] + e1 * tb[:, 2] + e2 * tc[:, 2]) / np.where(wsum != 0, wsum, 1.0)
    z0 = zs[0]
    cells = []
    for sx, sy in ((1.0, 1.0), (1.0, -1.0), (-1.0, 1.0), (-1.0, -1.0)):
        s0, s1, s2 = (_sign(edge, sx, sy) for edge in edges)
        hit = (s0 == s1) & (s1 == s2)
        col, z = col_all[hit], z_all[hit]
        order = np.lexsort((z, col))
        col, z = col[order], z[order]
        if col.shape[0] % 2 or (col[0::2] != col[1::2]).any():  # crossings must pair up within each column
            raise ValueError("odd crossings")
        lo_k = np.clip(np.ceil((z[0::2] - z0) / spacing - 1e-9), 0, nz).astype(np.int64)
        hi_k = np.clip(np.floor((z[1::2] - z0) / spacing + 1e-9) + 1, 0, nz).astype(np.int64)
        counts = np.maximum(hi_k - lo_k, 0)
        total = int(counts.sum())
        if total > max_atoms:
            raise OverflowError(total)
        k = np.repeat(lo_k - (np.cumsum(counts) - counts), counts) + np.arange(total)
        cells.append(k * (nx * ny) + np.repeat(col[0::2], counts))  # linear cell index, x fastest
    cell = np.unique(np.concatenate(cells))
    if cell.shape[0] > max_atoms:
        raise OverflowError(int(cell.shape[0]))
    k, rest = np.divmod(cell, nx * ny)
    j, i = np.divmod(rest, nx)
    return np.stack([xs[i], ys[j], zs[k]], axis=1)


def load_mesh(path: Path):
    """A mesh file's triangles ((F, 3, 3) float64) via trimesh; ValueError if it is not closed."""
    import trimesh

    mesh = trimesh.load(str(path), force="mesh", process=True)
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise ValueError("holds no triangles")
    if not mesh.is_watertight:
        raise ValueError("is not a closed surface (trimesh: not watertight), so it has no inside to fill")
    return np.asarray(mesh.triangles, dtype=np.float64)


def thin_axes(x: np.ndarray, extent: np.ndarray, spacing: float) -> list[str]:
    """The axes along which a filled shape of this extent holds fewer than 2 lattice layers (a side of 0,
    a plate, is meant to be one layer and does not count)."""
    return ["xyz"[a] for a in range(3) if extent[a] > 0 and not (np.diff(np.sort(x[:, a])) > spacing / 2).any()]


def plain_atoms(ctx: Context, comp: dict, base=None) -> np.ndarray:
    """The (n, 3) atoms of a `string`, `block` or `positions` component (checked)."""
    kinds = [k for k in ("string", "block", "positions") if k in comp]
    if len(kinds) != 1:
        raise ctx.error("needs exactly one of 'string', 'block' or 'positions'"
                        + (f" (has {', '.join(kinds)})" if kinds else ""))
    kind = kinds[0]
    g = ctx.at(kind)
    if kind == "positions" and isinstance(comp[kind], dict):
        arrays, fname = scene_files.read_arrays(g, comp[kind], base, {"positions": (scene_files.FLOAT, (3,), True)},
                                                MAX_ATOMS)
        x = validate.finite_rows(g.at("file"), fname, "positions", arrays["positions"])
        if x.shape[0] == 0:
            raise g.at("file").error(f"{fname}: positions has no rows: a component needs at least one atom")
        return x
    if kind == "positions":
        if isinstance(comp[kind], np.ndarray):  # placed by parts.expand: validated, finite, (n, 3)
            return comp[kind]
        x = validate.vec3_list(g, comp[kind])
        if x.shape[0] == 0:
            raise g.error("needs at least one atom")
        return x
    spec = comp[kind]
    if kind == "string":
        validate.mapping(g, spec, {"count", "start", "step"})
        for key in ("count", "start", "step"):
            if key not in spec:
                raise g.at(key).error("required")
        count = validate.integer(g.at("count"), spec["count"], lo=1, hi=MAX_ATOMS)
        start = validate.vec3(g.at("start"), spec["start"])
        step = validate.vec3(g.at("step"), spec["step"])
        return start + np.arange(count)[:, None] * step
    validate.mapping(g, spec, {"counts", "start", "spacing"})
    for key in ("counts", "start", "spacing"):
        if key not in spec:
            raise g.at(key).error("required")
    counts = spec["counts"]
    if not isinstance(counts, list) or len(counts) != 3:
        raise g.at("counts").error("must be [nx, ny, nz]")
    nx, ny, nz = (validate.integer(g.at("counts").at(i), c, lo=1, hi=MAX_ATOMS) for i, c in enumerate(counts))
    if nx * ny * nz > MAX_ATOMS:
        raise g.at("counts").error(f"{nx * ny * nz} atoms is too many (at most {MAX_ATOMS})")
    start = validate.vec3(g.at("start"), spec["start"])
    sp = spec["spacing"]
    spacing = np.full(3, validate.number(g.at("spacing"), sp, lo=0.0, lo_open=True)) if not isinstance(sp, list) \
        else validate.vec3(g.at("spacing"), sp)
    k, j, i = np.meshgrid(np.arange(nz), np.arange(ny), np.arange(nx), indexing="ij")
    idx = np.stack([i.ravel(), j.ravel(), k.ravel()], axis=1)  # x fastest, then y, then z
    return start + idx * spacing
