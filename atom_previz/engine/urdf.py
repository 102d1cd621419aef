"""Robots from URDF files: parsed with yourdfpy (meshes are not loaded here), `package://` and `file://` resolved
the way ROS users expect, checked (every mistake one line naming the file and what is wrong), and placed by
forward kinematics. The atoms, bonds and joints a robot gets in a scene are built from this (docs/robots.md).

    robot = load_robot("ur5_robot.urdf", packages={"my_robot": "/path/to/my_robot"})
    frames = forward(robot, {"elbow_joint": 1.0})   # link name -> 4x4 pose in the robot's root frame
"""
from __future__ import annotations

import math
import os
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .validate import SceneError

JOINT_TYPES = ("revolute", "continuous", "prismatic", "fixed")
MOVING = ("revolute", "continuous", "prismatic")
ROTARY_TYPES = ("revolute", "continuous")
GEOMETRY = ("collision", "visual")


@dataclass(frozen=True)
class Element:
    """One <collision> or <visual> element of a link: a box (size), cylinder (radius, length, along z), sphere
    (radius) or mesh (path, scale), placed by `origin` (4x4) in the link's frame."""

    kind: str
    origin: np.ndarray
    size: tuple = ()
    radius: float = 0.0
    length: float = 0.0
    path: Path | None = None
    scale: tuple = (1.0, 1.0, 1.0)
    source: str = "collision"  # which kind of element it is (a link without the chosen kind falls back)


@dataclass(frozen=True)
class Joint:
    """A joint of the tree: its child's frame is parent frame @ origin @ motion(q) (motion: a rotation by q about
    `axis` for revolute and continuous, a translation q * axis for prismatic, none for fixed). lower/upper: the
    limits (None for a continuous joint, or where the URDF gives none)."""

    name: str
    type: str
    parent: str
    child: str
    origin: np.ndarray
    axis: np.ndarray
    lower: float | None = None
    upper: float | None = None
    effort: float | None = None
    velocity: float | None = None
    mimic: tuple | None = None  # (leader joint, multiplier, offset)


@dataclass(frozen=True)
class Robot:
    name: str
    source: str
    root: str
    links: tuple  # link names, parents before children
    joints: tuple  # Joint, in the same order (each after its parent link's joint)
    elements: dict  # link name -> tuple of Element (the chosen geometry, or the other kind where a link has none)
    notes: tuple = ()  # one line each: what was taken as it is (a fallback to visual geometry, a limit ignored)

    @property
    def moving(self) -> tuple:
        """The joints that move (revolute, continuous, prismatic), in tree order."""
        return tuple(j for j in self.joints if j.type in MOVING)

    def joint(self, name: str) -> Joint:
        return next(j for j in self.joints if j.name == name)


# --------------------------------------------------------------------------- resources
def share_dirs() -> list[Path]:
    """Where installed packages put their `share` folders: AMENT_PREFIX_PATH's prefixes, this Python's prefix,
    and the prefixes pip-installed description packages bring (e.g. site-packages/cmeel.prefix)."""
    out: list[Path] = []
    prefixes = [Path(p) for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    prefixes.append(Path(sys.prefix))
    for entry in sys.path:
        p = Path(entry)
        if p.name == "site-packages" and p.is_dir():
            prefixes += [d for d in sorted(p.glob("*.prefix")) if d.is_dir()]
    for prefix in prefixes:
        share = prefix / "share"
        if share.is_dir() and share not in out:
            out.append(share)
    return out


def package_candidates(package: str, urdf: Path, packages: dict | None = None) -> list[Path]:
    """Every folder `package://PACKAGE/...` may name, in the order they are tried: the scene's explicit map,
    share/PACKAGE of every share folder (share_dirs), ROS_PACKAGE_PATH's entries (a folder named PACKAGE
    within one, or the entry itself), then an ancestor folder of the URDF named PACKAGE."""
    out = []
    if packages and package in packages:
        out.append(Path(packages[package]))
    out += [share / package for share in share_dirs()]
    for entry in (p for p in os.environ.get("ROS_PACKAGE_PATH", "").split(os.pathsep) if p):
        e = Path(entry)
        out += [e] if e.name == package else [e / package]
    out += [a for a in urdf.resolve().parents if a.name == package]
    return out


def resolve(uri: str, urdf: Path, packages: dict | None = None) -> Path:
    """A URDF's file name (package://PKG/..., file://..., absolute, or relative to the URDF) -> the file.
    An unknown package is a SceneError naming it and where it was looked for; a missing file is not
    checked here (the caller names the link)."""
    if uri.startswith("package://"):
        package, _, rest = uri[len("package://"):].partition("/")
        tried = package_candidates(package, urdf, packages)
        for folder in tried:
            if folder.is_dir():
                return folder / rest
        where = ", ".join(str(t) for t in tried) or "nowhere (no share folder, no ROS_PACKAGE_PATH)"
        raise SceneError(f"{urdf}: unknown package {package!r} in {uri} (looked in {where}; name its folder "
                         f"with urdf.packages: {{{package}: DIR}})")
    if uri.startswith("file://"):
        return Path(uri[len("file://"):])
    p = Path(uri)
    return p if p.is_absolute() else urdf.parent / p


# --------------------------------------------------------------------------- loading
def _read(path: Path):
    """The URDF parsed by yourdfpy (xacro files expanded first), without meshes or a scene graph."""
    import yourdfpy
    from lxml import etree

    text = None  # the expanded text of a .xacro file
    if path.suffix == ".xacro":
        try:
            import xacro
        except ImportError:
            raise SceneError(f"{path}: a .xacro file; expand it first (pip install xacro; "
                             f"xacro {path.name} > {path.stem}) or install xacro") from None
        try:
            text = xacro.process_file(str(path)).toxml()
        except Exception as e:  # noqa: BLE001 - xacro raises its own and many others: one line
            raise SceneError(f"{path}: xacro could not expand it: {' '.join(str(e).split())}") from None
    data = path.read_bytes() if text is None else text.encode()
    try:
        etree.fromstring(data)  # strict: yourdfpy's own parser recovers from broken XML
    except etree.XMLSyntaxError as e:
        raise SceneError(f"{path}: not valid XML: {' '.join(str(e).split())}") from None
    import io

    try:
        return yourdfpy.URDF.load(io.BytesIO(data), build_scene_graph=False, load_meshes=False,
                                  load_collision_meshes=False, filename_handler=lambda fname: fname)
    except (KeyError, AttributeError, ValueError, TypeError) as e:
        raise SceneError(f"{path}: not a URDF yourdfpy can read ({type(e).__name__}: "
                         f"{' '.join(str(e).split())})") from None


def _elements(path: Path, link, kind: str, packages) -> tuple:
    out = []
    for e in (link.collisions if kind == "collision" else link.visuals):
        g = e.geometry
        origin = np.eye(4) if e.origin is None else np.asarray(e.origin, dtype=np.float64)
        if g is None:
            continue
        if g.box is not None:
            out.append(Element("box", origin, size=tuple(float(s) for s in np.ravel(g.box.size)), source=kind))
        elif g.cylinder is not None:
            out.append(Element("cylinder", origin, radius=float(g.cylinder.radius), length=float(g.cylinder.length),
                               source=kind))
        elif g.sphere is not None:
            out.append(Element("sphere", origin, radius=float(g.sphere.radius), source=kind))
        elif g.mesh is not None:
            file = resolve(g.mesh.filename, path, packages)
            if not file.is_file():
                raise SceneError(f"{path}: link {link.name}: mesh file {file} not found ({g.mesh.filename})")
            scale = g.mesh.scale
            scale = (1.0, 1.0, 1.0) if scale is None else tuple(float(s) for s in np.broadcast_to(scale, (3,)))
            out.append(Element("mesh", origin, path=file, scale=scale, source=kind))
    return tuple(out)


def load_robot(path, packages: dict | None = None, geometry: str = "collision") -> Robot:
    """A URDF file -> Robot: the tree checked (one root, no loop, every joint's links known, joint types this
    model builds), each link's elements of the chosen `geometry` (the other kind where a link has none: a
    note), mesh files resolved and present. Every mistake is a SceneError of one line naming the file."""
    path = Path(path)
    if geometry not in GEOMETRY:
        raise SceneError(f"{path}: geometry must be one of {', '.join(GEOMETRY)}, got {geometry!r}")
    if not path.is_file():
        raise SceneError(f"{path}: no such URDF file")
    urdf = _read(path)
    robot = urdf.robot
    names = [link.name for link in robot.links]
    if len(set(names)) != len(names):
        dup = next(n for n in names if names.count(n) > 1)
        raise SceneError(f"{path}: link {dup!r} is defined twice")
    known = set(names)
    children: dict[str, list] = {n: [] for n in names}
    parent_of: dict[str, str] = {}
    notes = []
    for j in robot.joints:
        if j.type in ("floating", "planar"):
            raise SceneError(f"{path}: joint {j.name} is {j.type}: this model builds revolute, continuous, "
                             f"prismatic and fixed joints only (a floating base: urdf.fixed_base: false)")
        if j.type not in JOINT_TYPES:
            raise SceneError(f"{path}: joint {j.name} has type {j.type!r} (allowed: {', '.join(JOINT_TYPES)})")
        for role, link in (("parent", j.parent), ("child", j.child)):
            if link not in known:
                raise SceneError(f"{path}: joint {j.name} names an unknown {role} link {link!r}")
        if j.child in parent_of:
            raise SceneError(f"{path}: link {j.child} is the child of two joints (a kinematic loop): "
                             f"{parent_of[j.child]} and {j.name}")
        parent_of[j.child] = j.name
        children[j.parent].append(j)
    roots = [n for n in names if n not in parent_of]
    if len(roots) != 1:
        what = ("no root link (every link is some joint's child: a kinematic loop)" if not roots
                else f"{len(roots)} root links ({', '.join(roots)}): a URDF is one tree")
        raise SceneError(f"{path}: {what}")
    order, joints = [roots[0]], []
    for link in order:  # breadth first: parents before children
        for j in children[link]:
            joints.append(_joint(path, j, notes))
            order.append(j.child)
    if len(order) != len(names):
        raise SceneError(f"{path}: links {', '.join(sorted(known - set(order)))} are not reached from the root "
                         f"{roots[0]} (a kinematic loop)")
    moving = {j.name for j in joints if j.type in MOVING}
    for j in joints:
        if j.mimic is not None and j.mimic[0] not in moving:
            raise SceneError(f"{path}: joint {j.name} mimics {j.mimic[0]!r}, which is not a moving joint")
    links = {link.name: link for link in robot.links}
    other = GEOMETRY[1 - GEOMETRY.index(geometry)]
    elements = {}
    for name in order:
        own = _elements(path, links[name], geometry, packages)
        if not own:
            own = _elements(path, links[name], other, packages)
            if own:
                notes.append(f"{path}: link {name} has no {geometry} geometry: its {other} geometry is used")
        elements[name] = own
    return Robot(name=robot.name, source=str(path), root=roots[0], links=tuple(order), joints=tuple(joints),
                 elements=elements, notes=tuple(notes))


def _joint(path: Path, j, notes: list) -> Joint:
    origin = np.eye(4) if j.origin is None else np.asarray(j.origin, dtype=np.float64)
    axis = np.array([1.0, 0.0, 0.0]) if j.axis is None else np.asarray(j.axis, dtype=np.float64).ravel()
    lower = upper = effort = velocity = None
    if j.type in MOVING:
        n = float(np.linalg.norm(axis))
        if not (n > 0 and math.isfinite(n)):
            raise SceneError(f"{path}: joint {j.name} has axis {axis.tolist()}: it must have a non-zero length")
        axis = axis / n
        lim = j.limit
        if lim is not None:
            effort = lim.effort if lim.effort else None
            velocity = lim.velocity if lim.velocity else None
            if j.type != "continuous" and lim.lower is not None and lim.upper is not None:
                if lim.lower < lim.upper:
                    lower, upper = float(lim.lower), float(lim.upper)
                else:  # untidy URDFs write lower = upper = 0 for "no limits"
                    notes.append(f"{path}: joint {j.name} has limits [{lim.lower:g}, {lim.upper:g}]: taken as "
                                 "no limits")
    mimic = None
    if j.mimic is not None:
        mimic = (j.mimic.joint, 1.0 if j.mimic.multiplier is None else float(j.mimic.multiplier),
                 0.0 if j.mimic.offset is None else float(j.mimic.offset))
    return Joint(name=j.name, type=j.type, parent=j.parent, child=j.child, origin=origin, axis=axis, lower=lower,
                 upper=upper, effort=effort, velocity=velocity, mimic=mimic)


def description(path, packages: dict | None = None) -> str:
    """The URDF's text (a .xacro expanded) with every mesh file name made an absolute file:// URI: what
    /robot_description carries, so RViz and Foxglove find the meshes without the packages."""
    from lxml import etree

    path = Path(path)
    data = path.read_bytes()
    if path.suffix == ".xacro":
        import xacro

        data = xacro.process_file(str(path)).toxml().encode()
    root = etree.fromstring(data)
    for mesh in root.iter("mesh"):
        name = mesh.get("filename")
        if name:
            mesh.set("filename", "file://" + str(resolve(name, path, packages).resolve()))
    return etree.tostring(root, encoding="unicode")


def scaled(text: str, scale: float) -> str:
    """A URDF's text with every length times `scale` (origins, box sizes, cylinder and sphere radii and lengths,
    mesh scales): the robot in scene units, so a viewer's URDF layer driven by /tf (scene units) draws it over
    its atoms. Joint limits stay as they are (a prismatic joint's in metres, as /joint_states)."""
    from lxml import etree

    def times(value: str | None, default: str) -> str:
        return " ".join(repr(float(v) * scale) for v in (value or default).split())

    root = etree.fromstring(text.encode())
    for origin in root.iter("origin"):
        origin.set("xyz", times(origin.get("xyz"), "0 0 0"))
    for box in root.iter("box"):
        box.set("size", times(box.get("size"), "0 0 0"))
    for shape in list(root.iter("cylinder")) + list(root.iter("sphere")):
        for key in ("radius", "length"):
            if shape.get(key) is not None:
                shape.set(key, times(shape.get(key), "0"))
    for mesh in root.iter("mesh"):
        mesh.set("scale", times(mesh.get("scale"), "1 1 1"))
    return etree.tostring(root, encoding="unicode")


# --------------------------------------------------------------------------- kinematics
def motion(joint: Joint, q: float) -> np.ndarray:
    """The 4x4 motion of a joint at position q (radians or metres): a rotation about its axis, a translation
    along it, or the identity for a fixed joint."""
    m = np.eye(4)
    if joint.type == "prismatic":
        m[:3, 3] = q * joint.axis
    elif joint.type in ("revolute", "continuous"):
        x, y, z = joint.axis
        c, s = math.cos(q), math.sin(q)
        k = np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])
        m[:3, :3] = np.eye(3) + s * k + (1.0 - c) * (k @ k)  # Rodrigues
    return m


def positions(robot: Robot, initial: dict | None = None) -> dict:
    """Every moving joint's position: `initial` where given, a mimic joint from its leader, else 0. An unknown
    joint name or a position beyond a joint's limits is a SceneError naming it."""
    initial = dict(initial or {})
    moving = {j.name: j for j in robot.moving}
    for name, value in initial.items():
        j = moving.get(name)
        if j is None:
            raise SceneError(f"{robot.source}: initial names {name!r}, not a moving joint "
                             f"(moving joints: {', '.join(moving) or 'none'})")
        if not (isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)):
            raise SceneError(f"{robot.source}: initial {name}: must be a finite number, got {value!r}")
        if j.lower is not None and not j.lower - 1e-12 <= value <= j.upper + 1e-12:
            raise SceneError(f"{robot.source}: initial {name} = {value:g} is beyond its limits "
                             f"[{j.lower:g}, {j.upper:g}]")
    q = {name: float(initial.get(name, 0.0)) for name in moving}
    for j in robot.moving:
        if j.mimic is not None and j.name not in initial:
            leader, multiplier, offset = j.mimic
            q[j.name] = multiplier * q[leader] + offset
    return q


def forward(robot: Robot, q: dict | None = None) -> dict:
    """link name -> its 4x4 pose in the robot's root frame at joint positions q (missing ones 0)."""
    q = q or {}
    frames = {robot.root: np.eye(4)}
    for j in robot.joints:  # parents before children
        frames[j.child] = frames[j.parent] @ j.origin @ motion(j, q.get(j.name, 0.0))
    return frames
