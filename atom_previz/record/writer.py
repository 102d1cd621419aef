"""Recording: rosbag2 (Jazzy) bag directories with one MCAP file, no ROS graph needed.

    rec = Recorder()                                   # errors go to stderr (or on_error=...)
    rec.open("run1", {"/clock": Clock, "/atom_previz/cloud": PointCloud2}, info={"scene": "..."})
    rec.write("/clock", clock_msg, log_time_ns)        # rclpy message, or its CDR bytes
    rec.close()                                        # summary, `rosbag2` metadata record, metadata.yaml

Layout, as rosbag2_storage_mcap writes it: `DIR/DIR_0.mcap` (profile `ros2`, one schema per
type with encoding `ros2msg` and the full definition text, channels with message encoding
`cdr` and metadata `offered_qos_profiles` + `topic_type_hash`, chunked, message indexes,
chunk indexes, statistics, the `rosbag2` metadata record written on close) and
`DIR/metadata.yaml` (`rosbag2_bagfile_information`, version 9).

Nothing lost: a chunk is closed and flushed to the OS at least every `flush_period` seconds of
log (simulation) time and every `flush_wall` seconds of wall time, so after a hard kill the
file holds every complete chunk and `recover` (see reader.py) rebuilds the rest. Any I/O
error is reported once and the recorder stops; its caller keeps running.
"""
from __future__ import annotations

import os
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from . import schema

STORAGE = "mcap"
PROFILE = "ros2"
METADATA_VERSION = 9
ROS_DISTRO = "jazzy"
LIBRARY = "atom_previz"
# mcap-cpp's default chunk size, which rosbag2_storage_mcap keeps
CHUNK_SIZE = 768 * 1024
COMPRESSIONS = ("none", "zstd", "lz4")
INT64_MAX = 2**63 - 1


class RecordError(RuntimeError):
    """A bag could not be opened or written."""


@dataclass
class TopicInfo:
    name: str
    type: str
    qos: list = field(default_factory=lambda: [schema.qos_profile()])
    type_hash: str = ""
    serialization_format: str = "cdr"
    message_count: int = 0
    channel_id: int = 0


def bag_file_name(directory: str | os.PathLike) -> str:
    """rosbag2's first storage file name: <basename>_0.mcap."""
    return f"{Path(directory).resolve().name}_0.mcap"


def metadata_dict(topics: list[TopicInfo], relative_file: str, start_ns: int, end_ns: int, count: int,
                  compression: str = "", custom_data: dict | None = None) -> dict:
    """BagMetadata as YAML::convert<BagMetadata>::encode lays it out (key order kept), version 9."""
    duration = max(0, end_ns - start_ns) if count else 0
    start = start_ns if count else 0
    return {
        "version": METADATA_VERSION,
        "storage_identifier": STORAGE,
        "duration": {"nanoseconds": duration},
        "starting_time": {"nanoseconds_since_epoch": start},
        "message_count": count,
        "topics_with_message_count": [
            {"topic_metadata": {"name": t.name, "type": t.type, "serialization_format": t.serialization_format,
                                "offered_qos_profiles": t.qos, "type_description_hash": t.type_hash},
             "message_count": t.message_count}
            for t in topics],
        # rosbag2 `compression_format` is for file/message compression; MCAP chunk compression
        # lives inside the MCAP file and is not listed here (as with storage_config zstd).
        "compression_format": "",
        "compression_mode": "",
        "relative_file_paths": [relative_file],
        "files": [{"path": relative_file, "starting_time": {"nanoseconds_since_epoch": start},
                   "duration": {"nanoseconds": duration}, "message_count": count}],
        "custom_data": dict(custom_data) if custom_data else None,
        "ros_distro": ROS_DISTRO,
    }


def dump_yaml(data) -> str:
    return yaml.safe_dump(data, sort_keys=False, default_flow_style=False, allow_unicode=True, width=1000)


def write_metadata_yaml(directory: str | os.PathLike, meta: dict) -> None:
    """DIR/metadata.yaml, written to a temporary file and renamed (never half a file)."""
    path = Path(directory) / "metadata.yaml"
    tmp = path.with_suffix(".yaml.tmp")
    with open(tmp, "w", encoding="utf-8") as f:
        f.write(dump_yaml({"rosbag2_bagfile_information": meta}))
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def _compression(name: str):
    from mcap.writer import CompressionType

    try:
        return {"none": CompressionType.NONE, "zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4}[name]
    except KeyError:
        raise RecordError(f"unknown compression {name!r}; choose one of {', '.join(COMPRESSIONS)}") from None


class BagWriter:
    """The plain writer: raises OSError/RecordError. Use Recorder for fault handling."""

    def __init__(self, directory: str | os.PathLike, topics, info: dict | None = None, compression: str = "none",
                 chunk_size: int = CHUNK_SIZE, flush_period: float = 0.5, flush_wall: float = 1.0):
        from mcap.writer import Writer

        self.directory = Path(directory)
        if self.directory.exists() and (not self.directory.is_dir() or any(self.directory.iterdir())):
            raise RecordError(f"output folder '{self.directory}' already exists")
        comp = _compression(compression)
        self.directory.mkdir(parents=True, exist_ok=True)
        self.file_name = bag_file_name(self.directory)
        self.path = self.directory / self.file_name
        self._stream = open(self.path, "xb", buffering=1 << 20)
        self._writer = Writer(self._stream, chunk_size=chunk_size, compression=comp)
        self._writer.start(profile=PROFILE, library=LIBRARY)
        self.info = {str(k): str(v) for k, v in (info or {}).items()}
        if self.info:
            # scene, dt, integrator, the scene text...: the bag explains itself next week
            self._writer.add_metadata("atom_previz", self.info)
        # SequentialWriter::open() calls update_metadata(init_metadata()) once: a `rosbag2` record with
        # no topics and starting_time = nanoseconds::max(); close() writes the final one after it
        opening = metadata_dict([], self.file_name, 0, 0, 0, custom_data=self._custom())
        opening["starting_time"]["nanoseconds_since_epoch"] = INT64_MAX
        opening["files"][0]["starting_time"]["nanoseconds_since_epoch"] = INT64_MAX
        self._writer.add_metadata("rosbag2", {"serialized_metadata": dump_yaml(opening)})
        self.topics: dict[str, TopicInfo] = {}
        self._schemas: dict[str, int] = {}
        self.count = 0
        self.start_ns = None
        self.end_ns = 0
        self.flush_ns = int(flush_period * 1e9)
        self.flush_wall = flush_wall
        self._chunk_first_ns = None
        self._last_flush_wall = time.monotonic()
        self.bytes_written = 0
        for name, spec in (topics.items() if isinstance(topics, dict) else topics):
            self.add_topic(name, spec)
        self._stream.flush()

    def add_topic(self, name: str, spec, qos: list | None = None) -> TopicInfo:
        """Declare a topic: spec is 'pkg/msg/Type', an rclpy message class, or (type, qos)."""
        if isinstance(spec, tuple):
            spec, qos = spec
        type_name = spec if isinstance(spec, str) else schema.type_name_of(spec)
        if name in self.topics:
            return self.topics[name]
        if type_name not in self._schemas:
            text = schema.full_definition(type_name)
            self._schemas[type_name] = self._writer.register_schema(type_name, "ros2msg", text.encode("utf-8"))
        t = TopicInfo(name, type_name, qos or [schema.qos_profile()], schema.type_hash(type_name))
        meta = {"offered_qos_profiles": schema.qos_yaml(t.qos), "topic_type_hash": t.type_hash}
        t.channel_id = self._writer.register_channel(name, "cdr", self._schemas[type_name], meta)
        self.topics[name] = t
        return t

    def write(self, topic: str, msg, log_time_ns: int) -> None:
        t = self.topics.get(topic)
        if t is None:
            raise RecordError(f"topic {topic!r} was not declared when the bag was opened")
        if isinstance(msg, (bytes, bytearray, memoryview)):
            data = bytes(msg)
        else:
            from rclpy.serialization import serialize_message

            data = serialize_message(msg)
        log_time_ns = int(log_time_ns)
        if self._chunk_first_ns is not None and (log_time_ns - self._chunk_first_ns >= self.flush_ns
                                                 or time.monotonic() - self._last_flush_wall >= self.flush_wall):
            self.flush()
        self._writer.add_message(t.channel_id, log_time_ns, data, log_time_ns, 0)
        if self._chunk_first_ns is None:
            self._chunk_first_ns = log_time_ns
        t.message_count += 1
        self.count += 1
        self.bytes_written += len(data)
        self.start_ns = log_time_ns if self.start_ns is None else min(self.start_ns, log_time_ns)
        self.end_ns = max(self.end_ns, log_time_ns)

    def flush(self) -> None:
        """Close the chunk in progress and hand it to the OS (survives a kill of this process)."""
        self._writer.flush()
        self._chunk_first_ns = None
        self._last_flush_wall = time.monotonic()

    def add_info(self, extra: dict) -> None:
        """Add keys to the `atom_previz` metadata (e.g. a fault): written now as a later record of that
        name (readers and `recover` take the last) and into metadata.yaml's custom_data at close."""
        self.info.update({str(k): str(v) for k, v in extra.items()})
        self._writer.add_metadata("atom_previz", self.info)
        self._stream.flush()

    def _custom(self) -> dict:
        return {k: v for k, v in self.info.items() if k != "scene_text"}

    def metadata(self) -> dict:
        return metadata_dict(list(self.topics.values()), self.file_name, self.start_ns or 0, self.end_ns, self.count,
                             custom_data=self._custom())

    def close(self) -> dict:
        """Finish the MCAP file (rosbag2 metadata record, summary, footer) and write metadata.yaml."""
        meta = self.metadata()
        self._writer.add_metadata("rosbag2", {"serialized_metadata": dump_yaml(meta)})
        self._writer.finish()
        self._stream.flush()
        os.fsync(self._stream.fileno())
        self._stream.close()
        write_metadata_yaml(self.directory, meta)
        return meta

    def abandon(self) -> None:
        """Drop the stream without finishing (after an I/O error); the file stays recoverable."""
        try:
            self._stream.close()
        except OSError:
            pass


class Recorder:
    """A fault-tolerant bag recorder for a simulation loop or a ROS node.

    open() / write() / close() never raise for I/O trouble: the first error is reported
    through on_error(text) (default: one line on stderr), the recorder turns itself off
    (`failed`, `error`) and the caller goes on simulating.
    """

    def __init__(self, on_error=None):
        self._on_error = on_error or (lambda text: print(f"atom_previz: recording error: {text}", file=sys.stderr))
        self._bag: BagWriter | None = None
        self._lock = threading.Lock()
        self.directory: Path | None = None
        self.error: str | None = None
        self.metadata: dict | None = None

    @property
    def active(self) -> bool:
        return self._bag is not None

    @property
    def failed(self) -> bool:
        return self.error is not None

    @property
    def bag(self) -> BagWriter | None:
        return self._bag

    def open(self, directory, topics, info: dict | None = None, compression: str = "none", **options) -> bool:
        with self._lock:
            self.directory = Path(directory)
            self.error = None
            self.metadata = None
            try:
                self._bag = BagWriter(directory, topics, info=info, compression=compression, **options)
            except (OSError, RecordError, ValueError) as e:
                self._bag = None
                self._report(f"cannot record to '{directory}': {_reason(e)}")
                return False
            return True

    def write(self, topic: str, msg, log_time_ns: int) -> bool:
        with self._lock:
            if self._bag is None:
                return False
            try:
                self._bag.write(topic, msg, log_time_ns)
                return True
            except (OSError, RecordError, ValueError, TypeError) as e:
                self._fail(e)
                return False

    def add_info(self, extra: dict) -> bool:
        with self._lock:
            if self._bag is None:
                return False
            try:
                self._bag.add_info(extra)
                return True
            except OSError as e:
                self._fail(e)
                return False

    def flush(self) -> bool:
        with self._lock:
            if self._bag is None:
                return False
            try:
                self._bag.flush()
                return True
            except OSError as e:
                self._fail(e)
                return False

    def close(self) -> dict | None:
        """Finish the bag; returns its metadata (None if nothing was recorded or it failed)."""
        with self._lock:
            bag, self._bag = self._bag, None
            if bag is None:
                return None
            try:
                self.metadata = bag.close()
                return self.metadata
            except (OSError, RecordError, ValueError) as e:
                bag.abandon()
                self._report(f"could not finish '{self.directory}': {_reason(e)}; "
                             f"recover it with: python -m atom_previz recover {self.directory}")
                return None

    def _fail(self, e: Exception) -> None:
        bag, self._bag = self._bag, None
        if bag is not None:
            bag.abandon()
        self._report(f"recording to '{self.directory}' stopped: {_reason(e)}; the simulation goes on; "
                     f"what was flushed can be recovered with: python -m atom_previz recover {self.directory}")

    def _report(self, text: str) -> None:
        self.error = text
        try:
            self._on_error(text)
        except Exception:  # noqa: BLE001 - a broken reporter must not stop the simulation
            pass


def _reason(e: Exception) -> str:
    if isinstance(e, OSError) and e.strerror:
        return e.strerror + (f" ({e.filename})" if e.filename else "")
    return str(e)
