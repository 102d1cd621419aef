"""The layout of the node's ~/cloud (sensor_msgs/PointCloud2): little-endian, 32 bytes per point, and its
reading as a structured array, from a message object or from its CDR bytes. No ROS: reading a bag's clouds
(render, verify) needs no message packages."""
from __future__ import annotations

import struct

import numpy as np

CLOUD_DTYPE = np.dtype({"names": ["x", "y", "z", "vx", "vy", "vz", "atom", "component"],
                        "formats": ["<f4"] * 6 + ["<u4", "<u2"],
                        "offsets": [0, 4, 8, 12, 16, 20, 24, 28], "itemsize": 32})
POINT_STEP = 32


class _Cdr:
    """Little-endian CDR (XCDR1, as rmw writes it): the 4-byte encapsulation header, then fields aligned to
    their size from the end of it."""

    def __init__(self, data: bytes):
        if len(data) < 4 or data[:2] != b"\x00\x01":
            raise ValueError("not little-endian CDR")
        self.data, self.pos = data, 4

    def _take(self, fmt: str, size: int):
        self.pos = 4 + ((self.pos - 4 + size - 1) // size) * size
        value = struct.unpack_from(fmt, self.data, self.pos)[0]
        self.pos += size
        return value

    def u8(self) -> int:
        return self._take("<B", 1)

    def u32(self) -> int:
        return self._take("<I", 4)

    def string(self) -> str:
        n = self.u32()  # with its NUL
        text = self.data[self.pos:self.pos + n - 1].decode("utf-8")
        self.pos += n
        return text

    def octets(self) -> memoryview:
        n = self.u32()
        view = memoryview(self.data)[self.pos:self.pos + n]
        self.pos += n
        return view


class _Cloud:
    """The fields of a PointCloud2 that cloud_array reads, from its CDR bytes."""

    def __init__(self, data: bytes):
        r = _Cdr(bytes(data))
        r.u32()  # header.stamp.sec
        r.u32()  # header.stamp.nanosec
        r.string()  # header.frame_id
        self.height, self.width = r.u32(), r.u32()
        self.fields = []
        for _ in range(r.u32()):
            name = r.string()
            r.u32()  # offset
            r.u8()  # datatype
            r.u32()  # count
            self.fields.append(type("Field", (), {"name": name}))
        self.is_bigendian = bool(r.u8())
        self.point_step, _row_step = r.u32(), r.u32()
        self.data = r.octets()


def cloud_array(cloud) -> np.ndarray:
    """A PointCloud2 of CLOUD_DTYPE layout (a message object, or its CDR bytes) -> structured array (N,), a
    view of its data."""
    if isinstance(cloud, (bytes, bytearray, memoryview)):
        try:
            cloud = _Cloud(cloud)
        except (struct.error, UnicodeDecodeError) as e:
            raise ValueError(f"not a PointCloud2 ({e})") from None
    names = [f.name for f in cloud.fields]
    if names != list(CLOUD_DTYPE.names) or cloud.point_step != POINT_STEP or cloud.is_bigendian:
        raise ValueError(f"not an atom_previz cloud (fields {names}, point_step {cloud.point_step})")
    return np.frombuffer(cloud.data, dtype=CLOUD_DTYPE, count=cloud.width * cloud.height)
