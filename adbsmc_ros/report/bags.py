"""Read a closed-loop bag back into a :class:`~adbsmc_ros.core.results.RunResult` (:func:`read_run`).

Bags of ``bag_recorder`` and of ``ros2 bag record`` (MCAP or sqlite3, metadata v8/v9): the states and the
controller's reference are required (joined on equal stamps, else interpolated; the reference recomputed
from run.json when absent), internals, commands and the truth optional. A CDR buffer rosbags rejects is
decoded with rclpy; a bag never closed (killed recorder, full disk: no metadata, an MCAP without summary)
is read from its complete chunks with a warning (:func:`open_bag`), never modified. Topics, alignment and
time: docs/commands.md.
"""
from __future__ import annotations

import json
import os
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

from adbsmc_ros.core.results import RunResult
from adbsmc_ros.fci.step_tag import U32
from adbsmc_ros.fci.step_tag import read_tag

__all__ = ["read_run", "read_topics", "open_bag", "UnclosedBag", "DEFAULTS", "BagError"]

DEFAULTS = {
    "state_topic": "/joint_states",
    "reference_topic": "/adbsmc_controller/reference",
    "internals_topic": "/adbsmc_controller/internals",
    "command_topic": "/effort_controller/commands",
    "truth_topic": "/mujoco_bridge/external_torque_truth",
}


class BagError(ValueError):
    """The bag lacks a required topic or its data cannot be aligned."""


def _stamp(msg) -> int:
    st = msg.header.stamp
    return int(st.sec) * 1_000_000_000 + int(st.nanosec)


def _rclpy_decode(raw: bytes, msgtype: str):
    import importlib

    from rclpy.serialization import deserialize_message

    pkg, kind, name = msgtype.split("/")
    return deserialize_message(bytes(raw), getattr(importlib.import_module(f"{pkg}.{kind}"), name))


class UnclosedBag:
    """A rosbag2 MCAP directory that was never closed, read like a ``rosbags`` Reader (``connections``,
    ``messages(connections=...)``): the MCAP records of every complete chunk, streamed in file order
    (``mcap``'s StreamReader, which needs no summary); reading stops at the first incomplete record.
    ``recovered`` says what was read and where it stopped."""

    def __init__(self, path: str):
        import glob

        from mcap.exceptions import McapError
        from mcap.records import Channel, Message, Schema
        from mcap.stream_reader import StreamReader
        from rosbags.interfaces import Connection, ConnectionExtRosbag2, MessageDefinition, MessageDefinitionFormat

        files = sorted(glob.glob(os.path.join(path, "*.mcap")))
        if not files:
            raise BagError(f"bag {path!r} has neither metadata.yaml nor an .mcap file")
        schemas, self.connections, self._messages = {}, [], []
        by_channel: dict[tuple[int, int], object] = {}
        stops = []
        for i, name in enumerate(files):
            with open(name, "rb") as fh:
                try:
                    for rec in StreamReader(fh, skip_magic=False, emit_chunks=False, validate_crcs=True).records:
                        if isinstance(rec, Schema):
                            schemas[(i, rec.id)] = rec
                        elif isinstance(rec, Channel):
                            sch = schemas.get((i, rec.schema_id))
                            if sch is None:
                                continue
                            conn = Connection(
                                len(self.connections) + 1, rec.topic, sch.name,
                                MessageDefinition(MessageDefinitionFormat.MSG, sch.data.decode()), "", 0,
                                ConnectionExtRosbag2(rec.message_encoding, []), None)
                            by_channel[(i, rec.id)] = conn
                            self.connections.append(conn)
                        elif isinstance(rec, Message):
                            conn = by_channel.get((i, rec.channel_id))
                            if conn is not None:
                                self._messages.append((conn, rec.log_time, rec.data))
                except (McapError, EOFError, ValueError, OSError) as exc:  # the tail no chunk was closed for
                    stops.append(f"{os.path.basename(name)}: {type(exc).__name__} after byte {fh.tell()}")
        last = max((t for _, t, _ in self._messages), default=None)
        self.recovered = {"files": [os.path.basename(f) for f in files], "messages": len(self._messages),
                          "last_log_time_ns": last, "stopped": stops}

    def messages(self, connections=None):
        wanted = None if connections is None else {c.id for c in connections}
        for conn, t, raw in self._messages:
            if wanted is None or conn.id in wanted:
                yield conn, t, raw

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False


def open_bag(bag_path: str):
    """A reader of ``bag_path``: ``rosbags``' Reader for a closed bag, :class:`UnclosedBag` for one that was
    never closed (no ``metadata.yaml``, or one rosbags cannot open, beside an MCAP file) — with a warning."""
    import glob
    import logging

    from rosbags.rosbag2 import Reader, ReaderError

    if not os.path.isdir(bag_path):
        raise BagError(f"bag {bag_path!r} is not a rosbag2 directory")
    try:
        reader = Reader(bag_path)  # reads and checks metadata.yaml; opening the storage is the with block's
        with reader:
            pass  # the storage opens (an MCAP without its summary fails here)
        return Reader(bag_path)
    except (ReaderError, FileNotFoundError, ValueError, KeyError) as exc:
        if not glob.glob(os.path.join(bag_path, "*.mcap")):
            raise BagError(f"bag {bag_path!r} cannot be read: {exc}") from None
        bag = UnclosedBag(bag_path)
        r = bag.recovered
        logging.getLogger(__name__).warning(
            "bag %s was never closed (its recorder killed, or its disk full: %s): read %d messages from its complete "
            "chunks%s", bag_path, exc, r["messages"], f"; {'; '.join(r['stopped'])}" if r["stopped"] else "")
        return bag


#: message types :func:`read_topics` can read in place (``in_place=True``): type -> codec class name (ros/cdr.py)
_IN_PLACE = {"sensor_msgs/msg/JointState": "JointStateCodec", "std_msgs/msg/Float64MultiArray": "Float64MultiArrayCodec"}


def read_topics(bag_path: str, topics: Iterable[str], info: dict | None = None,
                in_place: bool = False) -> dict[str, list]:
    """``{topic: [msg, ...]}`` in log-time order for the topics present (rosbags typestore objects,
    or rclpy messages where rosbags could not decode the buffer). An unclosed bag (:func:`open_bag`) is read
    too; ``info`` (if given) then gets ``bag_unclosed`` = what was recovered.

    ``in_place``: JointState and Float64MultiArray buffers of a layout already seen on their topic (learned
    from the first one rosbags decodes) come as read-only views read at known offsets
    (:class:`~adbsmc_ros.ros.cdr.JointStateView`, ``Float64MultiArrayView``: the same fields, ~20× faster
    than rosbags' decoder); any other layout is decoded as above."""
    from rosbags.typesys import Stores, get_typestore

    from adbsmc_ros.ros import cdr

    topics = set(topics)
    ts = get_typestore(Stores.ROS2_JAZZY)
    out: dict[str, list] = {}
    with open_bag(bag_path) as reader:
        if info is not None and isinstance(reader, UnclosedBag):
            info["bag_unclosed"] = reader.recovered
        conns = [c for c in reader.connections if c.topic in topics]
        if not conns:  # (rosbags reads every connection when given none)
            return out
        for conn in conns:
            if conn.msgtype not in ts.types:  # a type the Jazzy store lacks: register the bag's definition
                from rosbags.typesys import get_types_from_msg

                ts.register(get_types_from_msg(conn.msgdef.data, conn.msgtype))
        # per connection: the codecs of the layouts seen (in place), None: decoded always
        layouts = {c.id: [] if in_place and c.msgtype in _IN_PLACE else None for c in conns}
        for conn, _t, raw in reader.messages(connections=conns):
            known = layouts[conn.id]
            msg = None
            if known:
                for codec in known:
                    msg = codec.parse(raw)
                    if msg is not None:
                        break
            if msg is None:
                try:
                    msg = ts.deserialize_cdr(raw, conn.msgtype)
                except Exception:
                    msg = _rclpy_decode(raw, conn.msgtype)
                if known is not None and len(known) < cdr.MAX_LAYOUTS and bytes(raw[:4]) == cdr.ENCAPSULATION:
                    try:
                        codec = getattr(cdr, _IN_PLACE[conn.msgtype]).like(msg)
                    except (ValueError, UnicodeError):  # cannot be laid out: stays on the decoder
                        codec = None
                    if codec is not None and codec.matches(raw):
                        known.append(codec)
            out.setdefault(conn.topic, []).append(msg)
    return out


def _by_stamp(msgs) -> dict[int, object]:
    d: dict[int, object] = {}
    for m in msgs:
        d.setdefault(_stamp(m), m)
    return d


def _rows(msgs, names, field):
    """Stack ``field`` of JointState messages, columns mapped by ``names``."""
    out = np.full((len(msgs), len(names)), np.nan)
    cache_key, idx = None, None
    for i, m in enumerate(msgs):
        key = tuple(m.name)
        if key != cache_key:
            pos = {nm: j for j, nm in enumerate(m.name)}
            missing = [nm for nm in names if nm not in pos]
            if missing:
                raise BagError(f"a message lacks joint(s) {missing} (has {list(m.name)})")
            cache_key, idx = key, np.array([pos[nm] for nm in names])
        values = np.asarray(getattr(m, field), dtype=float)
        if values.size:
            out[i] = values[idx]
    return out


def _group_internals(labels, values: np.ndarray) -> dict[str, np.ndarray]:
    """``s[0]..s[6]`` columns → internals['s'] (N, 7); scalar labels → (N,)."""
    groups: dict[str, list[tuple[int, int]]] = {}
    for col, lab in enumerate(labels):
        if lab.endswith("]") and "[" in lab:
            key, _, i = lab[:-1].partition("[")
            groups.setdefault(key, []).append((int(i), col))
        else:
            groups.setdefault(lab, []).append((-1, col))
    out = {}
    for key, cols in groups.items():
        if len(cols) == 1 and cols[0][0] == -1:
            out[key] = values[:, cols[0][1]].copy()
        else:
            out[key] = values[:, [c for _, c in sorted(cols)]].copy()
    return out


def _run_meta(bag_path: str) -> dict:
    path = os.path.join(os.path.dirname(os.path.abspath(bag_path)), "run.json")
    if os.path.isfile(path):
        with open(path, encoding="utf-8") as fh:
            return json.load(fh)
    return {}


def read_run(bag_path: str, controller: str | None = None, scenario: str | None = None, *,
             state_topic: str = DEFAULTS["state_topic"], reference_topic: str = DEFAULTS["reference_topic"],
             internals_topic: str | None = DEFAULTS["internals_topic"],
             command_topic: str | None = DEFAULTS["command_topic"],
             truth_topic: str | None = DEFAULTS["truth_topic"], control_dt: float | None = None) -> RunResult:
    """The RunResult of a bag (see the module docstring). ``controller``/``scenario`` default to
    ``run.json`` beside the bag (written by ``adbsmc run``), else ``"unknown"``. In steps: the topics
    (:func:`read_topics`), the states aligned with the reference (:func:`_align`), the commanded torques
    and internals (:func:`_torques`), the disturbance truth (:func:`_truth`)."""
    meta = _run_meta(bag_path)
    controller = controller or meta.get("controller", "unknown")
    scenario = scenario or meta.get("scenario", "unknown")
    wanted = [state_topic, reference_topic] + [t for t in (internals_topic, command_topic, truth_topic) if t]
    opened: dict = {}
    data = read_topics(bag_path, wanted, opened, in_place=True)
    required = [(state_topic, "states")] + ([] if meta.get("config") is not None else [(reference_topic, "reference")])
    for topic, what in required:
        if not data.get(topic):
            raise BagError(f"bag {bag_path} has no messages on {topic} ({what}, required); topics in the bag: "
                           f"{sorted(data)} — point the reader at others with the topic options")
    states = _by_stamp(data[state_topic])
    info = {"bag": os.path.abspath(bag_path), "aligned": "stamp", **opened}
    al = _align(states, data, state_topic, reference_topic, meta, info)
    names, stamps = al.names, al.stamps
    q, dq = _rows(al.smsgs, names, "position"), _rows(al.smsgs, names, "velocity")
    d0 = stamps - stamps[0]
    t = (d0 // 1_000_000_000).astype(float) + (d0 % 1_000_000_000).astype(float) * 1e-9
    n_s = len(stamps)
    dt = control_dt or meta.get("control_dt") or (float(np.median(np.diff(stamps))) * 1e-9 if n_s > 1 else 0.001)
    info["control_dt"] = dt
    internals, tau = _torques(data, internals_topic, command_topic, stamps, names, dt)
    xi = _truth(data, truth_topic, stamps, names)
    info.update({"samples": int(n_s), "first_stamp_ns": int(stamps[0]),
                 "topics": {k: len(v) for k, v in data.items()}})
    return RunResult(controller, scenario, names, t, q, dq, al.q_d, al.dq_d, tau, xi, internals, info)


@dataclass
class _Aligned:
    """The states a run is made of and the reference at their stamps."""

    names: tuple
    stamps: np.ndarray
    smsgs: list
    q_d: np.ndarray
    dq_d: np.ndarray


def _align(states: dict, data: dict, state_topic: str, reference_topic: str, meta: dict, info: dict) -> _Aligned:
    """The states with the reference at their stamps: on the shared stamps, else interpolated within the
    reference's span, else (no reference topic) recomputed from run.json's config; how, in ``info['aligned']``."""
    if not data.get(reference_topic):  # recompute the reference from the run's config (run.json)
        from adbsmc_ros.core.config import load_panda_setup

        setup = load_panda_setup(meta["config"] or None)
        names = tuple(setup.joint_names)
        stamps = np.array(sorted(states), dtype=np.int64)
        smsgs = [states[int(s)] for s in stamps]
        d0 = stamps - stamps[0]
        ts_ = (d0 // 1_000_000_000).astype(float) + (d0 % 1_000_000_000).astype(float) * 1e-9
        refs_ = [setup.reference(float(x)) for x in ts_]
        q_d = np.array([r.q_d for r in refs_])
        dq_d = np.array([r.dq_d for r in refs_])
        info["aligned"] = "reference recomputed from run.json's config (no reference topic)"
        return _Aligned(names=names, stamps=stamps, smsgs=smsgs, q_d=q_d, dq_d=dq_d)
    refs = _by_stamp(data[reference_topic])
    names = tuple(next(iter(refs.values())).name)
    common = sorted(set(states) & set(refs))
    if common:
        stamps = np.array(common, dtype=np.int64)
        smsgs = [states[s] for s in common]
        rmsgs = [refs[s] for s in common]
        q_d, dq_d = _rows(rmsgs, names, "position"), _rows(rmsgs, names, "velocity")
        return _Aligned(names=names, stamps=stamps, smsgs=smsgs, q_d=q_d, dq_d=dq_d)
    # no shared stamp: interpolate the reference onto the state stamps within its span
    r_st = np.array(sorted(refs), dtype=np.int64)
    s_all = np.array(sorted(states), dtype=np.int64)
    keep = s_all[(s_all >= r_st[0]) & (s_all <= r_st[-1])]
    if keep.size == 0:
        raise BagError(f"the stamps of {state_topic} and {reference_topic} do not overlap")
    smsgs = [states[int(s)] for s in keep]
    rm = [refs[int(s)] for s in r_st]
    rq, rdq = _rows(rm, names, "position"), _rows(rm, names, "velocity")
    x, xp = (keep - r_st[0]).astype(float), (r_st - r_st[0]).astype(float)
    q_d = np.column_stack([np.interp(x, xp, rq[:, j]) for j in range(len(names))])
    dq_d = np.column_stack([np.interp(x, xp, rdq[:, j]) for j in range(len(names))])
    info["aligned"] = "interpolated"
    return _Aligned(names=names, stamps=keep, smsgs=smsgs, q_d=q_d, dq_d=dq_d)


def _torques(data: dict, internals_topic, command_topic, stamps, names, dt: float) -> tuple[dict, np.ndarray]:
    """The law's internals and τ per state: from the internals topic (its ``tau``), else the commands
    matched by their step tag; NaN where none."""
    n_s = len(stamps)
    internals: dict[str, np.ndarray] = {}
    tau = np.full((n_s, len(names)), np.nan)
    if internals_topic and data.get(internals_topic):
        ints = _by_stamp(data[internals_topic])
        labels = list(next(iter(ints.values())).name)
        vals = np.full((n_s, len(labels)), np.nan)
        for i, s in enumerate(stamps):
            m = ints.get(int(s))
            if m is not None and len(m.position) == len(labels):
                vals[i] = np.asarray(m.position, dtype=float)
        internals = _group_internals(labels, vals)
        if "tau" in internals:
            tau = internals.pop("tau")
    elif command_topic and data.get(command_topic):
        by_tag = {}
        for m in data[command_topic]:
            if read_tag(m.layout) is not None:
                by_tag.setdefault(int(m.layout.data_offset), np.asarray(m.data, dtype=float))
        dt_ns = int(round(dt * 1e9))
        for i, s in enumerate(stamps):
            v = by_tag.get(int(round(int(s) / dt_ns)) & U32)
            if v is not None and v.size == len(names):
                tau[i] = v
    return internals, tau


def _truth(data: dict, truth_topic, stamps, names):
    """The external-torque truth over [t_k, t_k+1) (published with state k+1) per state; None without the topic."""
    if not (truth_topic and data.get(truth_topic)):
        return None
    n_s = len(stamps)
    truth = _by_stamp(data[truth_topic])
    xi = np.full((n_s, len(names)), np.nan)
    for i in range(n_s - 1):
        m = truth.get(int(stamps[i + 1]))
        if m is not None:
            xi[i] = _rows([m], names, "effort")[0]
    return xi
