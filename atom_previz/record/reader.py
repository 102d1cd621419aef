"""Reading bags back, and recovering one after a hard kill.

    bag = Bag("run1")                      # a bag directory (or its .mcap file)
    bag.metadata                           # metadata.yaml's rosbag2_bagfile_information
    for topic, type_name, log_ns, data in bag.raw_messages(): ...
    for topic, log_ns, msg in bag.messages(["/atom_previz/cloud"]): ...   # rclpy messages
    bag.info                               # the `atom_previz` metadata record (scene, dt, ...)

    recover("run1")                        # keep every complete chunk, rewrite summary + metadata.yaml
"""
from __future__ import annotations

import importlib
import os
from pathlib import Path

import yaml

from .writer import (LIBRARY, PROFILE, TopicInfo, bag_file_name, dump_yaml, metadata_dict,
                     write_metadata_yaml)


class BagError(RuntimeError):
    """A path is not a readable bag."""


def message_class(type_name: str):
    """The rclpy class of 'pkg/msg/Type'."""
    try:
        package, kind, name = type_name.split("/")
        return getattr(importlib.import_module(f"{package}.{kind}"), name)
    except (ValueError, ImportError, AttributeError):
        raise BagError(f"message type {type_name!r} is not installed") from None


def find_mcap(path: str | os.PathLike) -> Path:
    p = Path(path)
    if p.is_file():
        return p
    if not p.is_dir():
        raise BagError(f"no bag at '{p}' (not a directory or .mcap file)")
    meta = p / "metadata.yaml"
    if meta.is_file():
        try:
            rel = yaml.safe_load(meta.read_text())["rosbag2_bagfile_information"]["relative_file_paths"][0]
            if (p / rel).is_file():
                return p / rel
        except (yaml.YAMLError, KeyError, IndexError, TypeError):
            pass
    if (p / bag_file_name(p)).is_file():
        return p / bag_file_name(p)
    files = sorted(p.glob("*.mcap"))
    if not files:
        raise BagError(f"'{p}' holds no .mcap file")
    return files[0]


class Bag:
    def __init__(self, path: str | os.PathLike):
        self.mcap_path = find_mcap(path)
        self.directory = self.mcap_path.parent
        meta = self.directory / "metadata.yaml"
        self.metadata = None
        if meta.is_file():
            try:
                self.metadata = yaml.safe_load(meta.read_text())["rosbag2_bagfile_information"]
            except (yaml.YAMLError, KeyError, TypeError):
                self.metadata = None
        from mcap.reader import make_reader

        try:
            with open(self.mcap_path, "rb") as f:
                reader = make_reader(f)
                self.header = reader.get_header()
                self.summary = reader.get_summary()
                self._meta_records = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
        except Exception as e:  # noqa: BLE001 - mcap raises many kinds on a broken file
            raise BagError(f"'{self.mcap_path}' is not a complete MCAP file ({e}); if the recording was killed, "
                           f"run: python -m atom_previz recover {self.directory}") from None
        if self.summary is None:
            raise BagError(f"'{self.mcap_path}' has no summary; run: python -m atom_previz recover {self.directory}")

    @property
    def info(self) -> dict:
        return self._meta_records.get("atom_previz", {})

    @property
    def rosbag2_record(self) -> dict | None:
        rec = self._meta_records.get("rosbag2")
        return yaml.safe_load(rec["serialized_metadata"]) if rec else None

    @property
    def topics(self) -> dict[str, str]:
        """topic -> type of every channel."""
        return {c.topic: self.summary.schemas[c.schema_id].name for c in self.summary.channels.values()}

    def offered_qos(self) -> dict[str, list]:
        """topic -> offered QoS profiles (dicts) from the channel metadata."""
        out = {}
        for c in self.summary.channels.values():
            try:
                out[c.topic] = yaml.safe_load(c.metadata.get("offered_qos_profiles", "")) or []
            except yaml.YAMLError:
                out[c.topic] = []
        return out

    def counts(self) -> dict[str, int]:
        st = self.summary.statistics
        return {c.topic: st.channel_message_counts.get(cid, 0) for cid, c in self.summary.channels.items()}

    def raw_messages(self, topics=None, start_ns=None, end_ns=None):
        """(topic, type, log_time_ns, cdr bytes) in log-time order."""
        from mcap.reader import make_reader

        with open(self.mcap_path, "rb") as f:
            reader = make_reader(f)
            for sch, ch, msg in reader.iter_messages(topics=topics, start_time=start_ns, end_time=end_ns,
                                                     log_time_order=True):
                yield ch.topic, sch.name if sch else "", msg.log_time, msg.data

    def messages(self, topics=None):
        """(topic, log_time_ns, rclpy message) in log-time order."""
        from rclpy.serialization import deserialize_message

        classes = {}
        for topic, type_name, t, data in self.raw_messages(topics):
            cls = classes.get(type_name) or classes.setdefault(type_name, message_class(type_name))
            yield topic, t, deserialize_message(data, cls)


def recover(path: str | os.PathLike) -> dict:
    """Rebuild a killed recording: keep every complete chunk, write summary, footer, metadata.yaml.

    Works in place (writes DIR/<file>.recovering, then renames it over the original).
    Returns {"messages", "chunks", "kept_until_ns", "dropped_bytes", "was_complete"}.
    """
    from mcap.records import Channel, Chunk, Footer, Header, Message, Metadata, Schema
    from mcap.stream_reader import StreamReader, breakup_chunk
    from mcap.writer import CompressionType, Writer

    src = find_mcap(path)
    directory = src.parent
    size = src.stat().st_size
    schemas, channels, metas, chunks = {}, {}, {}, []
    header = None
    complete = False
    good_end = 0
    with open(src, "rb") as f:
        reader = StreamReader(f, emit_chunks=True, validate_crcs=True)
        try:
            for rec in reader.records:
                if isinstance(rec, Header):
                    header = rec
                elif isinstance(rec, Schema):
                    schemas.setdefault(rec.id, rec)
                elif isinstance(rec, Channel):
                    channels.setdefault(rec.id, rec)
                elif isinstance(rec, Metadata):
                    metas[rec.name] = rec
                elif isinstance(rec, Chunk):
                    inner = breakup_chunk(rec, validate_crc=True)
                    chunks.append((rec.compression, inner))
                    good_end = f.tell()
                elif isinstance(rec, Footer):
                    complete = True
        except Exception:  # noqa: BLE001 - the torn tail of a killed file: stop at the last good record
            pass
    if header is None:
        raise BagError(f"'{src}' does not start with an MCAP header; nothing to recover")
    tmp = src.with_name(src.name + ".recovering")
    compression = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4}.get(
        chunks[0][0] if chunks else "", CompressionType.NONE)
    topics: dict[int, TopicInfo] = {}
    count, start, end = 0, None, 0
    from .writer import CHUNK_SIZE

    with open(tmp, "wb") as out:
        w = Writer(out, chunk_size=CHUNK_SIZE, compression=compression)
        w.start(profile=header.profile or PROFILE, library=header.library or LIBRARY)
        if "atom_previz" in metas:
            w.add_metadata("atom_previz", dict(metas["atom_previz"].metadata))
        schema_ids, channel_ids = {}, {}

        def ensure_channel(cid):
            if cid in channel_ids:
                return channel_ids[cid]
            ch = channels[cid]
            sch = schemas.get(ch.schema_id)
            if ch.schema_id not in schema_ids:
                schema_ids[ch.schema_id] = w.register_schema(sch.name, sch.encoding, sch.data) if sch else 0
            channel_ids[cid] = w.register_channel(ch.topic, ch.message_encoding, schema_ids[ch.schema_id],
                                                  dict(ch.metadata))
            qos = yaml.safe_load(ch.metadata.get("offered_qos_profiles", "")) or []
            topics[cid] = TopicInfo(ch.topic, sch.name if sch else "", qos, ch.metadata.get("topic_type_hash", ""),
                                    ch.message_encoding)
            return channel_ids[cid]

        for _, inner in chunks:
            for rec in inner:
                if isinstance(rec, Schema):
                    schemas.setdefault(rec.id, rec)
                elif isinstance(rec, Channel):
                    channels.setdefault(rec.id, rec)
                    ensure_channel(rec.id)
                elif isinstance(rec, Message):
                    cid = ensure_channel(rec.channel_id)
                    w.add_message(cid, rec.log_time, rec.data, rec.publish_time, rec.sequence)
                    topics[rec.channel_id].message_count += 1
                    count += 1
                    start = rec.log_time if start is None else min(start, rec.log_time)
                    end = max(end, rec.log_time)
            w.flush()
        for cid in channels:  # channels declared but never written still belong to the bag
            ensure_channel(cid)
        custom = dict(metas["atom_previz"].metadata) if "atom_previz" in metas else {}
        custom.pop("scene_text", None)
        if not complete:
            custom["recovered"] = "true"
        meta = metadata_dict([topics[c] for c in sorted(topics)], src.name, start or 0, end, count,
                             custom_data=custom)
        w.add_metadata("rosbag2", {"serialized_metadata": dump_yaml(meta)})
        w.finish()
        out.flush()
        os.fsync(out.fileno())
    os.replace(tmp, src)
    write_metadata_yaml(directory, meta)
    return {"messages": count, "chunks": len(chunks), "kept_until_ns": end,
            "dropped_bytes": 0 if complete else max(0, size - good_end), "was_complete": complete}
