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

import numpy as np

from adbsmc_ros.core.params import Param, ParameterError, Schema
from adbsmc_ros.ros.rt import RT_PARAMS
from adbsmc_ros.hardware.command_guard import CommandGuard, DEFAULT_RATE
from adbsmc_ros.hardware.pylibfranka_backend import PylibfrankaBackend, _robot_time_ns, error_names, resolve_realtime
from adbsmc_ros.fci.step_tag import read_tag, step_of_stamp

__all__ = ["FCI_BRIDGE_SCHEMA", "CommandGuard", "PylibfrankaBackend", "error_names", "resolve_realtime", "main"]

NODE_NAME = "fci_bridge"
N = 7
FR3_JOINTS = tuple(f"fr3_joint{i}" for i in range(1, 8))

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


# -- the pylibfranka backend ---------------------------------------------------------------------


# -- the node ------------------------------------------------------------------------------------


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
        from adbsmc_ros.ros.params import declare_schema

        node = self.node = Node(NODE_NAME)
        self.p, _ = declare_schema(node, FCI_BRIDGE_SCHEMA, n_joints=N)
        p = self.p
        if not p.robot_ip:
            raise ParameterError("parameter 'robot_ip' is required (the robot's FCI address)")
        names = list(p.joint_names)
        if len(set(names)) != N or any(not nm for nm in names):
            raise ParameterError(f"parameter 'joint_names' = {names} must hold {N} distinct, non-empty names")
        from adbsmc_ros.ros.rt import apply_realtime_params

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

        from adbsmc_ros.ros.qos import loop_publication_qos

        # what the robot-paced loop publishes: best effort (adbsmc_ros/ros/qos.py) — a lagging reader loses
        # samples, the loop never waits for one (the robot would count the missed cycles)
        loop_qos = loop_publication_qos("realtime")
        best_effort1 = QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT, history=HistoryPolicy.KEEP_LAST)
        self.pub_state = node.create_publisher(JointState, p.state_topic, loop_qos)
        self.pub_clock = node.create_publisher(Clock, p.clock_topic, loop_qos) if p.stamp_source == "robot" else None
        self.pub_diag = node.create_publisher(DiagnosticArray, p.diagnostics_topic, loop_qos)
        self.pub_written = node.create_publisher(JointState, p.written_topic, loop_qos) if p.written_topic else None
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
            self._last_tag = read_tag(msg.layout)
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
        from adbsmc_ros.ros.stamps import set_stamp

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

        from adbsmc_ros.ros.stamps import set_stamp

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
                k = step_of_stamp(self.t_ns, 1_000_000)  # the controller node's step tag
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


def parameter_rows() -> list[tuple[str, Param, bool]]:
    """(declared name, Param, settable at runtime) of every parameter the node declares (none at runtime)."""
    return [(p.name, p, False) for p in FCI_BRIDGE_SCHEMA.params]


def _help() -> str:
    from adbsmc_ros.ros.node_main import help_text

    return help_text(NODE_NAME, __doc__, parameter_rows())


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
    from adbsmc_ros.ros.node_main import node_main

    return node_main(NODE_NAME, argv, _help, _make, _loop, _finish, signal_handlers=False)


if __name__ == "__main__":
    sys.exit(main())
