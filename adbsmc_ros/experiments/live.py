"""The live view: the graph's topics, or a bag's, over the Foxglove WebSocket protocol (foxglove-sdk).

* ``adbsmc run --foxglove [--foxglove-port 8765]`` starts a relay node beside the graph
  (``python -m adbsmc_ros.experiments.live relay``): an rclpy node that subscribes to the bag
  recorder's topics (:data:`~adbsmc_ros.nodes.recorder_node.DEFAULT_TOPICS`) best effort — it never
  slows the graph down; a sample the relay misses is missing in the view only — and forwards every
  message as it came (CDR, schema ``ros2msg``: what foxglove_bridge sends, so Foxglove decodes it
  natively), logged at its header stamp (sim time) where it has one, else at the last ``/clock``
  (as a bag recorded on sim time logs it).
* ``adbsmc live BAG [--rate 1] [--loop] [--wait-client]`` serves a recorded bag the same way, paced by
  the messages' log times (``--rate 0``: as fast as possible).

The server binds to 127.0.0.1 only (``--foxglove-host`` does not exist on purpose: to reach it from
another machine, tunnel the port, e.g. ``ssh -L 8765:127.0.0.1:8765 robot-pc``). Foxglove connects
with one click on the link the server prints (Foxglove → "Open connection" → ``ws://127.0.0.1:8765``);
the layout for these topics is ``docs/foxglove_layout.json``. docs/report.md.
"""
from __future__ import annotations

import argparse
import os
import sys
import threading
import time

__all__ = ["register", "serve_bag", "channel_for", "HOST", "PORT", "ros2msg_schema"]

HOST = "127.0.0.1"  # loopback only, never 0.0.0.0
PORT = 8765


def ros2msg_schema(msgtype: str, msgdef: str | None = None) -> bytes:
    """The concatenated ros2msg definition of ``msgtype`` (``pkg/msg/Name``), as MCAP and foxglove_bridge carry it."""
    if msgdef:
        return msgdef.encode("utf-8")
    from rosbags.typesys import Stores, get_typestore

    text, _ = get_typestore(Stores.ROS2_JAZZY).generate_msgdef(msgtype, ros_version=2)
    return text.encode("utf-8")


def channel_for(topic: str, msgtype: str, context, msgdef: str | None = None):
    import foxglove

    schema = foxglove.Schema(name=msgtype, encoding="ros2msg", data=ros2msg_schema(msgtype, msgdef))
    return foxglove.Channel(topic, schema=schema, message_encoding="cdr", context=context)


def _start_server(port: int, name: str, context, listener=None):
    import foxglove

    server = foxglove.start_server(name=name, host=HOST, port=int(port), context=context, server_listener=listener)
    return server


def _listener():
    import foxglove

    class _FirstSubscriber(foxglove.ServerListener):
        """Sets an event when a client subscribes to any channel."""

        def __init__(self):
            self.subscribed = threading.Event()

        def on_subscribe(self, client, channel) -> None:
            self.subscribed.set()

    return _FirstSubscriber()


def _header_stamp_ns(raw: bytes) -> int | None:
    """The header stamp of a CDR message whose first field is a std_msgs/Header (little-endian CDR):
    bytes 4..12 after the encapsulation header are sec (int32) and nanosec (uint32)."""
    if len(raw) >= 12 and raw[1] == 1:  # CDR_LE
        sec = int.from_bytes(raw[4:8], "little", signed=True)
        nsec = int.from_bytes(raw[8:12], "little")
        if 0 <= nsec < 1_000_000_000:
            return sec * 1_000_000_000 + nsec
    return None


HEADER_TYPES = ("sensor_msgs/msg/JointState", "geometry_msgs/msg/WrenchStamped", "diagnostic_msgs/msg/DiagnosticArray")


def serve_bag(bag: str, port: int = PORT, rate: float = 1.0, loop: bool = False, wait_client: bool = False,
              topics=None, log=print, stop: threading.Event | None = None, ready=None) -> int:
    """Serve ``bag``'s messages over the Foxglove WebSocket protocol until the end (or ``stop``);
    return how many messages were logged. ``ready(server)`` is called once the server listens."""
    import foxglove
    from rosbags.rosbag2 import Reader

    if not os.path.isdir(bag):
        raise FileNotFoundError(f"bag {bag!r} is not a rosbag2 directory")
    if rate < 0:
        raise ValueError(f"--rate must be >= 0, got {rate}")
    stop = stop or threading.Event()
    ctx = foxglove.Context()
    listener = _listener()
    sent = 0
    with Reader(bag) as reader:
        conns = [c for c in reader.connections if topics is None or c.topic in topics]
        chans = {c.id: channel_for(c.topic, c.msgtype, ctx, c.msgdef.data if c.msgdef and c.msgdef.data else None)
                 for c in conns}
        server = _start_server(port, f"adbsmc bag {os.path.basename(os.path.abspath(bag))}", ctx, listener)
        try:
            log(f"adbsmc live: serving {bag} on ws://{HOST}:{server.port} ({len(chans)} topics); in Foxglove: "
                f"Open connection → Foxglove WebSocket → ws://{HOST}:{server.port}; layout docs/foxglove_layout.json")
            if ready:
                ready(server)
            if wait_client:
                log("  waiting for a client to subscribe …")
                while not listener.subscribed.wait(0.1):
                    if stop.is_set():
                        return sent
                time.sleep(0.2)  # let the client subscribe to the rest of the channels it wants
            while True:
                t_wall0, t_log0 = time.monotonic(), None
                for conn, t_log, raw in reader.messages(connections=conns):
                    if stop.is_set():
                        return sent
                    if t_log0 is None:
                        t_log0 = t_log
                    if rate > 0:
                        due = t_wall0 + (t_log - t_log0) * 1e-9 / rate
                        delay = due - time.monotonic()
                        if delay > 0:
                            time.sleep(delay)
                    stamp = _header_stamp_ns(raw) if conn.msgtype in HEADER_TYPES else None
                    chans[conn.id].log(bytes(raw), log_time=stamp if stamp is not None else int(t_log))
                    sent += 1
                if not loop:
                    break
            time.sleep(0.5)  # let the last messages go out
        finally:
            server.stop()
    log(f"adbsmc live: {sent} messages served")
    return sent


# -- the relay node (adbsmc run --foxglove) --------------------------------------------------------------

def relay_main(argv=None) -> int:
    """``python -m adbsmc_ros.experiments.live relay [--port P] [--topics /a,/b] [--ros-args ...]``."""
    import foxglove
    import rclpy
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
    from rclpy.utilities import remove_ros_args

    from adbsmc_ros.nodes.recorder_node import DEFAULT_TOPICS

    args_in = remove_ros_args(args=list(sys.argv if argv is None else argv))[1:]
    ap = argparse.ArgumentParser(prog="adbsmc live relay")
    ap.add_argument("--port", type=int, default=PORT)
    ap.add_argument("--topics", default="", help="comma-separated subset of the recorder's topics (default: all)")
    ns = ap.parse_args(args_in)
    wanted = [t for t in ns.topics.split(",") if t] or list(DEFAULT_TOPICS)
    unknown = [t for t in wanted if t not in DEFAULT_TOPICS]
    if unknown:
        print(f"adbsmc live relay: unknown topics {unknown}; known: {', '.join(DEFAULT_TOPICS)}", file=sys.stderr)
        return 2
    rclpy.init(args=sys.argv if argv is None else argv)
    node = rclpy.create_node("foxglove_relay")
    ctx = foxglove.Context()
    qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100, reliability=ReliabilityPolicy.BEST_EFFORT)
    counts = {t: 0 for t in wanted}
    try:
        server = _start_server(ns.port, "adbsmc live", ctx)
    except Exception as exc:  # noqa: BLE001 - a port in use: say so and stop
        print(f"adbsmc live relay: cannot serve on {HOST}:{ns.port}: {exc}", file=sys.stderr)
        node.destroy_node()
        rclpy.shutdown()
        return 1

    clock = [None]  # the last /clock (sim time): the log time of messages without a header, as rosbag2 does

    def make_cb(topic, chan, has_header):
        is_clock = topic == "/clock"

        def cb(raw: bytes) -> None:
            stamp = _header_stamp_ns(raw) if has_header or is_clock else None
            if is_clock and stamp is not None:
                clock[0] = stamp
            if stamp is None:
                stamp = clock[0] if clock[0] is not None else time.time_ns()
            chan.log(bytes(raw), log_time=stamp)
            counts[topic] += 1
        return cb

    import importlib

    subs = []
    for topic in wanted:
        msgtype = DEFAULT_TOPICS[topic]
        pkg, kind, name = msgtype.split("/")
        cls = getattr(importlib.import_module(f"{pkg}.{kind}"), name)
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


# -- CLI ----------------------------------------------------------------------------------------------------

def _cmd(args) -> int:
    topics = [t for t in args.topics.split(",") if t] or None
    try:
        serve_bag(args.bag, args.port, args.rate, args.loop, args.wait_client, topics)
    except (FileNotFoundError, ValueError, OSError, RuntimeError) as exc:
        print(f"adbsmc live: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 0
    return 0


def register(subparsers) -> None:
    p = subparsers.add_parser("live", help="serve a bag over the Foxglove WebSocket protocol (127.0.0.1)",
                              description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("bag", metavar="BAG", help="rosbag2 directory")
    p.add_argument("--port", type=int, default=PORT, help=f"TCP port on 127.0.0.1 (default {PORT}; 0 = any free port)")
    p.add_argument("--rate", type=float, default=1.0, help="playback speed (1 = recorded pace, 0 = as fast as possible)")
    p.add_argument("--loop", action="store_true", help="start over at the end")
    p.add_argument("--wait-client", action="store_true", help="start playing once a client subscribes")
    p.add_argument("--topics", default="", help="comma-separated topics (default: all in the bag)")
    p.set_defaults(func=_cmd)


if __name__ == "__main__":
    if len(sys.argv) >= 2 and sys.argv[1] == "relay":
        sys.exit(relay_main([sys.argv[0], *sys.argv[2:]]))
    sys.exit("usage: python -m adbsmc_ros.experiments.live relay [--port P] [--topics ...] [--ros-args ...]")
