"""The QoS of what a bridge's loop publishes (states, truth, /clock, the loop's /diagnostics): one place
for both bridges, chosen so that a subscriber's lag can never block or stall the loop.

* ``realtime`` (the simulator's 1 kHz loop, and the robot-paced ``fci_bridge``): BEST_EFFORT,
  KEEP_LAST 1, VOLATILE. Fast DDS then uses its pure synchronous flow controller: a publication is one
  non-blocking send per matched reader and nothing else — no history kept for repairs, no hand-off to
  the participant's asynchronous sender thread (``dds.asyn``), no lock shared with it. A reader that
  lags loses samples, like a logger behind FCI's UDP. Readers must subscribe best effort (a reliable
  reader does not match); ``adbsmc run`` tells the recorder so (``best_effort_topics``).
* ``lockstep``: RELIABLE, KEEP_LAST 10000 — the loop waits for its controller by design, and the bag of a
  lockstep run must be complete: a sample a lagging recorder missed is repaired only after the writer's
  next heartbeat (Fast DDS: every 3 s), so the history must outlast that at the fastest lockstep rate
  (~2000 steps/s: 6000 samples; 1000 lost a burst of 94 states in a 2 min soak at ~330 steps/s).

Why (measured, docs/ros_graph.md "QoS of the loop"): a RELIABLE writer hands samples it cannot deliver
at once (a reader's full transport queue, a retransmission a reader asked for) to ``dds.asyn``, whose
loop retries without sleeping; at SCHED_FIFO on the loop's CPU that thread starved the loop forever.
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
