"""Parts: `use`, `pose`, `shape`, `mesh`, `fixed` and `planes` -> the plain components form.

scene.py hands a parsed scene to expand() before it compiles the components
form; expand() returns the same scene written out: every component a leaf with
its atoms as `positions` in the world frame (or untouched when it uses none of
the keys above), part files' components named `NAME/child`, their links and
collide rules resolved to leaf names, plus what the plain form cannot say
(which components are fixed, the planes) and where each leaf came from (file
and key, for one-line errors).

Conventions (docs/scenes.md):
  * pose: R = Rz(yaw) Ry(pitch) Rx(roll) (URDF), about the component's local
    origin, then translated; a use's pose composes with its children's.
  * shape / mesh: atom centres on a cubic lattice of `spacing`, centred on the
    shape's (the mesh's) bounding box, kept where they lie inside the shape.
    A mesh's own coordinates (times `scale`) are the component's local frame.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from . import sizes

MAX_DEPTH = 8  # parts using parts, at most this deep
NEW_COMPONENT_KEYS = ("use", "pose", "shape", "mesh", "fixed")
USE_KEYS = {"name", "use", "pose", "velocity", "damping", "fixed"}
PART_KEYS = {"components", "links", "collide", "actuators"}
SHAPES = ("sphere", "box", "cylinder")
INSIDE = 1e-9  # a lattice point this close outside a shape's surface (relative to its size) still counts


# --------------------------------------------------------------------------- rotation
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


# --------------------------------------------------------------------------- lattice filling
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


# --------------------------------------------------------------------------- validation helpers
def _kind(v) -> str:
    if v is None:
        return "nothing"
    if isinstance(v, bool):
        return "a boolean"
    if isinstance(v, (int, float)):
        return "a number"
    return {str: "a string", list: "a list", dict: "a mapping"}.get(type(v), type(v).__name__)


def _number(ctx, v, positive=False) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise ctx.error(f"must be a number, got {_kind(v)}")
    f = float(v)
    if not math.isfinite(f):
        raise ctx.error(f"must be finite, got {v!r}")
    if positive and f <= 0:
        raise ctx.error(f"must be > 0, got {v!r}")
    return f


def _vec3(ctx, v) -> np.ndarray:
    if not isinstance(v, list) or len(v) != 3:
        got = _kind(v) if not isinstance(v, list) else f"{len(v)} items"
        raise ctx.error(f"must be a list of 3 numbers, got {got}")
    return np.array([_number(ctx.at(i), c) for i, c in enumerate(v)])


def _mapping(ctx, v, allowed) -> dict:
    if not isinstance(v, dict):
        raise ctx.error(f"must be a mapping, got {_kind(v)}")
    for k in v:
        if k not in allowed:
            raise ctx.at(str(k)).error(f"unknown key (allowed here: {', '.join(sorted(allowed))})")
    return v


def user_name(ctx, v, what="names") -> str:
    """A name the user gives (component, part use, actuator, plane): a non-empty string without '/'."""
    if not isinstance(v, str) or not v:
        raise ctx.error(f"{what} must be non-empty strings, got {v!r}")
    if "/" in v:
        raise ctx.error(f"{what} may not contain '/' (it joins a part's name to its children's), got {v!r}")
    return v


def parse_pose(ctx, v, warnings: list | None = None) -> Pose:
    """`pose: {position, rpy}`; an rpy angle over 2 pi in size adds a line to warnings (degrees by mistake?)."""
    _mapping(ctx, v, {"position", "rpy"})
    t = _vec3(ctx.at("position"), v["position"]) if "position" in v else None
    r = None
    if "rpy" in v:
        rpy = _vec3(ctx.at("rpy"), v["rpy"])
        big = [f"{a:g}" for a in rpy if abs(a) > 2 * math.pi]
        if big and warnings is not None:
            warnings.append(str(ctx.at("rpy").error(
                f"{', '.join(big)} is more than 2 pi in size: radians? (rpy is in radians; 90 degrees is "
                f"{math.pi / 2:.6g})")))
        r = rpy_matrix(*rpy)
    return Pose(r, t)


def thin_axes(x: np.ndarray, extent: np.ndarray, spacing: float) -> list[str]:
    """The axes along which a filled shape of this extent holds fewer than 2 lattice layers (a side of 0,
    a plate, is meant to be one layer and does not count)."""
    return ["xyz"[a] for a in range(3) if extent[a] > 0 and not (np.diff(np.sort(x[:, a])) > spacing / 2).any()]


def parse_planes(ctx, v):
    """`planes: [{name, point, normal}]` -> (names, points (P, 3), unit normals (P, 3))."""
    if not isinstance(v, list):
        raise ctx.error(f"must be a list of {{name, point, normal}}, got {_kind(v)}")
    names, points, normals = [], [], []
    for p, entry in enumerate(v):
        pctx = ctx.at(p)
        _mapping(pctx, entry, {"name", "point", "normal"})
        for key in ("name", "point", "normal"):
            if key not in entry:
                raise pctx.at(key).error("required")
        name = user_name(pctx.at("name"), entry["name"], "plane names")
        if name in names:
            raise pctx.at("name").error(f"plane names must be unique, got {name!r} twice")
        point = _vec3(pctx.at("point"), entry["point"])
        normal = _vec3(pctx.at("normal"), entry["normal"])
        length = float(np.linalg.norm(normal))
        if not length > 0 or not math.isfinite(length):
            raise pctx.at("normal").error(f"must have a non-zero finite length, got {entry['normal']!r}")
        names.append(name)
        points.append(point)
        normals.append(normal / length)
    return tuple(names), np.array(points).reshape(-1, 3), np.array(normals).reshape(-1, 3)


# --------------------------------------------------------------------------- expansion
class Expansion:
    """What expand() found: the plain scene, and what the plain form cannot say."""

    def __init__(self, data, where=None, fixed=None, plane_names=(), plane_point=None, plane_normal=None,
                 warnings=()):
        self.data = data  # the scene in the plain components (or explicit) form
        self.warnings = tuple(warnings)  # one line each: what loads but is likely not what was meant
        self.where = where  # per leaf component: (file, key path) its errors name; None = scene.py's own
        self.fixed = fixed  # per leaf component: True if its atoms never move; None = none fixed
        self.plane_names = plane_names
        self.plane_point = np.zeros((0, 3)) if plane_point is None else plane_point
        self.plane_normal = np.zeros((0, 3)) if plane_normal is None else plane_normal


class _Leaf:
    __slots__ = ("name", "comp", "where", "fixed", "count")

    def __init__(self, name, comp, where, fixed, count):
        self.name, self.comp, self.where, self.fixed, self.count = name, comp, where, fixed, count


class _Expander:
    def __init__(self, top, load_part, context, generate, max_atoms, base=None):
        self.top = top
        self.base = None if base is None else Path(base)  # the scene's folder, when not its source's
        self.load_part = load_part
        self.context = context
        self.generate = generate
        self.max_atoms = max_atoms
        self.leaves: list[_Leaf] = []
        self.groups: dict[str, tuple[int, int]] = {}  # use path -> leaves [first, stop)
        self.links: list = []  # resolved part links: [leafA, i, leafB, k, rest?]
        self.pairs: set = set()  # collide pairs of leaf indices from part files and group entries
        self.atoms = 0
        self.actuator_names: set = set()
        self.warnings: list[str] = []

    def _folder(self, ctx) -> Path:
        """The folder ctx's file names are relative to: base for the scene itself, else beside the file."""
        if self.base is not None and ctx.source == self.top.source:
            return self.base
        return Path(ctx.source).parent

    # a component's atoms in its local frame, or None for a top-level leaf left to scene.py
    def _local_atoms(self, ctx, comp: dict, must: bool):
        kinds = [k for k in ("string", "block", "positions", "shape", "mesh") if k in comp]
        if len(kinds) != 1:
            raise ctx.error("needs exactly one of 'string', 'block', 'positions', 'shape', 'mesh' or 'use'"
                            + (f" (has {', '.join(kinds)})" if kinds else ""))
        kind = kinds[0]
        if kind in ("block", "shape", "mesh") and isinstance(comp.get("bonds"), dict) and "nearest" in comp["bonds"]:
            raise ctx.at("bonds").at("nearest").error(f"only a 'string' or 'positions' has an order along it; "
                                                      f"use 'within' for a {kind}")
        if kind == "shape":
            return self._shape(ctx.at("shape"), comp["shape"])
        if kind == "mesh":
            return self._mesh(ctx.at("mesh"), comp["mesh"])
        if not must:
            return None
        plain = {k: comp[k] for k in (kind,)}
        x = self.generate(ctx, plain)
        if self.atoms + x.shape[0] > self.max_atoms:
            raise ctx.error(f"the scene has more than {self.max_atoms} atoms")
        return x

    def _room(self, ctx, count: int):
        if self.atoms + count > self.max_atoms:
            raise ctx.error(f"holds {count} atoms: the scene would have more than {self.max_atoms}")

    def _spacing(self, ctx, spec) -> float:
        return _number(ctx.at("spacing"), spec.get("spacing", 2.0), positive=True)

    def _shape(self, ctx, spec) -> np.ndarray:
        _mapping(ctx, spec, set(SHAPES) | {"spacing"})
        kinds = [k for k in SHAPES if k in spec]
        if len(kinds) != 1:
            raise ctx.error("needs exactly one of sphere: {radius}, box: {size: [x, y, z]}, "
                            "cylinder: {radius, length}")
        kind = kinds[0]
        sctx = ctx.at(kind)
        spacing = self._spacing(ctx, spec)
        keys = {"sphere": ("radius",), "box": ("size",), "cylinder": ("radius", "length")}[kind]
        raw = _mapping(sctx, spec[kind], set(keys))
        for key in keys:
            if key not in raw:
                raise sctx.at(key).error("required")
        dims = {}
        for key in keys:
            if key == "size":
                size = _vec3(sctx.at("size"), raw["size"])
                if (size < 0).any():  # a side of 0 is one layer of atoms (a plate)
                    raise sctx.at("size").error(f"every side must be >= 0, got {raw['size']!r}")
                dims["size"] = size
            else:
                dims[key] = _number(sctx.at(key), raw[key], positive=True)
        extent = 2 * shape_extent(kind, dims)[1]
        cells = np.floor(extent / spacing * (1 + 1e-12) + 1e-9) + 1  # lattice points per axis, before allocating
        if float(np.prod(cells)) > 8.0 * self.max_atoms:
            raise ctx.error(f"{float(np.prod(cells)):.3g} lattice points to test: over the atom limit "
                            f"({self.max_atoms})")
        try:
            x = fill_shape(kind, dims, spacing, self.max_atoms - self.atoms)
        except OverflowError as e:
            raise self._too_many(ctx, e.args[0], spacing) from None
        if x.shape[0] == 0:
            raise ctx.error(f"too small to hold one lattice point at spacing {spacing:g}")
        self._warn_thin(ctx, x, extent, spacing)
        return x

    def _too_many(self, ctx, count: int, spacing: float):
        """The refusal of a shape or mesh over the atom limit, counted before its atoms are allocated."""
        fit = spacing * (count / max(1, self.max_atoms - self.atoms)) ** (1 / 3) * 1.01
        return ctx.error(f"holds {count} atoms: the scene would have more than {self.max_atoms} "
                         f"({sizes.human(count * sizes.BYTES_PER_ATOM)} to step); a spacing of {fit:.3g} would fit")

    def _warn_thin(self, ctx, x: np.ndarray, extent: np.ndarray, spacing: float) -> None:
        thin = thin_axes(x, extent, spacing)
        if len(thin) >= 2:  # a point or a line where a solid was described (one thin side is a plate: meant)
            # half a side holds 2 layers along it, inside a box, cylinder or sphere: resolve all thin sides but one
            enough = sorted((float(extent["xyz".index(a)]) for a in thin), reverse=True)[len(thin) - 2] / 2
            self.warnings.append(str(ctx.error(
                f"spacing {spacing:g} gives {x.shape[0]} atom(s), fewer than 2 layers along {', '.join(thin)}: a "
                f"coarse stand-in for the shape (a spacing of at most {enough:.3g} resolves it)")))

    def _mesh(self, ctx, spec) -> np.ndarray:
        _mapping(ctx, spec, {"file", "spacing", "scale"})
        if "file" not in spec:
            raise ctx.at("file").error("required: a closed STL, OBJ or PLY mesh")
        if not isinstance(spec["file"], str) or not spec["file"]:
            raise ctx.at("file").error(f"must be a file name, got {_kind(spec['file'])}")
        spacing = self._spacing(ctx, spec)
        scale = _number(ctx.at("scale"), spec.get("scale", 1.0), positive=True)
        path = self._folder(ctx) / spec["file"]
        if path.suffix.lower() not in (".stl", ".obj", ".ply"):
            raise ctx.at("file").error(f"{spec['file']!r}: a mesh must be an .stl, .obj or .ply file")
        if not path.is_file():
            raise ctx.at("file").error(f"no such mesh file {str(path)!r}")
        try:
            triangles = load_mesh(path) * scale
        except ValueError as e:
            raise ctx.at("file").error(f"mesh {str(path)!r} {e}") from None
        except Exception as e:  # noqa: BLE001 - any reader failure is a bad file, one line
            why = " ".join(str(e).split()) or type(e).__name__
            raise ctx.at("file").error(f"cannot read mesh {str(path)!r}: {why}") from None
        extent = np.ptp(triangles.reshape(-1, 3), axis=0)
        cells = np.floor(extent / spacing * (1 + 1e-12) + 1e-9) + 1
        if float(np.prod(cells)) > 8.0 * self.max_atoms:
            raise ctx.error(f"{float(np.prod(cells)):.3g} lattice points to test: over the atom limit "
                            f"({self.max_atoms})")
        try:
            x = fill_triangles(triangles, spacing, self.max_atoms - self.atoms)
        except OverflowError as e:
            raise self._too_many(ctx, e.args[0], spacing) from None
        except ValueError:
            raise ctx.at("file").error(f"mesh {str(path)!r}: a lattice column crosses its surface an odd number "
                                       "of times (is it closed and free of self-intersections?)") from None
        if x.shape[0] == 0:
            raise ctx.error(f"too small to hold one lattice point at spacing {spacing:g}")
        self._warn_thin(ctx, x, extent, spacing)
        return x

    def components(self, ctx, comps, prefix: str, pose: Pose, inherit: dict, depth: int, chain: tuple):
        """Expand one file's component list; returns this scope's child name -> (first leaf, stop)."""
        if not isinstance(comps, list) or not comps:
            raise ctx.error(f"must be a non-empty list of components, got {_kind(comps)}")
        scope: dict[str, tuple[int, int]] = {}
        for c, comp in enumerate(comps):
            cctx = ctx.at(c)
            if not isinstance(comp, dict):
                raise cctx.error(f"must be a mapping, got {_kind(comp)}")
            if "name" not in comp:
                raise cctx.at("name").error("required: every component has a name")
            name = user_name(cctx.at("name"), comp["name"], "component names")
            if name in scope:
                raise cctx.at("name").error(f"component names must be unique, got {name!r} twice")
            full = prefix + name
            here = self.context(ctx.source, f"{ctx.path}[{c}]({full})")
            first = len(self.leaves)
            own = parse_pose(here.at("pose"), comp["pose"], self.warnings) if "pose" in comp else Pose()
            placed = own.then(pose)
            if "fixed" in comp and not isinstance(comp["fixed"], bool):
                raise here.at("fixed").error(f"must be true or false, got {_kind(comp['fixed'])}")
            mine = {k: comp[k] for k in ("velocity", "damping", "fixed") if k in comp}
            if "use" in comp:
                _mapping(here, comp, USE_KEYS)
                merged = {**mine, **inherit}  # an outer use's values win over an inner one's
                if merged.get("fixed") and "velocity" in merged:
                    raise here.at("velocity").error("a fixed component never moves: give it no velocity "
                                                    "(or drop 'fixed')")
                self._use(here, comp["use"], full, placed, merged, depth, chain)
                self.groups[full] = (first, len(self.leaves))
            else:
                self._leaf(here, comp, full, placed, inherit, top_level=not prefix)
            scope[name] = (first, len(self.leaves))
        return scope

    def _leaf(self, ctx, comp, full, pose: Pose, inherit: dict, top_level: bool):
        fixed = bool(inherit.get("fixed", comp.get("fixed", False)))
        must = not top_level or not pose.identity
        x = self._local_atoms(ctx, comp, must)
        out = {k: v for k, v in comp.items() if k not in NEW_COMPONENT_KEYS + ("string", "block", "positions")}
        out["name"] = full
        if x is None:  # a top-level string/block/positions with no pose: scene.py generates it as before
            kind = next(k for k in ("string", "block", "positions") if k in comp)
            out[kind] = comp[kind]
            count = None
        else:
            x = np.ascontiguousarray(pose.apply(x), dtype=np.float64)
            if not np.isfinite(x).all():
                raise ctx.at("pose").error("places atoms at non-finite positions")
            x.setflags(write=False)
            out["positions"] = x
            count = x.shape[0]
            self.atoms += count
        if "velocity" in inherit:
            out["velocity"] = inherit["velocity"]
            out.pop("atom_velocities", None)
        if "damping" in inherit:
            out["damping"] = inherit["damping"]
        if fixed and ("velocity" in out or "atom_velocities" in out):
            raise ctx.at("velocity" if "velocity" in out else "atom_velocities").error(
                "a fixed component never moves: give it no velocity (or drop 'fixed')")
        for aname in (out.get("actuators") or {}) if isinstance(out.get("actuators"), dict) else ():
            user_name(ctx.at("actuators"), aname, "actuator names")
            self._actuator_name(ctx.at("actuators").at(str(aname)), f"{full}/{aname}")
        self.leaves.append(_Leaf(full, out, (ctx.source, ctx.path), fixed, count))

    def _actuator_name(self, ctx, full):
        if full in self.actuator_names:
            raise ctx.error(f"two actuators are named {full!r}")
        self.actuator_names.add(full)

    def _use(self, ctx, use, full, pose: Pose, inherit: dict, depth: int, chain: tuple):
        uctx = ctx.at("use")
        if not isinstance(use, str) or not use:
            raise uctx.error(f"must be a part file name, got {_kind(use)}")
        path = (self._folder(ctx) / use).resolve()
        if path in chain:
            names = " -> ".join(str(p) for p in chain + (path,))
            raise uctx.error(f"use cycle: {names}")
        if depth + 1 > MAX_DEPTH:
            names = " -> ".join(str(p) for p in chain + (path,))
            raise uctx.error(f"parts nest deeper than {MAX_DEPTH} levels ({names})")
        if not path.is_file():
            raise uctx.error(f"no such part file {str(path)!r}")
        try:
            data = self.load_part(path)
        except (OSError, UnicodeDecodeError) as e:
            raise uctx.error(f"cannot read part file {str(path)!r}: {e}") from None
        pctx = self.context(str(path), "")
        if not isinstance(data, dict):
            raise pctx.error(f"a part file must be a mapping of keys, got {_kind(data)}")
        if "planes" in data:
            raise pctx.at("planes").error("planes belong to the scene, not to a part")
        _mapping(pctx, data, PART_KEYS)
        if "components" not in data:
            raise pctx.at("components").error("required: a part file lists its components")
        scope = self.components(pctx.at("components"), data["components"], full + "/", pose, inherit, depth + 1,
                                chain + (path,))
        self._collide(pctx.at("collide"), data.get("collide", "all"), scope, full + "/")
        if "links" in data:
            self._links(pctx.at("links"), data["links"], scope, full + "/")
        if "actuators" in data:
            self._part_actuators(pctx.at("actuators"), data["actuators"], scope, full + "/")

    # names in a scope: a child, or a path through uses to a descendant ('gripper/finger_left')
    def _resolve(self, ctx, v, scope: dict, prefix: str) -> tuple[int, int]:
        if isinstance(v, str) and v:
            head = v.split("/", 1)[0]
            if head in scope:
                if "/" not in v:
                    return scope[head]
                full = prefix + v
                if full in self.groups:
                    return self.groups[full]
                for li in range(*scope[head]):
                    if self.leaves[li].name == full:
                        return li, li + 1
        raise ctx.error(f"no component or part named {v!r} here (names: {', '.join(scope)})")

    def _collide(self, ctx, coll, scope: dict, prefix: str):
        if coll == "none":
            return
        if coll == "all":
            spans = list(scope.values())
            for s, (a0, a1) in enumerate(spans):
                for b0, b1 in spans[s + 1:]:
                    self.pairs.update((a, b) for a in range(a0, a1) for b in range(b0, b1))
            return
        if not isinstance(coll, list):
            raise ctx.error(f"must be 'all', 'none' or a list of [a, b] component or part names, got {_kind(coll)}")
        for p, entry in enumerate(coll):
            ectx = ctx.at(p)
            if not isinstance(entry, list) or len(entry) != 2:
                raise ectx.error("must be [a, b]: two component or part names")
            (a0, a1), (b0, b1) = (self._resolve(ectx.at(q), e, scope, prefix) for q, e in enumerate(entry))
            if (a0, a1) == (b0, b1) and a1 - a0 == 1:
                raise ectx.error("use the component's self_collision for collisions within one component")
            self.pairs.update((min(a, b), max(a, b)) for a in range(a0, a1) for b in range(b0, b1) if a != b)

    def _group_atom(self, ctx, span, index):
        """Atom `index` of a group (its leaves' atoms in order) -> (leaf, index within it)."""
        counts = [self.leaves[li].count for li in range(*span)]
        if isinstance(index, float) and index.is_integer():
            index = int(index)
        if isinstance(index, bool) or not isinstance(index, int):
            raise ctx.error(f"must be an atom index, got {_kind(index)}")
        total = sum(counts)
        if -total <= index < 0:
            index += total
        if not 0 <= index < total:
            raise ctx.error(f"atom index {index} out of range (0..{total - 1})")
        for li, n in zip(range(*span), counts):
            if index < n:
                return li, index
            index -= n
        raise AssertionError("unreachable")

    def _links(self, ctx, links, scope: dict, prefix: str):
        """Links of one scope -> entries naming leaves, indices resolved where the atoms are known here
        (a top-level string/block/positions keeps its index: scene.py checks it, under the same key)."""
        if not isinstance(links, list):
            raise ctx.error(f"must be a list of [a, i, b, k] or [a, i, b, k, rest], got {_kind(links)}")
        out = []
        for p, entry in enumerate(links):
            ectx = ctx.at(p)
            if not isinstance(entry, list) or len(entry) not in (4, 5):
                raise ectx.error("must be [a, i, b, k] or [a, i, b, k, rest]")
            row = list(entry)
            for q in (0, 2):
                span = self._resolve(ectx.at(q), entry[q], scope, prefix)
                if self.leaves[span[0]].count is None:
                    row[q] = self.leaves[span[0]].name
                else:
                    li, row[q + 1] = self._group_atom(ectx.at(q + 1), span, entry[q + 1])
                    row[q] = self.leaves[li].name
            if len(entry) == 5:
                _number(ectx.at(4), entry[4])
            if row[0] == row[2] and row[1] == row[3]:
                raise ectx.error("an atom cannot bond to itself")
            out.append(row)
        self.links.extend(out)
        return out

    def _part_actuators(self, ctx, acts, scope: dict, prefix: str):
        if not isinstance(acts, dict):
            raise ctx.error(f"must be a mapping of name: [component, [atom indices] or all], got {_kind(acts)}")
        for aname, spec in acts.items():
            actx = ctx.at(str(aname))
            user_name(actx, aname, "actuator names")
            if not isinstance(spec, list) or len(spec) != 2:
                raise actx.error("must be [component, [atom indices] or all]")
            a0, a1 = self._resolve(actx.at(0), spec[0], scope, prefix)
            if a1 - a0 != 1 or prefix + spec[0] in self.groups:
                raise actx.at(0).error(f"{spec[0]!r} is a part: an actuator acts on one component's atoms")
            leaf = self.leaves[a0]
            idx = spec[1]
            if idx != "all":
                if not isinstance(idx, list) or not idx:
                    raise actx.at(1).error("must be a non-empty list of atom indices or 'all'")
                for q, i in enumerate(idx):
                    self._group_atom(actx.at(1).at(q), (a0, a1), i)
            self._actuator_name(actx, f"{leaf.name}/{aname}")
            acts_of = dict(leaf.comp.get("actuators") or {})
            acts_of[aname] = idx
            leaf.comp["actuators"] = acts_of


def uses_parts(data) -> bool:
    """Whether a parsed scene uses any key this module expands."""
    if not isinstance(data, dict):
        return False
    if "planes" in data:
        return True
    comps = data.get("components")
    return isinstance(comps, list) and any(isinstance(c, dict) and any(k in c for k in NEW_COMPONENT_KEYS)
                                           for c in comps)


def expand(top, data: dict, *, load_part, context, generate, max_atoms: int, base=None) -> Expansion:
    """A parsed scene -> Expansion (the plain scene plus fixed flags, planes and error origins).

    top: the scene's error context (.source, .path, .at(key), .error(msg)); base: the folder the scene's
    own `use:` and `mesh: {file:}` names are relative to (default: its source's folder; a part file's
    names are always relative to the part file);
    load_part(path) -> parsed YAML of a part file (raises OSError / UnicodeDecodeError);
    context(source, path) -> a new error context; generate(ctx, comp) -> the (n, 3) atoms of a
    string, block or positions component; max_atoms: the scene's atom limit."""
    comps = data.get("components") if isinstance(data, dict) else None
    if isinstance(comps, list):  # '/' joins part and child names: no user name may hold one
        for c, comp in enumerate(comps):
            if isinstance(comp, dict) and isinstance(comp.get("name"), str):
                user_name(top.at("components").at(c).at("name"), comp["name"], "component names")
    if not uses_parts(data):
        return Expansion(data)
    data = dict(data)
    names, points, normals = ((), None, None)
    if "planes" in data:
        names, points, normals = parse_planes(top.at("planes"), data.pop("planes"))
    if "components" not in data:  # the explicit form: planes only
        return Expansion(data, plane_names=names, plane_point=points, plane_normal=normals)
    ex = _Expander(top, load_part, context, generate, max_atoms, base)
    scope = ex.components(top.at("components"), data["components"], "", Pose(), {}, 0,
                          (Path(top.source).resolve(),))
    plain = [leaf.comp for leaf in ex.leaves]
    coll = data.get("collide", "all")
    if ex.groups or ex.pairs:  # rules over groups: write the collide rule out as leaf pairs
        ex._collide(top.at("collide"), coll, scope, "")
        data["collide"] = [[ex.leaves[a].name, ex.leaves[b].name] for a, b in sorted(ex.pairs)]
    part_links = list(ex.links)
    ex.links = []
    top_links = ex._links(top.at("links"), data["links"], scope, "") if "links" in data else []
    if top_links or part_links:
        data["links"] = top_links + part_links  # the scene's own first: scene.py's errors keep their index
    data["components"] = plain
    fixed = [leaf.fixed for leaf in ex.leaves]
    return Expansion(data, where=[leaf.where for leaf in ex.leaves], fixed=fixed if any(fixed) else None,
                     plane_names=names, plane_point=points, plane_normal=normals, warnings=ex.warnings)
