"""``bag_recorder``: records the closed loop into a rosbag2 MCAP bag (metadata v9, as Jazzy writes it) with ``rosbags``.

Every topic needed to recompute metrics and plots (``topics`` adds others, typed or discovered), taken as
raw CDR in batches (every queued sample of every topic each ``take_period``, not one wake-up per message)
and written without decoding in reception order, logged in ROS time at reception like ``ros2 bag
record``; byte-identical repeats of a timed message skipped (counted); samples lost before the take
counted from the publication sequence numbers; the offered QoS kept in the metadata; written
incrementally (a chunk every ``flush_period`` ≤ 1 s). Promises: SIGINT/SIGTERM ends it cleanly after draining what DDS still
holds for the run's topics (:func:`drain`, judged by the topics, not by /diagnostics: the policy is
:mod:`adbsmc_ros.nodes.recorder_drain`); a full disk is one
error naming the path (exit 4), never a traceback. The default topics, log time, repeats, repairs and
the drain: docs/nodes.md. Why ~630 lines: the take, the write and the loss accounting work on one set of
readers and one writer (the drain's decisions are apart: :mod:`adbsmc_ros.nodes.recorder_drain`).
"""
from __future__ import annotations

from adbsmc_ros.ros.shutdown import STOP  # first: SIGINT/SIGTERM only set the stop flag from here on

import json
import os
import shutil
import struct
import sys
import time


from adbsmc_ros.core.params import Param, ParameterError, Schema
from adbsmc_ros.ros.params import declare_schema
from adbsmc_ros.ros.node_main import help_text, node_main
from adbsmc_ros.ros.rt import RT_PARAMS, apply_realtime_params
from adbsmc_ros.fci.step_tag import read_tag
from adbsmc_ros.ros.bag_io import close_as_jazzy, to_rosbags, write_batch
from adbsmc_ros.nodes.recorder_drain import (DRAIN_PARAMS, DrainPolicy, DrainRules, TopicView, carries_label,
                                             drain_report, label_marks, parse_announced, report_line)

__all__ = ["RECORDER_SCHEMA", "DEFAULT_TOPICS", "to_rosbags", "close_as_jazzy", "main"]

NODE_NAME = "bag_recorder"
#: the node that owns the subscriptions: never added to an executor, so no message wakes the recorder;
#: :meth:`Recorder.take` takes what DDS queued for them
TAKE_NODE_NAME = NODE_NAME + "_take"
#: the depth check: the fastest topic of the loop (1 kHz states) and how many take periods late a take may be
RATE_BOUND = 1000.0  # Hz
TAKE_MARGIN = 10

#: topic -> message type of the closed loop (the defaults of the four nodes)
DEFAULT_TOPICS = {
    "/joint_states": "sensor_msgs/msg/JointState",
    "/effort_controller/commands": "std_msgs/msg/Float64MultiArray",
    "/adbsmc_controller/reference": "sensor_msgs/msg/JointState",
    "/adbsmc_controller/internals": "sensor_msgs/msg/JointState",
    "/adbsmc_controller/virtual_disturbance": "std_msgs/msg/Float64MultiArray",
    "/mujoco_bridge/disturbance_torque": "std_msgs/msg/Float64MultiArray",
    "/mujoco_bridge/disturbance_wrench": "geometry_msgs/msg/WrenchStamped",
    "/mujoco_bridge/external_torque_truth": "sensor_msgs/msg/JointState",
    "/diagnostics": "diagnostic_msgs/msg/DiagnosticArray",
    "/clock": "rosgraph_msgs/msg/Clock",
}

RECORDER_SCHEMA = Schema(
    NODE_NAME,
    (
        Param("path", str, "", description="bag directory to create (must not exist)"),
        Param("topics", str, ",".join(DEFAULT_TOPICS),
              description="comma-separated topics to record: '/name' (known or discovered type) or "
                          "'/name=pkg/msg/Type'"),
        Param("best_effort_topics", str, "", description="comma-separated topics subscribed best effort"),
        Param("depth", int, 10000, "", "KEEP_LAST depth of every subscription: what DDS holds between two takes; "
              "must be ≥ 1 kHz × take_period × 10 (a 1 kHz topic, a take ten periods late, checked at start-up)",
              lo=1, hi=1_000_000),
        Param("take_period", float, 0.02, "s", "take every queued sample of every topic this often (wall): the "
              "recorder wakes at this rate, not per message (depth ≥ 1 kHz × take_period × 10)", lo=0.005, hi=0.1),
        Param("flush_period", float, 1.0, "s", "close the pending chunk and flush to disk this often (wall): what a "
              "killed recorder loses (at most 1 s, docs/safety.md)", lo=0.05, hi=1.0),
        *DRAIN_PARAMS,
        Param("progress_period", float, 1.0, "s", "log 'progress: sim time … s' from /clock this often (wall; "
              "0: never)", lo=0.0),
        *RT_PARAMS,
    ),
)


def _time_kind(typestore, typename: str) -> str | None:
    """How a message of this type carries its time: "stamped", "clock", "tagged" (a multi-array that may
    carry a step tag), or None."""
    if typename == "rosgraph_msgs/msg/Clock":
        return "clock"
    if typename == "std_msgs/msg/Float64MultiArray":
        return "tagged"
    fields = typestore.fielddefs[typename][1]
    if fields and fields[0][0] == "header" and fields[0][1][1] == "std_msgs/msg/Header":
        return "stamped"
    return None


def _py_type(typename: str):
    import importlib

    pkg, kind, name = typename.split("/")
    return getattr(importlib.import_module(f"{pkg}.{kind}"), name)


class Recorder:
    def __init__(self):
        from rclpy.node import Node
        from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
        from rosbags.rosbag2 import StoragePlugin, Writer
        from rosbags.typesys import Stores, get_typestore

        node = self.node = Node(NODE_NAME)
        self.p, _ = declare_schema(node, RECORDER_SCHEMA)
        p = self.p
        self.realtime = apply_realtime_params(p, node.get_logger())
        if not p.path:
            raise ParameterError("parameter 'path' (the bag directory to create) is required")
        if os.path.exists(p.path):
            raise ParameterError(f"parameter 'path' = {p.path!r} exists; a bag is never overwritten")
        self.typestore = get_typestore(Stores.ROS2_JAZZY)
        self.wanted: dict[str, str | None] = {}
        for entry in (e.strip() for e in p.topics.split(",")):
            if not entry:
                continue
            name, _, typ = entry.partition("=")
            name = name.strip()
            if not name.startswith("/") or " " in name:
                raise ParameterError(f"parameter 'topics' has an invalid entry {entry!r} (absolute topic name, "
                                     "optionally '=pkg/msg/Type')")
            typ = typ.strip() or DEFAULT_TOPICS.get(name)
            if typ is not None:
                self._check_type(typ, entry)
            self.wanted[name] = typ
        self.announcing = {}  # announcing topic -> [(announced topic, the label's CDR marks)]
        for topic, (announcer, label) in parse_announced(p.drain_announced).items():
            self.announcing.setdefault(announcer, []).append((topic, label_marks(label)))
        self.best_effort = {t.strip() for t in p.best_effort_topics.split(",") if t.strip()}
        if p.depth < RATE_BOUND * p.take_period * TAKE_MARGIN:
            raise ParameterError(f"parameter 'depth' = {p.depth} cannot hold what a {RATE_BOUND:g} Hz topic publishes in "
                                 f"{TAKE_MARGIN} take periods of {p.take_period:g} s (need ≥ "
                                 f"{RATE_BOUND * p.take_period * TAKE_MARGIN:.0f}; or a shorter take_period)")
        self._qos_rel = QoSProfile(depth=p.depth, reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST)
        self._qos_be = QoSProfile(depth=p.depth, reliability=ReliabilityPolicy.BEST_EFFORT, history=HistoryPolicy.KEEP_LAST)
        parent = os.path.dirname(os.path.abspath(p.path))
        os.makedirs(parent, exist_ok=True)
        self.writer = None
        writer = Writer(p.path, version=9, storage_plugin=StoragePlugin.MCAP)
        try:
            writer.open()
        except OSError as exc:  # a full or read-only disk: a clear start-up error naming the path (exit 2)
            shutil.rmtree(p.path, ignore_errors=True)
            raise ParameterError(f"parameter 'path' = {p.path!r}: the bag cannot be created: {exc}") from None
        except BaseException:
            shutil.rmtree(p.path, ignore_errors=True)
            raise
        self.writer = writer
        try:
            self._start(node)
        except BaseException:
            self.abort()
            raise

    def _start(self, node) -> None:
        from rclpy.node import Node
        from rclpy.parameter import Parameter

        # the subscriptions' node: global arguments (remaps) apply, but no sim time (its TimeSource would
        # subscribe /clock for nothing), no parameter services, no rosout
        self.take_node = Node(TAKE_NODE_NAME, namespace=node.get_namespace(), start_parameter_services=False,
                              enable_rosout=False,
                              parameter_overrides=[Parameter("use_sim_time", Parameter.Type.BOOL, False)])
        self._pending: list = []  # (received ns, topic, raw) taken after a batch's cut: written with the next
        self._out: list = []  # (connection, log time, raw) of the batch being written
        self.lost: dict[str, int] = {}  # topic -> publication sequence numbers skipped (lost before the take)
        self.seq_unchecked: set[str] = set()  # topics with more than one writer: gaps not judged
        self._seq: dict[str, int] = {}
        self.queue_full: dict[str, int] = {}  # topic -> takes that found its queue full (depth samples)
        self.last_stamp_ns: dict[str, int] = {}  # stamped topic / clock -> its last stamp taken [ns]
        self.last_tag: dict[str, int] = {}  # tagged topic -> the step its last message taken is tagged with
        self.announced: dict[str, int] = {}  # announced topic -> its announcer's messages taken carrying the label
        self.conns = {}
        self.subs = {}
        self.repeats: dict[str, int] = {}
        self._last_raw: dict[str, bytes] = {}
        self._timed: dict[str, str] = {}  # topic -> "stamped" | "clock" | "tagged" (repeat-skippable)
        self.use_sim_time = bool(node.get_parameter("use_sim_time").value)
        self.sim_ns = 0  # last /clock received [ns] (log time with sim time)
        self.counts: dict[str, int] = {}
        self.repaired = 0
        self.dropped = 0
        self._valid_sizes: dict[str, set[int]] = {}
        self.matched: set[str] = set()  # topics that had a publisher once ("publisher matched on" logged)
        self.unmatched: set[str] = set()  # of those, the ones whose publishers are gone ("no publisher left on")
        self.skipped: dict[str, str] = {}  # discovered topics whose type cannot be recorded
        self.last_clock = None
        self.last_rx: dict[str, float] = {}  # topic -> monotonic time of the last take that got one (the drain's)
        self.drain_report: dict | None = None
        self.write_error: str | None = None  # set when the bag could not be written (write_failed)
        self.log = node.get_logger()
        for name, typ in self.wanted.items():
            if typ is not None:
                self._subscribe(name, typ)
        if self.use_sim_time and "/clock" in self.subs:
            # our reliable /clock subscription is the log clock (take): the node's TimeSource would take
            # every tick a second time (best effort) for nothing — switching it off drops that subscription
            from rclpy.parameter import Parameter

            node.set_parameters([Parameter("use_sim_time", Parameter.Type.BOOL, False)])
        self.log.info(f"ready: recording {len(self.wanted)} topics into {self.p.path}")

    def _check_type(self, typ: str, entry: str) -> None:
        if typ not in self.typestore.types:
            raise ParameterError(f"parameter 'topics': type {typ!r} of {entry!r} is not a ROS 2 Jazzy message type "
                                 "known to rosbags")
        try:
            _py_type(typ)
        except Exception:
            raise ParameterError(f"parameter 'topics': message type {typ!r} of {entry!r} is not installed") from None

    def _subscribe(self, name: str, typ: str) -> None:
        pytype = _py_type(typ)
        self.conns[name] = None  # added at the first message, with the offered QoS of its publishers
        self.counts[name] = 0
        self.repeats[name] = 0
        self._timed[name] = _time_kind(self.typestore, typ)
        self._valid_sizes[name] = set()
        self.lost[name] = 0
        self.queue_full[name] = 0
        qos = self._qos_be if name in self.best_effort else self._qos_rel
        # the callback never runs (the take node is not spun): take() takes the samples
        self.subs[name] = (self.take_node.create_subscription(pytype, name, _never_called, qos, raw=True), pytype, typ)

    def discover(self) -> None:
        """Subscribe to wanted topics without a type once they appear; log first publisher matches."""
        pending = [n for n in self.wanted if n not in self.subs and n not in self.skipped]
        if pending:
            graph = dict(self.node.get_topic_names_and_types())
            for name in pending:
                types = graph.get(name)
                if not types:
                    continue
                try:
                    self._check_type(types[0], name)
                    self._subscribe(name, types[0])
                except Exception as exc:  # never end the recording for one topic
                    self.skipped[name] = types[0]
                    self.conns.pop(name, None)
                    self.subs.pop(name, None)
                    self.log.warning(f"topic {name} ({types[0]}) not recorded: {exc}")
                    continue
                self.wanted[name] = types[0]
        for name, (sub, _, _) in self.subs.items():
            count = sub.get_publisher_count()  # the reader's own matched writers (not the graph cache)
            if count > 1:  # more than one writer: their sequence numbers interleave, gaps are not losses
                self.seq_unchecked.add(name)
            if name not in self.matched and count > 0:
                self.matched.add(name)
                self.log.info(f"publisher matched on {name}")
            # the event a stop can wait for (the drain judges the other topics by the steps' topic once it is gone)
            if count == 0 and name in self.matched and name not in self.unmatched:
                self.unmatched.add(name)
                self.log.info(f"no publisher left on {name}")
            elif count > 0:
                self.unmatched.discard(name)

    def take(self, final: bool = False) -> int:
        """Take every queued sample of every topic and write them in reception order; return how many.

        The batch is cut at the wall time it started (DDS's reception stamps are wall time): a sample received
        while the topics are being taken waits for the next batch, so that the bag's messages stay in reception
        order across topics and batches (``final``: no cut, everything is written). Per topic, a gap in the
        publication sequence numbers of its one writer is a sample lost before the take (counted in ``lost``)."""
        cut = None if final else time.time_ns()
        batch = self._pending
        self._pending = []
        depth = self.p.depth
        taken_at = time.monotonic()
        for name, (sub, _, _) in self.subs.items():
            handle, mtype = sub.handle, sub.msg_type
            n = 0
            last = self._seq.get(name)
            with handle:
                while True:
                    got = handle.take_message(mtype, True)
                    if got is None:
                        break
                    raw, info = got
                    n += 1
                    seq = info.get("publication_sequence_number")
                    if seq is None:
                        self.seq_unchecked.add(name)
                    elif last is not None:
                        if seq > last + 1:
                            self.lost[name] += seq - last - 1
                        elif seq <= last:  # another writer (or a restarted one): gaps cannot be judged
                            self.seq_unchecked.add(name)
                    last = seq
                    batch.append((info.get("received_timestamp") or time.time_ns(), name, raw))
            if n:
                self._seq[name] = last
                self.last_rx[name] = taken_at
                kind = self._timed[name]
                if kind in ("stamped", "clock") and len(raw) >= 12:  # header.stamp / clock first
                    sec, nsec = struct.unpack_from("<iI" if raw[1] == 1 else ">iI", raw, 4)
                    self.last_stamp_ns[name] = sec * 1_000_000_000 + nsec
                elif kind == "tagged":  # (one decode per topic and take: the last message's tag)
                    try:
                        tag = read_tag(self.typestore.deserialize_cdr(raw, self.subs[name][2]).layout)
                    except Exception:  # noqa: BLE001 - not decodable: no tag (the repair path records it)
                        tag = None
                    if tag is not None:
                        self.last_tag[name] = tag
                if n >= depth:  # the queue was full: older samples may have been replaced (the gaps say)
                    self.queue_full[name] += 1
        if not batch:
            return 0
        batch.sort(key=_received)
        if cut is not None and batch[-1][0] > cut:
            import bisect

            i = bisect.bisect_right(batch, cut, key=_received)
            batch, self._pending = batch[:i], batch[i:]
        sim = self.use_sim_time
        clock = "/clock" in self.subs
        for received, name, raw in batch:
            if name == "/clock" and len(raw) >= 12:
                sec, nsec = struct.unpack_from("<iI" if raw[1] == 1 else ">iI", raw, 4)  # CDR header, then Time
                self.sim_ns = max(self.sim_ns, sec * 1_000_000_000 + nsec)
            # log time: ROS time at reception (sim time: the last /clock received before it)
            t = received if not sim else self.sim_ns if clock else self.node.get_clock().now().nanoseconds
            self._record(name, raw, t)
        out, self._out = self._out, []
        write_batch(self.writer, out)
        return len(batch)

    def lost_report(self) -> dict:
        """Samples lost before the take, per topic with one writer (publication sequence gaps); the rest."""
        return {"lost": {n: v for n, v in self.lost.items() if n not in self.seq_unchecked},
                "lost_total": sum(v for n, v in self.lost.items() if n not in self.seq_unchecked),
                "unchecked": sorted(self.seq_unchecked & set(self.subs)),
                "queue_full_takes": {n: v for n, v in self.queue_full.items() if v},
                # the last stamp taken per stamped topic and /clock: a tail DDS never delivered (its writer gone
                # before a repair) leaves no gap, but its topic ends before the others
                "last_stamp_s": {n: v * 1e-9 for n, v in self.last_stamp_ns.items()}}

    def _offered_qos(self, name: str) -> list:
        """The QoS profiles the publishers of ``name`` offer, as rosbags Qos (rosbag2's offered_qos_profiles)."""
        from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime

        def dur(d):
            ns = int(d.nanoseconds)
            return QosTime(ns // 1_000_000_000, ns % 1_000_000_000)

        out = []
        try:
            infos = self.node.get_publishers_info_by_topic(name)
        except Exception:  # the graph query failed: record without QoS rather than not at all
            return out
        for info in infos:
            q = info.qos_profile
            out.append(Qos(QosHistory(int(q.history)), int(q.depth), QosReliability(int(q.reliability)),
                           QosDurability(int(q.durability)), dur(q.deadline), dur(q.lifespan),
                           QosLiveliness(int(q.liveliness)), dur(q.liveliness_lease_duration),
                           bool(q.avoid_ros_namespace_conventions)))
        return out

    def _connection(self, name: str):
        conn = self.conns.get(name)
        if conn is None:
            typ = self.subs[name][2]
            conn = self.conns[name] = self.writer.add_connection(name, typ, typestore=self.typestore,
                                                                 offered_qos_profiles=self._offered_qos(name))
        return conn

    def _is_repeat(self, name: str, raw: bytes) -> bool:
        """A byte-identical repeat of the last message on a topic whose messages carry their time."""
        kind = self._timed.get(name)
        if kind is None or self._last_raw.get(name) != raw:
            return False
        if kind == "tagged":
            msg = self.typestore.deserialize_cdr(raw, self.subs[name][2])
            return read_tag(msg.layout) is not None
        return True

    def _record(self, name: str, raw: bytes, t: int) -> None:
        """Write one taken sample at log time ``t`` [ns] (unless a repeat; repaired if rosbags cannot read it)."""
        if self._is_repeat(name, raw):
            self.repeats[name] += 1
            return
        self._last_raw[name] = raw
        for topic, marks in self.announcing.get(name, ()):
            if carries_label(raw, marks):
                self.announced[topic] = self.announced.get(topic, 0) + 1
        size = len(raw)
        sizes = self._valid_sizes[name]
        if size not in sizes:
            _, pytype, typ = self.subs[name]
            try:
                self.typestore.deserialize_cdr(raw, typ)
                if len(sizes) < 64:
                    sizes.add(size)
            except Exception:
                try:
                    from rclpy.serialization import deserialize_message

                    msg = deserialize_message(raw, pytype)
                    raw = self.typestore.serialize_cdr(to_rosbags(self.typestore, msg, typ), typ)
                    self.repaired += 1
                except Exception as exc:  # never stop recording for one bad message
                    self.dropped += 1
                    self.log.warning(f"message on {name} dropped: {exc}", throttle_duration_sec=1.0)
                    return
        self._out.append((self._connection(name), t, raw))  # written by take() after the batch
        self.counts[name] += 1
        if name == "/clock":
            self.last_clock = raw

    def progress(self) -> None:
        raw = self.last_clock
        if raw is None or len(raw) < 12:
            return
        sec, nsec = struct.unpack_from("<iI" if raw[1] == 1 else ">iI", raw, 4)  # CDR header, then Time
        self.log.info(f"progress: sim time {sec + nsec * 1e-9:.3f} s, {sum(self.counts.values())} messages")

    def flush(self) -> None:
        storage = getattr(self.writer, "storage", None)
        chunk = getattr(storage, "chunk", None)
        if chunk is not None and hasattr(storage, "close_chunk") and chunk.bio.tell():
            storage.close_chunk()
            storage.bio.flush()

    def close(self) -> None:
        if self.writer is not None:
            for name in self.subs:  # topics that never got a message are listed too (count 0)
                self._connection(name)
            self.writer.set_custom_data("adbsmc.repeats_skipped", json.dumps(self.repeats, sort_keys=True))
            self.writer.set_custom_data("adbsmc.lost", json.dumps(self.lost_report(), sort_keys=True))
            if self.drain_report is not None:
                self.writer.set_custom_data("adbsmc.drain", json.dumps(self.drain_report, sort_keys=True))
            close_as_jazzy(self.writer)
            self.writer = None

    def abort(self) -> None:
        """Start-up failed after the bag was opened: close it and remove the half-written bag."""
        writer, self.writer = self.writer, None
        try:
            if writer is not None:
                writer.close()
        except Exception:
            pass
        shutil.rmtree(self.p.path, ignore_errors=True)  # it did not exist before (checked above)
        take_node = getattr(self, "take_node", None)
        if take_node is not None:
            take_node.destroy_node()
            self.take_node = None


def _never_called(msg) -> None:  # pragma: no cover - the take node is never spun
    raise AssertionError("bag_recorder: a subscription callback ran (its node must not be in an executor)")


def _received(item) -> int:
    return item[0]


#: exit code when the bag could not be written (a full disk, a read-only file system, a removed directory)
EXIT_WRITE_FAILED = 4


def _loop(rec: Recorder, executor) -> int:
    flush_every = rec.p.flush_period
    next_flush = time.monotonic() + flush_every
    next_discover = 0.0
    progress_every = rec.p.progress_period
    next_progress = time.monotonic() + progress_every
    take_every = rec.p.take_period
    next_take = time.monotonic() + take_every
    try:
        while not STOP.requested:  # SIGINT/SIGTERM (adbsmc_ros/ros/shutdown.py): drain, then close the bag
            # the executor has only the node's services (no subscription): it sleeps until the next take
            executor.spin_once(timeout_sec=max(0.0, next_take - time.monotonic()))
            if STOP.requested:  # a stop asked while waiting: everything left is the drain's (and in its report)
                break
            now = time.monotonic()
            if now >= next_take:
                rec.take()
                next_take += take_every
                if next_take <= now:  # a late take: the next one a full period on, not at once
                    next_take = now + take_every
            if progress_every > 0 and now >= next_progress:
                rec.progress()
                next_progress = now + progress_every
            if now >= next_discover:
                rec.discover()
                next_discover = now + 0.1
            if now >= next_flush:
                rec.flush()
                next_flush = now + flush_every
        drain(rec, executor)
    except OSError as exc:  # the bag cannot be written: say so once, keep what reached the disk, exit 4
        return write_failed(rec, exc)
    return 0


def write_failed(rec: Recorder, exc: OSError) -> int:
    """The bag cannot be written (``exc``): one clear error naming the path, no more writing (what was flushed
    stays readable: an unclosed bag, adbsmc_ros/report/bags.py), exit :data:`EXIT_WRITE_FAILED`."""
    rec.write_error = f"cannot write the bag {rec.p.path}: {exc.strerror or exc} (errno {exc.errno})"
    clock = rec.last_clock
    t = ""
    if clock is not None and len(clock) >= 12:
        sec, nsec = struct.unpack_from("<iI" if clock[1] == 1 else ">iI", clock, 4)
        t = f" (sim time {sec + nsec * 1e-9:.3f} s received)"
    print(f"{NODE_NAME}: error: {rec.write_error}{t}; recording stopped — the bag holds what was flushed before, "
          "readable as an unclosed bag", file=sys.stderr, flush=True)
    return EXIT_WRITE_FAILED


def drain(rec: Recorder, executor) -> dict:
    """Take what DDS still holds for the run's topics every ``take_period`` until the drain policy
    (:mod:`adbsmc_ros.nodes.recorder_drain`, docs/nodes.md) ends it, then return (the bag is closed after). The
    report is logged and written to the bag's custom data (``adbsmc.drain``)."""
    p = rec.p
    ignore = frozenset(t.strip() for t in p.drain_ignore.split(",") if t.strip())
    start = time.monotonic()
    steps = p.drain_steps_topic if p.drain_steps_topic in rec.subs else ""
    announced = {t: a for t, (a, _) in parse_announced(p.drain_announced).items()}
    policy = DrainPolicy(DrainRules(p.drain_quiet, p.drain_timeout, steps, max(1, round(p.control_dt * 1e9)),
                                    ignore, announced), start)
    before = dict(rec.counts)
    waited = [n for n in rec.subs if n not in ignore]
    gone_at: dict[str, float] = {}  # topic -> when its publisher count was first seen 0 (forgotten if one comes)
    next_graph = 0.0
    while True:
        now = time.monotonic()
        if now >= next_graph:  # publisher counts are a graph query: not on every turn
            for n in waited:
                if n in rec.subs and rec.subs[n][0].get_publisher_count() == 0:
                    gone_at.setdefault(n, now)
                else:
                    gone_at.pop(n, None)
            next_graph = now + 0.05
        rec.take()  # after the graph query: a topic seen gone is judged by a take that came after it
        verdict = policy.judge(time.monotonic(), _views(rec, gone_at))
        if verdict.reason is not None:
            break
        executor.spin_once(timeout_sec=p.take_period)
    rec.take(final=True)  # what came since the last cut (and the samples held back by it)
    rec.drain_report = drain_report(verdict, start, time.monotonic(), before, rec.counts, rec.last_rx, list(rec.subs),
                                    sorted(gone_at), p.drain_quiet)
    rec.log.info(report_line(rec.drain_report, p.drain_timeout, rec.lost_report()["lost_total"]))
    return rec.drain_report


def _views(rec: Recorder, gone_at: dict[str, float]) -> dict[str, TopicView]:
    """What the drain policy judges, per subscribed topic (its last take, publishers, last step, gaps)."""
    kinds = rec._timed
    return {n: TopicView(rec.last_rx.get(n), gone_at.get(n), kinds.get(n),
                         rec.last_stamp_ns.get(n) if kinds.get(n) in ("stamped", "clock") else None,
                         rec.last_tag.get(n) if kinds.get(n) == "tagged" else None,
                         not rec.lost.get(n) and n not in rec.seq_unchecked, rec.counts.get(n, 0),
                         rec.announced.get(n, 0)) for n in rec.subs}


def _finish(rec: Recorder) -> None:
    try:
        _finish_bag(rec)
    finally:
        take_node = getattr(rec, "take_node", None)
        if take_node is not None:
            take_node.destroy_node()


def _finish_bag(rec: Recorder) -> None:
    if rec.write_error is not None:  # the disk refused: closing would only fail again
        rec.writer = None
        print(f"{NODE_NAME}: the bag {rec.p.path} was not closed ({rec.write_error})", flush=True)
        return
    try:
        rec.close()
    except OSError as exc:  # the summary or metadata.yaml did not fit: the bag stays readable, unclosed
        write_failed(rec, exc)
        rec.writer = None
        return
    total = sum(rec.counts.values())
    per = ", ".join(f"{k} {v}" for k, v in rec.counts.items())
    reps = {k: v for k, v in rec.repeats.items() if v}
    if reps:
        per += "; repeats skipped: " + ", ".join(f"{k} {v}" for k, v in reps.items())
    skipped = f"; not recorded (type unknown): {', '.join(rec.skipped)}" if rec.skipped else ""
    lost = rec.lost_report()
    lost_text = f"lost {lost['lost_total']} (publication sequence gaps" + (
        f"; not judged, several writers: {', '.join(lost['unchecked'])})" if lost["unchecked"] else ")")
    if lost["lost_total"]:
        lost_text += ": " + ", ".join(f"{k} {v}" for k, v in lost["lost"].items() if v)
    print(f"{NODE_NAME}: wrote {total} messages to {rec.p.path} ({per}); repaired {rec.repaired}, dropped "
          f"{rec.dropped}, {lost_text}{skipped}", flush=True)


def parameter_rows() -> list[tuple[str, Param, bool]]:
    """(declared name, Param, settable at runtime) of every parameter the node declares (none at runtime)."""
    return [(p.name, p, False) for p in RECORDER_SCHEMA.params]


def _help() -> str:
    return help_text(NODE_NAME, __doc__, parameter_rows())


def main(argv=None) -> int:
    return node_main(NODE_NAME, argv, _help, Recorder, _loop, _finish)


if __name__ == "__main__":
    sys.exit(main())
