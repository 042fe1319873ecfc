"""Writing rosbag2 bags as Jazzy's rosbag2 does, with rosbags: an rclpy message as a rosbags message
(:func:`to_rosbags`), a batch of messages written in one go (:func:`write_batch`, the same bytes as rosbags'
``Writer.write``) and a writer closed with Jazzy's metadata (:func:`close_as_jazzy`). docs/ros_graph.md.
"""
from __future__ import annotations

import numpy as np


_NP_BASE = {
    "bool": np.bool_, "byte": np.uint8, "char": np.uint8, "int8": np.int8, "uint8": np.uint8,
    "int16": np.int16, "uint16": np.uint16, "int32": np.int32, "uint32": np.uint32, "int64": np.int64,
    "uint64": np.uint64, "float32": np.float32, "float64": np.float64,
}


def to_rosbags(typestore, msg, typename: str):
    """An rclpy message as the equivalent ``rosbags`` message object (for serialize_cdr)."""
    from rosbags.interfaces import Nodetype

    cls = typestore.types[typename]
    _, fields = typestore.fielddefs[typename]
    kwargs = {}
    for name, (ntype, detail) in fields:
        value = getattr(msg, name)
        if ntype == Nodetype.NAME:
            kwargs[name] = to_rosbags(typestore, value, detail)
        elif ntype == Nodetype.BASE:
            base = detail[0]
            if isinstance(value, (bytes, bytearray)) and base in ("byte", "char", "uint8"):
                value = value[0] if len(value) else 0
            kwargs[name] = value
        else:
            (sub_type, sub_detail), _ = detail
            if sub_type == Nodetype.NAME:
                kwargs[name] = [to_rosbags(typestore, v, sub_detail) for v in value]
            elif sub_detail[0] in ("string", "wstring"):
                kwargs[name] = list(value)
            else:
                dtype = _NP_BASE[sub_detail[0]]
                if isinstance(value, (bytes, bytearray)):
                    kwargs[name] = np.frombuffer(bytes(value), dtype=dtype)
                else:
                    kwargs[name] = np.asarray(list(value) if not hasattr(value, "__len__") else value, dtype=dtype)
    return cls(**kwargs)


def close_as_jazzy(writer) -> None:
    """Close a rosbags Writer so that its metadata reads as Jazzy's rosbag2 writes it: ``ros_distro: jazzy``
    (rosbags writes its own name there) in ``metadata.yaml`` and in the MCAP file's copy of it."""
    storage = writer.storage
    path = writer.metapath
    orig = storage.close

    def close(version, metadata):
        return orig(version, metadata.replace("ros_distro: rosbags", "ros_distro: jazzy"))

    storage.close = close
    writer.close()
    text = path.read_text(encoding="utf-8")
    path.write_text(text.replace("ros_distro: rosbags", "ros_distro: jazzy"), encoding="utf-8")


_MESSAGE_HEAD = None  # struct.Struct("<BQHIQQ"): an MCAP Message record's opcode, length and fixed fields


def write_batch(writer, items) -> None:
    """Write ``items`` — (connection, log time ns, CDR bytes), in order — as ``writer.write`` would, one by one.

    For rosbags' uncompressed MCAP storage, each message record is packed in one call, with the same
    bookkeeping (the bag's, the file's and the chunk's time ranges, per-channel counts and chunk index, a
    chunk closed past 1 MiB) and the same bytes as rosbags' own ``Writer.write`` (held to it: test/unit/nodes/test_recorder_batch.py);
    any other writer is written message by message through ``writer.write``."""
    global _MESSAGE_HEAD
    storage = getattr(writer, "storage", None)
    if (type(storage).__name__ != "McapWriter" or getattr(writer, "compression_mode", None) is None
            or writer.compression_mode.name != "NONE" or not hasattr(storage, "chunk")):
        for conn, t, data in items:
            writer.write(conn, t, data)
        return
    if _MESSAGE_HEAD is None:
        import struct

        _MESSAGE_HEAD = struct.Struct("<BQHIQQ")
    pack = _MESSAGE_HEAD.pack
    counts, stats = writer.counts, storage.channel_stats
    known = {id(c) for c in writer.connections}
    for conn, t, data in items:
        if id(conn) not in known:  # not one of the writer's own objects: its checks (WriterError if unknown)
            writer.write(conn, t, data)
            continue
        chunk = storage.chunk
        bio = chunk.bio
        if t < storage.message_start_time:
            storage.message_start_time = t
        if t > storage.message_end_time:
            storage.message_end_time = t
        if t < chunk.message_start_time:
            chunk.message_start_time = t
        if t > chunk.message_end_time:
            chunk.message_end_time = t
        cid = conn.id
        stats[cid] += 1
        chunk.msgs[cid].append((t, bio.tell()))
        bio.write(pack(0x05, 22 + len(data), cid, 0, t, t))  # channel, sequence 0, log and publish time
        bio.write(data)
        if bio.tell() > 2**20:
            storage.close_chunk()
        counts[cid] += 1
        if t < writer.min_timestamp:
            writer.min_timestamp = t
        if t > writer.max_timestamp:
            writer.max_timestamp = t
