"""``mujoco_bridge``: a robot behind FCI semantics as a ROS 2 node (lockstep or realtime) — the ROS face.

Three parts (docs/sim_bridge.md): this thin rclpy adapter (topics, QoS, /clock, /diagnostics, the
recovery service, parameters); the FCI loop :class:`adbsmc_ros.fci.bridge_loop.BridgeLoop` (schedule,
lockstep handshake, deadlines, lost packets, the 20-miss rule, jitter — over an injectable clock,
here the executor); and a robot backend (:class:`adbsmc_ros.fci.backend.RobotBackend`), here
:class:`sim_bridge.mujoco_backend.MujocoBackend`: the MuJoCo Panda behind FCI's torque rules. Per
control step k (``t_k = k · control_dt``, sim time)::

    publish /joint_states(k), truth(k), then /clock(t_k)       state first, clock second
    wait for the command answering state k                     lockstep: until it comes (or timeout)
                                                               realtime: until the cycle deadline
    backend.write(command or None)                             FCI rules, gravity added, plant steps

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

Command matching (a command tagged ``layout.dim[0].label == "step"``, ``layout.data_offset == k mod
2³²`` answers state k; untagged answers the latest published state), the timing modes and the
realtime rules (never publish early, the controller's deadline, the bridge's own overruns) are the
loop's: see :mod:`adbsmc_ros.fci.bridge_loop` and docs/ros_graph.md.

In both modes the robot is Idle (braked, no misses) until the first command; states keep flowing
while it is stopped or in error. ``duration`` > 0 [s sim] publishes states 0 … N−1 (N =
duration / control_dt), consumes N commands, steps N times, writes the summary and exits 0.

Summary (``summary_path``, JSON, written on exit also after Ctrl-C): counters, FCI state, the error
events with their step, the step of the last command used, round-trip latency statistics and the
final state; see :meth:`MujocoBridge.summary`.
"""
from __future__ import annotations

import json
import os
import re
import sys
import time

import numpy as np

from adbsmc_ros.core.params import Param, ParameterError, Params, Schema
from adbsmc_ros.fci.step_tag import STEP_LABEL, U32
from adbsmc_ros.ros.params import declare_schema, ParameterGuard, ros_default
from adbsmc_ros.ros.node_main import node_main
from adbsmc_ros.ros.qos import LOOP_DEPTH_LOCKSTEP, loop_publication_qos
from adbsmc_ros.ros.stamps import set_stamp
from adbsmc_ros.ros.rt import RT_PARAMS, apply_realtime_params
from adbsmc_ros.fci.step_tag import read_tag

__all__ = ["BRIDGE_SCHEMA", "STEP_LABEL", "MujocoBridge", "bridge_schema", "main"]

NODE_NAME = "mujoco_bridge"
PUB_DEPTH = LOOP_DEPTH_LOCKSTEP  # lockstep: KEEP_LAST depth of the /joint_states, truth and /clock publishers
DEFAULT_JOINTS = tuple(f"panda_joint{i}" for i in range(1, 8))
_NAME_RX = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")
_TOPIC_RX = re.compile(r"~?/?[A-Za-z_][A-Za-z0-9_/]*")

BRIDGE_SCHEMA = Schema(
    "mujoco_bridge",
    (
        Param("timing", str, "lockstep", description="lockstep (deterministic) or realtime (1 kHz wall clock)",
              choices=("lockstep", "realtime")),
        Param("joint_names", str, list(DEFAULT_JOINTS), size=7,
              description="names published in JointState, in plant joint order (e.g. fer_joint1..7); "
                          "default: the robot's (robot:=fr3: fr3_joint1..7)"),
        Param("duration", float, 0.0, "s", "sim time to run, then exit 0 (0: run until stopped)", lo=0.0),
        Param("command_timeout", float, 0.5, "s", "lockstep: wall time to wait for the command of a step "
              "before it counts as a miss", lo=0.0, lo_open=True, hi=60.0),
        Param("start_timeout", float, 0.0, "s", "lockstep: wall time to wait for a controller before step 0; "
              "exceeded → exit 1 (0: wait forever)", lo=0.0),
        Param("state_republish_period", float, 0.05, "s", "lockstep: republish state 0 this often (wall) until "
              "the first command arrives", lo=0.001, hi=10.0),
        Param("realtime_resync_cycles", int, 20, "", "no effect (kept so that parameter files stay valid): "
              "realtime restarts its schedule after every bridge overrun, see realtime_overrun_margin",
              lo=2, hi=100000),
        Param("realtime_overrun_margin", float, 0.0005, "s", "realtime: the bridge publishing a state, or waking "
              "at a deadline, this late is its own overrun (bridge_overruns; the schedule restarts, the controller "
              "keeps a full period; never a controller miss)", lo=0.0, lo_open=True, hi=0.1),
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
        Param("wrench_default_body", str, "panda_hand", description="body for a wrench with empty frame_id "
              "(robot:=fr3: fr3_link8, the flange: the FR3 model has no hand)"),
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
              "command (step k), wrench stamped t_k (only when that torque announces one, layout.dim[1].label "
              "'wrench'; always when it does not say) — before stepping, so step k applies the disturbance "
              "computed from state k (deterministic injection); false: apply whatever was received"),
        Param("success_rate_warn", float, 0.95, "", "/diagnostics WARN while a loop runs and "
              "control_command_success_rate is below this (or a lockstep step timed out since the last status)",
              lo=0.0, hi=1.0),
        Param("disturbance_torque_max", float, 1000.0, "N·m", "a joint disturbance with |τ| above this is rejected "
              "(counted, warned)", lo=0.0, lo_open=True),
        Param("disturbance_force_max", float, 1.0e4, "N", "a disturbance wrench with |F| above this is rejected",
              lo=0.0, lo_open=True),
        Param("disturbance_moment_max", float, 1.0e3, "N·m", "a disturbance wrench with |M| above this is rejected",
              lo=0.0, lo_open=True),
        Param("warn_period", float, 1.0, "s", "throttle period of warnings about rejected inputs", lo=0.0),
        Param("allow_unknown_parameters", bool, False, description="ignore parameters the bridge does not "
              "know (for a parameter file shared by all nodes under /**); false: they are errors"),
        Param("summary_path", str, "", description="write the run summary as JSON here on exit ('' = none)"),
        Param("latency_capacity", int, 200000, "", "round-trip latencies kept for the summary (ring)", lo=1,
              hi=10_000_000),
        *RT_PARAMS,
    ),
)


#: parameters the running bridge applies when changed (ros2 param set); every other one is read_only
DYNAMIC = ("success_rate_warn", "disturbance_torque_max", "disturbance_force_max", "disturbance_moment_max",
           "warn_period")


def _part_schemas() -> dict[str, Schema]:
    """The schemas besides the bridge's own: the backend's (plant, FCI rules) and the loop's."""
    from adbsmc_ros.fci.bridge_loop import LOOP_SCHEMA
    from sim_bridge.mujoco_backend import BACKEND_SCHEMAS

    return {**BACKEND_SCHEMAS, "loop": LOOP_SCHEMA}


def bridge_schema() -> Schema:
    """The bridge's own parameters plus the plant's, the FCI rules' and the loop's, as one flat schema."""
    params: dict[str, Param] = {}
    for schema in (BRIDGE_SCHEMA, *_part_schemas().values()):
        for p in schema.params:
            old = params.get(p.name)
            if old is not None:
                if (old.kind, old.size, ros_default(old.default)) != (p.kind, p.size, ros_default(p.default)):
                    raise RuntimeError(f"parameter '{p.name}' declared differently by two schemas ({schema.name})")
                continue  # shared (e.g. control_dt): one value goes to both
            params[p.name] = p
    return Schema("mujoco_bridge", tuple(params.values()))


def _schema_names(name: str) -> tuple[str, ...]:
    return _part_schemas()[name].names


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


class RosClock:
    """The loop's :class:`~adbsmc_ros.fci.bridge_loop.Clock` on rclpy: wall time, and waits that spin the executor
    (so the subscription callbacks run inside ``wait``)."""

    now_ns = staticmethod(time.perf_counter_ns)

    def __init__(self, context):
        import rclpy

        self._ok = rclpy.ok
        self._context = context
        self.executor = None  # set by main once the executor exists

    def wait(self, timeout_ns: int) -> None:
        from adbsmc_ros.fci.bridge_loop import LoopStop

        if not self._ok(context=self._context):
            raise LoopStop
        self.executor.spin_once(timeout_sec=max(0, timeout_ns) * 1e-9)

    @staticmethod
    def sleep_until(t_ns: int) -> None:
        while time.perf_counter_ns() < t_ns:
            pass


class MujocoBridge:
    """The ROS face: owns the rclpy node, the backend (MuJoCo Panda + FCI rules) and the loop; :meth:`run`."""

    def __init__(self, context=None):
        from rclpy.node import Node

        self.node = Node(NODE_NAME, context=context, start_parameter_services=True)
        self.schema = bridge_schema()
        self.params = self._read_params()
        validate_bridge_params(self.params)
        p = self.params
        self.realtime = apply_realtime_params(p, self.node.get_logger())

        from adbsmc_ros.fci.backend import SimInputs
        from adbsmc_ros.fci.bridge_loop import BridgeLoop, LoopConfig
        from sim_bridge.mujoco_backend import MujocoBackend

        # each object validates its own cross-parameter rules (ParameterError naming the parameters)
        parts = _part_schemas()
        self.backend = MujocoBackend({k: p[k] for k in parts["plant"].names + parts["fci"].names
                                      + parts["delay"].names})
        self.sim = self.backend if isinstance(self.backend, SimInputs) else None
        self.n = int(self.backend.n)
        if self.n != 7:
            raise ParameterError(f"the plant has {self.n} joints; the bridge publishes 7 joint_names")
        self.control_dt = float(self.backend.control_dt)
        self.dt_ns = int(round(self.control_dt * 1e9))
        self.n_steps = int(round(p.duration / self.control_dt)) if p.duration > 0 else 0
        self.diag_every = max(1, int(round(p.diagnostics_period / self.control_dt)))
        self.timing = p.timing
        self._bodies = self.sim.body_names() if self.sim is not None else set()
        if self.sim is not None and p.wrench_default_body not in self._bodies:
            raise ParameterError(f"parameter 'wrench_default_body' = {p.wrench_default_body!r} is not a body "
                                 f"of the model; bodies: {', '.join(sorted(self._bodies))}")
        cfg = LoopConfig(
            timing=p.timing, control_dt_ns=self.dt_ns, n_steps=self.n_steps,
            command_timeout_ns=round(p.command_timeout * 1e9), start_timeout_ns=round(p.start_timeout * 1e9),
            republish_ns=round(p.state_republish_period * 1e9), busy_wait_ns=round(p.realtime_busy_wait * 1e9),
            overrun_margin_ns=round(p.realtime_overrun_margin * 1e9), hold_last_command=p.hold_last_command,
            wait_disturbance=p.lockstep_wait_disturbance, max_consecutive_misses=p.max_consecutive_misses,
            success_window=p.success_window, ring_capacity=p.latency_capacity, command_source=p.command_topic)
        self.clock = RosClock(self.node.context)
        self.loop = BridgeLoop(self.backend, self.clock, cfg, hooks=self)
        self.loop.log_info = self.node.get_logger().info
        self.diverged = None
        self._dist_tag = None  # step tag of the last disturbance torque (None: untagged)
        self._dist_wrench = None  # that torque message announces a wrench for its step (None: does not say)
        self._wrench_ns = None  # stamp of the last disturbance wrench [ns]
        from sim_bridge.inputs import WarnOnce

        self._warned_bodies = WarnOnce(capacity=16)  # names come from the network: bounded
        self._warned_sizes = 0
        self.disturbances_rejected = 0
        self._diag_misses = 0
        self._make_ros_interfaces()

    # -- parameters ------------------------------------------------------------------------
    def _read_params(self) -> Params:
        node = self.node

        def other_nodes(name: str) -> bool:  # asked once every parameter is declared
            return bool(node.get_parameter("allow_unknown_parameters").value)

        # -p robot:=fr3: joint names, FCI limits and the default wrench body follow the robot unless given
        from sim_bridge.mujoco_backend import robot_defaults
        from sim_bridge.panda_mjcf import ROBOT_MJCF

        given = getattr(node, "_parameter_overrides", {}).get("robot")
        robot = given.value if given is not None else "panda"
        defaults = robot_defaults(robot) if robot != "panda" and robot in ROBOT_MJCF else {}
        params, ignored = declare_schema(node, self.schema, n_joints=7, defaults=defaults, extra_ok=other_nodes,
                                         dynamic=DYNAMIC, unknown_hint=" (a shared /** parameter file: set allow_unknown_parameters:=true)")
        self.guard = ParameterGuard({k: (self.schema[k], 7) for k in DYNAMIC}, {k: params[k] for k in DYNAMIC},
                                    self._apply_parameters).install(node)
        if ignored:
            node.get_logger().info(f"ignoring parameters meant for other nodes: {', '.join(sorted(ignored))}")
        return params

    def _apply_parameters(self, changes: dict) -> None:
        """Runtime changes of DYNAMIC parameters (validated by the guard): read at each use."""
        self.params = self.params.replace(**changes)
        self.node.get_logger().info("parameters changed: " + ", ".join(f"{k}={v}" for k, v in changes.items()))

    # -- ROS interfaces --------------------------------------------------------------------
    def _make_ros_interfaces(self) -> None:
        import array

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
        # what the loop publishes (adbsmc_ros/ros/qos.py, docs/ros_graph.md): realtime best effort (a lagging
        # reader loses samples, the loop never waits), lockstep reliable with a deep history (complete bags)
        loop_qos = loop_publication_qos(p.timing)
        self.pub_state = node.create_publisher(JointState, p.state_topic, loop_qos)
        self.pub_truth = node.create_publisher(JointState, p.truth_topic, loop_qos) if self.sim else None
        self.pub_clock = node.create_publisher(Clock, p.clock_topic, loop_qos)
        self.pub_diag = node.create_publisher(DiagnosticArray, p.diagnostics_topic,
                                              reliable10 if p.timing == "lockstep" else loop_qos)
        if p.command_reliability == "reliable":
            # no loss (lockstep with a reliable publisher); tagged duplicates are dropped as stale
            cmd_qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST)
        else:
            # best effort depth 1: matches reliable and best-effort publishers, never queues stale torques and,
            # like FCI's UDP, a lost packet is lost (a reliable reader would hold newer samples behind a gap)
            cmd_qos = QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT, history=HistoryPolicy.KEEP_LAST)
        self.sub_cmd = node.create_subscription(Float64MultiArray, p.command_topic, self._on_command, cmd_qos)
        self.sub_dtau = self.sub_wrench = None
        if self.sim is not None:
            self.sub_dtau = node.create_subscription(Float64MultiArray, p.disturbance_torque_topic,
                                                     self._on_disturbance_torque, reliable10)
            self.sub_wrench = node.create_subscription(WrenchStamped, p.disturbance_wrench_topic,
                                                       self._on_disturbance_wrench, reliable10)
        self.srv_recovery = node.create_service(Trigger, "~/error_recovery", self._on_error_recovery)
        self.srv_guiding = (node.create_service(Trigger, "~/guiding_recovery", self._on_guiding)
                            if hasattr(self.backend, "guide") else None)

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

    # -- callbacks (run inside the loop's clock.wait) ---------------------------------------
    def _on_command(self, msg) -> None:
        data = msg.data
        if len(data) != self.n and self._warned_sizes < 3:
            self._warned_sizes += 1
            self.node.get_logger().warning(
                f"command with {len(data)} values ignored (need {self.n}); counted as wrong_size")
        tag = read_tag(msg.layout)
        self.loop.offer_command(data, tag)

    def _reject_disturbance(self, why: str) -> None:
        self.disturbances_rejected += 1
        self.node.get_logger().warning(f"{why}: ignored ({self.disturbances_rejected} rejected so far)",
                                       throttle_duration_sec=self.params.warn_period)

    def _on_disturbance_torque(self, msg) -> None:
        from sim_bridge.inputs import InputRejected, check_disturbance_torque

        dims = msg.layout.dim
        self._dist_tag = read_tag(msg.layout)
        # the injector says whether a wrench message answers this state too (None: not said — wait for one)
        self._dist_wrench = (dims[1].label == "wrench") if (len(dims) > 1 and dims[1].label in
                                                            ("wrench", "no_wrench")) else None
        try:
            tau = check_disturbance_torque(msg.data, self.n, self.params.disturbance_torque_max)
        except InputRejected as exc:
            self._reject_disturbance(str(exc))
            return
        self.sim.set_disturbance_torque(tau)

    def _on_disturbance_wrench(self, msg) -> None:
        from sim_bridge.inputs import InputRejected, check_wrench

        self._wrench_ns = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        body = msg.header.frame_id or self.params.wrench_default_body
        f, m = msg.wrench.force, msg.wrench.torque
        p = self.params
        try:
            wrench = check_wrench(body, (f.x, f.y, f.z), (m.x, m.y, m.z), self._bodies, p.disturbance_force_max,
                                  p.disturbance_moment_max)
        except InputRejected as exc:
            if body not in self._bodies and self._warned_bodies.first(body):
                self.disturbances_rejected += 1  # once per new name (bounded), with the model's bodies
                self.node.get_logger().warning(f"{exc}: ignored; bodies: {', '.join(sorted(self._bodies))}")
            else:
                self._reject_disturbance(str(exc))
            return
        self.sim.set_disturbance_wrench(wrench)

    def _on_error_recovery(self, request, response):
        """``~/error_recovery``: libfranka's automaticErrorRecovery — refused while a loop runs."""
        response.success, response.message = self.loop.recover()
        if response.success:
            self.node.get_logger().info(f"error recovery: {response.message}")
        else:
            self.node.get_logger().warning(f"error recovery: {response.message}")
        return response

    def _on_guiding(self, request, response):
        """``~/guiding_recovery``: the robot's guiding as a documented recovery move — every joint beyond
        its limit is moved back to ``limit_recovery_margin`` inside it, the arm at rest; mode Guiding
        until ``~/error_recovery``. Refused while a loop runs."""
        response.success, response.message = self.backend.guide()
        self.node.get_logger().info(f"guiding: {response.message}")
        return response

    # -- the loop's hooks ----------------------------------------------------------------------
    def publish(self, k: int, state, republish: bool) -> None:
        t_ns = k * self.dt_ns
        self.v_q[:] = state.q
        self.v_dq[:] = state.dq
        self.v_tau[:] = state.tau_J
        set_stamp(self.msg_state.header.stamp, t_ns)
        self.pub_state.publish(self.msg_state)
        if self.pub_truth is not None and k % self.params.truth_decimation == 0:
            self.v_tq[:] = state.q
            self.v_tdq[:] = state.dq
            self.v_text[:] = self.sim.external_torque_truth()
            set_stamp(self.msg_truth.header.stamp, t_ns)
            self.pub_truth.publish(self.msg_truth)
        set_stamp(self.msg_clock.clock, t_ns)
        self.pub_clock.publish(self.msg_clock)
        if not republish and k % self.diag_every == 0:
            self._publish_diagnostics(t_ns)

    def command_matched(self) -> bool:
        return self.sub_cmd.get_publisher_count() > 0

    def disturbance_ready(self, k: int):
        if self.sub_dtau is None:
            return None
        tau_gate = self.sub_dtau.get_publisher_count() > 0
        wrench_gate = self.sub_wrench.get_publisher_count() > 0
        if not (tau_gate or wrench_gate):
            return None
        if tau_gate and self._dist_tag != (k & U32):
            return False
        if wrench_gate and (self._dist_wrench is not False or not tau_gate) and self._wrench_ns != k * self.dt_ns:
            return False  # a wrench answering state k is announced (or, not told, expected)
        return True

    def on_errors(self, k: int, errors: tuple[str, ...]) -> None:
        self.node.get_logger().error(
            f"FCI error at step {k}: {', '.join(errors)}; robot stopped (mode {self.backend.mode()})")

    # -- diagnostics -----------------------------------------------------------------------
    def _publish_diagnostics(self, t_ns: int) -> None:
        from diagnostic_msgs.msg import DiagnosticStatus, KeyValue

        status = DiagnosticStatus()
        errs = self.backend.errors()
        mode = self.backend.mode()
        status.name = f"{NODE_NAME}: FCI"
        status.hardware_id = self.backend.hardware_id
        rate = self.loop.success_rate()
        misses = int(self.loop.step_counters().get("misses_timeout", 0))
        timed_out = misses > self._diag_misses
        self._diag_misses = misses
        low = self.backend.running and rate < self.params.success_rate_warn
        if errs:
            status.level = DiagnosticStatus.ERROR
            status.message = mode + ": " + ", ".join(errs)
        elif low or timed_out:
            status.level = DiagnosticStatus.WARN
            status.message = mode + ": " + "; ".join(
                m for m, on in ((f"control_command_success_rate {rate:.2f} < {self.params.success_rate_warn:g}", low),
                                ("lockstep command timeout (the controller did not answer in time)", timed_out)) if on)
        else:
            status.level = DiagnosticStatus.OK
            status.message = mode
        values = {"robot_mode": mode, "current_errors": ",".join(errs), "step": self.loop.k,
                  "sim_time": f"{t_ns * 1e-9:.3f}"}
        values.update(self._counters())
        status.values = [KeyValue(key=str(k), value=str(v)) for k, v in values.items()]
        msg = self._DiagnosticArray()
        set_stamp(msg.header.stamp, t_ns)
        msg.status = [status]
        self.pub_diag.publish(msg)

    def _counters(self) -> dict:
        loop = self.loop
        out = {"control_command_success_rate": round(loop.success_rate(), 4), **loop.step_counters(),
               "disturbances_rejected": self.disturbances_rejected}
        out.update({f"fci.{k}": v for k, v in loop.fci_counters().items()})
        if self.timing == "realtime":
            rt = loop.realtime_counters()
            out.update({f"rt.{k}": (round(v, 1) if isinstance(v, float) else v) for k, v in rt.items()
                        if k not in ("jitter_p50_us", "jitter_p99_us")})
        return out

    # -- main ------------------------------------------------------------------------------
    def run(self) -> None:
        self.node.get_logger().info(
            f"ready: timing={self.timing}, control_dt={self.control_dt} s, duration={self.params.duration} s, "
            f"state {self.params.state_topic}, command {self.params.command_topic}")
        self.loop.run()

    # -- summary -----------------------------------------------------------------------------
    def latency_stats(self) -> dict:
        return self.loop.latency_stats()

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
        with the disturbance answering their state), ``bridge_overruns`` (realtime: cycles the bridge
        itself was late in — never controller misses), ``max_consecutive_misses``, ``first_command_step``,
        ``last_command_step``, ``robot_mode``, ``current_errors``, ``error_events`` (list of {error, step, t,
        last_command_step}), ``control_command_success_rate``, ``fci`` (the robot's counters and the packet
        rules': cycles, commands_received, lost, rejected, clamped, rate_limited, consecutive_misses),
        ``realtime`` (bridge_overruns (= overruns), slipped_cycles, resyncs, late_commands,
        min_jitter_us, max_jitter_us, jitter_p50_us, jitter_p99_us, jitter_early (published before T_k:
        must stay 0), jitter_over_100us/500us; jitter = state publication − its nominal time T_k),
        ``latency`` (state publication → answering command, µs: count, p50, p99, max, mean, min),
        ``final`` (q, dq, tau_J), ``all_finite``, ``diverged`` (message or null), ``joint_names``.
        """
        loop = self.loop
        now = time.perf_counter_ns()
        end = loop.wall_end_ns or now
        wall = (end - (loop.wall_start_ns or end)) * 1e-9
        steps = loop.k
        if loop.t_first_command_ns is not None and end > loop.t_first_command_ns:
            loop_steps = steps - loop.first_command_step
            loop_wall = (end - loop.t_first_command_ns) * 1e-9
        else:
            loop_steps, loop_wall = 0, 0.0
        fci = loop.fci_counters()
        final = self.backend.final_state()
        finite = all(bool(np.all(np.isfinite(final[key]))) for key in ("q", "dq", "tau_J"))
        return {
            "node": NODE_NAME,
            "timing": self.timing,
            "control_dt": self.control_dt,
            "steps": steps,
            "sim_time": steps * self.control_dt,
            "wall_time": wall,
            "steps_per_second": loop_steps / loop_wall if loop_wall > 0 else None,
            "loop_wall_time": loop_wall,
            "cycles_since_first_command": max(loop_steps, 0),
            "commands_in_time_fraction": (fci["commands_received"] / (fci["commands_received"] + fci["lost"])
                                          if fci["commands_received"] + fci["lost"] else None),
            **loop.step_counters(),
            "disturbances_rejected": self.disturbances_rejected,
            "max_consecutive_misses": loop.packets.max_consecutive,
            "first_command_step": loop.first_command_step,
            "last_command_step": loop.last_command_step,
            "robot_mode": self.backend.mode(),
            "current_errors": list(self.backend.errors()),
            "error_events": loop.error_events,
            "control_command_success_rate": loop.success_rate(),
            "fci": fci,
            "realtime": loop.realtime_counters() if self.timing == "realtime" else None,
            "latency": loop.latency_stats(),
            "final": final,
            "all_finite": finite,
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
    """Markdown table of the bridge's parameters (own, plant, FCI rules, loop), as in --help and the docs."""
    schema = schema or bridge_schema()
    owner = {n: "bridge" for n in BRIDGE_SCHEMA.names}
    for part in ("plant", "fci", "delay", "loop"):
        for n in _schema_names(part):
            owner.setdefault(n, part)
    rows = ["| parameter | from | type | default | allowed | description |", "|---|---|---|---|---|---|"]
    for p in schema.params:
        default = ros_default(p.default)
        rows.append(f"| `{p.name}` | {owner.get(p.name, '')} | {p.kind.__name__}{'[]' if p.size is not None else ''} "
                    f"| `{default!r}` | {_allowed(p)} | {p.description} |")
    return "\n".join(rows)


def parameter_rows() -> list[tuple[str, Param, bool]]:
    """(declared name, Param, settable at runtime) of every parameter the bridge declares (its own, the
    plant's, the FCI rules', the loop's)."""
    return [(p.name, p, p.name in DYNAMIC) for p in bridge_schema().params]


def _help_text() -> str:
    doc = (__doc__ or "").split("\n\n")[0]
    return (f"{doc}\n\nusage: {NODE_NAME} [--help] [--ros-args -p name:=value ... | --params-file FILE]\n\n"
            f"Topics, timing modes and the command-matching convention: docs/ros_graph.md.\n\n"
            f"Parameters:\n\n{parameter_table()}\n")


def _loop(bridge: MujocoBridge, executor) -> int:
    from sim_bridge.panda_plant import SimulationDiverged

    bridge.clock.executor = executor  # (node_main froze the start-up objects: gc.freeze)
    try:
        bridge.run()
    except TimeoutError as exc:
        print(f"{NODE_NAME}: {exc}", file=sys.stderr)
        return 1
    except SimulationDiverged as exc:
        bridge.diverged = str(exc)
        print(f"{NODE_NAME}: simulation diverged at step {bridge.loop.k}: {exc}", file=sys.stderr)
        return 3
    return 0


def _finish(bridge: MujocoBridge) -> None:
    try:
        bridge.write_summary()
    finally:
        s = bridge.summary()
        print(f"{NODE_NAME}: done: {s['steps']} steps, {s['states_published']} states, "
              f"{s['commands_used']} commands used, mode {s['robot_mode']}, "
              f"errors {s['current_errors']}, {s['steps_per_second'] or 0:.0f} steps/s", flush=True)


def main(argv=None) -> int:
    return node_main(NODE_NAME, argv, _help_text, MujocoBridge, _loop, _finish)


if __name__ == "__main__":
    sys.exit(main())
