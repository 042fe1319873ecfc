"""The QoS of what a bridge's loop publishes (states, truth, /clock, the loop's /diagnostics): one place
for both bridges, chosen so that a subscriber's lag can never block or stall the loop.

* ``realtime`` (the simulator's 1 kHz loop and the robot-paced ``fci_bridge``): BEST_EFFORT, KEEP_LAST 1 —
  one non-blocking send per matched reader, nothing handed to Fast DDS's busy-retrying sender thread; a
  lagging reader loses samples. Every reader must subscribe best effort (``adbsmc run`` tells the
  recorder and the injector so).
* ``lockstep``: RELIABLE, KEEP_LAST 10000 — the loop waits for its controller by design, and the bag must
  be complete: the history outlasts one 3 s heartbeat at the fastest lockstep rate.

Why, and what was measured: docs/ros_graph.md, "QoS of the loop".
"""
from __future__ import annotations

__all__ = ["LOOP_TIMINGS", "LOOP_DEPTH_LOCKSTEP", "loop_publication_qos", "loop_qos_text"]

LOOP_TIMINGS = ("lockstep", "realtime")
#: KEEP_LAST depth of the loop's RELIABLE writers in lockstep (10 s at 1 kHz; > one 3 s heartbeat at 2 kHz)
LOOP_DEPTH_LOCKSTEP = 10000


def loop_publication_qos(timing: str):
    """The rclpy QoSProfile of the loop's publications in ``timing`` (``lockstep`` | ``realtime``)."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    if timing == "lockstep":
        return QoSProfile(depth=LOOP_DEPTH_LOCKSTEP, reliability=ReliabilityPolicy.RELIABLE,
                          history=HistoryPolicy.KEEP_LAST, durability=DurabilityPolicy.VOLATILE)
    if timing == "realtime":
        return QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT, history=HistoryPolicy.KEEP_LAST,
                          durability=DurabilityPolicy.VOLATILE)
    raise ValueError(f"timing must be one of {LOOP_TIMINGS}, got {timing!r}")


def loop_qos_text(timing: str) -> str:
    """The same, in words (logs, docs)."""
    return ("RELIABLE, KEEP_LAST %d" % LOOP_DEPTH_LOCKSTEP) if timing == "lockstep" else "BEST_EFFORT, KEEP_LAST 1"
