"""Foxglove WebSocket helpers shared by the relay node and ``adbsmc live``: the loopback server, a
channel carrying ROS 2 CDR as it is (schema ``ros2msg``, as foxglove_bridge and MCAP carry it), and the
header stamp read from a CDR buffer. docs/report.md ("The live view and Foxglove").
"""
from __future__ import annotations

__all__ = ["HOST", "PORT", "HEADER_TYPES", "ros2msg_schema", "channel_for", "start_server", "header_stamp_ns"]

HOST = "127.0.0.1"  # loopback only, never 0.0.0.0
PORT = 8765
#: message types whose first field is a std_msgs/Header (or, for the Clock, a builtin_interfaces/Time)
HEADER_TYPES = ("sensor_msgs/msg/JointState", "geometry_msgs/msg/WrenchStamped", "diagnostic_msgs/msg/DiagnosticArray",
                "rosgraph_msgs/msg/Clock")


def ros2msg_schema(msgtype: str, msgdef: str | None = None) -> bytes:
    """The concatenated ros2msg definition of ``msgtype`` (``pkg/msg/Name``)."""
    if msgdef:
        return msgdef.encode("utf-8")
    from rosbags.typesys import Stores, get_typestore

    text, _ = get_typestore(Stores.ROS2_JAZZY).generate_msgdef(msgtype, ros_version=2)
    return text.encode("utf-8")


def channel_for(topic: str, msgtype: str, context, msgdef: str | None = None):
    """A foxglove Channel for raw CDR of ``msgtype`` on ``topic`` in ``context``."""
    import foxglove

    schema = foxglove.Schema(name=msgtype, encoding="ros2msg", data=ros2msg_schema(msgtype, msgdef))
    return foxglove.Channel(topic, schema=schema, message_encoding="cdr", context=context)


def start_server(port: int, name: str, context, listener=None, backlog: int | None = None):
    """A Foxglove WebSocket server on 127.0.0.1:``port`` (0: any free port; ``server.port`` tells).
    ``backlog``: messages buffered per client before the oldest is dropped (the SDK's default, 1024, if None)."""
    import foxglove

    return foxglove.start_server(name=name, host=HOST, port=int(port), context=context, server_listener=listener,
                                 message_backlog_size=None if backlog is None else int(backlog))


def header_stamp_ns(raw: bytes) -> int | None:
    """The stamp of a little-endian CDR message that starts with a std_msgs/Header or a Time: after the
    4-byte encapsulation header, sec (int32) and nanosec (uint32)."""
    if len(raw) >= 12 and raw[1] == 1:  # CDR_LE
        sec = int.from_bytes(raw[4:8], "little", signed=True)
        nsec = int.from_bytes(raw[8:12], "little")
        if 0 <= nsec < 1_000_000_000:
            return sec * 1_000_000_000 + nsec
    return None
