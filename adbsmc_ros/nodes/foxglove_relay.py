"""``foxglove_relay``: the graph's topics, live, over the Foxglove WebSocket protocol (127.0.0.1 only).

Started by ``adbsmc run --foxglove`` beside the graph (``python -m adbsmc_ros.nodes.foxglove_relay``),
or ``ros2 run adbsmc_ros foxglove_relay [--port 8765] [--topics /a,/b=pkg/msg/Type] [--ros-args …]``
beside any graph (on the robot: ``--topics /franka/joint_states=sensor_msgs/msg/JointState,…``). Subscribes to the bag recorder's topics
(:data:`~adbsmc_ros.nodes.recorder_node.DEFAULT_TOPICS`) **best effort** — it never slows the graph;
a sample it misses is missing in the view only — and forwards every message as it came (raw CDR,
schema ``ros2msg``), logged at its header stamp (sim time), or for a message without a header at the
last ``/clock`` (as a bag recorded on sim time logs it). Prints ``ready: foxglove relay on ws://…``
once it serves, and the per-topic counts when stopped (SIGINT). docs/report.md.
"""
from __future__ import annotations

import argparse
import importlib
import sys
import time

from adbsmc_ros.nodes.recorder_node import DEFAULT_TOPICS
from adbsmc_ros.ros.foxglove_io import HEADER_TYPES, HOST, PORT, channel_for, header_stamp_ns, start_server

__all__ = ["main"]


def main(argv=None) -> int:
    import foxglove
    import rclpy
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
    from rclpy.utilities import remove_ros_args

    argv = list(sys.argv if argv is None else argv)
    ap = argparse.ArgumentParser(prog="foxglove_relay", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--port", type=int, default=PORT, help=f"TCP port on {HOST} (0: any free port)")
    ap.add_argument("--topics", default="", help="comma-separated: recorder topics by name, others as "
                    "/topic=pkg/msg/Type (e.g. /franka/joint_states=sensor_msgs/msg/JointState); default: the recorder's")
    ns = ap.parse_args(remove_ros_args(args=argv)[1:])
    types = {}
    for item in [t.strip() for t in ns.topics.split(",") if t.strip()] or list(DEFAULT_TOPICS):
        topic, _, msgtype = item.partition("=")
        msgtype = msgtype or DEFAULT_TOPICS.get(topic, "")
        if not msgtype or msgtype.count("/") != 2:
            print(f"foxglove_relay: topic {topic!r} needs a type (/topic=pkg/msg/Type); the recorder's topics: "
                  f"{', '.join(DEFAULT_TOPICS)}", file=sys.stderr)
            return 2
        types[topic] = msgtype
    wanted = list(types)
    rclpy.init(args=argv)
    node = rclpy.create_node("foxglove_relay")
    ctx = foxglove.Context()
    qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100, reliability=ReliabilityPolicy.BEST_EFFORT)
    counts = {t: 0 for t in wanted}
    try:
        server = start_server(ns.port, "adbsmc live", ctx)
    except Exception as exc:  # noqa: BLE001 - a port in use: say so and stop
        print(f"foxglove_relay: cannot serve on {HOST}:{ns.port}: {exc}", file=sys.stderr)
        node.destroy_node()
        rclpy.shutdown()
        return 1
    clock = [None]  # the last /clock (sim time)

    def make_cb(topic, chan, has_stamp):
        is_clock = topic == "/clock"

        def cb(raw: bytes) -> None:
            stamp = header_stamp_ns(raw) if has_stamp else None
            if is_clock and stamp is not None:
                clock[0] = stamp
            if stamp is None:
                stamp = clock[0] if clock[0] is not None else time.time_ns()
            chan.log(bytes(raw), log_time=stamp)
            counts[topic] += 1
        return cb

    subs = []
    for topic in wanted:
        msgtype = types[topic]
        pkg, kind, name = msgtype.split("/")
        try:
            cls = getattr(importlib.import_module(f"{pkg}.{kind}"), name)
        except (ImportError, AttributeError):
            print(f"foxglove_relay: message type {msgtype} is not installed", file=sys.stderr)
            server.stop()
            return 2
        chan = channel_for(topic, msgtype, ctx)
        subs.append(node.create_subscription(cls, topic, make_cb(topic, chan, msgtype in HEADER_TYPES), qos, raw=True))
    print(f"ready: foxglove relay on ws://{HOST}:{server.port}, {len(wanted)} topics; in Foxglove: Open connection → "
          f"Foxglove WebSocket → ws://{HOST}:{server.port} (layout: docs/foxglove_layout.json)", flush=True)
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, rclpy.executors.ExternalShutdownException):
        pass
    finally:
        server.stop()
        print("foxglove relay: forwarded " + ", ".join(f"{t} {n}" for t, n in counts.items()), flush=True)
        node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
