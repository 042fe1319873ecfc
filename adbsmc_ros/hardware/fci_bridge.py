"""``fci_bridge``: a Franka robot (FR3) through pylibfranka as a ROS 2 node, with the face of ``mujoco_bridge``.

:class:`FciBridge` is the shared bridge face (:class:`adbsmc_ros.nodes.bridge_face.BridgeFace`:
``/joint_states``, ``/clock``, ``/diagnostics``, the command topic, ``~/error_recovery``, the summary)
over :class:`~adbsmc_ros.hardware.pylibfranka_backend.PylibfrankaBackend`, run by the robot-paced
:class:`~adbsmc_ros.fci.bridge_loop.BridgeLoop` with :class:`~adbsmc_ros.hardware.command_guard.CommandGuard`
as its write filter (the robot enforces its own lost-packet rule). Only the robot's here: the
connection (``robot_ip``, ``realtime_config``), ``wait_for_subscribers``, ``stamp_source``, the guard's
parameters, ``~/commanded_torque`` (what was written, stamped like its state), and the end: Ctrl-C,
SIGTERM or ``duration`` ramp the torque to 0 through the guard, then the motion is finished.
docs/hardware.md (route B: topics, safety, what is tested).
"""
from __future__ import annotations

from adbsmc_ros.ros.shutdown import STOP  # first: SIGINT/SIGTERM only set the stop flag from here on

import sys

import numpy as np

from adbsmc_ros.core.params import Param, ParameterError, Schema
from adbsmc_ros.hardware.command_guard import CommandGuard, DEFAULT_RATE
from adbsmc_ros.hardware.pylibfranka_backend import PylibfrankaBackend, resolve_realtime
from adbsmc_ros.nodes.bridge_face import EXIT_WRITE_FAILED, BridgeFace, joint_state_message
from adbsmc_ros.ros.qos import loop_publication_qos
from adbsmc_ros.ros.rt import RT_PARAMS
from adbsmc_ros.ros.stamps import set_stamp
from adbsmc_ros.core.franka_limits import FRANKA_N_JOINTS

__all__ = ["FCI_BRIDGE_SCHEMA", "FciBridge", "main"]

NODE_NAME = "fci_bridge"
N = FRANKA_N_JOINTS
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
        Param("command_wait", float, 0.0005, "s", "the loop's command deadline: after publishing state k, wait "
              "(wall) at most this long for the command tagged with its step (round(t_k / dt) of the robot's "
              "time) before writing what the guard holds (the robot's cycle is 1 ms: leave it room; 0: never "
              "wait, write the latest at once)", lo=0.0, hi=0.1),
        Param("tau_rate_max", float, DEFAULT_RATE, "N·m/s", "bound on the change of every written torque "
              "(FCI: 1000)", lo=1.0, hi=1000.0),
        Param("stamp_source", str, "robot", description="robot: stamps and /clock from the robot's time (run "
              "the other nodes with use_sim_time:=true, as with mujoco_bridge); wall: the node's clock "
              "(no /clock)", choices=("robot", "wall")),
        Param("duration", float, 0.0, "s", "robot time to run, then ramp to 0, stop and exit 0 (0: until "
              "SIGINT/SIGTERM)", lo=0.0),
        Param("diagnostics_period", float, 0.1, "s", "period of /diagnostics (robot time)", lo=0.001, hi=60.0),
        Param("error_read_period", float, 0.01, "s", "no effect (kept so that parameter files stay valid): "
              "after an error the states keep coming at the robot's rate (read_once) until recovery",
              lo=0.001, hi=1.0),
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


class FciBridge(BridgeFace):
    """The robot's face: the shared :class:`BridgeFace` over :class:`PylibfrankaBackend`, the guard as the
    loop's write filter; :meth:`run` connects nothing (the constructor did), starts torque control, runs."""

    node_name = NODE_NAME
    time_key = "robot_time"

    def __init__(self, backend_factory=None):
        from rclpy.node import Node

        from adbsmc_ros.core.robots import robot_spec
        from adbsmc_ros.fci.bridge_loop import LoopConfig
        from adbsmc_ros.ros.params import declare_schema
        from adbsmc_ros.ros.rt import apply_realtime_params

        node = self.node = Node(NODE_NAME)
        self.p, _ = declare_schema(node, FCI_BRIDGE_SCHEMA, n_joints=N)
        p = self.p
        if not p.robot_ip:
            raise ParameterError("parameter 'robot_ip' is required (the robot's FCI address)")
        names = list(p.joint_names)
        if len(set(names)) != N or any(not nm for nm in names):
            raise ParameterError(f"parameter 'joint_names' = {names} must hold {N} distinct, non-empty names")
        self.log = node.get_logger()
        self.rt = apply_realtime_params(p, self.log)  # before connecting: a bad cpu_affinity is exit 2
        self.spec = robot_spec(p.robot)
        self.realtime = resolve_realtime(p.realtime_config)
        make = backend_factory or (lambda: PylibfrankaBackend(p.robot_ip, self.realtime))
        self.log.info(f"connecting to {p.robot_ip} (realtime_config {self.realtime})")
        try:
            backend = make()
        except Exception as exc:  # noqa: BLE001 - libfranka's NetworkException/IncompatibleVersion/...
            raise ParameterError(f"parameter 'robot_ip' = {p.robot_ip!r}: cannot connect to FCI: {exc}") from None
        self.guard = CommandGuard(N, backend.control_dt, p.tau_rate_max, self.spec.tau_max, p.command_timeout)
        cfg = LoopConfig(timing="realtime", control_dt_ns=round(backend.control_dt * 1e9),
                         command_wait_ns=round(p.command_wait * 1e9), stop_timeout_ns=round(p.shutdown_timeout * 1e9),
                         lost_packet_abort=False,  # libfranka enforces the robot's own 20-packet rule
                         command_source=p.command_topic)
        robot_stamps = p.stamp_source == "robot"
        self.open_face(backend, cfg, joint_names=names, state_topic=p.state_topic, command_topic=p.command_topic,
                       clock_topic=p.clock_topic if robot_stamps else None, diagnostics_topic=p.diagnostics_topic,
                       diagnostics_period_ns=round(p.diagnostics_period * 1e9), write_filter=self.guard,
                       wall_stamps=not robot_stamps)
        self.pub_written = None
        if p.written_topic:
            from sensor_msgs.msg import JointState

            # what the robot-paced loop publishes: best effort (adbsmc_ros/ros/qos.py) — a lagging reader loses
            # samples, the loop never waits for one (the robot would count the missed cycles)
            self.pub_written = node.create_publisher(JointState, p.written_topic, loop_publication_qos("realtime"))
            self.msg_written, (_, _, self.v_written) = joint_state_message(names)
        self._duration_ns = round(p.duration * 1e9)
        self.t_start_ns = None   # robot time of the first state under torque control
        self.cycles = 0          # cycles that wrote a torque
        self.max_abs_written = 0.0
        self.nonfinite_written = 0
        self._stop = False
        self._stop_logged = False

    # -- stop (signal handlers, duration) ------------------------------------------------------
    def request_stop(self, *_args) -> None:
        """SIGINT/SIGTERM: the loop ramps the torque to 0 through the guard, then ends (see :meth:`run`)."""
        self._stop = True
        self.loop.request_stop()

    # -- the loop's hooks (the shared ones: BridgeFace) --------------------------------------------
    def after_state(self, k: int, state, t_ns: int) -> None:
        if self.t_start_ns is None and self.backend.running:
            self.t_start_ns = state.time_ns
        if (self._duration_ns and not self._stop and self.t_start_ns is not None
                and state.time_ns - self.t_start_ns >= self._duration_ns):
            self.log.info(f"duration {self.p.duration:g} s of robot time reached")
            self.request_stop()
        if self._stop and not self._stop_logged:
            self._stop_logged = True
            self.log.info("stop requested: ramping the torque to 0")

    def on_written(self, k: int, state, tau) -> None:
        """After each write under torque control: what was written, observed (finite, largest |τ|) and published."""
        self.cycles += 1
        if not np.all(np.isfinite(tau)):  # pragma: no cover - the guard cannot produce one
            self.nonfinite_written += 1
        else:
            self.max_abs_written = max(self.max_abs_written, float(np.abs(tau).max()))
        if self.pub_written is not None:
            self.v_written[:] = tau
            set_stamp(self.msg_written.header.stamp, self.last_stamp_ns)
            self.pub_written.publish(self.msg_written)

    def on_errors(self, k: int, errors: tuple[str, ...]) -> None:
        self.log.error(f"torque control aborted: {', '.join(errors)}; call ~/error_recovery to resume")

    def _on_command(self, msg) -> None:
        c = self.guard.counters
        before = c.nonfinite
        super()._on_command(msg)
        if c.nonfinite > before and c.nonfinite <= 3:
            self.log.warning(f"command rejected (non-finite values): {c.nonfinite} so far")

    # -- diagnostics and summary: the robot's own parts --------------------------------------------
    def warnings(self) -> list[str]:
        return ["command timeout: ramping to 0"] if self.guard.timed_out else []

    def face_counters(self) -> dict:
        c, b = self.guard.counters, self.backend
        return {
            "torque_control": b.controlling, "cycles": self.cycles, "missed_cycles": self.loop.counters.bridge_overruns,
            "commands_accepted": c.accepted, "commands_nonfinite": c.nonfinite,
            "command_timeout_active": self.guard.timed_out, "command_timeouts": c.timeouts,
            "timeout_cycles": c.timeout_cycles, "rate_limited": c.rate_limited, "clipped": c.clipped,
            "answered_in_cycle": self.loop.counters.commands_used,
            "control_exceptions": b.exceptions, "recoveries": b.recoveries, "last_error": ",".join(b.last_error),
            "max_abs_torque_written": round(self.max_abs_written, 4), "nonfinite_written": self.nonfinite_written,
        }

    def summary_extra(self) -> dict:
        st = self.loop.state
        return {"robot_ip": self.p.robot_ip, "realtime_config": self.realtime, "final_torque": self.guard.tau.tolist(),
                "robot_time": st.time_ns * 1e-9 if st is not None else None,
                "robot_time_start": self.t_start_ns * 1e-9 if self.t_start_ns is not None else None,
                "wall_s": self.wall_time()}

    # -- main ------------------------------------------------------------------------------------
    def run(self) -> None:
        """Wait for ``wait_for_subscribers``, start torque control, run the loop until stopped (the guard
        ramps to 0 first), end the motion (``motion_finished``)."""
        from adbsmc_ros.fci.bridge_loop import LoopStop

        p = self.p
        try:
            while self.pub_state.get_subscription_count() < p.wait_for_subscribers:
                if self._stop:
                    return
                try:
                    self.clock.wait(10_000_000)  # 10 ms of the executor
                except LoopStop:
                    return
            self.backend.start()
            self.guard.restart()
            self.log.info(f"ready: torque control on {p.robot_ip}, state {p.state_topic}, "
                          f"command {p.command_topic}, command_timeout {p.command_timeout} s")
            self.loop.run()
        finally:
            self.backend.finish()
        self.log.info(f"torque control stopped (torque at 0: {self.guard.at_zero})")


def parameter_rows() -> list[tuple[str, Param, bool]]:
    """(declared name, Param, settable at runtime) of every parameter the node declares (none at runtime)."""
    return [(p.name, p, False) for p in FCI_BRIDGE_SCHEMA.params]


def _help() -> str:
    from adbsmc_ros.ros.node_main import help_text

    return help_text(NODE_NAME, __doc__, parameter_rows())


def _make() -> FciBridge:
    return FciBridge()


def _loop(obj: FciBridge, executor) -> int:
    """The loop owns the main thread; the executor runs inside its waits (commands, the recovery service)."""
    STOP.on_stop(obj.request_stop)  # SIGINT/SIGTERM: the guard ramps the torque to 0, then the loop ends
    obj.clock.executor = executor
    obj.run()
    return 0


def _finish(obj: FciBridge) -> int:
    written = True
    try:
        written = obj.write_summary(obj.p.summary_path)
    finally:
        s = obj.summary()
        print(f"{NODE_NAME}: {s['cycles']} cycles, commands {s['commands_accepted']} accepted, "
              f"{s['commands_wrong_size']} wrong size, {s['commands_nonfinite']} non-finite; "
              f"command timeouts {s['command_timeouts']}, control exceptions {s['control_exceptions']}, "
              f"recoveries {s['recoveries']}", flush=True)
    return 0 if written else EXIT_WRITE_FAILED


def main(argv=None) -> int:
    from adbsmc_ros.ros.node_main import node_main

    return node_main(NODE_NAME, argv, _help, _make, _loop, _finish)


if __name__ == "__main__":
    sys.exit(main())
