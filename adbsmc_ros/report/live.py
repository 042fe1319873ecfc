"""The live view: the graph's topics, or a bag's, over the Foxglove WebSocket protocol (foxglove-sdk).

* ``adbsmc run --foxglove [--foxglove-port 8765]`` starts the relay node beside the graph
  (:mod:`adbsmc_ros.nodes.foxglove_relay`: the recorder's topics, best effort, forwarded as they came).
* ``adbsmc live BAG [--rate 1] [--loop] [--wait-client]`` serves a recorded bag the same way, paced by
  the messages' log times (``--rate 0``: as fast as possible).

The server binds to 127.0.0.1 only (``--foxglove-host`` does not exist on purpose: to reach it from
another machine, tunnel the port, e.g. ``ssh -L 8765:127.0.0.1:8765 robot-pc``). Foxglove connects
with one click on the link the server prints (Foxglove → "Open connection" → ``ws://127.0.0.1:8765``);
the layout for these topics is ``docs/foxglove_layout.json``. docs/report.md.
"""
from __future__ import annotations

import os
import sys
import threading
import time

from adbsmc_ros.ros.foxglove_io import HEADER_TYPES, HOST, PORT, channel_for, header_stamp_ns, start_server

__all__ = ["command", "serve_bag", "HOST", "PORT"]


def _listener():
    import foxglove

    class _FirstSubscriber(foxglove.ServerListener):
        """Sets an event when a client subscribes to any channel."""

        def __init__(self):
            self.subscribed = threading.Event()

        def on_subscribe(self, client, channel) -> None:
            self.subscribed.set()

    return _FirstSubscriber()


def serve_bag(bag: str, port: int = PORT, rate: float = 1.0, loop: bool = False, wait_client: bool = False,
              topics=None, log=print, stop: threading.Event | None = None, ready=None, backlog: int | None = None,
              hold: bool = False) -> int:
    """Serve ``bag``'s messages over the Foxglove WebSocket protocol until the end (or ``stop``);
    return how many messages were logged. ``ready(server)`` is called once the server listens. ``backlog``:
    messages the server buffers per client before it drops the oldest (default the SDK's 1024; a client
    that must get every message of the bag, however slow it reads, needs at least the bag's count); ``hold``:
    after the last message keep serving until ``stop`` is set (what is still buffered for a slow client goes
    out; without it the server stops 0.5 s after the last message)."""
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
        server = start_server(port, f"adbsmc bag {os.path.basename(os.path.abspath(bag))}", ctx, listener, backlog)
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
                    stamp = header_stamp_ns(raw) if conn.msgtype in HEADER_TYPES else None
                    chans[conn.id].log(bytes(raw), log_time=stamp if stamp is not None else int(t_log))
                    sent += 1
                if not loop:
                    break
            if hold:
                log(f"adbsmc live: end of the bag ({sent} messages); serving until stopped")
                while not stop.wait(0.1):  # the caller says when its client has everything
                    pass
            else:
                time.sleep(0.5)  # let the last messages go out
        finally:
            server.stop()
    log(f"adbsmc live: {sent} messages served")
    return sent


# -- CLI ----------------------------------------------------------------------------------------------------

def command(args) -> int:
    topics = [t for t in args.topics.split(",") if t] or None
    try:
        serve_bag(args.bag, args.port, args.rate, args.loop, args.wait_client, topics)
    except (FileNotFoundError, ValueError, OSError, RuntimeError) as exc:
        print(f"adbsmc live: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 0
    return 0
