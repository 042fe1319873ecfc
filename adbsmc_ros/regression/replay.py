"""``adbsmc replay BAG``: open-loop replay of a bag through a freshly started controller node.

::

    adbsmc replay BAG [--controller NAME] [--config FILE] [--state-topic /joint_states]
                      [--command-topic /effort_controller/commands] [--joint-names j1,...,j7]
                      [--tolerance 1e-7] [--max-states N] [-p name:=value ...]

Feeds the bag's recorded states (the ones the recorded controller answered) one at a time to an
``adbsmc_controller`` process on a private domain and compares each answer with the recorded command
(matched by the step tag): exit 1 when any joint differs by more than ``--tolerance`` (:data:`TAU_TOL`,
1e-7 N·m) or a command gets no answer — the check that today's code still does what ran on the arm.
Which states are fed, and why the tolerance: docs/commands.md.
"""
from __future__ import annotations

import json
import os
import sys
import time
from dataclasses import dataclass, field

import numpy as np

from adbsmc_ros.core.params import ParameterError
from adbsmc_ros.fci.step_tag import U32
from adbsmc_ros.fci.step_tag import read_tag

__all__ = ["replay_bag", "ReplayResult", "TAU_TOL", "command"]

TAU_TOL = 1e-7  # N·m
VIRTUAL_TOPIC = "/adbsmc_controller/virtual_disturbance"


@dataclass
class ReplayResult:
    bag: str
    controller: str
    states_fed: int = 0
    compared: int = 0
    missing: int = 0                       # recorded commands the replay did not answer
    not_comparable: int = 0                # recorded commands after a break of the recorded history
    break_step: int | None = None          # step tag where the bag stops holding the controller's history
    break_reason: str = ""
    max_dev: np.ndarray | None = None      # per joint, N·m
    worst_step: np.ndarray | None = None   # step tag of each joint's max deviation
    tolerance: float = TAU_TOL
    wall_s: float = 0.0
    joint_names: list = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return self.missing == 0 and self.compared > 0 and bool(np.all(self.max_dev <= self.tolerance))

    @property
    def text(self) -> str:
        head = (f"replay {self.bag}: {self.controller}, {self.states_fed} states fed, {self.compared} commands "
                f"compared, {self.missing} unanswered, {self.wall_s:.1f} s "
                f"({self.states_fed / max(self.wall_s, 1e-9):.0f} states/s)")
        if self.break_step is not None:
            head += (f"\n  {self.not_comparable} later recorded commands not compared: from step {self.break_step} "
                     f"on the bag does not hold the controller's history ({self.break_reason})")
        if self.max_dev is None:
            return head + "\n  nothing compared"
        row = "  /effort_controller/commands max |Δτ| [N·m] per joint (tol {:.0e}): ".format(self.tolerance)
        row += " ".join(f"{v:.2e}" for v in self.max_dev)
        verdict = "  OK" if self.ok else "  REPLAY MISMATCH (worst at steps " + ", ".join(
            str(int(s)) for s in self.worst_step) + ")"
        return "\n".join([head, row, verdict])


def _bag_meta(bag: str) -> dict:
    folder = os.path.dirname(os.path.abspath(bag))
    meta = {}
    for f in ("run.json", "provenance.json"):
        p = os.path.join(folder, f)
        if os.path.isfile(p):
            with open(p, encoding="utf-8") as fh:
                meta.update(json.load(fh))
    return meta


def _stamp(m) -> int:
    return int(m.header.stamp.sec) * 1_000_000_000 + int(m.header.stamp.nanosec)


#: the controller's outputs, one message per state it answered, stamped with that state (besides the command)
ANSWER_TOPICS = ("/adbsmc_controller/reference", "/adbsmc_controller/internals")


def recorder_losses(bag: str) -> dict | None:
    """The recorder's own loss accounting of ``bag`` (``adbsmc.lost`` in metadata.yaml's custom data:
    samples lost per topic, counted from publication sequence gaps, and the topics it could not judge);
    None when the bag has none (another recorder, or a bag never closed)."""
    import yaml

    path = os.path.join(bag, "metadata.yaml")
    try:
        with open(path, encoding="utf-8") as fh:
            meta = yaml.safe_load(fh) or {}
        return json.loads(meta["rosbag2_bagfile_information"]["custom_data"]["adbsmc.lost"])
    except (OSError, KeyError, TypeError, ValueError):
        return None


def history_break(answered, states, losses, witnesses) -> tuple[int | None, str]:
    """The first step from which the bag no longer holds the controller's history, and why (None, "": never).

    ``answered``: the steps some recorded output of the controller answers (commands, reference, internals);
    ``states``: the steps whose state is in the bag; ``witnesses``: the topics those outputs came from. The
    controller's next answer depends on every state it answered before, so the replay reproduces an answer
    only while it feeds exactly those states: the history breaks (1) at a state the controller answered that
    the bag lacks (a best-effort recording lost it), (2) at a recorded state with no recorded answer, when
    the recorder counted losses on every witness topic — the controller may have answered it, the bag
    cannot say. Without the recorder's accounting (``losses`` None) a state without answer counts as not
    answered (the bag is taken as complete)."""
    first = answered[0]
    missing_state = next((k for k in answered if k not in states), None)
    cut = (missing_state, f"the controller answered state {missing_state}, which the bag lacks") \
        if missing_state is not None else (None, "")
    if losses is not None:
        lost, unchecked = losses.get("lost", {}), set(losses.get("unchecked", []))
        complete = [t for t in witnesses if t in lost and t not in unchecked and not lost[t]]
        if not complete:
            done = set(answered)
            unsure = next((k for k in sorted(states) if first < k < answered[-1] and k not in done), None)
            if unsure is not None and (cut[0] is None or unsure < cut[0]):
                cut = (unsure, f"state {unsure} has no recorded answer and the recorder lost samples of "
                               f"{', '.join(witnesses)}: whether the controller answered it is unknown")
    return cut


@dataclass
class ReplayInputs:
    """What a bag gives a replay: the states to feed [(t_ns, msg)] (those the recorded controller answered, up
    to the first break of its recorded history), the recorded commands {tag: τ}, the clock times [ns] (None:
    no /clock), the virtual disturbances [(log_ns, values)], the states' log times {t_ns: log_ns}, the joint
    names of the reference (None: none recorded), and the break (step or None, why: :func:`history_break`)."""

    feed: list
    recorded: dict
    clock: np.ndarray | None
    virtual: list
    log_of: dict
    names: list | None
    cut: tuple


def load_inputs(bag: str, state_topic: str, command_topic: str, control_dt: float,
                clock_topic: str = "/clock") -> ReplayInputs:
    """The :class:`ReplayInputs` of ``bag`` (a clear BagError when it cannot be replayed)."""
    from rosbags.typesys import Stores, get_typestore

    from adbsmc_ros.report.bags import BagError, open_bag, read_topics

    if not os.path.isdir(bag):
        raise BagError(f"bag {bag!r} is not a rosbag2 directory")
    data = read_topics(bag, [state_topic, command_topic, clock_topic, *ANSWER_TOPICS])
    if not data.get(state_topic):
        raise BagError(f"bag {bag} has no messages on {state_topic} (states); topics: {sorted(data)} — "
                       "name the state topic with --state-topic")
    if not data.get(command_topic):
        raise BagError(f"bag {bag} has no messages on {command_topic} (the commands to compare with); "
                       f"topics: {sorted(data)} — record it (docs/hardware.md) or name it with --command-topic")
    recorded = {}
    for m in data[command_topic]:
        if read_tag(m.layout) is None:
            raise BagError(f"{command_topic}: commands without a step tag; replay matches answers by the tag "
                           "(the controller's tag_step parameter, on by default)")
        recorded.setdefault(int(m.layout.data_offset), np.asarray(m.data, dtype=float))
    dt_ns = int(round(control_dt * 1e9))
    states = {}
    for m in data[state_topic]:
        states.setdefault(_stamp(m), m)
    ordered = sorted(states)
    if not any((int(round(s / dt_ns)) & U32) in recorded for s in ordered):
        raise BagError(f"no recorded command answers a state of {state_topic} (tags vs stamps / control_dt "
                       f"{control_dt} s)")
    # every state the controller answered, by step: its commands' tags, and the stamps of its reference and
    # internals (one each per answered state): a command the recording lost leaves the others
    step_of = {int(round(s / dt_ns)) & U32: s for s in ordered}  # step tags (mod 2³², as the commands carry)
    answered = set(recorded)
    witnesses = [command_topic]
    for topic in ANSWER_TOPICS:
        if data.get(topic):
            answered |= {int(round(_stamp(m) / dt_ns)) & U32 for m in data[topic]}
            witnesses.append(topic)
    answered = sorted(answered)  # from the controller's first answer (the recorder subscribed before it)
    cut = history_break(answered, set(step_of), recorder_losses(bag), witnesses)
    feed = [(step_of[k], states[step_of[k]]) for k in answered if k in step_of and (cut[0] is None or k < cut[0])]
    clock = None
    if data.get(clock_topic):
        clock = np.array(sorted({int(m.clock.sec) * 1_000_000_000 + int(m.clock.nanosec) for m in data[clock_topic]}),
                         dtype=np.int64)
    virtual, log_of = [], {}
    ts = get_typestore(Stores.ROS2_JAZZY)
    with open_bag(bag) as reader:  # (a bag never closed too: its complete chunks)
        conns = [c for c in reader.connections if c.topic in (VIRTUAL_TOPIC, state_topic)]
        if any(c.topic == VIRTUAL_TOPIC for c in conns):
            for c, t_log, raw in reader.messages(connections=conns):
                if c.topic == VIRTUAL_TOPIC:
                    virtual.append((t_log, np.asarray(ts.deserialize_cdr(raw, c.msgtype).data, dtype=float)))
                else:
                    try:
                        log_of.setdefault(_stamp(ts.deserialize_cdr(raw, c.msgtype)), t_log)
                    except Exception:
                        pass
    refs = data.get("/adbsmc_controller/reference")
    names = list(refs[0].name) if refs else None
    return ReplayInputs(feed=feed, recorded=recorded, clock=clock, virtual=virtual, log_of=log_of, names=names,
                        cut=cut)


def replay_bag(bag: str, controller: str | None = None, config: str | None = None, *,
               state_topic: str = "/joint_states", command_topic: str = "/effort_controller/commands",
               joint_names=None, tolerance: float = TAU_TOL, extra_params: dict | None = None,
               max_states: int | None = None,
               answer_timeout: float = 10.0, log=print, log_dir: str | None = None) -> ReplayResult:
    """Replay ``bag`` open loop through a fresh ``adbsmc_controller`` process (module docstring)."""
    from adbsmc_ros.core.controllers import CONTROLLERS
    from adbsmc_ros.core.config import load_panda_setup

    from adbsmc_ros.graph.supervisor import Graph

    log = log or (lambda *a, **k: None)
    meta = _bag_meta(bag)
    controller = controller or meta.get("controller") or "adbsmc"
    if controller not in CONTROLLERS:
        raise ParameterError(f"unknown controller {controller!r}; allowed: {', '.join(CONTROLLERS)}")
    if not tolerance > 0:
        raise ParameterError(f"tolerance must be > 0, got {tolerance}")
    config = config or (meta.get("config") or None)
    setup = load_panda_setup(config)
    control_dt = float(setup.control_dt)
    inputs = load_inputs(bag, state_topic, command_topic, control_dt)
    feed, recorded, clock, virtual, log_of, ref_names, cut = (inputs.feed, inputs.recorded, inputs.clock,
                                                              inputs.virtual, inputs.log_of, inputs.names, inputs.cut)
    if max_states is not None:
        if max_states < 1:
            raise ParameterError(f"max_states must be >= 1, got {max_states}")
        feed = feed[:max_states]  # a prefix: the controller's history from its first state, cut short
    names = list(joint_names) if joint_names else (ref_names or list(setup.joint_names))
    if len(names) != len(setup.joint_names):
        raise ParameterError(f"joint names {names}: need {len(setup.joint_names)} (--joint-names)")
    dt_ns = int(round(control_dt * 1e9))
    res = ReplayResult(os.path.abspath(bag), controller, tolerance=tolerance, joint_names=names)
    params = {"controller": controller, "use_sim_time": True, "state_reliability": "reliable",
              "joint_names": names, "state_topic": "/replay/joint_states", "command_topic": "/replay/commands"}
    if config:
        # a config name (``--config fr3``: config/fr3.yaml) or a path, resolved here as the setup above
        # read it: the node runs in another working directory
        from adbsmc_ros.core.params import config_path

        params["config"] = os.path.abspath(config_path(config))
    params.update(extra_params or {})
    t0 = time.monotonic()
    replayed: dict[int, np.ndarray] = {}
    with Graph(log_dir=log_dir) as g:
        g.start_node("controller", "adbsmc_ros.nodes.controller_node", params=params, expect_exit=False)
        g.wait_for_output("controller", r"ready: controller=", timeout=120)
        _feed(g, feed, clock, virtual, log_of, replayed, dt_ns, answer_timeout, log)
        g.stop("controller")
    res.wall_s = time.monotonic() - t0
    res.states_fed = len(feed)
    n = len(names)
    dev = np.zeros(n)
    worst = np.zeros(n, dtype=np.int64)
    res.break_step, res.break_reason = cut
    if cut[0] is not None:
        fed_tags = {int(round(s / dt_ns)) & U32 for s, _ in feed}
        res.not_comparable = sum(1 for tag in recorded if tag not in fed_tags)
    for s, _ in feed:
        tag = int(round(s / dt_ns)) & U32
        if tag not in recorded:  # answered (its reference or internals say), its command not recorded
            continue
        a, b = replayed.get(tag), recorded[tag]
        if a is None or a.size != n or b.size != n:
            res.missing += 1
            continue
        d = np.abs(a - b)
        d = np.where(np.isnan(d), np.inf, d)
        better = d > dev
        dev = np.where(better, d, dev)
        worst = np.where(better, tag, worst)
        res.compared += 1
    res.max_dev, res.worst_step = dev, worst
    log(res.text)
    return res


def _feed(g, feed, clock, virtual, log_of, replayed, dt_ns, answer_timeout, log) -> None:
    """An rclpy participant in this process, on the graph's domain (localhost only, like the nodes)."""
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray

    with g.participant("adbsmc_replay") as (node, ex):
        got = {}

        def on_cmd(m):
            if read_tag(m.layout) is not None:
                got.setdefault(int(m.layout.data_offset), np.array(m.data, dtype=float))

        reliable = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
        node.create_subscription(Float64MultiArray, "/replay/commands", on_cmd, reliable)
        pub_state = node.create_publisher(JointState, "/replay/joint_states", reliable)
        pub_clock = node.create_publisher(Clock, "/clock", reliable)
        pub_virtual = node.create_publisher(Float64MultiArray, "/adbsmc_controller/virtual_disturbance", reliable)
        v_i = 0
        every = max(1, len(feed) // 10)
        for k, (s, m) in enumerate(feed):
            msg = JointState()
            msg.header.stamp.sec, msg.header.stamp.nanosec = s // 1_000_000_000, s % 1_000_000_000
            msg.header.frame_id = str(m.header.frame_id)
            msg.name = list(m.name)
            msg.position = [float(x) for x in m.position]
            msg.velocity = [float(x) for x in m.velocity]
            msg.effort = [float(x) for x in m.effort]
            c = Clock()
            tc = s
            if clock is not None:
                i = int(np.searchsorted(clock, s, side="right")) - 1
                tc = int(clock[i]) if i >= 0 else s
            c.clock.sec, c.clock.nanosec = tc // 1_000_000_000, tc % 1_000_000_000
            while v_i < len(virtual) and s in log_of and virtual[v_i][0] <= log_of[s]:
                vm = Float64MultiArray()
                vm.data = [float(x) for x in virtual[v_i][1]]
                pub_virtual.publish(vm)
                v_i += 1
            tag = int(round(s / dt_ns)) & U32
            deadline = time.monotonic() + (60.0 if k == 0 else answer_timeout)
            next_send = 0.0
            while tag not in got:
                now = time.monotonic()
                if now >= next_send and (k == 0 or next_send == 0.0):
                    # the first state is re-sent until discovery settles (the node answers a repeat of its
                    # first state with the same command); later states go once (reliable)
                    pub_clock.publish(c)
                    pub_state.publish(msg)
                    next_send = now + 0.1
                if now > deadline:
                    log(f"  no answer to state {k} (step {tag}) within {answer_timeout:g} s: stopping the replay")
                    replayed.update(got)
                    return
                ex.spin_once(timeout_sec=0.002)
            if log and (k + 1) % every == 0:
                log(f"  replay: {k + 1}/{len(feed)} states answered")
        replayed.update(got)


def command(args) -> int:
    from adbsmc_ros.report.bags import BagError
    from adbsmc_ros.graph.supervisor import GraphError

    names = [n.strip() for n in args.joint_names.split(",")] if args.joint_names else None
    try:
        res = replay_bag(args.bag, args.controller, args.config, state_topic=args.state_topic,
                         command_topic=args.command_topic, joint_names=names, tolerance=args.tolerance,
                         extra_params=dict(args.param or []), max_states=args.max_states)
    except (BagError, GraphError) as exc:
        print(f"adbsmc replay: {exc}", file=sys.stderr)
        return 2 if isinstance(exc, BagError) else 1
    return 0 if res.ok else 1
