"""The recorder's drain policy: when a stopped ``bag_recorder`` has taken all it waits for (no ROS here).

Once a stop is asked, every recorded topic but ``drain_ignore`` must settle: no message for ``drain_quiet``
while a publisher is left, or — once its publishers are gone — a take :data:`GONE_GRACE` after that which
found nothing; at most ``drain_timeout``. Once the steps' topic (``drain_steps_topic``) is gone and settled,
its last stamp is the run's last step, and a topic still published ends as soon as it holds that step
without a publication sequence gap: a stamped topic by its last stamp, a tagged one by its last step tag
(``control_dt``), an *announced* topic (sent on change; :class:`DrainRules` ``announced``: topic -> the
topic whose messages announce each of its messages) once its announcer holds the last step and it holds as
many messages as were announced. While the steps' topic, its publishers gone, has not settled, no topic
ends by ``drain_quiet`` (the last step judges first). docs/nodes.md.

The recorder (:mod:`adbsmc_ros.nodes.recorder_node`) takes, queries the publisher counts and calls
:meth:`DrainPolicy.judge` after every take with a :class:`TopicView` per subscribed topic; the policy
keeps no clock of its own (``now`` is given), so that it is tested on constructed inputs.
"""
from __future__ import annotations

import struct
from dataclasses import dataclass, field
from typing import Mapping

from adbsmc_ros.core.params import Param, ParameterError

__all__ = ["DRAIN_PARAMS", "drain_report", "report_line", "GONE_GRACE", "TopicView", "DrainRules", "Verdict", "DrainPolicy", "parse_announced", "label_marks",
           "carries_label"]

#: a topic whose publishers are gone is done once a take this long after that found nothing for it (what its
#: writer sent is then in our queue: no repair can come from a writer that is gone)
GONE_GRACE = 0.05  # s

#: the recorder's drain parameters (declared by bag_recorder, docs/parameters.md)
DRAIN_PARAMS = (
        Param("drain_timeout", float, 1.0, "s", "on SIGINT/SIGTERM: keep taking queued messages until every "
              "recorded topic (but drain_ignore) has gone quiet, at most this long", lo=0.0, hi=60.0),
        Param("drain_quiet", float, 3.5, "s", "drain: a topic with a publisher left is done after this long without a "
              "message (> Fast DDS's 3 s heartbeat period: what a reliable writer still has for us is announced "
              "within one; a topic whose publishers are gone: once a take 0.05 s after that found nothing)",
              lo=0.05, hi=30.0),
        Param("drain_steps_topic", str, "/joint_states", description="drain: the topic whose stamps are the run's "
              "steps; once its publishers are gone, a topic still published ends as soon as it holds the last "
              "step (docs/nodes.md) instead of after drain_quiet ('': off)"),
        Param("control_dt", float, 0.001, "s", "drain: the step period, to read the step of a tagged message "
              "(commands, disturbances)", lo=0.0, hi=0.1, lo_open=True),
        Param("drain_announced", str, "/mujoco_bridge/disturbance_wrench=/mujoco_bridge/disturbance_torque:wrench",
              description="drain: comma-separated '/topic=/announcer:label': a topic sent on change holds the last "
              "step once its announcer does and it holds as many messages as the announcer's carrying the layout "
              "label (the injector's wrench, announced by its torque's 'wrench'; '': none)"),
        Param("drain_ignore", str, "/diagnostics", description="drain: comma-separated topics not waited for "
              "(status heartbeats their nodes keep publishing after the run; still recorded meanwhile)"),
)

# why a topic is done / still pending (Verdict.why)
DONE_GONE = "gone"  # its publishers are gone and a take GONE_GRACE after that found nothing
DONE_QUIET = "quiet"  # a publisher is left and nothing came for drain_quiet
DONE_LAST_STEP = "last_step"  # it holds the run's last step without a gap
WAIT_GONE_GRACE = "gone_grace"  # gone, but not GONE_GRACE yet since its last message / since gone
WAIT_QUIET = "quiet_window"  # a message less than drain_quiet ago and not (or not yet known) complete
WAIT_STEPS_SETTLING = "steps_settling"  # quiet long enough, but the steps' topic (gone) has not settled


@dataclass(frozen=True)
class TopicView:
    """What the recorder knows of one topic at a turn of the drain.

    ``last_rx``: monotonic time [s] of the last take that got a message (None: none yet); ``gone_since``:
    when its publisher count was first seen 0 during the drain (None: a publisher is left, or not queried);
    ``kind``: "stamped", "clock", "tagged" or None (how its messages carry their time); ``stamp_ns``: its
    last stamp taken (stamped / clock); ``tag``: the step its last message is tagged with (tagged);
    ``gap_free``: no publication sequence gap and one writer; ``count``: messages recorded; ``announced``:
    for an announced topic, how many of its messages its announcer's messages announced."""

    last_rx: float | None = None
    gone_since: float | None = None
    kind: str | None = None
    stamp_ns: int | None = None
    tag: int | None = None
    gap_free: bool = True
    count: int = 0
    announced: int = 0


@dataclass(frozen=True)
class DrainRules:
    """The drain's parameters: ``quiet`` (drain_quiet) [s], ``timeout`` (drain_timeout) [s], ``steps_topic``
    ('' off), ``dt_ns`` (control_dt, to read a step tag) [ns], ``ignore`` (not waited for), ``announced``
    (topic -> its announcing topic), ``gone_grace`` [s]."""

    quiet: float
    timeout: float
    steps_topic: str = ""
    dt_ns: int = 1_000_000
    ignore: frozenset = frozenset()
    announced: Mapping[str, str] = field(default_factory=dict)
    gone_grace: float = GONE_GRACE


@dataclass
class Verdict:
    """One turn's judgement: ``reason`` "quiet" (every waited topic done) or "timeout" (``drain_timeout``
    reached with ``pending`` left) once the drain ends, else None; ``why`` per waited topic (DONE_* or
    WAIT_*); ``complete``: the topics ended by holding the last step so far; ``last_step_ns``: the run's
    last step once the steps' topic has settled."""

    reason: str | None
    pending: list[str]
    why: dict[str, str]
    complete: set[str]
    last_step_ns: int | None
    ignored: frozenset = frozenset()


class DrainPolicy:
    """The drain's decisions, turn by turn (``start``: monotonic time [s] the drain began)."""

    def __init__(self, rules: DrainRules, start: float):
        self.rules = rules
        self.start = start
        self.end = start + rules.timeout
        self.complete: set[str] = set()  # topics ended by holding the last step (kept once seen, as reported)

    def _last(self, v: TopicView) -> float:
        return self.start if v.last_rx is None else max(v.last_rx, self.start)

    def holds_last_step(self, views: Mapping[str, TopicView], name: str, last_ns: int) -> bool:
        """Whether topic ``name`` holds the run's last step (stamped ``last_ns``) with no gap on the way."""
        v = views.get(name)
        if v is None or not v.gap_free:
            return False
        announcer = self.rules.announced.get(name)
        if announcer is not None:
            return announcer in views and self.holds_last_step(views, announcer, last_ns) and v.count >= v.announced
        if v.kind == "stamped":
            return v.stamp_ns is not None and v.stamp_ns >= last_ns
        if v.kind == "tagged":
            return v.tag is not None and v.tag >= round(last_ns / self.rules.dt_ns)
        return False  # any other topic cannot tell (it waits drain_quiet)

    def judge(self, now: float, views: Mapping[str, TopicView]) -> Verdict:
        """Judge every subscribed topic (``views``) at ``now`` (after a take)."""
        r = self.rules
        steps = views.get(r.steps_topic) if r.steps_topic and r.steps_topic not in r.ignore else None
        steps_gone = steps is not None and steps.gone_since is not None
        last_ns = steps.stamp_ns if steps_gone and now - max(self._last(steps), steps.gone_since) >= r.gone_grace \
            else None
        # the steps' publishers are gone but their topic has not settled yet: no topic ends by drain_quiet before
        # it can be judged by the last step (the quiet window must not decide what the step tags can)
        settling = steps_gone and last_ns is None
        pending: list[str] = []
        why: dict[str, str] = {}
        for n, v in views.items():
            if n in r.ignore:
                continue
            last = self._last(v)
            if v.gone_since is not None:
                if now - max(last, v.gone_since) < r.gone_grace:
                    why[n] = WAIT_GONE_GRACE
                else:
                    why[n] = DONE_GONE
            elif now - last < r.quiet or settling:
                if last_ns is not None and self.holds_last_step(views, n, last_ns):
                    self.complete.add(n)
                    why[n] = DONE_LAST_STEP
                else:
                    self.complete.discard(n)
                    why[n] = WAIT_QUIET if now - last < r.quiet else WAIT_STEPS_SETTLING
            else:
                why[n] = DONE_QUIET
            if why[n].startswith(("gone_", "quiet_", "steps_")):
                pending.append(n)
        reason = "quiet" if not pending else "timeout" if now >= self.end else None
        return Verdict(reason, pending, why, set(self.complete), last_ns, r.ignore)


def parse_announced(text: str) -> dict[str, tuple[str, str]]:
    """``drain_announced``: comma-separated ``/topic=/announcer:label`` -> {topic: (announcer, label)}."""
    out: dict[str, tuple[str, str]] = {}
    for entry in (e.strip() for e in text.split(",")):
        if not entry:
            continue
        topic, _, rest = entry.partition("=")
        announcer, _, label = rest.partition(":")
        topic, announcer, label = topic.strip(), announcer.strip(), label.strip()
        if not topic.startswith("/") or not announcer.startswith("/") or not label or topic == announcer:
            raise ParameterError(f"parameter 'drain_announced' has an invalid entry {entry!r} "
                                 "('/topic=/announcing_topic:label', two different topics)")
        out[topic] = (announcer, label)
    return out


def label_marks(label: str) -> tuple[bytes, bytes]:
    """The CDR string ``label`` (length with its NUL, little and big endian): how a layout label looks raw."""
    body = label.encode() + b"\x00"
    return struct.pack("<I", len(body)) + body, struct.pack(">I", len(body)) + body


def carries_label(raw: bytes, marks: tuple[bytes, bytes]) -> bool:
    """A multi-array message whose layout holds the label (its CDR string lies in the layout, before the data)."""
    head = raw[:128]
    return marks[0] in head or marks[1] in head


def drain_report(verdict: Verdict, start: float, now: float, before: Mapping[str, int], counts: Mapping[str, int],
                 last_rx: Mapping[str, float], topics: list[str], gone: list[str], quiet: float) -> dict:
    """``adbsmc.drain``: messages taken per topic, how long, why it ended, what was still arriving."""
    taken = {n: counts.get(n, 0) - before.get(n, 0) for n in counts}
    return {
        "reason": verdict.reason, "before": dict(before), "seconds": round(now - start, 3), "taken": taken,
        "taken_total": sum(taken.values()),
        "last_message_s": {n: round(last_rx[n] - start, 3) for n in topics if last_rx.get(n, start) > start},
        "publishers_gone": sorted(gone), "complete_at_last_step": sorted(verdict.complete),
        "still_arriving": sorted(n for n in topics if now - last_rx.get(n, -1e9) < quiet),
        "pending_at_timeout": [] if verdict.reason == "quiet" else sorted(verdict.pending),
        "ignored": sorted(verdict.ignored)}


def report_line(r: dict, timeout: float, lost_total: int) -> str:
    """The recorder's one log line on the drain."""
    return (f"drain: took {r['taken_total']} messages in {r['seconds']:.2f} s; ended: "
            + ("every run topic quiet, without publishers"
               + (f" or holding the last step ({', '.join(r['complete_at_last_step'])})"
                  if r["complete_at_last_step"] else "") if r["reason"] == "quiet" else
               f"drain_timeout {timeout:g} s with {', '.join(r['pending_at_timeout'])} still arriving")
            + (f"; still arriving (not waited for): {', '.join(r['still_arriving'])}" if r["still_arriving"] else "")
            + f"; lost before a take: {lost_total}")
