"""Writing rosbag2 bags as Jazzy's rosbag2 does, with rosbags: an rclpy message as a rosbags message
(:func:`to_rosbags`) and a writer closed with Jazzy's metadata (:func:`close_as_jazzy`). docs/ros_graph.md.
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
