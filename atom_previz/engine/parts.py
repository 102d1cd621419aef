"""Parts: `use`, `pose`, `shape`, `mesh`, `fixed` and `planes` -> the plain components form.

scene.py hands a parsed scene to expand() before it compiles the components
form; expand() returns the same scene written out: every component a leaf with
its atoms as `positions` in the world frame (or untouched when it uses none of
the keys above), part files' components named `NAME/child`, their links and
collide rules resolved to leaf names, plus what the plain form cannot say
(which components are fixed, the planes) and where each leaf came from (file
and key, for one-line errors).

A use's pose composes with its children's; a mesh's own coordinates (times `scale`) are the component's
local frame. The geometry (poses, filling shapes and meshes) is engine/geometry.py's; the checks
engine/validate.py's; part files are read by engine/resources.py.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from . import robots, sizes, validate
from .geometry import (SHAPES, Pose, fill_shape, fill_triangles, load_mesh, plain_atoms, rpy_matrix, shape_extent,
                       thin_axes)
from .resources import read_part
from .urdf import scaled
from .validate import Context

MAX_DEPTH = 8  # parts using parts, at most this deep
NEW_COMPONENT_KEYS = ("use", "pose", "shape", "mesh", "fixed", "urdf")
ROBOT_KEYS = {"name", "urdf", "pose", "damping"}
USE_KEYS = {"name", "use", "pose", "velocity", "damping", "fixed"}
PART_KEYS = {"components", "links", "collide", "actuators"}


# --------------------------------------------------------------------------- validation helpers
def user_name(ctx, v, what="names") -> str:
    """A name the user gives (component, part use, actuator, plane): a non-empty string without '/'."""
    if not isinstance(v, str) or not v:
        raise ctx.error(f"{what} must be non-empty strings, got {v!r}")
    if "/" in v:
        raise ctx.error(f"{what} may not contain '/' (it joins a part's name to its children's), got {v!r}")
    return v


def parse_pose(ctx, v, warnings: list | None = None) -> Pose:
    """`pose: {position, rpy}`; an rpy angle over 2 pi in size adds a line to warnings (degrees by mistake?)."""
    validate.mapping(ctx, v, {"position", "rpy"})
    t = validate.vec3(ctx.at("position"), v["position"], xyz=False) if "position" in v else None
    r = None
    if "rpy" in v:
        rpy = validate.vec3(ctx.at("rpy"), v["rpy"], xyz=False)
        big = [f"{a:g}" for a in rpy if abs(a) > 2 * math.pi]
        if big and warnings is not None:
            warnings.append(str(ctx.at("rpy").error(
                f"{', '.join(big)} is more than 2 pi in size: radians? (rpy is in radians; 90 degrees is "
                f"{math.pi / 2:.6g})")))
        r = rpy_matrix(*rpy)
    return Pose(r, t)


def parse_planes(ctx, v):
    """`planes: [{name, point, normal}]` -> (names, points (P, 3), unit normals (P, 3))."""
    if not isinstance(v, list):
        raise ctx.error(f"must be a list of {{name, point, normal}}, got {validate.kind(v)}")
    names, points, normals = [], [], []
    for p, entry in enumerate(v):
        pctx = ctx.at(p)
        validate.mapping(pctx, entry, {"name", "point", "normal"})
        for key in ("name", "point", "normal"):
            if key not in entry:
                raise pctx.at(key).error("required")
        name = user_name(pctx.at("name"), entry["name"], "plane names")
        if name in names:
            raise pctx.at("name").error(f"plane names must be unique, got {name!r} twice")
        point = validate.vec3(pctx.at("point"), entry["point"], xyz=False)
        normal = validate.vec3(pctx.at("normal"), entry["normal"], xyz=False)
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
                 warnings=(), joints=(), descriptions=(), frames=(), models=()):
        self.data = data  # the scene in the plain components (or explicit) form
        self.joints = tuple(joints)  # the robots' joints: dicts naming their parent and child components
        self.descriptions = tuple(descriptions)  # (robot component name, URDF text) of each urdf: component
        self.models = tuple(models)  # (robot component name, the URDF in scene units) of each urdf: component
        self.frames = tuple(frames)  # (link frame, body component, 4x4 pose at the start) of the robots' links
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
    def __init__(self, top, max_atoms, base=None):
        self.top = top
        self.base = None if base is None else Path(base)  # the scene's folder, when not its source's
        self.max_atoms = max_atoms
        self.leaves: list[_Leaf] = []
        self.groups: dict[str, tuple[int, int]] = {}  # use path -> leaves [first, stop)
        self.links: list = []  # resolved part links: [leafA, i, leafB, k, rest?]
        self.pairs: set = set()  # collide pairs of leaf indices from part files and group entries
        self.atoms = 0
        self.actuator_names: set = set()
        self.warnings: list[str] = []
        self.joints: list[dict] = []  # the robots' joints (_robot)
        self.descriptions: list[tuple] = []  # (robot name, URDF text with absolute mesh URIs)
        self.models: list[tuple] = []  # (robot name, that URDF in scene units)
        self.frames: list[tuple] = []  # (link frame name, its body's component, 4x4 pose at the start)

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
        x = plain_atoms(ctx, plain)
        if self.atoms + x.shape[0] > self.max_atoms:
            raise ctx.error(f"the scene has more than {self.max_atoms} atoms")
        return x

    def _room(self, ctx, count: int):
        if self.atoms + count > self.max_atoms:
            raise ctx.error(f"holds {count} atoms: the scene would have more than {self.max_atoms}")

    def _spacing(self, ctx, spec) -> float:
        return validate.number(ctx.at("spacing"), spec.get("spacing", 2.0), lo=0.0, lo_open=True)

    def _shape(self, ctx, spec) -> np.ndarray:
        validate.mapping(ctx, spec, set(SHAPES) | {"spacing"})
        kinds = [k for k in SHAPES if k in spec]
        if len(kinds) != 1:
            raise ctx.error("needs exactly one of sphere: {radius}, box: {size: [x, y, z]}, "
                            "cylinder: {radius, length}")
        kind = kinds[0]
        sctx = ctx.at(kind)
        spacing = self._spacing(ctx, spec)
        keys = {"sphere": ("radius",), "box": ("size",), "cylinder": ("radius", "length")}[kind]
        raw = validate.mapping(sctx, spec[kind], set(keys))
        for key in keys:
            if key not in raw:
                raise sctx.at(key).error("required")
        dims = {}
        for key in keys:
            if key == "size":
                size = validate.vec3(sctx.at("size"), raw["size"], xyz=False)
                if (size < 0).any():  # a side of 0 is one layer of atoms (a plate)
                    raise sctx.at("size").error(f"every side must be >= 0, got {raw['size']!r}")
                dims["size"] = size
            else:
                dims[key] = validate.number(sctx.at(key), raw[key], lo=0.0, lo_open=True)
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
        validate.mapping(ctx, spec, {"file", "spacing", "scale"})
        if "file" not in spec:
            raise ctx.at("file").error("required: a closed STL, OBJ or PLY mesh")
        if not isinstance(spec["file"], str) or not spec["file"]:
            raise ctx.at("file").error(f"must be a file name, got {validate.kind(spec['file'])}")
        spacing = self._spacing(ctx, spec)
        scale = validate.number(ctx.at("scale"), spec.get("scale", 1.0), lo=0.0, lo_open=True)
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
            raise ctx.error(f"must be a non-empty list of components, got {validate.kind(comps)}")
        scope: dict[str, tuple[int, int]] = {}
        for c, comp in enumerate(comps):
            cctx = ctx.at(c)
            if not isinstance(comp, dict):
                raise cctx.error(f"must be a mapping, got {validate.kind(comp)}")
            if "name" not in comp:
                raise cctx.at("name").error("required: every component has a name")
            name = user_name(cctx.at("name"), comp["name"], "component names")
            if name in scope:
                raise cctx.at("name").error(f"component names must be unique, got {name!r} twice")
            full = prefix + name
            here = Context(ctx.source, f"{ctx.path}[{c}]({full})")
            first = len(self.leaves)
            own = parse_pose(here.at("pose"), comp["pose"], self.warnings) if "pose" in comp else Pose()
            placed = own.then(pose)
            if "fixed" in comp and not isinstance(comp["fixed"], bool):
                raise here.at("fixed").error(f"must be true or false, got {validate.kind(comp['fixed'])}")
            mine = {k: comp[k] for k in ("velocity", "damping", "fixed") if k in comp}
            if "urdf" in comp:
                self._robot(here, comp, full, placed, inherit)
                self.groups[full] = (first, len(self.leaves))
            elif "use" in comp:
                validate.mapping(here, comp, USE_KEYS)
                # checked here, where they are written: the part's leaves they reach would name the part file
                if "velocity" in comp:
                    validate.vec3(here.at("velocity"), comp["velocity"])
                if "damping" in comp:
                    validate.number(here.at("damping"), comp["damping"], lo=0.0, hi=1.0)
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

    def _robot(self, ctx, comp, full, pose: Pose, inherit: dict):
        """A `urdf:` component: its bodies and axles as leaves NAME/LINK and NAME/JOINT.axle (engine/robots.py),
        their bonds as links, the pairs inside the robot that may collide (none but with self_collision)."""
        validate.mapping(ctx, comp, ROBOT_KEYS)
        spec = robots.parse(ctx.at("urdf"), comp["urdf"], self._folder(ctx))
        built = robots.build(ctx, spec, self.max_atoms - self.atoms)
        damping = inherit.get("damping", comp.get("damping"))
        first = len(self.leaves)
        index = {}
        for suffix, x in list(built.bodies.items()) + list(built.axles.items()):
            name = f"{full}/{spec['prefix']}{suffix}" if suffix in built.axles else f"{full}/{suffix}"
            x = np.ascontiguousarray(pose.apply(x), dtype=np.float64)
            if not np.isfinite(x).all():
                raise ctx.at("pose").error("places atoms at non-finite positions")
            x.setflags(write=False)
            out = {"name": name, "positions": x}
            if suffix in built.bodies and x.shape[0] > 1:
                out["bonds"] = {"within": spec["bond_reach"] * spec["spacing"]}
            if damping is not None:
                out["damping"] = damping
            fixed = suffix in built.fixed or bool(inherit.get("fixed", False))
            index[suffix] = len(self.leaves)
            self.leaves.append(_Leaf(name, out, (ctx.source, ctx.path), fixed, x.shape[0]))
            self.atoms += x.shape[0]
        for a, i, b, k in built.links:
            self.links.append([self.leaves[index[a]].name, i, self.leaves[index[b]].name, k])
        for a, b in built.collide:
            self.pairs.add((min(index[a], index[b]), max(index[a], index[b])))
        r = np.eye(3) if pose.rotation is None else pose.rotation
        robot = [leaf.name for leaf in self.leaves[first:]]
        limits = spec["max_effort"]
        for j in built.joints:
            leaf = self.leaves.__getitem__
            mimic = None if j.mimic is None else (spec["prefix"] + j.mimic[0],) + tuple(j.mimic[1:])
            self.joints.append({
                "name": spec["prefix"] + j.name, "type": j.type, "parent": leaf(index[j.parent]).name,
                "child": leaf(index[j.child]).name, "carried": [leaf(index[b]).name for b in j.carried],
                "axle": leaf(index[j.axle]).name, "robot": robot, "axis": r @ j.axis,
                "point": pose.apply(j.point[None])[0], "q0": j.q0, "lower": j.lower, "upper": j.upper,
                "mimic": mimic, "hold": spec["hold"], "bandwidth": spec["bandwidth"],
                "max_effort": limits.get(j.name) if isinstance(limits, dict) else limits,
                "max_velocity": min(spec["max_velocity"], j.velocity or float("inf")),
                "unit": 1.0 if j.type in ("revolute", "continuous") else spec["scale"]})
        self.warnings += [str(ctx.at("urdf").error(n)) for n in built.notes]
        self.descriptions.append((full, built.description))
        self.models.append((full, scaled(built.description, spec["scale"])))
        for link, body, f in built.frames:  # the links' frames at the start, posed
            t = np.eye(4)
            t[:3, :3] = r @ f[:3, :3]
            t[:3, 3] = pose.apply(f[:3, 3][None])[0]
            self.frames.append((spec["prefix"] + link, self.leaves[index[body]].name, t))
        return first

    def _actuator_name(self, ctx, full):
        if full in self.actuator_names:
            raise ctx.error(f"two actuators are named {full!r}")
        self.actuator_names.add(full)

    def _use(self, ctx, use, full, pose: Pose, inherit: dict, depth: int, chain: tuple):
        uctx = ctx.at("use")
        if not isinstance(use, str) or not use:
            raise uctx.error(f"must be a part file name, got {validate.kind(use)}")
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
            data = read_part(path)
        except (OSError, UnicodeDecodeError) as e:
            raise uctx.error(f"cannot read part file {str(path)!r}: {e}") from None
        pctx = Context(str(path), "")
        if not isinstance(data, dict):
            raise pctx.error(f"a part file must be a mapping of keys, got {validate.kind(data)}")
        if "planes" in data:
            raise pctx.at("planes").error("planes belong to the scene, not to a part")
        validate.mapping(pctx, data, PART_KEYS)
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
            raise ctx.error("must be 'all', 'none' or a list of [a, b] component or part names, "
                            f"got {validate.kind(coll)}")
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
            raise ctx.error(f"must be an atom index, got {validate.kind(index)}")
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
            raise ctx.error(f"must be a list of [a, i, b, k] or [a, i, b, k, rest], got {validate.kind(links)}")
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
                validate.number(ectx.at(4), entry[4])
            if row[0] == row[2] and row[1] == row[3]:
                raise ectx.error("an atom cannot bond to itself")
            out.append(row)
        self.links.extend(out)
        return out

    def _part_actuators(self, ctx, acts, scope: dict, prefix: str):
        if not isinstance(acts, dict):
            raise ctx.error(f"must be a mapping of name: [component, [atom indices] or all], got {validate.kind(acts)}")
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


def expand(top: Context, data: dict, *, max_atoms: int, base=None) -> Expansion:
    """A parsed scene -> Expansion (the plain scene plus fixed flags, planes and error origins).

    top: the scene's error context (.source, .path, .at(key), .error(msg)); base: the folder the scene's
    own `use:` and `mesh: {file:}` names are relative to (default: its source's folder; a part file's
    names are always relative to the part file); max_atoms: the scene's atom limit."""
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
    ex = _Expander(top, max_atoms, base)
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
                     plane_names=names, plane_point=points, plane_normal=normals, warnings=ex.warnings,
                     joints=ex.joints, descriptions=ex.descriptions, frames=ex.frames, models=ex.models)
