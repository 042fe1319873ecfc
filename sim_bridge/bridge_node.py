"""``mujoco_bridge``: the MuJoCo Panda behind FCI semantics as a ROS 2 node (lockstep or realtime).

The node only converts messages and calls two plain objects: :class:`sim_bridge.panda_plant.PandaPlant`
(MuJoCo, one 1 ms control period per ``step``) and :class:`sim_bridge.fci.FciLoop` (FCI rules:
idle until the first command, misses and the 20-miss abort, success rate, limits, reflexes, error
recovery). Per control step k (``t_k = k · control_dt``, sim time)::

    publish /joint_states(k), truth(k), then /clock(t_k)       state first, clock second
    wait for the command answering state k                     lockstep: until it comes (or timeout)
                                                               realtime: until the cycle deadline
    rec = fci.cycle(command or None, q, dq, tau_ext_hat)       tau_d without gravity
    plant.step(rec.tau_d + G(q), disturbances)                 or the braked step when stopped

Topics (defaults; every name is a parameter):

* publishes ``/joint_states`` (sensor_msgs/JointState, every step: position [rad], velocity
  [rad/s], effort = measured link-side torque τ_J [N·m]), ``/clock`` (rosgraph_msgs/Clock, after
  the state of the same step), ``/diagnostics`` (diagnostic_msgs/DiagnosticArray every
  ``diagnostics_period``), ``/mujoco_bridge/external_torque_truth`` (sensor_msgs/JointState, effort =
  joint-space external torque actually applied to the plant [N·m], incl. Jᵀ·wrench; position and
  velocity repeat q, dq so that no array is empty).
* subscribes ``/effort_controller/commands`` (std_msgs/Float64MultiArray, 7 torques [N·m] WITHOUT
  gravity — the bridge adds the plant's gravity as FCI does; wrong sizes are ignored and counted
  like a ros2_control forward controller; QoS ``command_reliability``: best effort depth 1 by default,
  matching reliable and best-effort publishers; ``reliable`` depth 10 guarantees no loss in lockstep),
  ``/mujoco_bridge/disturbance_torque``
  (std_msgs/Float64MultiArray, 7 joint torques [N·m] added to the plant, held until replaced; an
  empty array clears it), ``/mujoco_bridge/disturbance_wrench`` (geometry_msgs/WrenchStamped, force
  [N] and torque [N·m] in the world frame, applied at the body named in ``header.frame_id`` —
  empty: ``wrench_default_body``; unknown body: warning, ignored; held until replaced).
* service ``~/error_recovery`` (std_srvs/Trigger): clears the errors (FCI automatic error recovery);
  the robot then waits, idle, for a new first command.

Command matching. Float64MultiArray has no stamp, so a command says which state it answers with its
layout: ``layout.dim[0].label == "step"`` and ``layout.data_offset == k`` (the state's
``round(stamp / control_dt)`` modulo 2³²). ros2_control's forward command controller ignores the
layout, so such commands work on hardware unchanged. A *tagged* command for another step is stale:
dropped and counted. An *untagged* command (any other layout) answers the latest published state:
the first one received after publishing state k is taken for k. Lockstep determinism needs tagging,
or a controller that answers every distinct state exactly once (the bridge republishes state 0 while
discovery settles, see below).

Timing modes (``timing``):

* ``lockstep``: before step 0 the bridge waits until a command publisher is matched, then publishes
  state 0 every ``state_republish_period`` [s wall] until the first command answering it arrives
  (a subscription matched late by DDS discovery would otherwise miss it); while Idle only state 0
  is ever republished. Then: publish state k, spin until the command for k arrives, step. A command
  not received within ``command_timeout`` [s wall] counts as a miss (FCI reuses the last torque; one
  miss per step, so the 20th in a row raises ``communication_constraints_violation`` on exactly the
  20th step). Once ``max_consecutive_misses`` steps in a row went without a command the controller
  is taken as gone: the following steps do not wait at all (counted in ``misses_without_wait``)
  until any command arrives again (even a stale one), so ``duration`` still ends quickly.
  Deterministic as long as no timeout hits.
  With ``lockstep_wait_disturbance`` the step also waits for the disturbance answering state k
  (torque tagged with step k like a command, wrench stamped t_k) while a disturbance publisher is
  matched (``disturbance_injector``): step k then applies the disturbance computed from state k.
* ``realtime``: a 1 kHz wall-clock loop; the command for state k must arrive before the start of
  cycle k+1 (the deadline), else it is a miss (the last torque is reused; 20 in a row raise
  ``communication_constraints_violation``). Timing counters: cycle overruns (state published more
  than one period late), late commands (received after their deadline, or tagged for an earlier
  step), resynchronisations (more than ``realtime_resync_cycles`` behind: the schedule restarts from
  now) and the jitter of the state publication against its nominal time T_k = T_0 + k·dt. The step
  is computed as soon as the command arrives; the next state is held until its nominal time. A
  command received in that gap (after the step of k, before state k+1 is published) answers state k
  at the latest: it is late (timed against the publication of k) or a duplicate, never used for k+1.

In both modes the robot is Idle (braked, no misses) until the first command; states keep flowing
while it is stopped or in error. ``duration`` > 0 [s sim] publishes states 0 … N−1 (N =
duration / control_dt), consumes N commands, steps N times, writes the summary and exits 0.

Summary (``summary_path``, JSON, written on exit also after Ctrl-C): counters, FCI state, the error
events with their step, the step of the last command used, round-trip latency statistics and the
final state; see :meth:`MujocoBridge.summary`.
"""
from __future__ import annotations

import argparse
import array
import gc
import json
import os
import re
import sys
import time

import numpy as np

from adbsmc_ros.core.params import Param, ParameterError, Params, Schema
from adbsmc_ros.nodes.ros_common import STEP_LABEL, U32, declare_schema, ros_default, set_stamp

__all__ = ["BRIDGE_SCHEMA", "STEP_LABEL", "MujocoBridge", "bridge_schema", "main"]

NODE_NAME = "mujoco_bridge"
PUB_DEPTH = 1000  # KEEP_LAST depth of the /joint_states, truth and /clock publishers
DEFAULT_JOINTS = tuple(f"panda_joint{i}" for i in range(1, 8))
_NAME_RX = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")
_TOPIC_RX = re.compile(r"~?/?[A-Za-z_][A-Za-z0-9_/]*")

BRIDGE_SCHEMA = Schema(
    "mujoco_bridge",
    (
        Param("timing", str, "lockstep", description="lockstep (deterministic) or realtime (1 kHz wall clock)",
              choices=("lockstep", "realtime")),
        Param("joint_names", str, list(DEFAULT_JOINTS), size=7,
              description="names published in JointState, in plant joint order (e.g. fer_joint1..7)"),
        Param("duration", float, 0.0, "s", "sim time to run, then exit 0 (0: run until stopped)", lo=0.0),
        Param("command_timeout", float, 0.5, "s", "lockstep: wall time to wait for the command of a step "
              "before it counts as a miss", lo=0.0, lo_open=True, hi=60.0),
        Param("start_timeout", float, 0.0, "s", "lockstep: wall time to wait for a controller before step 0; "
              "exceeded → exit 1 (0: wait forever)", lo=0.0),
        Param("state_republish_period", float, 0.05, "s", "lockstep: republish state 0 this often (wall) until "
              "the first command arrives", lo=0.001, hi=10.0),
        Param("realtime_resync_cycles", int, 20, "", "realtime: when this many cycles behind, restart the "
              "schedule from now (counted)", lo=2, hi=100000),
        Param("realtime_busy_wait", float, 0.0, "s", "realtime: busy-wait this long before publishing a state "
              "(spin_once overshoots ~0.1 ms; busy-waiting trades CPU for jitter, and starves the DDS "
              "threads on a 2-core machine)", lo=0.0, hi=0.001),
        Param("diagnostics_period", float, 0.1, "s", "period of /diagnostics (sim time = wall time in realtime)",
              lo=0.001, hi=60.0),
        Param("truth_decimation", int, 1, "", "publish the external-torque truth every this many steps", lo=1),
        Param("state_topic", str, "/joint_states", description="sensor_msgs/JointState output"),
        Param("command_topic", str, "/effort_controller/commands",
              description="std_msgs/Float64MultiArray input, torques without gravity"),
        Param("clock_topic", str, "/clock", description="rosgraph_msgs/Clock output"),
        Param("diagnostics_topic", str, "/diagnostics", description="diagnostic_msgs/DiagnosticArray output"),
        Param("truth_topic", str, "~/external_torque_truth",
              description="sensor_msgs/JointState output, effort = applied external joint torque"),
        Param("disturbance_torque_topic", str, "~/disturbance_torque",
              description="std_msgs/Float64MultiArray input, 7 joint torques, held"),
        Param("disturbance_wrench_topic", str, "~/disturbance_wrench",
              description="geometry_msgs/WrenchStamped input (world frame, at body header.frame_id), held"),
        Param("wrench_default_body", str, "panda_hand", description="body for a wrench with empty frame_id"),
        Param("hold_last_command", bool, False, description="hold the last command when none arrived in time, "
              "like ros2_control's forward controller in front of FCI (no misses, no "
              "communication_constraints_violation); false: FCI rules on the topic"),
        Param("command_reliability", str, "best_effort", description="QoS reliability of the command "
              "subscription: best_effort (depth 1) matches reliable and best-effort publishers and, like FCI's UDP, "
              "loses a lost packet; reliable (depth 10) needs a reliable publisher and guarantees no loss "
              "(lockstep; in realtime a retransmission can hold newer commands back)",
              choices=("best_effort", "reliable")),
        Param("lockstep_wait_disturbance", bool, False, description="lockstep: while a disturbance publisher is "
              "matched, also wait (command_timeout) for the disturbance answering state k — torque tagged like a "
              "command (step k), wrench stamped t_k — before stepping, so step k applies the disturbance computed "
              "from state k (deterministic injection); false: apply whatever was received"),
        Param("allow_unknown_parameters", bool, False, description="ignore parameters the bridge does not "
              "know (for a parameter file shared by all nodes under /**); false: they are errors"),
        Param("summary_path", str, "", description="write the run summary as JSON here on exit ('' = none)"),
        Param("latency_capacity", int, 200000, "", "round-trip latencies kept for the summary (ring)", lo=1,
              hi=10_000_000),
    ),
)


def bridge_schema() -> Schema:
    """The bridge's own parameters plus the plant's and the FCI layer's, as one flat schema."""
    parts = [BRIDGE_SCHEMA]
    try:
        from sim_bridge.panda_plant import PLANT_SCHEMA
        parts.append(PLANT_SCHEMA)
    except ImportError:  # pragma: no cover - during development only
        pass
    try:
        from sim_bridge.fci import FCI_SCHEMA
        parts.append(FCI_SCHEMA)
    except ImportError:  # pragma: no cover
        pass
    params: dict[str, Param] = {}
    for schema in parts:
        for p in schema.params:
            old = params.get(p.name)
            if old is not None:
                if (old.kind, old.size, ros_default(old.default)) != (p.kind, p.size, ros_default(p.default)):
                    raise RuntimeError(f"parameter '{p.name}' declared differently by two schemas ({schema.name})")
                continue  # shared (e.g. control_dt): one value goes to both
            params[p.name] = p
    return Schema("mujoco_bridge", tuple(params.values()))


def _schema_names(name: str) -> tuple[str, ...]:
    mod = {"plant": "sim_bridge.panda_plant", "fci": "sim_bridge.fci"}[name]
    attr = {"plant": "PLANT_SCHEMA", "fci": "FCI_SCHEMA"}[name]
    try:
        module = __import__(mod, fromlist=[attr])
        return getattr(module, attr).names
    except ImportError:  # pragma: no cover
        return ()


def validate_bridge_params(p: Params) -> None:
    """Cross-field checks the per-parameter ranges cannot express."""
    names = list(p.joint_names)
    for n in names:
        if not _NAME_RX.fullmatch(n):
            raise ParameterError(f"parameter 'joint_names' has an invalid joint name {n!r} "
                                 "(letters, digits, underscore; not starting with a digit)")
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise ParameterError(f"parameter 'joint_names' repeats {dup}; 7 distinct names are needed")
    for key in ("state_topic", "command_topic", "clock_topic", "diagnostics_topic", "truth_topic",
                "disturbance_torque_topic", "disturbance_wrench_topic"):
        if not _TOPIC_RX.fullmatch(p[key]) or "//" in p[key] or p[key].endswith("/"):
            raise ParameterError(f"parameter '{key}' = {p[key]!r} is not a valid ROS topic name")


class _Stop(Exception):
    """Internal: leave the main loop (duration reached or shutdown requested)."""


class MujocoBridge:
    """The bridge: owns the rclpy node, the plant and the FCI loop; :meth:`run` is the main loop."""

    def __init__(self, context=None):
        import rclpy
        from rclpy.node import Node

        self._rclpy = rclpy
        self.node = Node(NODE_NAME, context=context, start_parameter_services=True)
        self.schema = bridge_schema()
        self.params = self._read_params()
        validate_bridge_params(self.params)
        p = self.params

        from sim_bridge.fci import FciLoop
        from sim_bridge.panda_plant import PandaPlant

        # each object validates its own cross-parameter rules (ParameterError naming the parameters)
        self.plant = PandaPlant({k: p[k] for k in _schema_names("plant")})
        self.fci = FciLoop({k: p[k] for k in _schema_names("fci")})
        q0 = np.asarray(p.q0, float)
        bad = np.flatnonzero((q0 < p.q_min) | (q0 > p.q_max))
        if bad.size:
            raise ParameterError(
                f"parameter 'q0' = {q0.tolist()} is outside the joint limits at joint(s) "
                f"{', '.join(str(i + 1) for i in bad)}; allowed: [q_min, q_max] = "
                f"{list(zip(p.q_min.tolist(), p.q_max.tolist()))}")
        self.n = int(self.plant.n)
        if self.n != 7:
            raise ParameterError(f"the plant has {self.n} joints; the bridge publishes 7 joint_names")
        self.control_dt = float(self.plant.control_dt)
        self.dt_ns = int(round(self.control_dt * 1e9))
        self.n_steps = int(round(p.duration / self.control_dt)) if p.duration > 0 else 0
        self.diag_every = max(1, int(round(p.diagnostics_period / self.control_dt)))
        self.timing = p.timing
        self._bodies = self._body_names()
        if p.wrench_default_body not in self._bodies and self._bodies:
            raise ParameterError(f"parameter 'wrench_default_body' = {p.wrench_default_body!r} is not a body "
                                 f"of the model; bodies: {', '.join(sorted(self._bodies))}")
        self._init_state()
        self._make_ros_interfaces()

    # -- parameters ------------------------------------------------------------------------
    def _read_params(self) -> Params:
        node = self.node

        def other_nodes(name: str) -> bool:  # asked once every parameter is declared
            return bool(node.get_parameter("allow_unknown_parameters").value)

        params, ignored = declare_schema(node, self.schema, n_joints=7, extra_ok=other_nodes,
                                         unknown_hint=" (a shared /** parameter file: set allow_unknown_parameters:=true)")
        if ignored:
            node.get_logger().info(f"ignoring parameters meant for other nodes: {', '.join(sorted(ignored))}")
        return params

    def _body_names(self) -> set[str]:
        fn = getattr(self.plant, "body_names", None)
        if callable(fn):
            return set(fn())
        if fn is not None:
            return set(fn)
        model = getattr(self.plant, "model", None)
        if model is not None and hasattr(model, "nbody"):
            import mujoco

            return {mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, i) for i in range(model.nbody)} - {None}
        return set()

    # -- state -----------------------------------------------------------------------------
    def _init_state(self) -> None:
        p = self.params
        self.k = 0  # index of the latest published state
        self.states_published = 0  # distinct states
        self.state_republishes = 0
        self.commands_received = 0
        self.commands_used = 0
        self.commands_stale = 0  # tagged for another step (lockstep) / earlier step (realtime: late)
        self.commands_wrong_size = 0
        self.commands_untagged = 0
        self.misses_timeout = 0  # lockstep: steps run without their command (waited command_timeout, or not at all)
        self.misses_without_wait = 0  # lockstep: those of them run at once (controller gone, see _run_lockstep)
        self._timeouts_in_row = 0  # lockstep: consecutive steps without a command; reset by any received command
        self.max_consecutive_misses = 0
        self.first_command_step = None
        self.t_first_command = None
        self.last_command_step = None
        self.error_events: list[dict] = []
        self._last_errors: tuple[str, ...] = ()
        self.diverged = None
        # command mailbox: filled by the subscription callback, emptied by the loop
        self._cmd = np.zeros(self.n)
        self._cmd_ready = False
        self._have_command = False
        self.commands_held = 0
        self._tau_total = np.zeros(self.n)
        self._cmd_tag = None
        self._cmd_t = 0
        # latency ring [ns]
        self._lat = np.zeros(p.latency_capacity, dtype=np.int64)
        self._lat_n = 0
        self._jit = np.zeros(p.latency_capacity, dtype=np.int64)  # realtime publication jitter [ns]
        self._jit_n = 0
        self._t_pub = 0  # perf_counter_ns of the latest state publication
        self._t_pub_prev = 0  # ... and of the one before (state k-1 while state k is the latest)
        # between _step (k += 1) and the publication of state k the latest published state is k-1, already stepped
        self._unpublished = True
        self._prev_used = False  # the step of the latest stepped state used a command received for it
        # realtime timing
        self.rt_overruns = 0
        self.rt_resyncs = 0
        self.rt_late_commands = 0
        self.rt_max_jitter_ns = 0
        self.rt_jitter_over_100us = 0
        self.rt_jitter_over_500us = 0
        # disturbances
        self._dist_tau = None
        self._wrench = None
        self._dist_tag = None  # step tag of the last disturbance torque (None: untagged)
        self._wrench_ns = None  # stamp of the last disturbance wrench [ns]
        self.disturbance_timeouts = 0  # lockstep_wait_disturbance: steps run without their disturbance (timeout)
        self.disturbances_waited = 0  # lockstep_wait_disturbance: steps whose disturbance was awaited and received
        self._dist_gated = False
        self._warned_bodies: set[str] = set()
        self._warned_sizes = 0
        self._rec = None
        self.wall_start = None
        self.wall_end = None

    # -- ROS interfaces --------------------------------------------------------------------
    def _make_ros_interfaces(self) -> None:
        from diagnostic_msgs.msg import DiagnosticArray
        from geometry_msgs.msg import WrenchStamped
        from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
        from rosgraph_msgs.msg import Clock
        from sensor_msgs.msg import JointState
        from std_msgs.msg import Float64MultiArray
        from std_srvs.srv import Trigger

        p = self.params
        node = self.node
        reliable10 = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST)
        # states, truth and clock: a deep writer history (KEEP_LAST, never blocks) so that a reliable reader
        # starved for a moment (the bag recorder while Python writes) still gets every sample resent
        reliable_deep = QoSProfile(depth=PUB_DEPTH, reliability=ReliabilityPolicy.RELIABLE,
                                   history=HistoryPolicy.KEEP_LAST)
        self.pub_state = node.create_publisher(JointState, p.state_topic, reliable_deep)
        self.pub_truth = node.create_publisher(JointState, p.truth_topic, reliable_deep)
        self.pub_clock = node.create_publisher(Clock, p.clock_topic, reliable_deep)
        self.pub_diag = node.create_publisher(DiagnosticArray, p.diagnostics_topic, reliable10)
        if p.command_reliability == "reliable":
            # no loss (lockstep with a reliable publisher); tagged duplicates are dropped as stale
            cmd_qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST)
        else:
            # best effort depth 1: matches reliable and best-effort publishers, never queues stale torques and,
            # like FCI's UDP, a lost packet is lost (a reliable reader would hold newer samples behind a gap)
            cmd_qos = QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT, history=HistoryPolicy.KEEP_LAST)
        self.sub_cmd = node.create_subscription(Float64MultiArray, p.command_topic, self._on_command, cmd_qos)
        self.sub_dtau = node.create_subscription(Float64MultiArray, p.disturbance_torque_topic,
                                                 self._on_disturbance_torque, reliable10)
        self.sub_wrench = node.create_subscription(WrenchStamped, p.disturbance_wrench_topic,
                                                   self._on_disturbance_wrench, reliable10)
        self.srv_recovery = node.create_service(Trigger, "~/error_recovery", self._on_error_recovery)

        names = list(p.joint_names)
        # messages reused every step; numpy views write into their arrays in place
        self.msg_state = JointState()
        self.msg_state.name = names
        self.msg_truth = JointState()
        self.msg_truth.name = names
        for msg in (self.msg_state, self.msg_truth):
            msg.position = array.array("d", [0.0] * self.n)
            msg.velocity = array.array("d", [0.0] * self.n)
            msg.effort = array.array("d", [0.0] * self.n)
        self.v_q = np.frombuffer(self.msg_state.position, dtype=float)
        self.v_dq = np.frombuffer(self.msg_state.velocity, dtype=float)
        self.v_tau = np.frombuffer(self.msg_state.effort, dtype=float)
        self.v_tq = np.frombuffer(self.msg_truth.position, dtype=float)
        self.v_tdq = np.frombuffer(self.msg_truth.velocity, dtype=float)
        self.v_text = np.frombuffer(self.msg_truth.effort, dtype=float)
        self.msg_clock = Clock()
        self._DiagnosticArray = DiagnosticArray

    def _on_command(self, msg) -> None:
        t = time.perf_counter_ns()
        self.commands_received += 1
        data = msg.data
        if len(data) != self.n:
            self.commands_wrong_size += 1
            if self._warned_sizes < 3:
                self._warned_sizes += 1
                self.node.get_logger().warning(
                    f"command with {len(data)} values ignored (need {self.n}); counted as wrong_size")
            return
        self._timeouts_in_row = 0  # the controller is alive: lockstep waits for commands again
        dims = msg.layout.dim
        tag = msg.layout.data_offset if (len(dims) > 0 and dims[0].label == STEP_LABEL) else None
        if tag is None:
            self.commands_untagged += 1
        prev = (self.k - 1) & U32
        if self._unpublished:
            # state k is not published yet (realtime: waiting for T_k): the latest published state, k-1, was
            # already stepped — a command now (tagged k-1 or untagged) is late for it, never one for k
            if tag is None or tag == prev:
                self._late(t - self._t_pub)
            self.commands_stale += 1
            return
        if tag is not None and tag != (self.k & U32):
            if tag == prev:
                self._late(t - self._t_pub_prev)
            self.commands_stale += 1
            return
        self._cmd[:] = np.frombuffer(data, dtype=float) if isinstance(data, array.array) else data
        if not self._cmd_ready:
            self._record_latency(t - self._t_pub)
        self._cmd_ready = True
        self._have_command = True
        self._cmd_tag = tag
        self._cmd_t = t

    def _late(self, latency_ns: int) -> None:
        """An answer to state k-1 after its step ran: late (realtime) unless that step had its command."""
        if self._prev_used or self.states_published == 0:
            return  # a duplicate answer, not a late one
        self._record_latency(latency_ns)  # the latency of a late answer still says something about the loop
        if self.timing == "realtime":
            self.rt_late_commands += 1

    def _record_latency(self, dt_ns: int) -> None:
        if self.states_published <= 1 and self.timing == "lockstep":
            return  # state 0 may have been republished: its latency means nothing
        cap = self._lat.shape[0]
        self._lat[self._lat_n % cap] = dt_ns
        self._lat_n += 1

    def _on_disturbance_torque(self, msg) -> None:
        dims = msg.layout.dim
        self._dist_tag = msg.layout.data_offset if (len(dims) > 0 and dims[0].label == STEP_LABEL) else None
        data = np.asarray(msg.data, dtype=float)
        if data.size == 0:
            self._dist_tau = None
            return
        if data.size != self.n or not np.all(np.isfinite(data)):
            self.node.get_logger().warning(
                f"disturbance torque ignored: need {self.n} finite values, got {data.tolist()}")
            return
        self._dist_tau = data.copy()

    def _on_disturbance_wrench(self, msg) -> None:
        self._wrench_ns = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        body = msg.header.frame_id or self.params.wrench_default_body
        if self._bodies and body not in self._bodies:
            if body not in self._warned_bodies:
                self._warned_bodies.add(body)
                self.node.get_logger().warning(
                    f"disturbance wrench on unknown body {body!r} ignored; bodies: {', '.join(sorted(self._bodies))}")
            return
        f, m = msg.wrench.force, msg.wrench.torque
        w = np.array([f.x, f.y, f.z, m.x, m.y, m.z], dtype=float)
        if not np.all(np.isfinite(w)):
            self.node.get_logger().warning("disturbance wrench with non-finite values ignored")
            return
        self._wrench = None if not np.any(w) else (body, w[:3].copy(), w[3:].copy())

    def _on_error_recovery(self, request, response):
        before = tuple(self._errors())
        try:
            self.fci.recover()
        except Exception as exc:  # the FCI layer refuses (e.g. still violating a limit)
            response.success = False
            response.message = f"error recovery failed: {exc}"
            return response
        response.success = True
        response.message = ("recovered from " + ", ".join(before)) if before else "no error to recover from"
        self.node.get_logger().info(response.message)
        return response

    # -- one step ----------------------------------------------------------------------------
    def _errors(self) -> tuple[str, ...]:
        return tuple(self.fci.state.errors)

    def _publish_state(self, republish: bool = False) -> None:
        plant = self.plant
        t_ns = self.k * self.dt_ns
        self.v_q[:] = plant.q
        self.v_dq[:] = plant.dq
        self.v_tau[:] = plant.tau_J()
        set_stamp(self.msg_state.header.stamp, t_ns)
        if not republish:
            self._t_pub_prev = self._t_pub
        self._t_pub = time.perf_counter_ns()
        self._unpublished = False
        self.pub_state.publish(self.msg_state)
        if self.k % self.params.truth_decimation == 0:
            self.v_tq[:] = self.v_q
            self.v_tdq[:] = self.v_dq
            self.v_text[:] = plant.external_torque_truth()
            set_stamp(self.msg_truth.header.stamp, t_ns)
            self.pub_truth.publish(self.msg_truth)
        set_stamp(self.msg_clock.clock, t_ns)
        self.pub_clock.publish(self.msg_clock)
        if republish:
            self.state_republishes += 1
        else:
            self.states_published += 1
            if self.k % self.diag_every == 0:
                self._publish_diagnostics(t_ns)

    def _take_command(self):
        """The command answering state k, or None; empties the mailbox."""
        if not self._cmd_ready:
            return None
        self._cmd_ready = False
        self.commands_used += 1
        if self.first_command_step is None:
            self.first_command_step = self.k
            self.t_first_command = time.perf_counter()
        self.last_command_step = self.k
        return self._cmd

    def _step(self, command) -> None:
        """FCI cycle with the command answering state k (or None), plant step, k += 1."""
        plant = self.plant
        self._prev_used = command is not None
        if command is None and self.params.hold_last_command and self._have_command:
            command = self._cmd  # ros2_control forward controller: the last command is held
            self.commands_held += 1
        rec = self.fci.cycle(command, plant.q, plant.dq, plant.tau_ext_hat())
        self._rec = rec
        if rec.consecutive_misses > self.max_consecutive_misses:
            self.max_consecutive_misses = rec.consecutive_misses
        if rec.new_errors:
            for e in rec.new_errors:
                self.error_events.append({"error": e, "step": self.k, "t": self.k * self.control_dt,
                                          "last_command_step": self.last_command_step})
            self.node.get_logger().error(
                f"FCI error at step {self.k}: {', '.join(rec.new_errors)}; robot stopped (mode {rec.mode.name})")
        if rec.stopped:
            plant.step_braked(tau_ext=self._dist_tau, wrench=self._wrench)
        else:
            self._tau_total[:] = rec.tau_d
            self._tau_total += plant.gravity()
            plant.step(self._tau_total, tau_ext=self._dist_tau, wrench=self._wrench)
        self.k += 1
        self._unpublished = True

    def _publish_diagnostics(self, t_ns: int) -> None:
        from diagnostic_msgs.msg import DiagnosticStatus, KeyValue

        status = DiagnosticStatus()
        errs = self._errors()
        mode = self._mode()
        status.name = f"{NODE_NAME}: FCI"
        status.hardware_id = "mujoco_panda"
        status.level = DiagnosticStatus.ERROR if errs else DiagnosticStatus.OK
        status.message = mode + (": " + ", ".join(errs) if errs else "")
        values = {"robot_mode": mode, "current_errors": ",".join(errs), "step": self.k,
                  "sim_time": f"{t_ns * 1e-9:.3f}"}
        values.update(self._counters())
        status.values = [KeyValue(key=str(k), value=str(v)) for k, v in values.items()]
        msg = self._DiagnosticArray()
        set_stamp(msg.header.stamp, t_ns)
        msg.status = [status]
        self.pub_diag.publish(msg)

    def _mode(self) -> str:
        return self.fci.state.mode.name

    def _success_rate(self) -> float:
        return float(self.fci.success_rate())

    def _fci_counters(self) -> dict:
        st = self.fci.state
        return {"cycles": int(st.cycles), "commands_received": int(st.commands_received), "lost": int(st.lost),
                "rejected": int(st.rejected), "clamped": int(st.clamped), "rate_limited": int(st.rate_limited),
                "consecutive_misses": int(st.consecutive_misses)}

    def _step_counters(self) -> dict:
        """The bridge's own per-step counters, shared by /diagnostics and the summary."""
        return {
            "states_published": self.states_published,
            "state_republishes": self.state_republishes,
            "commands_received": self.commands_received,
            "commands_used": self.commands_used,
            "commands_stale": self.commands_stale,
            "commands_wrong_size": self.commands_wrong_size,
            "commands_untagged": self.commands_untagged,
            "misses_timeout": self.misses_timeout,
            "commands_held": self.commands_held,
            "misses_without_wait": self.misses_without_wait,
            "disturbance_timeouts": self.disturbance_timeouts,
            "disturbances_waited": self.disturbances_waited,
        }

    def _counters(self) -> dict:
        out = {"control_command_success_rate": round(self._success_rate(), 4), **self._step_counters()}
        out.update({f"fci.{k}": v for k, v in self._fci_counters().items()})
        if self.timing == "realtime":
            out.update({
                "rt.overruns": self.rt_overruns,
                "rt.resyncs": self.rt_resyncs,
                "rt.late_commands": self.rt_late_commands,
                "rt.max_jitter_us": round(self.rt_max_jitter_ns / 1e3, 1),
                "rt.jitter_over_100us": self.rt_jitter_over_100us,
                "rt.jitter_over_500us": self.rt_jitter_over_500us,
            })
        return out

    # -- main loops --------------------------------------------------------------------------
    def _spin(self, executor, timeout: float) -> None:
        if not self._rclpy.ok(context=self.node.context):
            raise _Stop
        executor.spin_once(timeout_sec=max(0.0, timeout))

    def _done(self) -> bool:
        return self.n_steps > 0 and self.k >= self.n_steps

    def run(self, executor) -> None:
        self.node.get_logger().info(
            f"ready: timing={self.timing}, control_dt={self.control_dt} s, duration={self.params.duration} s, "
            f"state {self.params.state_topic}, command {self.params.command_topic}")
        self.wall_start = time.perf_counter()
        try:
            if self.timing == "lockstep":
                self._run_lockstep(executor)
            else:
                self._run_realtime(executor)
        except _Stop:
            pass
        finally:
            self.wall_end = time.perf_counter()

    def _inputs_ready(self) -> bool:
        """Lockstep: the command for state k is in (and, with lockstep_wait_disturbance, the disturbance)."""
        self._dist_gated = False
        if not self._cmd_ready:
            return False
        if not self.params.lockstep_wait_disturbance:
            return True
        tau_gate = self.sub_dtau.get_publisher_count() > 0
        wrench_gate = self.sub_wrench.get_publisher_count() > 0
        self._dist_gated = tau_gate or wrench_gate
        if tau_gate and self._dist_tag != (self.k & U32):
            return False
        if wrench_gate and self._wrench_ns != self.k * self.dt_ns:
            return False
        return True

    def _run_lockstep(self, executor) -> None:
        p = self.params
        log = self.node.get_logger()
        t_start = time.perf_counter()
        while self.sub_cmd.get_publisher_count() == 0:
            self._spin(executor, 0.01)
            if p.start_timeout > 0 and time.perf_counter() - t_start > p.start_timeout:
                raise TimeoutError(f"no publisher on {p.command_topic} after start_timeout={p.start_timeout} s")
        log.info("command publisher matched; publishing state 0 until the first command")
        self._publish_state()
        next_re = time.perf_counter() + p.state_republish_period
        while not self._inputs_ready():
            now = time.perf_counter()
            if now >= next_re:
                self._publish_state(republish=True)
                next_re = now + p.state_republish_period
            if p.start_timeout > 0 and now - t_start > p.start_timeout:
                raise TimeoutError(f"no command on {p.command_topic} after start_timeout={p.start_timeout} s")
            self._spin(executor, min(0.01, next_re - now))
        log.info("first command received; lockstep running")
        timeout = p.command_timeout
        gone_after = p.max_consecutive_misses
        perf = time.perf_counter
        while True:
            ready = self._inputs_ready()
            if not ready and self._timeouts_in_row >= gone_after:
                # FCI's max_consecutive_misses steps in a row without a command: the controller is gone and
                # the robot stopped (communication_constraints_violation); run the remaining steps without
                # waiting, still taking whatever arrived, until any command arrives again
                self._spin(executor, 0.0)
                ready = self._inputs_ready()
                if not ready:
                    if self._cmd_ready:
                        self.disturbance_timeouts += 1
                    else:  # (a stale command reset _timeouts_in_row: the next step waits again)
                        self.misses_timeout += 1
                        self.misses_without_wait += 1
                        self._timeouts_in_row += 1
            elif not ready:
                deadline = perf() + timeout
                while not ready:
                    remaining = deadline - perf()
                    if remaining <= 0:
                        if self._cmd_ready:
                            self.disturbance_timeouts += 1
                        else:
                            self.misses_timeout += 1
                            self._timeouts_in_row += 1
                        break
                    self._spin(executor, remaining)
                    ready = self._inputs_ready()
            if ready and self._dist_gated:
                self.disturbances_waited += 1
            self._step(self._take_command())
            if self._done():
                return
            self._publish_state()

    def _run_realtime(self, executor) -> None:
        """1 kHz wall clock: state k is published at T_k = T_0 + k·dt; its command must arrive by T_{k+1}.

        The step is computed as soon as the command for k arrives (or at the deadline without it),
        then the loop waits for T_{k+1} to publish state k+1 on time: the result of a step does not
        depend on when it is computed, only on which command it used.
        """
        p = self.params
        dt_ns = self.dt_ns
        clock = time.perf_counter_ns
        resync_ns = p.realtime_resync_cycles * dt_ns
        busy_ns = round(p.realtime_busy_wait * 1e9)
        t_due = clock() + 2 * dt_ns
        while True:
            # -- publish state k on time
            while True:
                now = clock()
                remaining = t_due - now
                if remaining <= 0:
                    break
                if remaining > busy_ns:
                    self._spin(executor, (remaining - busy_ns) * 1e-9)
                    if busy_ns == 0:
                        now = clock()
                        break
            jitter = now - t_due
            self._jit[self._jit_n % self._jit.shape[0]] = jitter
            self._jit_n += 1
            self.rt_max_jitter_ns = max(self.rt_max_jitter_ns, jitter)
            if jitter > 100_000:
                self.rt_jitter_over_100us += 1
                if jitter > 500_000:
                    self.rt_jitter_over_500us += 1
                    if jitter > dt_ns:
                        self.rt_overruns += 1
                        if jitter > resync_ns:
                            self.rt_resyncs += 1
                            t_due = now
            self._publish_state()
            deadline = t_due + dt_ns
            # -- collect the command answering state k until the deadline
            while not self._cmd_ready:
                remaining = deadline - clock()
                if remaining <= 0:
                    break
                self._spin(executor, remaining * 1e-9)
            if self._cmd_ready and self._cmd_t > deadline:
                self._cmd_ready = False  # received after the deadline: lost for FCI
                self.rt_late_commands += 1
            self._step(self._take_command())
            if self._done():
                return
            t_due = deadline

    # -- summary -----------------------------------------------------------------------------
    def latency_stats(self) -> dict:
        n = min(self._lat_n, self._lat.shape[0])
        if n == 0:
            return {"count": 0}
        lat = self._lat[:n] * 1e-3  # µs
        return {"count": int(self._lat_n), "p50_us": float(np.percentile(lat, 50)),
                "p99_us": float(np.percentile(lat, 99)), "max_us": float(lat.max()),
                "mean_us": float(lat.mean()), "min_us": float(lat.min())}

    def _jitter_percentiles(self) -> dict:
        n = min(self._jit_n, self._jit.shape[0])
        if n == 0:
            return {"jitter_p50_us": None, "jitter_p99_us": None}
        jit = self._jit[:n] * 1e-3
        return {"jitter_p50_us": float(np.percentile(jit, 50)), "jitter_p99_us": float(np.percentile(jit, 99))}

    def summary(self) -> dict:
        """Everything a test or benchmark needs, JSON-ready.

        Keys: ``timing``, ``control_dt`` [s], ``steps`` (plant steps done), ``sim_time`` [s],
        ``wall_time`` [s, from run start incl. discovery], ``steps_per_second`` (steps per wall second
        from the first command on), ``loop_wall_time`` [s], ``cycles_since_first_command``,
        ``commands_in_time_fraction`` (FCI cycles of a running loop answered in time / all of them:
        the success rate over the whole run), ``states_published`` (distinct states),
        ``state_republishes``, ``commands_received`` / ``_used`` / ``_stale`` / ``_wrong_size`` /
        ``_untagged``, ``commands_held``, ``misses_timeout`` (lockstep: steps run without their command),
        ``misses_without_wait`` (lockstep: those run without waiting, the controller being gone),
        ``disturbance_timeouts`` / ``disturbances_waited`` (lockstep_wait_disturbance: steps run without /
        with the disturbance answering their state), ``max_consecutive_misses``, ``first_command_step``, ``last_command_step``,
        ``robot_mode``, ``current_errors``, ``error_events`` (list of {error, step, t,
        last_command_step}), ``control_command_success_rate``, ``fci`` (the FCI layer's counters),
        ``realtime`` (overruns, resyncs, late_commands, max_jitter_us, jitter_p50_us, jitter_p99_us,
        jitter_over_100us/500us; jitter = state publication − its nominal time T_k),
        ``latency`` (state publication → answering command, µs: count, p50, p99, max, mean, min),
        ``final`` (q, dq, tau_J), ``all_finite``, ``diverged`` (message or null), ``joint_names``.
        """
        end = self.wall_end or time.perf_counter()
        wall = end - (self.wall_start or end)
        steps = self.k
        if self.t_first_command is not None and end > self.t_first_command:
            loop_steps = steps - self.first_command_step
            loop_wall = end - self.t_first_command
        else:
            loop_steps, loop_wall = 0, 0.0
        in_loop = max(loop_steps, 0)
        fci = self._fci_counters()
        q, dq = np.asarray(self.plant.q, float), np.asarray(self.plant.dq, float)
        tau = np.asarray(self.plant.tau_J(), float)
        return {
            "node": NODE_NAME,
            "timing": self.timing,
            "control_dt": self.control_dt,
            "steps": steps,
            "sim_time": steps * self.control_dt,
            "wall_time": wall,
            "steps_per_second": loop_steps / loop_wall if loop_wall > 0 else None,
            "loop_wall_time": loop_wall,
            "cycles_since_first_command": in_loop,
            "commands_in_time_fraction": (fci["commands_received"] / (fci["commands_received"] + fci["lost"])
                                          if fci["commands_received"] + fci["lost"] else None),
            **self._step_counters(),
            "max_consecutive_misses": self.max_consecutive_misses,
            "first_command_step": self.first_command_step,
            "last_command_step": self.last_command_step,
            "robot_mode": self._mode(),
            "current_errors": list(self._errors()),
            "error_events": self.error_events,
            "control_command_success_rate": self._success_rate(),
            "fci": fci,
            "realtime": {
                "overruns": self.rt_overruns, "resyncs": self.rt_resyncs,
                "late_commands": self.rt_late_commands, "max_jitter_us": self.rt_max_jitter_ns / 1e3,
                **self._jitter_percentiles(),
                "jitter_over_100us": self.rt_jitter_over_100us, "jitter_over_500us": self.rt_jitter_over_500us,
            } if self.timing == "realtime" else None,
            "latency": self.latency_stats(),
            "final": {"q": q.tolist(), "dq": dq.tolist(), "tau_J": tau.tolist()},
            "all_finite": bool(np.all(np.isfinite(q)) and np.all(np.isfinite(dq)) and np.all(np.isfinite(tau))),
            "diverged": self.diverged,
            "joint_names": list(self.params.joint_names),
        }

    def write_summary(self) -> None:
        path = self.params.summary_path
        if not path:
            return
        os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
        tmp = path + ".tmp"
        with open(tmp, "w", encoding="utf-8") as fh:
            json.dump(self.summary(), fh, indent=1, default=float)
        os.replace(tmp, path)


# -- command line ----------------------------------------------------------------------------

def _allowed(p: Param) -> str:
    if p.kind is bool:
        return "true / false"
    if p.kind is str and p.choices is None:
        return "string" if p.size is None else f"{p.size} strings"
    return p.range_text()


def parameter_table(schema: Schema | None = None) -> str:
    """Markdown table of the bridge's parameters (own, plant, FCI), as in --help and the docs."""
    schema = schema or bridge_schema()
    owner = {n: "bridge" for n in BRIDGE_SCHEMA.names}
    for part in ("plant", "fci"):
        for n in _schema_names(part):
            owner.setdefault(n, part)
    rows = ["| parameter | from | type | default | allowed | description |", "|---|---|---|---|---|---|"]
    for p in schema.params:
        default = ros_default(p.default)
        rows.append(f"| `{p.name}` | {owner.get(p.name, '')} | {p.kind.__name__}{'[]' if p.size is not None else ''} "
                    f"| `{default!r}` | {_allowed(p)} | {p.description} |")
    return "\n".join(rows)


def _help_text() -> str:
    doc = (__doc__ or "").split("\n\n")[0]
    return (f"{doc}\n\nusage: {NODE_NAME} [--help] [--ros-args -p name:=value ... | --params-file FILE]\n\n"
            f"Topics, timing modes and the command-matching convention: docs/ros_graph.md.\n\n"
            f"Parameters:\n\n{parameter_table()}\n")


def main(argv=None) -> int:
    argv = list(sys.argv if argv is None else argv)
    from rclpy.utilities import remove_ros_args

    non_ros = remove_ros_args(argv)[1:]
    parser = argparse.ArgumentParser(prog=NODE_NAME, add_help=False)
    parser.add_argument("-h", "--help", action="store_true")
    args, rest = parser.parse_known_args(non_ros)
    if args.help:
        print(_help_text())
        return 0
    if rest:
        print(f"{NODE_NAME}: unexpected arguments {rest} (ROS parameters go after --ros-args)", file=sys.stderr)
        return 2

    import rclpy
    from rclpy.executors import ExternalShutdownException
    from rclpy.experimental import EventsExecutor

    rclpy.init(args=argv)
    bridge = None
    code = 0
    try:
        bridge = MujocoBridge()
        executor = EventsExecutor()
        executor.add_node(bridge.node)
        # startup objects (rclpy, numpy, mujoco) to the permanent generation: a full collection in the
        # 1 kHz loop then walks only what the loop allocated (otherwise ~ms pauses)
        gc.collect()
        gc.freeze()
        try:
            bridge.run(executor)
        except (KeyboardInterrupt, ExternalShutdownException):
            pass
        except TimeoutError as exc:
            print(f"{NODE_NAME}: {exc}", file=sys.stderr)
            code = 1
        except Exception as exc:
            if type(exc).__name__ == "SimulationDiverged":
                bridge.diverged = str(exc)
                print(f"{NODE_NAME}: simulation diverged at step {bridge.k}: {exc}", file=sys.stderr)
                code = 3
            else:
                raise
        finally:
            try:
                bridge.write_summary()
            finally:
                s = bridge.summary()
                print(f"{NODE_NAME}: done: {s['steps']} steps, {s['states_published']} states, "
                      f"{s['commands_used']} commands used, mode {s['robot_mode']}, "
                      f"errors {s['current_errors']}, {s['steps_per_second'] or 0:.0f} steps/s", flush=True)
    except ParameterError as exc:
        print(f"{NODE_NAME}: invalid parameter: {exc}", file=sys.stderr)
        code = 2
    except KeyboardInterrupt:
        pass
    finally:
        if bridge is not None:
            bridge.node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()
    return code


if __name__ == "__main__":
    sys.exit(main())
