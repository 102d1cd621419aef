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
             "self_collision", "bond_reach", "motors"}
MOTOR_KEYS = {"bandwidth", "max_effort", "max_velocity"}
BOND_REACH = 3.0  # bodies are bonded within this many spacings (1.75, the 26 neighbours, lets a link stretch)
AXLE_LONGEST = 8  # an axle reaches at most this many spacings either side of the joint's origin
AXLE_BONDS = 4  # each axle atom bonds to this many nearest atoms of each body (at least 3 off one line)
AXLE_REACH = 2.5  # ... and to every atom of each body within this many spacings
AXLE_GAP = 0.5  # an axle atom bonds only to atoms at least this many spacings from it
MAX_VELOCITY = 0.5  # the speed (rad / time) a position command moves a joint at, at most (and the URDF's limit)
BANDWIDTH = 10.0  # the joint motors' bandwidth (1 / time): gains from each joint's carried atoms (engine/motors.py)
BRIDGE_BONDS = 3  # bonds from each atom of a separate piece of a body to its main piece
HUB_ATOMS = 4  # a link without geometry between two moving joints gets this many atoms round its origin
FILL_STEPS = (1.0, 0.75, 0.5)  # the spacings (times the scene's) a thin element is filled at, coarsest first
SOLID = 0.3  # an atom is inside a solid when its neighbours spread at least this many spacings every way
RAIL_PITCH = 0.5  # a prismatic joint's rail atoms this far apart along its axis (a smooth slide)
RAIL_OFFSET = 2.0  # its two rails this far either side of the axis
SLEEVE_RING = 6  # atoms in each ring of its sleeve
SLEEVE_RADIUS = 1.95  # the rings' radius round a rail: just inside contact (2), so the rail is held without play
SLIDE = 8  # a prismatic joint without limits gets rails this many spacings either way of its start
DUPLICATE = 0.4  # atoms of overlapping elements closer than this many spacings: the later one is dropped


@dataclass
class BuiltJoint:
    """A moving joint as built: its parent and child bodies, the bodies and axles it carries (the child's
    and everything below it), its axis and a point of it in the root frame (scene units), its position at the
    start, limits, and the joint it mimics (leader, multiplier, offset) or None."""

    name: str
    type: str
    parent: str
    child: str
    carried: tuple
    axle: str
    axis: np.ndarray
    point: np.ndarray
    q0: float
    lower: float | None
    upper: float | None
    mimic: tuple | None
    velocity: float | None


@dataclass
class RobotAtoms:
    """What a `urdf:` component becomes: bodies and axles (name suffix -> atoms in the robot's root frame,
    scene units), bonds between them, the pairs inside the robot that may collide, and the joints."""

    bodies: dict = field(default_factory=dict)  # body name -> (n, 3)
    fixed: set = field(default_factory=set)  # bodies that never move (the root, with fixed_base)
    axles: dict = field(default_factory=dict)  # "JOINT.axle" -> (2, 3)
    links: list = field(default_factory=list)  # [suffix a, i, suffix b, k]: bonds (rest: the start distance)
    collide: list = field(default_factory=list)  # [suffix a, suffix b] inside the robot that may collide
    joints: list = field(default_factory=list)  # BuiltJoint, in tree order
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
    motors = spec.get("motors", {})
    mctx = ctx.at("motors")
    validate.mapping(mctx, motors, MOTOR_KEYS)
    out["bandwidth"] = validate.number(mctx.at("bandwidth"), motors.get("bandwidth", BANDWIDTH), lo=0.0, lo_open=True)
    out["max_velocity"] = validate.number(mctx.at("max_velocity"), motors.get("max_velocity", MAX_VELOCITY), lo=0.0,
                                          lo_open=True)
    limit = motors.get("max_effort", {})
    if isinstance(limit, dict):
        out["max_effort"] = {str(k): validate.number(mctx.at("max_effort").at(str(k)), v, lo=0.0, lo_open=True)
                             for k, v in limit.items()}
    else:
        out["max_effort"] = validate.number(mctx.at("max_effort"), limit, lo=0.0, lo_open=True)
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


def _volume(element, scale: float, mesh) -> float:
    """An element's volume in scene units (a mesh's: its convex hull's, an upper bound)."""
    if element.kind == "box":
        return float(np.prod(np.asarray(element.size) * scale))
    if element.kind == "cylinder":
        return float(np.pi * (element.radius * scale) ** 2 * element.length * scale)
    if element.kind == "sphere":
        return float(4.0 / 3.0 * np.pi * (element.radius * scale) ** 3)
    try:
        return float(mesh.convex_hull.volume)
    except Exception:  # noqa: BLE001 - a degenerate hull (flat mesh): its bounding box
        return float(np.prod(np.ptp(np.asarray(mesh.vertices), axis=0)))


def _element_atoms(element, scale: float, spacing: float, reach: float, room: int, notes: list,
                   link: str, mesh=None) -> np.ndarray:
    """An element's atoms in its link's frame (scene units); never none (one atom at its centre if the lattice
    misses it: a note). Where the lattice leaves a part of it a string or a sheet of atoms (thinner than about
    two spacings), which would bend without resistance, it is filled at a finer spacing (down to FINEST
    spacings) until every atom's bonded neighbours surround it in three dimensions: a solid link."""
    if mesh is None and element.kind == "mesh":
        mesh = _load_mesh(element, scale, notes, link)
    for fine in (spacing * f for f in FILL_STEPS):
        x = _fill(element, scale, mesh, fine, room, notes, link)
        if x.shape[0] == 0 or _solid(x, reach * spacing, fine):
            break
    else:
        notes.append(f"link {link}: its {element.kind} is too thin for a solid fill even at spacing {fine:.3g}: "
                     "parts of it may bend freely")
    if fine < spacing:
        notes.append(f"link {link}: its {element.kind} is thin for spacing {spacing:g}: filled at spacing {fine:.3g}")
    if x.shape[0] == 0:
        notes.append(f"link {link}: its {element.kind} is thinner than the lattice (spacing {fine:g}): one atom")
        x = np.zeros((1, 3))
    r = element.origin[:3, :3]
    return x @ r.T + scale * element.origin[:3, 3]


def _fill(element, scale: float, mesh, spacing: float, room: int, notes: list, link: str) -> np.ndarray:
    if element.kind == "box":
        return fill_shape("box", {"size": np.asarray(element.size) * scale}, spacing, room)
    if element.kind == "cylinder":
        return fill_shape("cylinder", {"radius": element.radius * scale, "length": element.length * scale}, spacing,
                          room)
    if element.kind == "sphere":
        return fill_shape("sphere", {"radius": element.radius * scale}, spacing, room)
    return _fill_mesh(mesh, element, spacing, room, notes, link)


def _solid(x: np.ndarray, reach: float, spacing: float) -> bool:
    """True when every atom's neighbours within `reach` spread around it in three dimensions (the least
    principal spread of their offsets at least SOLID spacings): no part of the set is a string or a sheet.
    A set of fewer than four atoms counts as solid (nothing finer fills it better)."""
    n = x.shape[0]
    if n < 4:
        return True
    pairs = neighbors.pairs_within(x, reach)
    moment = np.zeros((n, 3, 3))
    count = np.zeros(n)
    d = x[pairs[:, 1]] - x[pairs[:, 0]]
    outer = d[:, :, None] * d[:, None, :]
    np.add.at(moment, pairs[:, 0], outer)
    np.add.at(moment, pairs[:, 1], outer)
    np.add.at(count, pairs[:, 0], 1.0)
    np.add.at(count, pairs[:, 1], 1.0)
    least = np.linalg.eigvalsh(moment / np.maximum(count, 1.0)[:, None, None])[:, 0]
    return bool((least >= (SOLID * spacing) ** 2).all())


def _load_mesh(element, scale: float, notes: list, link: str):
    """The element's mesh in scene units, closed (holes filled, or else its convex hull: a note)."""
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
    return mesh


def _fill_mesh(mesh, element, spacing: float, room: int, notes: list, link: str) -> np.ndarray:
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


def _axle_offsets(parent: np.ndarray, child: np.ndarray, point: np.ndarray, axis: np.ndarray,
                  spacing: float) -> np.ndarray:
    """Where a joint's axle atoms go along its axis (offsets from `point`): a spacing apart over the length of
    the axis both bodies have atoms near (within AXLE_REACH spacings of it), so the bearing is as long as the
    links allow, and never shorter than one spacing either side of the joint's origin."""
    reach = AXLE_REACH * spacing
    spans = []
    for x in (parent, child):
        d = x - point
        t = d @ axis
        near = np.linalg.norm(d - np.outer(t, axis), axis=1) <= reach
        spans.append((t[near].min(), t[near].max()) if near.any() else (0.0, 0.0))
    lo = max(min(spans[0][0], spans[1][0]), -AXLE_LONGEST * spacing)
    hi = min(max(spans[0][1], spans[1][1]), AXLE_LONGEST * spacing)
    lo, hi = min(lo, -spacing), max(hi, spacing)
    n = int(np.floor((hi - lo) / spacing)) + 1
    return lo + (hi - lo - (n - 1) * spacing) / 2.0 + spacing * np.arange(n)


def _pieces(n: int, pairs: np.ndarray) -> np.ndarray:
    """The connected piece of each of n atoms under bonds `pairs` (P, 2): labels, the smallest atom of each."""
    label = np.arange(n)
    if pairs.shape[0] == 0:
        return label
    a, b = pairs[:, 0], pairs[:, 1]
    while True:
        low = np.minimum(label[a], label[b])
        new = label.copy()
        np.minimum.at(new, a, low)
        np.minimum.at(new, b, low)
        new = new[new]  # pointer jumping: long chains settle in few rounds
        if np.array_equal(new, label):
            return label
        label = new


def _bridges(x: np.ndarray, reach: float) -> list:
    """Bonds (i, k) that make one piece of a body whose lattice atoms fall apart at its bond reach (a link
    thinner than the lattice fills as separate clumps): every atom outside the largest piece is bonded to its
    BRIDGE_BONDS nearest atoms of that piece, so the link is one rigid body."""
    label = _pieces(x.shape[0], neighbors.pairs_within(x, reach))
    main = np.flatnonzero(label == np.bincount(label).argmax())
    out = []
    for start in range(0, x.shape[0], 256):
        rows = np.arange(start, min(start + 256, x.shape[0]))
        rows = rows[label[rows] != label[main[0]]]
        if rows.shape[0] == 0:
            continue
        d2 = ((x[rows, None, :] - x[None, main, :]) ** 2).sum(axis=2)
        near = np.argsort(d2, axis=1, kind="stable")[:, :BRIDGE_BONDS]
        out += [(int(i), int(main[k])) for i, ks in zip(rows, near) for k in ks]
    return out


def _nearest(x: np.ndarray, p: np.ndarray, k: int, gap: float, reach: float) -> np.ndarray:
    """Indices of the atoms of x within `reach` of p but at least `gap` from it (a bond needs a length), at least
    the k nearest, taking more until they are not all on one line (at most all)."""
    d2 = ((x - p) ** 2).sum(axis=1)
    order = np.argsort(d2, kind="stable")
    order = order[d2[order] >= gap * gap]
    if order.shape[0] == 0:  # every atom within the gap: the farthest, unless it sits on p (no bond then)
        order = np.argsort(-d2, kind="stable")[:1]
        order = order[d2[order] > (1e-6 * max(gap, 1.0)) ** 2]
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
    if isinstance(spec["max_effort"], dict):
        moving = {j.name for j in robot.moving}
        for name in spec["max_effort"]:
            if name not in moving:
                raise ctx.at("urdf").at("motors").at("max_effort").error(
                    f"names {name!r}, not a moving joint of {robot.source} ({', '.join(sorted(moving)) or 'none'})")
    out = RobotAtoms(notes=list(robot.notes), description=description(spec["path"], spec["packages"]))
    scale, spacing = spec["scale"], spec["spacing"]
    frames = forward(robot, q)
    body_of = _bodies(robot)
    atoms: dict[str, list] = {b: [] for b in dict.fromkeys(body_of.values())}
    meshes = {}  # (link, element index) -> its mesh in scene units, loaded once
    estimate = 0.0
    for link in robot.links:  # refused before filling: the lattice of a huge robot does not fit in memory
        for e, element in enumerate(robot.elements[link]):
            if element.kind == "mesh":
                meshes[link, e] = _load_mesh(element, scale, out.notes, link)
            estimate += _volume(element, scale, meshes.get((link, e))) / spacing ** 3
    if estimate > room:
        fits = scale * (room / estimate) ** (1.0 / 3.0) * 0.9
        raise ctx.at("urdf").error(f"{robot.source}: about {estimate:.3g} atoms at scale {scale:g} and spacing "
                                   f"{spacing:g}, over the {room} that fit: scale {fits:.3g} or a larger spacing fits")
    count = 0
    for link in robot.links:
        for e, element in enumerate(robot.elements[link]):
            try:
                x = _element_atoms(element, scale, spacing, spec["bond_reach"], room - count, out.notes, link,
                                   meshes.get((link, e)))
            except OverflowError:
                x = np.zeros((room + 1, 3))  # over: the line below says so
            f = frames[link]
            atoms[body_of[link]].append(x @ f[:3, :3].T + scale * f[:3, 3])
            count += x.shape[0]
            if count > room:
                raise ctx.at("urdf").error(f"{robot.source}: holds more than {room} atoms at scale {scale:g} and "
                                           f"spacing {spacing:g} (thin links are filled finer): a larger spacing "
                                           "fits")
    for body, parts in atoms.items():
        if parts:
            x = out.bodies[body] = _without_duplicates(np.concatenate(parts), spacing)
            bridges = _bridges(x, spec["bond_reach"] * spacing)
            out.links += [[body, i, body, k] for i, k in bridges]
            if bridges:
                out.notes.append(f"link {body}: its atoms fall apart into pieces at bond_reach {spec['bond_reach']:g}: "
                                 f"{len(bridges)} bonds join them")
    _hubs(ctx, robot, body_of, out, frames, scale, spacing)
    if spec["fixed_base"] and robot.root in out.bodies:
        out.fixed.add(robot.root)
    # a body is named after its first link with geometry (a root `world` frame fixed to `base_link`: base_link)
    shown = {b: next((link for link in robot.links if body_of[link] == b and robot.elements[link]), b)
             for b in out.bodies}
    for j in robot.joints:
        if j.type not in MOVING:
            continue
        parent, child = body_of[j.parent], body_of[j.child]
        f = frames[j.parent] @ j.origin  # the joint frame at q = 0 of its motion: the axis does not move with q
        axis = f[:3, :3] @ j.axis
        point = scale * f[:3, 3]
        if j.type not in ROTARY_TYPES:
            out.joints.append(_slider(out, robot, j, parent, child, body_of, axis, point, scale * q[j.name], scale,
                                      spacing))
            continue
        axle = point + _axle_offsets(out.bodies[parent], out.bodies[child], point, axis, spacing)[:, None] * axis
        name = f"{j.name}.axle"
        out.axles[name] = axle
        if parent in out.fixed:  # a fixed body's bearing is fixed too: the child hangs on fixed points
            out.fixed.add(name)
        out.links += [[name, a, name, b] for a in range(len(axle)) for b in range(a + 1, len(axle))]
        for body in (parent, child):
            for a in range(len(axle)):
                for k in _nearest(out.bodies[body], axle[a], AXLE_BONDS, AXLE_GAP * spacing, AXLE_REACH * spacing):
                    out.links.append([name, a, body, int(k)])
        out.joints.append(BuiltJoint(j.name, j.type, parent, child, _carried(robot, j, body_of, out.bodies), name,
                                     axis, point, q[j.name], j.lower, j.upper, j.mimic, j.velocity))
    for j in out.joints:  # bodies by the names their components get
        j.parent, j.child = shown[j.parent], shown[j.child]
        j.carried = tuple(shown.get(b, b) for b in j.carried)
    out.links = [[shown.get(a, a), i, shown.get(b, b), k] for a, i, b, k in out.links]
    for link in robot.links:  # every link frame on a body with atoms (frames-only links ride on theirs)
        if body_of[link] in shown:
            f = frames[link].copy()
            f[:3, 3] *= scale
            out.frames.append((link, shown[body_of[link]], f))
    out.bodies = {shown[b]: x for b, x in out.bodies.items()}
    out.fixed = {shown.get(b, b) for b in out.fixed}
    if spec["self_collision"]:
        adjacent = {frozenset((j.parent, j.child)) for j in out.joints}
        names = list(out.bodies)
        out.collide = [[a, b] for i, a in enumerate(names) for b in names[i + 1:] if frozenset((a, b)) not in adjacent]
    return out


def _slider(out: RobotAtoms, robot: Robot, j, parent: str, child: str, body_of: dict, axis: np.ndarray,
            point: np.ndarray, q: float, scale: float, spacing: float) -> BuiltJoint:
    """A prismatic joint: two rails of the parent's (lines of atoms RAIL_PITCH apart along the axis, either side
    of it, bonded to the parent) threaded through a sleeve of the child's (two rings of SLEEVE_RING atoms round
    each rail, a spacing either side of the joint's origin, bonded to the child). The sleeve's atoms touch the
    rails' (Eq. 4, the only contacts inside a robot without self_collision), so the child slides along the
    axis and nothing else: two rails also stop it turning about the axis. Frictionless; the rails reach a
    sleeve's length past the limits (or SLIDE spacings either way without them), beyond which it comes off."""
    side = np.cross(axis, np.eye(3)[int(np.argmin(np.abs(axis)))])
    side /= np.linalg.norm(side)
    other = np.cross(axis, side)
    h = spacing
    lo = scale * j.lower if j.lower is not None else q - SLIDE * spacing
    hi = scale * j.upper if j.upper is not None else q + SLIDE * spacing
    t = np.arange(lo - h - SLEEVE_RADIUS, hi + h + SLEEVE_RADIUS + 1e-9, RAIL_PITCH)
    lines = [point + RAIL_OFFSET * sgn * side for sgn in (-1.0, 1.0)]
    rail = np.concatenate([c + t[:, None] * axis for c in lines])
    angles = 2.0 * np.pi * np.arange(SLEEVE_RING) / SLEEVE_RING
    ring = SLEEVE_RADIUS * (np.outer(np.cos(angles), side) + np.outer(np.sin(angles), other))
    sleeve = np.concatenate([c + (q + a) * axis + ring for c in lines for a in (-h, h)])
    rail_name, sleeve_name = f"{j.name}.rail", f"{j.name}.sleeve"
    out.axles[rail_name], out.axles[sleeve_name] = rail, sleeve
    if parent in out.fixed:
        out.fixed.add(rail_name)
    for name, x, body in ((rail_name, rail, parent), (sleeve_name, sleeve, child)):
        out.links += [[name, a, name, b] for a in range(len(x)) for b in range(a + 1, len(x))
                      if np.linalg.norm(x[a] - x[b]) <= AXLE_REACH * spacing * 2]
        for a in range(len(x)):
            for k in _nearest(out.bodies[body], x[a], AXLE_BONDS, AXLE_GAP * spacing, AXLE_REACH * spacing):
                out.links.append([name, a, body, int(k)])
    out.collide.append([rail_name, sleeve_name])
    carried = _carried(robot, j, body_of, out.bodies) + (sleeve_name,)
    return BuiltJoint(j.name, j.type, parent, child, carried, rail_name, axis, point, q / scale, j.lower, j.upper,
                      j.mimic, j.velocity)


def _carried(robot: Robot, joint, body_of: dict, bodies: dict) -> tuple:
    """The bodies (with atoms) and axles a moving joint turns: its child's body and everything below it."""
    below, out = {joint.child}, []
    for j in robot.joints:  # parents before children
        if j.parent in below:
            below.add(j.child)
            if j.type in ROTARY_TYPES:
                out.append(f"{j.name}.axle")
            elif j.type in MOVING:
                out += [f"{j.name}.rail", f"{j.name}.sleeve"]
    bodies_below = [b for b in dict.fromkeys(body_of[link] for link in robot.links if link in below) if b in bodies]
    return tuple(bodies_below + out)


def _bodies(robot: Robot) -> dict:
    """link -> the link that names its body: itself below a moving joint (or the root), else its parent's body
    (fixed joints merge their links)."""
    body = {robot.root: robot.root}
    for j in robot.joints:
        body[j.child] = j.child if j.type in MOVING else body[j.parent]
    return body


def _hubs(ctx, robot: Robot, body_of: dict, out: RobotAtoms, frames: dict, scale: float, spacing: float) -> None:
    """A body a moving joint joins that has no geometry (a frames-only link between two joints, as a hip made of
    three revolute joints has) gets a hub: HUB_ATOMS atoms round its origin, a rigid little body both joints'
    axles hold (a warning line). Only a moving joint with no geometry anywhere at or below its child is an
    error: nothing to move."""
    children: dict = {}
    for j in robot.joints:
        children.setdefault(j.parent, []).append(j.child)

    def has_geometry_below(link: str) -> bool:
        todo = [link]
        while todo:
            here = todo.pop()
            if robot.elements[here]:
                return True
            todo += children.get(here, [])
        return False

    hub = spacing * 0.5 * np.array([[1, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1]], dtype=np.float64)
    for j in robot.joints:
        if j.type not in MOVING:
            continue
        for link, is_child in ((j.parent, False), (j.child, True)):
            body = body_of[link]
            if body in out.bodies:
                continue
            if is_child and not has_geometry_below(j.child):
                raise ctx.at("urdf").error(f"{robot.source}: joint {j.name} moves link {j.child}, which has no "
                                           "geometry of either kind (collision or visual) at or below it")
            f = frames[body]
            out.bodies[body] = hub @ f[:3, :3].T + scale * f[:3, 3]
            out.notes.append(f"link {body}: no geometry: a hub of {len(hub)} atoms at its origin joins its joints")
