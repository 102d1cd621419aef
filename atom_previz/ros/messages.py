"""Message builders: Model + State -> ROS 2 messages. Pure functions, no node.

Every builder takes the header stamp (a builtin_interfaces/Time, or a float of
seconds, e.g. ``state.time``) and a frame id, and never loops over atoms in
Python. The two big messages come in two flavours:

* ``marker_array_cdr`` / ``point_cloud_cdr`` / ``pose_array_cdr`` return the serialized message
  (CDR bytes, exactly what ``rclpy.serialization.serialize_message`` gives),
  assembled with numpy from a per-model template. Publish them with
  ``publisher.publish(data)`` or write them straight into an MCAP/rosbag2 file.
  This is the fast path: rclpy's own conversion of a big message is far slower
  (figures in docs/node.md).
* ``marker_array`` / ``point_cloud`` return the message objects (built from the
  same bytes) for code that wants to inspect or modify them.

``cloud_array(msg_or_bytes)`` decodes a cloud back into a numpy structured
array (for tests, players and controllers); ``pose_arrays(msg_or_bytes)`` a PoseArray
into (positions, quaternions).

Units are the scene's: positions in atom radii, velocities in radii per time
unit (REP-103 frame ``world``, z up).
"""
from __future__ import annotations

import math
import struct
import threading
from collections import OrderedDict

import numpy as np
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Point, PoseArray
from rclpy.serialization import deserialize_message, serialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import PointCloud2, PointField
from std_msgs.msg import ColorRGBA, Header
from visualization_msgs.msg import Marker, MarkerArray

from atom_previz.record import cloud as record_cloud
from atom_previz.record.cloud import POINT_STEP
from atom_previz.record.palette import PLANE_RGBA, marker_colors

__all__ = ["CLOUD_FIELDS", "ATOM_DIAMETER", "BONDS_NS", "PLANES_NS", "time_msg", "to_seconds",
           "marker_array", "marker_array_cdr", "point_cloud", "point_cloud_cdr",
           "cloud_array", "pose_array", "pose_array_cdr", "pose_arrays", "clock", "diagnostics"]

ATOM_DIAMETER = 2.0  # atoms have radius 1 (collisions at distance 2, Eq. 4)
BONDS_NS = "_bonds"  # namespace of the optional LINE_LIST of bonds
BOND_WIDTH = 0.1
PLANES_NS = "_planes"  # namespace of the planes' CUBE markers (id = the plane's index)
PLANE_THICKNESS = 0.1  # a plane's cube: this thin, its top face on the plane
PLANE_MARGIN = 10.0  # radii the cube reaches beyond the scene's initial atoms on each side

# --- PointCloud2 layout: little-endian, 32 bytes per point ---------------------------------------
CLOUD_FIELDS = (("x", 0, PointField.FLOAT32), ("y", 4, PointField.FLOAT32), ("z", 8, PointField.FLOAT32),
                ("vx", 12, PointField.FLOAT32), ("vy", 16, PointField.FLOAT32), ("vz", 20, PointField.FLOAT32),
                ("atom", 24, PointField.UINT32), ("component", 28, PointField.UINT16))
# its reading (CLOUD_DTYPE, POINT_STEP, cloud_array of a message): atom_previz.record.cloud

# sentinels used to find where the varying parts lie in a serialized template
_SEC, _NSEC = 1_234_567_891, 987_654_321
_STAMP_BYTES = struct.pack("<iI", _SEC, _NSEC)


# --- time ------------------------------------------------------------------------------------------
def time_msg(seconds: float) -> Time:
    """Seconds (float, >= 0) -> builtin_interfaces/Time, rounded to the nanosecond."""
    ns = int(round(float(seconds) * 1e9))
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def _stamp(stamp) -> Time:
    return stamp if isinstance(stamp, Time) else time_msg(stamp)


def to_seconds(stamp: Time) -> float:
    return stamp.sec + stamp.nanosec * 1e-9


def to_ns(stamp: Time) -> int:
    """builtin_interfaces/Time -> integer nanoseconds (a Foxglove or bag log time)."""
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def _stamp_bytes(stamp) -> bytes:
    t = _stamp(stamp)
    return struct.pack("<iI", t.sec, t.nanosec)


def _plane_markers(model, header) -> list:
    """One thin CUBE per plane (ns _planes, id = index, text = name): top face on the plane, centred on the
    initial atoms' centroid projected onto it, reaching PLANE_MARGIN beyond them."""
    from atom_previz.engine.poses import quaternions, shortest_arc

    out = []
    if model.plane_point.shape[0] == 0:
        return out
    x0 = np.asarray(model.x0, dtype=np.float64)
    centre = x0.mean(axis=0)
    n = np.asarray(model.plane_normal, dtype=np.float64)
    q = quaternions(shortest_arc(np.tile([0.0, 0.0, 1.0], (n.shape[0], 1)), n))  # local z -> the normal
    for k, (point, normal) in enumerate(zip(np.asarray(model.plane_point, dtype=np.float64), n)):
        on = centre - ((centre - point) @ normal) * normal  # the centroid projected onto the plane
        d = x0 - on
        reach = float(np.sqrt(np.max(np.einsum("ij,ij->i", d, d) - (d @ normal) ** 2, initial=0.0)))
        side = 2.0 * (reach + PLANE_MARGIN)
        m = Marker(header=header, ns=PLANES_NS, id=k, type=Marker.CUBE, action=Marker.ADD,
                   text=str(model.plane_names[k]) if k < len(model.plane_names) else "")
        c = on - 0.5 * PLANE_THICKNESS * normal
        m.pose.position.x, m.pose.position.y, m.pose.position.z = (float(v) for v in c)
        m.pose.orientation.x, m.pose.orientation.y, m.pose.orientation.z, m.pose.orientation.w = \
            (float(v) for v in q[k])
        m.scale.x = m.scale.y = side
        m.scale.z = PLANE_THICKNESS
        m.color = ColorRGBA(r=PLANE_RGBA[0], g=PLANE_RGBA[1], b=PLANE_RGBA[2], a=PLANE_RGBA[3])
        out.append(m)
    return out


# --- templates ---------------------------------------------------------------------------------------
class _Template:
    """A serialized message cut into constant pieces around the varying parts."""

    __slots__ = ("pieces", "model")

    def __init__(self, pieces, model):
        self.pieces = pieces
        self.model = model  # keeps id(model) from being reused while cached


_CACHE: "OrderedDict[tuple, _Template]" = OrderedDict()
_CACHE_SIZE = 16
_LOCK = threading.Lock()  # the builders may be called from several threads (node, recorder)


def _cached(key, model, make):
    with _LOCK:
        t = _CACHE.get(key)
        if t is not None and t.model is model:
            _CACHE.move_to_end(key)
            return t
        t = _Template(make(), model)
        _CACHE[key] = t
        while len(_CACHE) > _CACHE_SIZE:
            _CACHE.popitem(last=False)
        return t


def _split(data: bytes, markers: list) -> list:
    """Cut data at each (bytes, kind) marker, in order; returns [const, kind, const, kind, ..., const]."""
    pieces, pos = [], 0
    for pattern, kind in markers:
        i = data.find(pattern, pos)
        if i < 0:
            raise RuntimeError(f"message template: marker for {kind!r} not found")  # a bug, not user input
        pieces.append(data[pos:i])
        pieces.append(kind)
        pos = i + len(pattern)
    pieces.append(data[pos:])
    return pieces


def _sentinel_point(k: int) -> Point:
    return Point(x=-1.2345678901234e-301, y=float(k) + 0.5, z=9.87654321e299)


def _point_bytes(p: Point) -> bytes:
    return struct.pack("<Iddd", 1, p.x, p.y, p.z)[4:]


def _marker_template(model, frame_id: str, bonds: bool) -> list:
    colors = marker_colors(model)
    header = Header(stamp=Time(sec=_SEC, nanosec=_NSEC), frame_id=frame_id)
    arr = MarkerArray()
    marks = []
    lists = [(c.name, i, Marker.SPHERE_LIST, colors[i], ("x", c.start, c.stop))
             for i, c in enumerate(model.components)]
    if bonds and model.n_bonds:
        lists.append((BONDS_NS, 0, Marker.LINE_LIST, (0.6, 0.6, 0.6), ("bonds",)))
    for k, (ns, mid, mtype, rgb, what) in enumerate(lists):
        m = Marker(header=header, ns=ns, id=mid, type=mtype, action=Marker.ADD)
        m.pose.orientation.w = 1.0
        if mtype == Marker.SPHERE_LIST:
            m.scale.x = m.scale.y = m.scale.z = ATOM_DIAMETER
        else:
            m.scale.x = BOND_WIDTH
        m.color = ColorRGBA(r=float(rgb[0]), g=float(rgb[1]), b=float(rgb[2]), a=1.0)
        sp = _sentinel_point(k)
        m.points = [sp]
        arr.markers.append(m)
        # the sequence length (1) sits 4 or 8 bytes before the first double; replace both
        marks.append((_STAMP_BYTES, "stamp"))
        marks.append((_point_bytes(sp), what))
        if k == len(model.components) - 1:  # the planes after the components, before the bonds
            for pm in _plane_markers(model, header):
                arr.markers.append(pm)
                marks.append((_STAMP_BYTES, "stamp"))
    data = serialize_message(arr)
    pieces = _split(data, marks)
    # turn each points piece into ("points", what) and strip the length field (uint32 1) before it
    out = []
    for p in pieces:
        if isinstance(p, tuple):
            prev = out[-1]
            # the length is the last 4-aligned uint32 == 1 before the (8-aligned) data: at -4 or -8
            for back in (4, 8):
                if prev[-back:len(prev) - back + 4] == b"\x01\x00\x00\x00":
                    pad = prev[len(prev) - back + 4:]
                    out[-1] = prev[:-back]
                    out.append(("points", p, pad))
                    break
            else:  # pragma: no cover - CDR layout changed
                raise RuntimeError("message template: points length not found")
        else:
            out.append(p)
    return out


def marker_array_cdr(model, state, stamp, frame_id: str = "world", bonds: bool = False) -> bytes:
    """Serialized visualization_msgs/MarkerArray: one SPHERE_LIST per component (ns = its full name,
    e.g. ``gripper/finger_left``, id = its index, scale 2.0 = atom diameter, a distinct colour each,
    greyed when fixed), one thin CUBE per plane (ns ``_planes``, id = its index, text = its name),
    plus a LINE_LIST of bonds (ns ``_bonds``) when ``bonds`` is true."""
    tmpl = _cached(("markers", id(model), frame_id, bool(bonds)), model,
                   lambda: _marker_template(model, frame_id, bool(bonds)))
    sb = _stamp_bytes(stamp)
    x = np.ascontiguousarray(state.x, dtype="<f8")
    parts = []
    for p in tmpl.pieces:
        if isinstance(p, bytes):
            parts.append(p)
        elif p == "stamp":
            parts.append(sb)
        else:
            _, what, pad = p
            if what[0] == "x":
                pts = x[what[1]:what[2]]
            else:
                pts = x[model.bonds.reshape(-1)]
            parts.append(struct.pack("<I", pts.shape[0]))
            parts.append(pad)
            parts.append(pts.tobytes())
    return b"".join(parts)


def marker_array(model, state, stamp, frame_id: str = "world", bonds: bool = False) -> MarkerArray:
    """The MarkerArray of ``marker_array_cdr`` as a message object."""
    return deserialize_message(marker_array_cdr(model, state, stamp, frame_id, bonds), MarkerArray)


# --- PointCloud2 ---------------------------------------------------------------------------------------
def _cloud_template(model, frame_id: str) -> list:
    n = model.n_atoms
    msg = PointCloud2(header=Header(stamp=Time(sec=_SEC, nanosec=_NSEC), frame_id=frame_id),
                      height=1, width=n, is_bigendian=False, point_step=POINT_STEP,
                      row_step=POINT_STEP * n, is_dense=True,
                      fields=[PointField(name=name, offset=off, datatype=dt, count=1)
                              for name, off, dt in CLOUD_FIELDS])
    sentinel = b"\xa5\x5a\xc3\x3c\x0f\xf0\x69\x96"
    msg.data = sentinel
    data = serialize_message(msg)
    pieces = _split(data, [(_STAMP_BYTES, "stamp"), (struct.pack("<I", len(sentinel)) + sentinel, "data")])
    return pieces


class _CloudBuffer:
    """A whole serialized cloud in one bytearray; the constant columns are filled once."""

    __slots__ = ("data", "stamp_at", "points", "model")

    def __init__(self, pieces, model):
        head, _, mid, _, tail = pieces
        n = model.n_atoms
        size = POINT_STEP * n
        self.data = bytearray(b"".join((head, _STAMP_BYTES, mid, struct.pack("<I", size), bytes(size), tail)))
        self.stamp_at = len(head)
        at = len(head) + 8 + len(mid) + 4
        self.points = np.frombuffer(self.data, dtype="<f4", count=8 * n, offset=at).reshape(n, 8)
        u = self.points.view("<u4")
        u[:, 6] = np.arange(n, dtype=np.uint32)
        u[:, 7] = np.asarray(model.group, dtype=np.uint32)  # component (uint16) in the low half, 0 above
        self.model = model


def point_cloud_cdr(model, state, stamp, frame_id: str = "world") -> bytes:
    """Serialized sensor_msgs/PointCloud2 (little-endian, height 1, width N, point_step 32):
    x, y, z, vx, vy, vz float32; atom uint32 (index in scene order); component uint16 (index in
    scene order)."""
    key = ("cloud", id(model), frame_id)
    sb = _stamp_bytes(stamp)
    with _LOCK:
        buf = _CACHE.get(key)
        if buf is None or buf.model is not model:
            buf = _CloudBuffer(_cloud_template(model, frame_id), model)
            _CACHE[key] = buf
            while len(_CACHE) > _CACHE_SIZE:
                _CACHE.popitem(last=False)
        else:
            _CACHE.move_to_end(key)
        buf.data[buf.stamp_at:buf.stamp_at + 8] = sb
        buf.points[:, 0:3] = state.x
        buf.points[:, 3:6] = state.v
        return bytes(buf.data)


def point_cloud(model, state, stamp, frame_id: str = "world") -> PointCloud2:
    """The PointCloud2 of ``point_cloud_cdr`` as a message object."""
    return deserialize_message(point_cloud_cdr(model, state, stamp, frame_id), PointCloud2)


cloud_array = record_cloud.cloud_array  # a PointCloud2 (message or CDR bytes) -> structured array (N,)


# --- PoseArray ----------------------------------------------------------------------------------------
_POSE_HEADS: dict = {}  # frame_id -> serialized PoseArray bytes before its poses' count


def _pose_head(frame_id: str) -> bytes:
    head = _POSE_HEADS.get(frame_id)
    if head is None:
        empty = serialize_message(PoseArray(header=Header(stamp=Time(sec=_SEC, nanosec=_NSEC), frame_id=frame_id)))
        end = 4 + 8 + 4 + len(frame_id.encode()) + 1  # header bytes, stamp, frame_id's length, text and NUL
        head = empty[:end] + bytes(len(empty) - 4 - end)  # then the padding (zeroed) and the count (0)
        if head[4:12] != _STAMP_BYTES:  # pragma: no cover - CDR layout changed
            raise RuntimeError("message template: PoseArray stamp not found")
        _POSE_HEADS[frame_id] = head
    return head


def pose_array_cdr(model, state, stamp, frame_id: str = "world") -> bytes:
    """Serialized geometry_msgs/PoseArray: one pose per component in scene order, its centroid and the
    rotation that best maps its initial atoms onto the current ones (engine/poses.py, Kabsch)."""
    from atom_previz.engine.poses import component_poses

    poses = component_poses(model, state.x)
    rows = np.concatenate([poses.positions, poses.quaternions()], axis=1)  # x y z, qx qy qz qw
    head = _pose_head(frame_id)
    pad = b"\x00" * ((-(len(head))) % 8)  # doubles align to 8 from the data's start (after 4 header bytes)
    return b"".join((head[:4], _stamp_bytes(stamp), head[12:], struct.pack("<I", rows.shape[0]), pad,
                     np.ascontiguousarray(rows, dtype="<f8").tobytes()))


def pose_array(model, state, stamp, frame_id: str = "world") -> PoseArray:
    """The PoseArray of ``pose_array_cdr`` as a message object."""
    return deserialize_message(pose_array_cdr(model, state, stamp, frame_id), PoseArray)


def pose_arrays(poses) -> tuple[np.ndarray, np.ndarray]:
    """A PoseArray (message or CDR bytes) -> (positions (C, 3), quaternions (C, 4) x, y, z, w)."""
    if isinstance(poses, (bytes, bytearray, memoryview)):
        poses = deserialize_message(bytes(poses), PoseArray)
    p = np.array([[q.position.x, q.position.y, q.position.z] for q in poses.poses], dtype=np.float64).reshape(-1, 3)
    o = np.array([[q.orientation.x, q.orientation.y, q.orientation.z, q.orientation.w] for q in poses.poses],
                 dtype=np.float64).reshape(-1, 4)
    return p, o


# --- clock and diagnostics ---------------------------------------------------------------------------------
def _cdr_string(out: bytearray, text: str) -> None:
    """A CDR string at the 4-aligned end of `out` (offsets from after the 4-byte encapsulation header)."""
    out += b"\x00" * ((-(len(out) - 4)) % 4)
    data = text.encode()
    out += struct.pack("<I", len(data) + 1) + data + b"\x00"


def tf_cdr(frames: dict, stamp, frame_id: str = "world") -> bytes:
    """Serialized tf2_msgs/TFMessage (encoded here: tf2_msgs is not on PyPI): one TransformStamped per frame
    (name -> 4x4 pose in `frame_id`), parent `frame_id`, a frame named as the parent left out."""
    from atom_previz.engine.poses import quaternions

    items = [(name, f) for name, f in frames.items() if name != frame_id]
    out = bytearray(b"\x00\x01\x00\x00") + struct.pack("<I", len(items))
    head = _stamp_bytes(stamp)
    for name, f in items:
        out += b"\x00" * ((-(len(out) - 4)) % 4)
        out += head
        _cdr_string(out, frame_id)
        _cdr_string(out, name)
        out += b"\x00" * ((-(len(out) - 4)) % 8)
        q = quaternions(np.asarray(f)[None, :3, :3])[0]
        out += struct.pack("<7d", *np.asarray(f)[:3, 3], *q)
    return bytes(out)


def joint_state(names, positions, velocities, stamp, frame_id: str = "", efforts=None):
    """sensor_msgs/JointState: every moving joint's position, velocity and motor effort (0 without), stamped."""
    from sensor_msgs.msg import JointState

    msg = JointState(name=list(names), position=[float(q) for q in positions],
                     velocity=[float(v) for v in velocities],
                     effort=[0.0] * len(names) if efforts is None else [float(e) for e in efforts])
    msg.header.stamp = _stamp(stamp)
    msg.header.frame_id = frame_id
    return msg


def clock(stamp) -> Clock:
    """rosgraph_msgs/Clock at the simulation time."""
    return Clock(clock=_stamp(stamp))


def _fmt(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (float, np.floating)):
        return "nan" if math.isnan(v) else f"{float(v):.9g}"
    if isinstance(v, (list, tuple, np.ndarray)):
        return "[" + ", ".join(_fmt(float(e)) for e in v) + "]"
    return str(v)


REJECTION_QUIET = 5.0  # s wall without a rejected command before the level returns to OK


def world_values(model, state, pairs, contacts: int, integrator: str, dt: float) -> dict:
    """The values of /diagnostics that come from the simulation: step, sim_time, energy and its terms
    (engine/quantities.py, with `pairs` the neighbour pairs of `state`), momentum, contacts, atoms, bonds,
    integrator, dt. Reads only its arguments: the node computes them from a snapshot while the next batch steps."""
    from atom_previz.engine.quantities import energy_terms

    terms = energy_terms(model, state.x, state.v, pairs)
    return {"step": state.step, "sim_time": float(state.time),
            "energy": terms["kinetic"] + (terms["bond"] + terms["contact"] + terms["gravity"] + terms["plane"]),
            "kinetic_energy": terms["kinetic"], "bond_energy": terms["bond"],
            "contact_energy": terms["contact"], "gravity_energy": terms["gravity"], "plane_energy": terms["plane"],
            "momentum": state.v.sum(axis=0), "contacts": int(contacts), "atoms": model.n_atoms,
            "bonds": model.n_bonds, "integrator": integrator, "dt": float(dt)}


def diagnostics(world, stamp, *, real_time_factor: float = float("nan"), target_real_time_factor: float = 1.0,
                accepted: int = 0, rejected: int = 0, paused: bool = False, name: str = "atom_previz",
                scene: str = "", extra: dict | None = None, last_rejection: str = "",
                since_rejection: float | None = None, values: dict | None = None) -> DiagnosticArray:
    """diagnostic_msgs/DiagnosticArray with one status "<name>: simulation".

    Values: world_values(...) of `world` now (or `values`, computed earlier by world_values), then
    real_time_factor (achieved), target_real_time_factor, paused, commands_accepted, commands_rejected,
    last_rejection ("topic field: why", "" if none), last_rejection_age_s, plus ``extra``. Level WARN
    when running slower than 90% of the target, or when a command was rejected less than
    REJECTION_QUIET s ago (since_rejection; None = unknown, then any rejection counts); OK otherwise.
    """
    rtf = float(real_time_factor)
    slow = (not paused and target_real_time_factor > 0 and math.isfinite(rtf)
            and rtf < 0.9 * target_real_time_factor)
    recent = rejected and (since_rejection is None or since_rejection < REJECTION_QUIET)
    if slow:
        level = DiagnosticStatus.WARN
        message = f"running slower than requested ({rtf:.3g}x of {target_real_time_factor:g}x)"
    elif recent:
        level, message = DiagnosticStatus.WARN, f"{rejected} command(s) rejected"
        message += f", the last: {last_rejection}" if last_rejection else ""
    else:
        level, message = DiagnosticStatus.OK, "paused" if paused else "running"
    if values is None:
        values = world_values(world.model, world.state, world.neighbor_pairs(), world.contacts(),
                              world.integrator, world.dt)
    values = {"step": values["step"], "sim_time": values["sim_time"], "real_time_factor": rtf,
              "target_real_time_factor": float(target_real_time_factor), **values}
    values.update({"paused": bool(paused), "commands_accepted": int(accepted), "commands_rejected": int(rejected),
                   "last_rejection": last_rejection,
                   "last_rejection_age_s": float(since_rejection) if since_rejection is not None and rejected
                   else math.nan})
    if extra:
        values.update(extra)
    status = DiagnosticStatus(level=level, name=f"{name}: simulation", message=message,
                              hardware_id=scene or world.model.name,
                              values=[KeyValue(key=k, value=_fmt(v)) for k, v in values.items()])
    return DiagnosticArray(header=Header(stamp=_stamp(stamp)), status=[status])
