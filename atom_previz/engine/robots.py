"""A URDF robot as atoms (the `urdf:` component, engine/parts.py): each body (a link with the links its fixed
joints carry) filled with atoms as `shape` and `mesh` are, placed by forward kinematics at the initial joint
positions, and each revolute or continuous joint an axle: two atoms on the joint axis, each bonded to atoms
of both bodies, so the child can only turn about the axis. No joint equations: bonds (Eq. 3) and contacts
(Eq. 4) between atoms, as everywhere else (docs/robots.md).

Lengths: URDF metres times `scale` (scene units per metre); the lattice spacing is in scene units.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import neighbors, validate
from .geometry import fill_shape, fill_triangles
from .urdf import MOVING, ROTARY_TYPES, Robot, description, forward, load_robot, positions

URDF_KEYS = {"file", "scale", "spacing", "geometry", "fixed_base", "hold", "initial", "prefix", "packages",
             "self_collision", "bond_reach"}
BOND_REACH = 3.0  # bodies are bonded within this many spacings (1.75, the 26 neighbours, lets a link stretch)
AXLE_BONDS = 4  # each axle atom bonds to this many nearest atoms of each body (at least 3 off one line)
AXLE_REACH = 2.5  # ... and to every atom of each body within this many spacings
AXLE_GAP = 0.5  # an axle atom bonds only to atoms at least this many spacings from it
DUPLICATE = 0.5  # atoms of overlapping elements closer than this many spacings: the later one is dropped


@dataclass
class RobotAtoms:
    """What a `urdf:` component becomes: bodies and axles (name suffix -> atoms in the robot's root frame,
    scene units), bonds between them, the pairs inside the robot that may collide, and the joints."""

    bodies: dict = field(default_factory=dict)  # body name -> (n, 3)
    fixed: set = field(default_factory=set)  # bodies that never move (the root, with fixed_base)
    axles: dict = field(default_factory=dict)  # "JOINT.axle" -> (2, 3)
    links: list = field(default_factory=list)  # [suffix a, i, suffix b, k]: bonds (rest: the start distance)
    collide: list = field(default_factory=list)  # [suffix a, suffix b] inside the robot that may collide
    joints: list = field(default_factory=list)  # (name, type, parent body, child body, axis, point, q0, lower, upper,
    # effort) in the root frame
    notes: list = field(default_factory=list)
    description: str = ""  # the URDF with absolute mesh URIs (urdf.description): /robot_description
    frames: list = field(default_factory=list)  # (link, its body, 4x4 pose at the start in the root frame, scene units)


def parse(ctx, spec, folder: Path) -> dict:
    """The `urdf:` mapping checked, with defaults: file (a Path or package:// URI), scale, spacing, geometry,
    fixed_base, hold, initial, prefix, packages (folders relative to the scene), self_collision."""
    validate.mapping(ctx, spec, URDF_KEYS)
    if "file" not in spec:
        raise ctx.at("file").error("required: the URDF (a path relative to the scene, or package://PKG/...)")
    file = validate.string(ctx.at("file"), spec["file"])
    out = {"file": file, "scale": validate.number(ctx.at("scale"), spec.get("scale", 40.0), lo=0.0, lo_open=True),
           "spacing": validate.number(ctx.at("spacing"), spec.get("spacing", 2.0), lo=0.0, lo_open=True),
           "geometry": validate.choice(ctx.at("geometry"), spec.get("geometry", "collision"), ("collision", "visual")),
           "prefix": validate.string(ctx.at("prefix"), spec.get("prefix", "")),
           "bond_reach": validate.number(ctx.at("bond_reach"), spec.get("bond_reach", BOND_REACH), lo=1.0)}
    for key, default in (("fixed_base", True), ("hold", True), ("self_collision", False)):
        v = spec.get(key, default)
        if not isinstance(v, bool):
            raise ctx.at(key).error(f"must be true or false, got {validate.kind(v)}")
        out[key] = v
    if out["hold"]:
        raise ctx.at("hold").error("true (the default) holds every joint with its motor, and the joint motors are "
                                   "not built yet: set hold: false for a limp robot")
    initial = spec.get("initial", {})
    if not isinstance(initial, dict):
        raise ctx.at("initial").error(f"must be a mapping of joint: position, got {validate.kind(initial)}")
    out["initial"] = {str(k): validate.number(ctx.at("initial").at(str(k)), v) for k, v in initial.items()}
    packages = spec.get("packages", {})
    if not isinstance(packages, dict):
        raise ctx.at("packages").error(f"must be a mapping of package: folder, got {validate.kind(packages)}")
    out["packages"] = {str(k): str(folder / validate.string(ctx.at("packages").at(str(k)), v))
                       for k, v in packages.items()}
    if file.startswith("package://"):
        from .urdf import resolve

        out["path"] = resolve(file, folder / "scene.urdf", out["packages"])
    else:
        out["path"] = folder / (file[len("file://"):] if file.startswith("file://") else file)
    return out


def _element_atoms(element, scale: float, spacing: float, room: int, notes: list, link: str) -> np.ndarray:
    """An element's atoms in its link's frame (scene units); never none (one atom at its centre if the lattice
    misses it: a note)."""
    if element.kind == "box":
        x = fill_shape("box", {"size": np.asarray(element.size) * scale}, spacing, room)
    elif element.kind == "cylinder":
        x = fill_shape("cylinder", {"radius": element.radius * scale, "length": element.length * scale}, spacing,
                       room)
    elif element.kind == "sphere":
        x = fill_shape("sphere", {"radius": element.radius * scale}, spacing, room)
    else:
        x = _mesh_atoms(element, scale, spacing, room, notes, link)
    if x.shape[0] == 0:
        notes.append(f"link {link}: its {element.kind} is thinner than the lattice (spacing {spacing:g}): one atom")
        x = np.zeros((1, 3))
    r = element.origin[:3, :3]
    return x @ r.T + scale * element.origin[:3, 3]


def _mesh_atoms(element, scale: float, spacing: float, room: int, notes: list, link: str) -> np.ndarray:
    import trimesh

    mesh = trimesh.load(str(element.path), force="mesh", process=True)
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise validate.SceneError(f"link {link}: mesh {element.path} holds no triangles")
    mesh.apply_scale(np.asarray(element.scale) * scale)
    if not mesh.is_watertight:
        trimesh.repair.fill_holes(mesh)
        if mesh.is_watertight:
            notes.append(f"link {link}: mesh {element.path.name} was not closed: its holes were filled")
        else:
            mesh = mesh.convex_hull
            notes.append(f"link {link}: mesh {element.path.name} is not closed: filled as its convex hull")
    try:
        return fill_triangles(np.asarray(mesh.triangles, dtype=np.float64), spacing, room)
    except ValueError:  # a column crossing the surface an odd number of times
        notes.append(f"link {link}: mesh {element.path.name} is not a clean closed surface: filled as its "
                     "convex hull")
        return fill_triangles(np.asarray(mesh.convex_hull.triangles, dtype=np.float64), spacing, room)


def _without_duplicates(x: np.ndarray, spacing: float) -> np.ndarray:
    """x less the later atom of every pair closer than DUPLICATE spacings (overlapping elements)."""
    pairs = neighbors.pairs_within(x, DUPLICATE * spacing)
    if pairs.shape[0] == 0:
        return x
    keep = np.ones(x.shape[0], dtype=bool)
    keep[pairs[:, 1]] = False
    return x[keep]


def _nearest(x: np.ndarray, p: np.ndarray, k: int, gap: float, reach: float) -> np.ndarray:
    """Indices of the atoms of x within `reach` of p but at least `gap` from it (a bond needs a length), at least
    the k nearest, taking more until they are not all on one line (at most all)."""
    d2 = ((x - p) ** 2).sum(axis=1)
    order = np.argsort(d2, kind="stable")
    order = order[d2[order] >= gap * gap]
    if order.shape[0] == 0:
        order = np.argsort(-d2, kind="stable")[:1]  # every atom within the gap: the farthest
    k = min(max(k, int((d2[order] <= reach * reach).sum())), order.shape[0])
    while k < order.shape[0] and np.linalg.matrix_rank(x[order[:k]] - x[order[:k]].mean(axis=0), tol=1e-9) < 2:
        k += 1
    return order[:k]


def build(ctx, spec: dict, room: int) -> RobotAtoms:
    """The checked `urdf:` spec (parse) -> RobotAtoms, at most `room` atoms (a SceneError beyond)."""
    try:
        robot = load_robot(spec["path"], packages=spec["packages"], geometry=spec["geometry"])
        q = positions(robot, spec["initial"])
    except validate.SceneError as e:
        raise ctx.at("urdf").error(str(e)) from None
    out = RobotAtoms(notes=list(robot.notes), description=description(spec["path"], spec["packages"]))
    scale, spacing = spec["scale"], spec["spacing"]
    frames = forward(robot, q)
    body_of = _bodies(robot)
    atoms: dict[str, list] = {b: [] for b in dict.fromkeys(body_of.values())}
    count = 0
    for link in robot.links:
        for element in robot.elements[link]:
            x = _element_atoms(element, scale, spacing, room - count, out.notes, link)
            f = frames[link]
            atoms[body_of[link]].append(x @ f[:3, :3].T + scale * f[:3, 3])
            count += x.shape[0]
            if count > room:
                raise ctx.at("urdf").error(f"{robot.source}: holds more than {room} atoms at scale {scale:g} and "
                                           f"spacing {spacing:g}: a larger spacing fits")
    for body, parts in atoms.items():
        if parts:
            out.bodies[body] = _without_duplicates(np.concatenate(parts), spacing)
    _check_moving_bodies(ctx, robot, body_of, out.bodies)
    if spec["fixed_base"] and robot.root in out.bodies:
        out.fixed.add(robot.root)
    # a body is named after its first link with geometry (a root `world` frame fixed to `base_link`: base_link)
    shown = {b: next(link for link in robot.links if body_of[link] == b and robot.elements[link])
             for b in out.bodies}
    for j in robot.joints:
        if j.type not in MOVING:
            continue
        if j.type not in ROTARY_TYPES:
            raise ctx.at("urdf").error(f"{robot.source}: joint {j.name} is {j.type}: prismatic joints from atoms "
                                       "are not built yet")
        parent, child = body_of[j.parent], body_of[j.child]
        f = frames[j.parent] @ j.origin  # the joint frame at q = 0 of its motion: the axis does not move with q
        axis = f[:3, :3] @ j.axis
        point = scale * f[:3, 3]
        h = spacing
        axle = np.stack([point - h * axis, point + h * axis])
        name = f"{j.name}.axle"
        out.axles[name] = axle
        out.links.append([name, 0, name, 1])
        for body in (parent, child):
            for a in (0, 1):
                for k in _nearest(out.bodies[body], axle[a], AXLE_BONDS, AXLE_GAP * spacing, AXLE_REACH * spacing):
                    out.links.append([name, a, body, int(k)])
        out.joints.append((j.name, j.type, shown[parent], shown[child], axis, point, q[j.name], j.lower, j.upper,
                           j.effort))
    out.links = [[shown.get(a, a), i, shown.get(b, b), k] for a, i, b, k in out.links]
    for link in robot.links:  # every link frame on a body with atoms (frames-only links ride on theirs)
        if body_of[link] in shown:
            f = frames[link].copy()
            f[:3, 3] *= scale
            out.frames.append((link, shown[body_of[link]], f))
    out.bodies = {shown[b]: x for b, x in out.bodies.items()}
    out.fixed = {shown[b] for b in out.fixed}
    if spec["self_collision"]:
        adjacent = {frozenset((j[2], j[3])) for j in out.joints}
        names = list(out.bodies)
        out.collide = [[a, b] for i, a in enumerate(names) for b in names[i + 1:] if frozenset((a, b)) not in adjacent]
    return out


def _bodies(robot: Robot) -> dict:
    """link -> the link that names its body: itself below a moving joint (or the root), else its parent's body
    (fixed joints merge their links)."""
    body = {robot.root: robot.root}
    for j in robot.joints:
        body[j.child] = j.child if j.type in MOVING else body[j.parent]
    return body


def _check_moving_bodies(ctx, robot: Robot, body_of: dict, bodies: dict) -> None:
    """A moving joint needs atoms on both sides: its child body, or an empty one's descendants (then the
    child body gets no atoms of its own, and the joint is refused too: nothing for its axle to hold)."""
    for j in robot.joints:
        if j.type in MOVING and (body_of[j.child] not in bodies or body_of[j.parent] not in bodies):
            side = j.child if body_of[j.child] not in bodies else j.parent
            raise ctx.at("urdf").error(f"{robot.source}: joint {j.name} moves link {side}, which has no geometry of "
                                       "either kind (collision or visual)")
