"""``mujoco_bridge``: the simulated robot (MuJoCo Panda or FR3 behind FCI's torque rules) as a ROS 2 node.

:class:`MujocoBridge` is the shared bridge face (:class:`adbsmc_ros.nodes.bridge_face.BridgeFace`:
``/joint_states``, ``/clock``, ``/diagnostics``, the command topic, ``~/error_recovery``, the summary,
over :class:`~adbsmc_ros.fci.bridge_loop.BridgeLoop`, lockstep or realtime) over
:class:`sim_bridge.mujoco_backend.MujocoBackend`, plus what only a simulator has: the disturbance
inputs, the external-torque truth topic, ``~/guiding_recovery``, the lockstep disturbance gate, and its
parameter schema (its own, the plant's, the FCI rules', the loop's). States are stamped t_k = k ·
control_dt (the backend's time). docs/ros_graph.md (topics, timing modes, summary), docs/sim_bridge.md.
"""
from __future__ import annotations

from adbsmc_ros.ros.shutdown import STOP  # first: SIGINT/SIGTERM only set the stop flag from here on

import os
import re
import sys
import time

import numpy as np

from adbsmc_ros.core.params import Param, ParameterError, Params, Schema
from adbsmc_ros.fci.step_tag import STEP_LABEL, U32
from adbsmc_ros.nodes.bridge_face import EXIT_WRITE_FAILED, BridgeFace, qos
from adbsmc_ros.ros.params import declare_schema, ParameterGuard, ros_default
from adbsmc_ros.ros.node_main import node_main
from adbsmc_ros.ros.cdr import Float64MultiArrayReader, JointStateCodec
from adbsmc_ros.ros.qos import loop_publication_qos
from adbsmc_ros.ros.rt import RT_PARAMS, apply_realtime_params
from adbsmc_ros.fci.step_tag import read_tag

__all__ = ["BRIDGE_SCHEMA", "STEP_LABEL", "MujocoBridge", "bridge_schema", "main"]

NODE_NAME = "mujoco_bridge"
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
        Param("state_republish_period", float, 0.05, "s", "lockstep: republish the current state this often "
              "(wall) while its command or disturbance is missing (slow, or lost over a best-effort link)", lo=0.001, hi=10.0),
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
        Param("disturbance_reliability", str, "reliable", description="QoS reliability of the disturbance "
              "torque subscription: reliable (depth 10: a torque is held until replaced, so a one-off must not be "
              "lost) or best_effort (depth 1: an injector answering every state in lockstep, which republishes a "
              "state whose disturbance it misses); the wrench, sent on change only, is always reliable",
              choices=("best_effort", "reliable")),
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


class MujocoBridge(BridgeFace):
    """The simulator's face: the shared :class:`BridgeFace` over the MuJoCo backend, plus the disturbance
    inputs, the truth topic and the guiding service; :meth:`run`."""

    node_name = NODE_NAME

    def __init__(self, context=None):
        from rclpy.node import Node

        self.node = Node(NODE_NAME, context=context, start_parameter_services=True)
        self.schema = bridge_schema()
        self.params = self._read_params()
        validate_bridge_params(self.params)
        p = self.params
        self.realtime = apply_realtime_params(p, self.node.get_logger())

        from adbsmc_ros.fci.backend import SimInputs
        from adbsmc_ros.fci.bridge_loop import LoopConfig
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
        # the shared face: clock, loop, /joint_states, /clock, /diagnostics, commands, ~/error_recovery
        self.open_face(self.backend, cfg, joint_names=p.joint_names, state_topic=p.state_topic,
                       command_topic=p.command_topic, clock_topic=p.clock_topic, diagnostics_topic=p.diagnostics_topic,
                       diagnostics_period_ns=self.diag_every * self.dt_ns,
                       command_reliable=p.command_reliability == "reliable")
        self.diverged = None
        self._dist_tag = None  # step tag of the last disturbance torque (None: untagged)
        self._dist_wrench = None  # that torque message announces a wrench for its step (None: does not say)
        self._wrench_ns = None  # stamp of the last disturbance wrench [ns]
        from sim_bridge.inputs import WarnOnce

        self._warned_bodies = WarnOnce(capacity=16)  # names come from the network: bounded
        self.disturbances_rejected = 0
        self._diag_misses = 0
        self._make_sim_interfaces()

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

    # -- the simulator's ROS interfaces (the shared ones: BridgeFace.open_face) --------------------
    def _make_sim_interfaces(self) -> None:
        from geometry_msgs.msg import WrenchStamped
        from sensor_msgs.msg import JointState
        from std_msgs.msg import Float64MultiArray
        from std_srvs.srv import Trigger

        p = self.params
        node = self.node
        reliable10 = qos(10)
        # the truth as the states (BridgeFace; adbsmc_ros/ros/qos.py): realtime best effort, lockstep reliable deep
        self.pub_truth = (node.create_publisher(JointState, p.truth_topic, loop_publication_qos(p.timing))
                          if self.sim else None)
        self.sub_dtau = self.sub_wrench = None
        if self.sim is not None:
            dtau_qos = reliable10 if p.disturbance_reliability == "reliable" else qos(1, reliable=False)
            self.sub_dtau = node.create_subscription(Float64MultiArray, p.disturbance_torque_topic,
                                                     self._on_raw_disturbance_torque, dtau_qos, raw=True)
            self.sub_wrench = node.create_subscription(WrenchStamped, p.disturbance_wrench_topic,
                                                       self._on_disturbance_wrench, reliable10)
        self.srv_guiding = (node.create_service(Trigger, "~/guiding_recovery", self._on_guiding)
                            if hasattr(self.backend, "guide") else None)
        # the truth message is reused every step; numpy views write into its arrays in place
        # joint disturbances as raw CDR at the injector's layouts (or a learned one); the truth as a prepared
        # CDR buffer reused every step (adbsmc_ros/ros/cdr.py)
        n = self.n
        self.dtau_reader = Float64MultiArrayReader([([(STEP_LABEL, n, n), (label, 1, 1)], n)
                                                    for label in ("wrench", "no_wrench")])
        self.msg_truth = JointStateCodec(list(p.joint_names))
        self.v_tq, self.v_tdq, self.v_text = self.msg_truth.position, self.msg_truth.velocity, self.msg_truth.effort

    # -- callbacks (run inside the loop's clock.wait) ---------------------------------------
    def _reject_disturbance(self, why: str) -> None:
        self.disturbances_rejected += 1
        self.node.get_logger().warning(f"{why}: ignored ({self.disturbances_rejected} rejected so far)",
                                       throttle_duration_sec=self.params.warn_period)

    def _on_raw_disturbance_torque(self, raw: bytes) -> None:
        msg = self.dtau_reader.read(raw)
        if msg is None:
            self._reject_disturbance("a disturbance torque rclpy cannot decode")
            return
        self._on_disturbance_torque(msg)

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

    def _on_guiding(self, request, response):
        """``~/guiding_recovery``: the robot's guiding as a documented recovery move — every joint beyond
        its limit is moved back to ``limit_recovery_margin`` inside it, the arm at rest; mode Guiding
        until ``~/error_recovery``. Refused while a loop runs."""
        response.success, response.message = self.backend.guide()
        self.node.get_logger().info(f"guiding: {response.message}")
        return response

    # -- the loop's hooks (the shared ones: BridgeFace) ------------------------------------------
    def after_state(self, k: int, state, t_ns: int) -> None:
        if self.pub_truth is not None and k % self.params.truth_decimation == 0:
            self.v_tq[:] = state.q
            self.v_tdq[:] = state.dq
            self.v_text[:] = self.sim.external_torque_truth()
            self.msg_truth.set_stamp(t_ns)
            self.pub_truth.publish(self.msg_truth.to_bytes())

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

    # -- diagnostics and summary: the face's own parts ---------------------------------------------
    def warnings(self) -> list[str]:
        rate = self.loop.success_rate()
        misses = int(self.loop.counters.misses_timeout)
        timed_out = misses > self._diag_misses
        self._diag_misses = misses
        low = self.backend.running and rate < self.params.success_rate_warn
        return [m for m, on in ((f"control_command_success_rate {rate:.2f} < {self.params.success_rate_warn:g}", low),
                                ("lockstep command timeout (the controller did not answer in time)", timed_out)) if on]

    def face_counters(self) -> dict:
        return {"disturbances_rejected": self.disturbances_rejected}

    # -- main ------------------------------------------------------------------------------
    def run(self) -> None:
        self.node.get_logger().info(
            f"ready: timing={self.timing}, control_dt={self.control_dt} s, duration={self.params.duration} s, "
            f"state {self.params.state_topic}, command {self.params.command_topic}")
        self.loop.run()

    # -- summary ---------------------------------------------------------------------------
    def summary_extra(self) -> dict:
        """The simulator's summary keys besides the common ones (docs/ros_graph.md "Summary file"): ``sim_time``,
        ``commands_in_time_fraction`` (FCI cycles of a running loop answered in time / all of them),
        ``final`` (q, dq, tau_J), ``all_finite``, ``diverged`` (message or null)."""
        fci = self.loop.fci_counters()
        final = self.backend.final_state()
        finite = all(bool(np.all(np.isfinite(final[key]))) for key in ("q", "dq", "tau_J"))
        return {
            "sim_time": self.loop.k * self.control_dt,
            "commands_in_time_fraction": (fci["commands_received"] / (fci["commands_received"] + fci["lost"])
                                          if fci["commands_received"] + fci["lost"] else None),
            "final": final,
            "all_finite": finite,
            "diverged": self.diverged,
        }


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
    bridge.clock.stopped = STOP  # SIGINT/SIGTERM: the loop ends at its next wait (a state published, not stepped)
    try:
        bridge.run()
        if bridge.timing == "lockstep":
            wait_acknowledged(bridge)
    except TimeoutError as exc:
        print(f"{NODE_NAME}: {exc}", file=sys.stderr)
        return 1
    except SimulationDiverged as exc:
        bridge.diverged = str(exc)
        print(f"{NODE_NAME}: simulation diverged at step {bridge.loop.k}: {exc}", file=sys.stderr)
        return 3
    return 0


#: s: how long a lockstep bridge waits at its end for its reliable readers (the recorder) to acknowledge every
#: sample it published (a bound, never reached when the reader lives: it acknowledges within a heartbeat)
ACK_TIMEOUT = 120.0


def wait_acknowledged(bridge: MujocoBridge, timeout: float = ACK_TIMEOUT) -> bool:
    """Lockstep's completeness by design: before it exits, the bridge waits (bounded by ``timeout``, ended
    early by a stop) until every reliable reader of its loop topics (states, clock, truth, diagnostics) has
    acknowledged every sample — a writer that exits takes its unacknowledged samples with it, and a tail that
    never arrived leaves no sequence gap for the recorder to count. Logs how long it took; returns whether
    everything was acknowledged."""
    import rclpy
    from rclpy.duration import Duration

    pubs = [pub for pub in (bridge.pub_state, bridge.pub_clock, bridge.pub_truth, bridge.pub_diag) if pub is not None]
    t0 = time.monotonic()
    left = list(pubs)
    # a stop (SIGINT/SIGTERM: our flag; rclpy's own handlers are off, so rclpy.ok() stays true) ends the wait
    while left and time.monotonic() - t0 < timeout and not STOP.requested and rclpy.ok(context=bridge.node.context):
        left = [pub for pub in left if not pub.wait_for_all_acked(Duration(seconds=0.5))]
    log = bridge.node.get_logger()
    if left:
        log.warning(f"end: {', '.join(pub.topic_name for pub in left)} not acknowledged by every reliable reader "
                    f"after {time.monotonic() - t0:.1f} s: a recorder may lack their last samples")
        return False
    log.info(f"end: every sample acknowledged by the reliable readers in {time.monotonic() - t0:.2f} s")
    return True


def _finish(bridge: MujocoBridge) -> int:
    written = True
    try:
        written = bridge.write_summary(bridge.params.summary_path)
    finally:
        s = bridge.summary()
        print(f"{NODE_NAME}: done: {s['steps']} steps, {s['states_published']} states, "
              f"{s['commands_used']} commands used, mode {s['robot_mode']}, "
              f"errors {s['current_errors']}, {s['steps_per_second'] or 0:.0f} steps/s", flush=True)
    return 0 if written else EXIT_WRITE_FAILED


def main(argv=None) -> int:
    # the bridge renders nothing: without this, importing mujoco imports glfw, whose library probe runs a python
    # child in the node's process group — a SIGINT to the group in those instants is a traceback in the log
    os.environ.setdefault("MUJOCO_GL", "disable")
    return node_main(NODE_NAME, argv, _help_text, MujocoBridge, _loop, _finish)


if __name__ == "__main__":
    sys.exit(main())
