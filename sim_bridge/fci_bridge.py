"""``fci_bridge``: a Franka robot (FR3) through pylibfranka, with the ROS face of ``mujoco_bridge``.

``ros2 run adbsmc_ros fci_bridge --ros-args -p robot_ip:=172.16.0.2`` connects with
``pylibfranka.Robot(robot_ip, RealtimeConfig)``, starts torque control and runs FCI's loop::

    state = readOnce()                               blocks until the robot's next state (1 kHz)
    publish /joint_states (q, q̇, τ_J), /clock         stamped with the robot's time (see stamp_source)
    wait ≤ command_wait for the command answering it   tagged with its step, as the controller node does
    τ = guard.torque(robot time)                     the latest command, checked (CommandGuard)
    writeOnce(Torques(τ))                            torques WITHOUT gravity: the robot adds G(q)

Same topics and messages as ``mujoco_bridge`` (every name is a parameter): publishes ``/joint_states``
(sensor_msgs/JointState: position [rad], velocity [rad/s], effort = measured τ_J [N·m]; names
``joint_names``, default fr3_joint1..7), ``/clock`` (rosgraph_msgs/Clock, after the state, with
``stamp_source:=robot``), ``/diagnostics`` (diagnostic_msgs/DiagnosticArray every
``diagnostics_period`` of robot time: ``robot_mode``, ``current_errors`` — libfranka's error names —,
``control_command_success_rate``, counters), ``~/commanded_torque`` (sensor_msgs/JointState, effort =
the torque written answering that state, same stamp); subscribes ``/effort_controller/commands``
(std_msgs/Float64MultiArray, 7 torques [N·m] without gravity, best effort depth 1 like a UDP link:
the latest command counts); service ``~/error_recovery`` (std_srvs/Trigger): libfranka's automatic
error recovery, then torque control is started again (the first torque after it is 0 and the
command is rate-limited up from there).

Safety (:class:`CommandGuard`; all checked in unit tests without a robot):

* nothing non-finite is ever written: a command with NaN/inf is rejected and counted
  (``commands_nonfinite``), the last valid one stays; a wrong-size command likewise
  (``commands_wrong_size``, what a ros2_control forward controller would refuse);
* every written torque is clipped to the robot's τ_max and differs by at most ``tau_rate_max`` ·
  dt from the last torque the robot reports having received (``tau_J_d``, as libfranka's
  ``limitRate``) (FCI's 1000 N·m/s ``controller_torque_discontinuity`` bound, with margin); the first
  torque after (re)starting torque control is 0;
* no valid command for ``command_timeout`` [s of robot time] → the torque ramps to 0 at the rate
  bound and stays there until a command arrives (``command_timeout_active`` on /diagnostics,
  ``command_timeouts`` counts the events) — where ros2_control's forward controller would hold the
  last torque forever;
* SIGINT/SIGTERM (Ctrl-C): the loop keeps running until the torque has ramped to 0, then ends the
  motion (``motion_finished``) and stops; the robot is left Idle.

A ``ControlException`` (a reflex, ``communication_constraints_violation`` when this loop stalls, …)
ends torque control: the control object is deleted (libfranka refuses recovery while it exists),
the error names go to /diagnostics (``current_errors``, ``last_error``), states keep being read
and published with ``read_once`` until ``~/error_recovery`` is called.

``realtime_config``: ``enforce`` (libfranka refuses to run without real-time scheduling), ``ignore``,
or ``auto`` (default: ``enforce`` on a PREEMPT_RT kernel, ``ignore`` elsewhere).
"""
from __future__ import annotations

import array
import json
import os
import signal
import sys
import threading
import time
from dataclasses import dataclass

import numpy as np

from adbsmc_ros.core.params import Param, ParameterError, Schema
from adbsmc_ros.nodes.rt import RT_PARAMS

__all__ = ["FCI_BRIDGE_SCHEMA", "CommandGuard", "PylibfrankaBackend", "error_names", "realtime_kernel",
           "resolve_realtime", "main"]

NODE_NAME = "fci_bridge"
N = 7
FR3_JOINTS = tuple(f"fr3_joint{i}" for i in range(1, 8))
#: N·m/s: 95 % of FCI's τ̇ bound (1000 N·m/s) — the guard's rate limit on every written torque
DEFAULT_RATE = 950.0

FCI_BRIDGE_SCHEMA = Schema(
    NODE_NAME,
    (
        Param("robot_ip", str, "", description="IP address or host name of the robot (FCI); required"),
        Param("robot", str, "fr3", description="limits of: fr3, panda or a .urdf path (adbsmc_ros.core.robots); "
              "pylibfranka (libfranka 0.21) drives the FR3"),
        Param("realtime_config", str, "auto", description="libfranka RealtimeConfig: enforce, ignore, or auto "
              "(enforce on a PREEMPT_RT kernel, ignore elsewhere)", choices=("auto", "enforce", "ignore")),
        Param("joint_names", str, list(FR3_JOINTS), size=N,
              description="names published in JointState, in robot joint order"),
        Param("command_timeout", float, 0.05, "s", "robot time without a valid command after which the torque "
              "ramps to 0 at the rate bound", lo=0.001, hi=10.0),
        Param("command_wait", float, 0.0005, "s", "after publishing state k, wait (wall) at most this long for "
              "the command tagged with step k before writing the latest one (the robot's cycle is 1 ms: "
              "leave it room; 0: never wait, write the latest at once)", lo=0.0, hi=0.1),
        Param("tau_rate_max", float, DEFAULT_RATE, "N·m/s", "bound on the change of every written torque "
              "(FCI: 1000)", lo=1.0, hi=1000.0),
        Param("stamp_source", str, "robot", description="robot: stamps and /clock from the robot's time (run "
              "the other nodes with use_sim_time:=true, as with mujoco_bridge); wall: the node's clock "
              "(no /clock)", choices=("robot", "wall")),
        Param("duration", float, 0.0, "s", "robot time to run, then ramp to 0, stop and exit 0 (0: until "
              "SIGINT/SIGTERM)", lo=0.0),
        Param("diagnostics_period", float, 0.1, "s", "period of /diagnostics (robot time)", lo=0.001, hi=60.0),
        Param("error_read_period", float, 0.01, "s", "after an error: read and publish the state this often "
              "(wall) until recovery", lo=0.001, hi=1.0),
        Param("shutdown_timeout", float, 2.0, "s", "on SIGINT/SIGTERM: at most this long (wall) to ramp to 0",
              lo=0.0, hi=60.0),
        Param("wait_for_subscribers", int, 0, "", "start torque control only once /joint_states has this many "
              "subscribers (so that every node's clock starts on the same first state; 0: don't wait)",
              lo=0, hi=100),
        Param("state_topic", str, "/joint_states", description="sensor_msgs/JointState output"),
        Param("command_topic", str, "/effort_controller/commands",
              description="std_msgs/Float64MultiArray input, torques without gravity"),
        Param("clock_topic", str, "/clock", description="rosgraph_msgs/Clock output (stamp_source robot)"),
        Param("diagnostics_topic", str, "/diagnostics", description="diagnostic_msgs/DiagnosticArray output"),
        Param("written_topic", str, "~/commanded_torque", description="sensor_msgs/JointState output: effort = "
              "the torque written in the cycle of that state (stamped like it; '' = none)"),
        Param("summary_path", str, "", description="write the run summary as JSON here on exit ('' = none)"),
        *RT_PARAMS,
    ),
)


# -- the command guard (no robot, no ROS) --------------------------------------------------------

@dataclass
class GuardCounters:
    received: int = 0
    accepted: int = 0
    nonfinite: int = 0
    wrong_size: int = 0
    timeouts: int = 0          # times the command timeout started a ramp
    timeout_cycles: int = 0    # cycles written while timed out (ramping or holding 0)
    rate_limited: int = 0      # cycles where the rate bound changed the torque
    clipped: int = 0           # cycles where τ_max changed the torque
    shutdown_cycles: int = 0


class CommandGuard:
    """What may be written to the robot this cycle: the latest valid command, made safe.

    ``offer(values, now)`` takes a command (a sequence of floats) received at robot time ``now`` [s]:
    accepted when it has ``n`` finite values, else rejected and counted. ``torque(now)`` returns the
    torque to write in the cycle at ``now``: the target is the latest accepted command, or 0 when none
    came for ``command_timeout`` (or none since :meth:`restart`, or during :meth:`shutdown`), clipped
    to ``tau_max`` and moved towards the target by at most ``rate_max · dt`` per call (|Δτ| ≤ 1 N·m per
    1 ms cycle at FCI's 1000 N·m/s). The clock is injected (``now``), so timing rules are unit tests.
    """

    def __init__(self, n: int, dt: float, rate_max: float, tau_max, command_timeout: float):
        self.n = int(n)
        self.dt = float(dt)
        self.rate_max = float(rate_max)
        self.step_max = self.rate_max * self.dt
        self.tau_max = np.asarray(tau_max, dtype=float)
        if self.tau_max.shape != (self.n,) or not np.all(self.tau_max > 0):
            raise ParameterError(f"tau_max must be {self.n} values > 0, got {self.tau_max.tolist()}")
        self.command_timeout = float(command_timeout)
        self.counters = GuardCounters()
        self._cmd = np.zeros(self.n)
        self._have_cmd = False
        self._t_cmd = -np.inf
        self.tau = np.zeros(self.n)  # last torque returned
        self.timed_out = False
        self.shutting_down = False
        self._fresh = True
        self._lock = threading.Lock()

    def offer(self, values, now: float) -> bool:
        """A command received at robot time ``now``; True when accepted."""
        c = self.counters
        c.received += 1
        a = np.asarray(values, dtype=float).reshape(-1) if len(values) else np.zeros(0)
        if a.size != self.n:
            c.wrong_size += 1
            return False
        if not np.all(np.isfinite(a)):
            c.nonfinite += 1
            return False
        with self._lock:
            self._cmd[:] = a
            self._have_cmd = True
            self._t_cmd = float(now)
        c.accepted += 1
        return True

    def restart(self) -> None:
        """Torque control (re)started: the first torque is 0 and only a new command counts."""
        with self._lock:
            self._have_cmd = False
            self._t_cmd = -np.inf
        self.tau[:] = 0.0
        self.timed_out = False
        self._fresh = True

    def shutdown(self) -> None:
        """From now on the target is 0 (the loop ends once :attr:`at_zero`)."""
        self.shutting_down = True

    @property
    def at_zero(self) -> bool:
        return not np.any(self.tau)

    def torque(self, now: float, applied=None) -> np.ndarray:
        """The torque for the cycle at robot time ``now``. ``applied``: the last torque the robot
        reports having received (libfranka's ``tau_J_d``); the rate bound is taken from it, as
        libfranka's own ``limitRate`` does, so that two writes landing in one robot cycle (a client
        catching up) still change the robot's torque by at most one step."""
        c = self.counters
        if self._fresh:  # the first torque after (re)starting torque control is 0 (FCI's rule)
            self._fresh = False
            self.tau[:] = 0.0
            return self.tau
        if applied is not None:
            a = np.asarray(applied, dtype=float)
            if a.shape == (self.n,) and np.all(np.isfinite(a)):
                self.tau = a.copy()
        with self._lock:
            have, t_cmd = self._have_cmd, self._t_cmd
            target = self._cmd.copy()
        stale = have and (now - t_cmd) > self.command_timeout
        if stale and not self.timed_out:
            c.timeouts += 1
        self.timed_out = bool(stale)
        if self.shutting_down or not have or stale:
            target[:] = 0.0
            if self.shutting_down:
                c.shutdown_cycles += 1
            elif stale:
                c.timeout_cycles += 1
        clipped = np.clip(target, -self.tau_max, self.tau_max)
        if np.any(clipped != target):
            c.clipped += 1
        delta = clipped - self.tau
        limited = np.clip(delta, -self.step_max, self.step_max)
        if np.any(limited != delta):
            c.rate_limited += 1
        self.tau = self.tau + limited
        # a value that would be non-finite cannot arise (finite inputs only); checked anyway
        if not np.all(np.isfinite(self.tau)):  # pragma: no cover - defensive
            self.tau[:] = 0.0
        return self.tau


# -- the pylibfranka backend ---------------------------------------------------------------------

def error_names(errors) -> list[str]:
    """libfranka's ``Errors`` as a list of names (its string form is a JSON list)."""
    try:
        names = json.loads(str(errors))
        return [str(x) for x in names] if isinstance(names, list) else []
    except (ValueError, TypeError):
        return [str(errors)] if str(errors) not in ("", "[]") else []


def realtime_kernel() -> bool:
    """True on a PREEMPT_RT kernel (``/sys/kernel/realtime`` = 1, or PREEMPT_RT in ``uname -v``)."""
    try:
        with open("/sys/kernel/realtime", encoding="ascii") as fh:
            if fh.read().strip() == "1":
                return True
    except OSError:
        pass
    return "PREEMPT_RT" in os.uname().version


def resolve_realtime(setting: str) -> str:
    if setting == "auto":
        return "enforce" if realtime_kernel() else "ignore"
    return setting


class PylibfrankaBackend:
    """One robot through pylibfranka: read the state, apply a torque for one cycle, errors, recovery.

    ``read_raw()`` → the libfranka RobotState of this cycle (``readOnce`` while torque control runs,
    else ``read_once``; None when torque control just ended); ``apply(tau)`` → ``writeOnce(Torques(tau))``;
    a ``ControlException`` from either ends torque control, deletes the control object and is kept in
    :attr:`last_error` (names); ``recover()`` → ``automatic_error_recovery()`` then
    ``start_torque_control()``; ``finish()`` ends the motion (``motion_finished``) and stops the robot.

    It is also a robot-paced :class:`sim_bridge.backend.RobotBackend` (``read()`` → a
    :class:`~sim_bridge.backend.RobotState` filled in place, ``write(tau)`` → the errors that cycle
    raised, ``running``, ``mode()``, ``errors()``, ``abort()``, ``counters()``), the interface the FCI
    loop of ``mujoco_bridge`` drives; ``fci_bridge`` runs its own robot-paced loop over ``read_raw`` /
    ``apply`` because it needs the raw state (``tau_J_d``, the success rate, the mode).
    """

    n = N
    control_dt = 0.001
    paced = True

    def __init__(self, robot_ip: str, realtime: str = "ignore", pf=None):
        if pf is None:
            import pylibfranka as pf
        self.pf = pf
        cfg = pf.RealtimeConfig.kEnforce if realtime == "enforce" else pf.RealtimeConfig.kIgnore
        self.robot = pf.Robot(robot_ip, cfg)
        self.ctl = None
        self.last_error: list[str] = []
        self.last_exception = ""
        self.exceptions = 0
        self.recoveries = 0
        self.hardware_id = f"franka@{robot_ip}"
        self.raw = None
        from sim_bridge.backend import RobotState

        self.state = RobotState()

    @property
    def controlling(self) -> bool:
        return self.ctl is not None

    def start(self) -> None:
        self.ctl = self.robot.start_torque_control()

    def _lost_control(self, exc) -> None:
        self.ctl = None  # libfranka: delete the control object before recovery
        self.exceptions += 1
        self.last_exception = str(exc)
        msg = str(exc)
        names = []
        if "[" in msg:
            try:
                names = [str(x) for x in json.loads(msg[msg.rindex("["):])]
            except ValueError:
                names = []
        self.last_error = names or [msg]

    def read_raw(self):
        """The libfranka state of this cycle, or None when torque control just ended with an exception."""
        if self.ctl is None:
            self.raw = self.robot.read_once()
            return self.raw
        try:
            state, _period = self.ctl.readOnce()
        except self.pf.ControlException as exc:
            self._lost_control(exc)
            return None
        self.raw = state
        return state

    # -- RobotBackend (sim_bridge.backend) ---------------------------------------------------------
    def read(self):
        """RobotBackend.read: the state of this cycle as a RobotState (filled in place); after a
        ControlException the robot's state read with ``read_once``."""
        raw = self.read_raw()
        if raw is None:
            raw = self.read_raw()
        st = self.state
        st.q[:], st.dq[:], st.tau_J[:] = raw.q, raw.dq, raw.tau_J
        st.time_ns = _robot_time_ns(raw)
        return st

    def write(self, tau) -> tuple[str, ...]:
        """RobotBackend.write: ``tau`` for this cycle (None: the last torque, as the robot would
        reuse it); the errors it raised (libfranka names)."""
        if tau is None:
            tau = self.raw.tau_J_d if self.raw is not None else np.zeros(N)
        before = self.exceptions
        self.apply(tau)
        return tuple(self.last_error) if self.exceptions > before else ()

    @property
    def running(self) -> bool:
        return self.ctl is not None and not self.errors()

    def mode(self) -> str:
        return "Other" if self.raw is None else str(self.raw.robot_mode).split(".")[-1]

    def errors(self) -> tuple[str, ...]:
        now = error_names(self.raw.current_errors) if self.raw is not None else []
        return tuple(sorted(set(now) | (set(self.last_error) if self.ctl is None else set())))

    def abort(self, error: str) -> None:
        """The loop gives up on this motion: end torque control (the robot's own rules judged the rest)."""
        self.ctl = None
        self.last_error = [error]

    def counters(self) -> dict:
        return {"control_exceptions": self.exceptions, "recoveries": self.recoveries}

    def apply(self, tau) -> bool:
        if self.ctl is None:
            return False
        try:
            self.ctl.writeOnce(self.pf.Torques([float(x) for x in tau]))
            return True
        except self.pf.ControlException as exc:
            self._lost_control(exc)
            return False

    def recover(self) -> None:
        self.ctl = None
        self.robot.automatic_error_recovery()
        self.recoveries += 1
        self.start()

    def finish(self) -> None:
        """End the motion cleanly (last command 0 with motion_finished), then stop."""
        if self.ctl is not None:
            try:
                self.ctl.readOnce()
                tq = self.pf.Torques([0.0] * N)
                tq.motion_finished = True
                self.ctl.writeOnce(tq)
            except self.pf.ControlException as exc:
                self._lost_control(exc)
            self.ctl = None
        try:
            self.robot.stop()
        except Exception:  # noqa: BLE001 - stopping an already stopped robot
            pass


# -- the node ------------------------------------------------------------------------------------

def _robot_time_ns(state) -> int:
    t = state.time
    return int(round((t.to_sec() if hasattr(t, "to_sec") else float(t)) * 1e9))


class FciBridge:
    """The rclpy face around :class:`PylibfrankaBackend` and :class:`CommandGuard`."""

    def __init__(self, backend_factory=None):
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.node import Node
        from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
        from rosgraph_msgs.msg import Clock
        from sensor_msgs.msg import JointState
        from std_msgs.msg import Float64MultiArray
        from std_srvs.srv import Trigger

        from adbsmc_ros.core.robots import robot_spec
        from adbsmc_ros.nodes.ros_common import declare_schema

        node = self.node = Node(NODE_NAME)
        self.p, _ = declare_schema(node, FCI_BRIDGE_SCHEMA, n_joints=N)
        p = self.p
        if not p.robot_ip:
            raise ParameterError("parameter 'robot_ip' is required (the robot's FCI address)")
        names = list(p.joint_names)
        if len(set(names)) != N or any(not nm for nm in names):
            raise ParameterError(f"parameter 'joint_names' = {names} must hold {N} distinct, non-empty names")
        from adbsmc_ros.nodes.rt import apply_realtime_params

        self.rt = apply_realtime_params(p, node.get_logger())  # before connecting: a bad cpu_affinity is exit 2
        self.spec = robot_spec(p.robot)
        self.dt = 0.001
        self.guard = CommandGuard(N, self.dt, p.tau_rate_max, self.spec.tau_max, p.command_timeout)
        self.log = node.get_logger()
        self.realtime = resolve_realtime(p.realtime_config)
        make = backend_factory or (lambda: PylibfrankaBackend(p.robot_ip, self.realtime))
        self.log.info(f"connecting to {p.robot_ip} (realtime_config {self.realtime})")
        try:
            self.backend = make()
        except Exception as exc:  # noqa: BLE001 - libfranka's NetworkException/IncompatibleVersion/...
            raise ParameterError(f"parameter 'robot_ip' = {p.robot_ip!r}: cannot connect to FCI: {exc}") from None

        reliable = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST)
        reliable10 = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST)
        best_effort1 = QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT, history=HistoryPolicy.KEEP_LAST)
        self.pub_state = node.create_publisher(JointState, p.state_topic, reliable)
        self.pub_clock = node.create_publisher(Clock, p.clock_topic, reliable) if p.stamp_source == "robot" else None
        self.pub_diag = node.create_publisher(DiagnosticArray, p.diagnostics_topic, reliable10)
        self.pub_written = node.create_publisher(JointState, p.written_topic, reliable) if p.written_topic else None
        self.sub_cmd = node.create_subscription(Float64MultiArray, p.command_topic, self._on_command, best_effort1)
        self.srv_recovery = node.create_service(Trigger, "~/error_recovery", self._on_error_recovery)
        self._DiagnosticArray = DiagnosticArray

        self.msg_state = JointState()
        self.msg_state.name = names
        for f in ("position", "velocity", "effort"):
            setattr(self.msg_state, f, array.array("d", [0.0] * N))
        self.v_q = np.frombuffer(self.msg_state.position, dtype=float)
        self.v_dq = np.frombuffer(self.msg_state.velocity, dtype=float)
        self.v_tau = np.frombuffer(self.msg_state.effort, dtype=float)
        self.msg_clock = Clock()
        self.msg_written = JointState()
        self.msg_written.name = names
        for f in ("position", "velocity", "effort"):
            setattr(self.msg_written, f, array.array("d", [0.0] * N))
        self.v_written = np.frombuffer(self.msg_written.effort, dtype=float)

        self.now = 0.0           # robot time of the latest state [s]
        self.t_ns = 0
        self.cycles = 0
        self.states_published = 0
        self.missed_cycles = 0   # robot-time gaps of more than one period between two readOnce
        self.mode = "Other"
        self.success_rate = 0.0
        self.current_errors: list[str] = []
        self.error_events: list[dict] = []
        self.recoveries = 0
        self.max_abs_written = 0.0
        self.nonfinite_written = 0
        self._recover_result = (False, "")
        self._stop = threading.Event()
        self._next_diag_ns = 0
        self._diag_period_ns = int(round(p.diagnostics_period * 1e9))
        self.wall_start = time.perf_counter()
        self.t_start = None      # robot time of the first state under torque control [s]
        self.spin = lambda: None  # set by the main loop: one non-blocking executor turn
        self.spin_wait = lambda timeout: None  # set by the main loop: one executor turn, at most timeout s
        self._last_tag = None
        self.answered_in_cycle = 0  # cycles whose own command (tagged with its step) came within command_wait

    # -- callbacks (executor thread) -----------------------------------------------------------
    def _on_command(self, msg) -> None:
        if self.guard.offer(msg.data, self.now):
            dims = msg.layout.dim
            self._last_tag = msg.layout.data_offset if (len(dims) > 0 and dims[0].label == "step") else None
        else:
            c = self.guard.counters
            if c.wrong_size + c.nonfinite <= 3:
                self.log.warning(f"command rejected ({len(msg.data)} values, need {N} finite): "
                                 f"{c.wrong_size} wrong size, {c.nonfinite} non-finite so far")

    def _on_error_recovery(self, request, response):
        # runs inside self.spin(), i.e. in the control loop's thread between two cycles
        self._serve_recovery()
        response.success, response.message = self._recover_result
        return response

    # -- the loop (main thread) ---------------------------------------------------------------
    def request_stop(self, *_args) -> None:
        self._stop.set()

    def _publish_state(self, state) -> None:
        t_ns = _robot_time_ns(state)
        if self.states_published and t_ns - self.t_ns > int(1.5e6):
            self.missed_cycles += int(round((t_ns - self.t_ns) / 1e6)) - 1
        self.t_ns = t_ns
        self.now = t_ns * 1e-9
        self.v_q[:] = state.q
        self.v_dq[:] = state.dq
        self.v_tau[:] = state.tau_J
        self.mode = str(state.robot_mode).split(".")[-1]
        self.success_rate = float(state.control_command_success_rate)
        self.current_errors = error_names(state.current_errors)
        from adbsmc_ros.nodes.ros_common import set_stamp

        if self.pub_clock is not None:
            set_stamp(self.msg_state.header.stamp, t_ns)
        else:
            self.msg_state.header.stamp = self.node.get_clock().now().to_msg()
        self.pub_state.publish(self.msg_state)
        if self.pub_clock is not None:
            set_stamp(self.msg_clock.clock, t_ns)
            self.pub_clock.publish(self.msg_clock)
        self.states_published += 1
        if t_ns >= self._next_diag_ns:
            self._next_diag_ns = t_ns + self._diag_period_ns
            self._publish_diagnostics(t_ns)

    def _publish_diagnostics(self, t_ns: int) -> None:
        from diagnostic_msgs.msg import DiagnosticStatus, KeyValue

        from adbsmc_ros.nodes.ros_common import set_stamp

        errs = sorted(set(self.current_errors) | (set(self.backend.last_error) if not self.backend.controlling else set()))
        status = DiagnosticStatus()
        status.name = f"{NODE_NAME}: FCI"
        status.hardware_id = f"franka@{self.p.robot_ip}"
        status.level = DiagnosticStatus.ERROR if errs else (DiagnosticStatus.WARN if self.guard.timed_out
                                                            else DiagnosticStatus.OK)
        status.message = self.mode + (": " + ", ".join(errs) if errs else "") + \
            (" (command timeout: ramping to 0)" if self.guard.timed_out else "")
        values = {"robot_mode": self.mode, "current_errors": ",".join(errs),
                  "last_error": ",".join(self.backend.last_error), "robot_time": f"{t_ns * 1e-9:.3f}"}
        values.update(self.counters())
        status.values = [KeyValue(key=str(k), value=str(v)) for k, v in values.items()]
        msg = self._DiagnosticArray()
        set_stamp(msg.header.stamp, t_ns) if self.pub_clock is not None else None
        msg.status = [status]
        self.pub_diag.publish(msg)

    def counters(self) -> dict:
        c = self.guard.counters
        return {
            "control_command_success_rate": round(self.success_rate, 4),
            "torque_control": self.backend.controlling,
            "cycles": self.cycles, "states_published": self.states_published, "missed_cycles": self.missed_cycles,
            "commands_received": c.received, "commands_accepted": c.accepted,
            "commands_nonfinite": c.nonfinite, "commands_wrong_size": c.wrong_size,
            "command_timeout_active": self.guard.timed_out, "command_timeouts": c.timeouts,
            "timeout_cycles": c.timeout_cycles, "rate_limited": c.rate_limited, "clipped": c.clipped,
            "answered_in_cycle": self.answered_in_cycle,
            "control_exceptions": self.backend.exceptions, "recoveries": self.recoveries,
            "max_abs_torque_written": round(self.max_abs_written, 4), "nonfinite_written": self.nonfinite_written,
        }

    def _serve_recovery(self) -> None:
        before = sorted(set(self.current_errors) | set(self.backend.last_error))
        try:
            self.backend.recover()
        except Exception as exc:  # noqa: BLE001 - libfranka refuses (still in a reflex, no connection)
            self._recover_result = (False, f"error recovery failed: {exc}")
        else:
            self.guard.restart()
            self.recoveries += 1
            self.backend.last_error = []
            self._recover_result = (True, ("recovered from " + ", ".join(before)) if before
                                    else "no error to recover from; torque control restarted")
            self.log.info(self._recover_result[1])

    def run(self) -> None:
        if self.p.wait_for_subscribers:
            while self.pub_state.get_subscription_count() < self.p.wait_for_subscribers:
                if self._stop.is_set():
                    self.backend.finish()
                    return
                self.spin()
                time.sleep(0.01)
        self.backend.start()
        self.guard.restart()
        self.log.info(f"ready: torque control on {self.p.robot_ip}, state {self.p.state_topic}, "
                      f"command {self.p.command_topic}, command_timeout {self.p.command_timeout} s")
        shutdown_deadline = None
        t_start = None
        while True:
            if (self.p.duration > 0 and t_start is not None and self.now - t_start >= self.p.duration
                    and not self._stop.is_set()):
                self.log.info(f"duration {self.p.duration:g} s of robot time reached")
                self._stop.set()
            if self._stop.is_set() and shutdown_deadline is None:
                shutdown_deadline = time.monotonic() + self.p.shutdown_timeout
                self.guard.shutdown()
                self.log.info("stop requested: ramping the torque to 0")
            if not self.backend.controlling:
                if shutdown_deadline is not None:
                    break
                state = self.backend.read_raw()
                self._publish_state(state)
                t_end = time.monotonic() + self.p.error_read_period
                while time.monotonic() < t_end and self.backend.controlling is False and not self._stop.is_set():
                    self.spin()
                    time.sleep(0.001)
                continue
            state = self.backend.read_raw()
            if state is None:  # ControlException: torque control ended
                self.error_events.append({"errors": list(self.backend.last_error), "robot_time": self.now})
                self.log.error(f"torque control aborted: {', '.join(self.backend.last_error)}; "
                               f"call ~/error_recovery to resume")
                continue
            self._publish_state(state)
            if t_start is None:
                t_start = self.t_start = self.now
            if self.p.command_wait > 0.0:  # the answer to this state, if it comes within command_wait
                k = int(round(self.t_ns / 1e6)) & 0xFFFFFFFF  # the controller node's step tag
                deadline = time.perf_counter() + self.p.command_wait
                while self._last_tag != k:
                    remaining = deadline - time.perf_counter()
                    if remaining <= 0.0:
                        break
                    self.spin_wait(remaining)
                if self._last_tag == k:
                    self.answered_in_cycle += 1
            tau = self.guard.torque(self.now, state.tau_J_d)
            if not np.all(np.isfinite(tau)):  # pragma: no cover - the guard cannot produce one
                self.nonfinite_written += 1
                tau = np.zeros(N)
            self.max_abs_written = max(self.max_abs_written, float(np.abs(tau).max()))
            self.backend.apply(tau)
            if self.pub_written is not None:
                self.v_written[:] = tau
                self.msg_written.header.stamp = self.msg_state.header.stamp
                self.pub_written.publish(self.msg_written)
            self.cycles += 1
            self.spin()
            if shutdown_deadline is not None and (self.guard.at_zero or time.monotonic() > shutdown_deadline):
                break
        self.backend.finish()
        self.log.info(f"torque control stopped (torque at 0: {self.guard.at_zero})")

    def summary(self) -> dict:
        return {"robot_ip": self.p.robot_ip, "realtime_config": self.realtime, **self.counters(),
                "robot_mode": self.mode, "current_errors": self.current_errors,
                "error_events": self.error_events, "final_torque": self.guard.tau.tolist(),
                "robot_time": self.now, "robot_time_start": self.t_start, "wall_s": time.perf_counter() - self.wall_start}


def _help() -> str:
    from adbsmc_ros.nodes.ros_common import help_text

    return help_text(NODE_NAME, __doc__, FCI_BRIDGE_SCHEMA)


def _make() -> FciBridge:
    return FciBridge()


def _loop(obj: FciBridge, executor) -> int:
    """The FCI loop owns the main thread and spins the executor once per cycle (no wait: commands and
    the recovery service are taken between writeOnce and the next readOnce)."""
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, obj.request_stop)
    obj.spin = lambda: executor.spin_once(timeout_sec=0.0)
    obj.spin_wait = lambda timeout: executor.spin_once(timeout_sec=timeout)
    obj.run()
    return 0


def _finish(obj: FciBridge) -> None:
    s = obj.summary()
    if obj.p.summary_path:
        tmp = obj.p.summary_path + ".tmp"
        with open(tmp, "w", encoding="utf-8") as fh:
            json.dump(s, fh, indent=1)
        os.replace(tmp, obj.p.summary_path)
    print(f"{NODE_NAME}: {s['cycles']} cycles, commands {s['commands_accepted']} accepted, "
          f"{s['commands_wrong_size']} wrong size, {s['commands_nonfinite']} non-finite; "
          f"command timeouts {s['command_timeouts']}, control exceptions {s['control_exceptions']}, "
          f"recoveries {s['recoveries']}", flush=True)


def main(argv=None) -> int:
    from adbsmc_ros.nodes.ros_common import node_main

    return node_main(NODE_NAME, argv, _help, _make, _loop, _finish, signal_handlers=False)


if __name__ == "__main__":
    sys.exit(main())
