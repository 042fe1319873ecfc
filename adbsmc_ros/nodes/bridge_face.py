"""The ROS face both bridges share (:class:`BridgeFace`), written once: ``mujoco_bridge`` and
``fci_bridge`` are a :class:`BridgeFace` over their backend, with what is only theirs on top.

Holds: the executor-backed loop clock (:class:`RosClock`); the :class:`~adbsmc_ros.fci.bridge_loop.BridgeLoop`
over the backend (and an optional write filter); ``/joint_states`` (one prepared JointState filled in
place, stamped with the state's time), ``/clock`` after it, ``/diagnostics`` (one status from the
loop's, the backend's and the face's counters), the command subscription (step tag → the loop),
``~/error_recovery`` (std_srvs/Trigger through ``BridgeLoop.recover``) and the summary JSON with its
common keys. Promises: the loop's hooks publish in the order state → (the face's extra topics) → clock →
diagnostics; nothing here knows a simulator or a robot driver. docs/ros_graph.md (topics, summary),
docs/hardware.md (route B), docs/architecture.md (the faces layer).
"""
from __future__ import annotations

import array
import json
import math
import os
import sys
import time

import numpy as np

from adbsmc_ros.fci.step_tag import STEP_LABEL, read_tag
from adbsmc_ros.ros.qos import LOOP_DEPTH_LOCKSTEP, loop_publication_qos
from adbsmc_ros.ros.cdr import ClockCodec, Float64MultiArrayReader, JointStateCodec
from adbsmc_ros.ros.stamps import set_stamp

#: the exit code of a bridge whose summary could not be written (the recorder's on a full disk too)
EXIT_WRITE_FAILED = 4

__all__ = ["BridgeFace", "RosClock", "PUB_DEPTH", "joint_state_message", "qos"]

PUB_DEPTH = LOOP_DEPTH_LOCKSTEP  # lockstep: KEEP_LAST depth of the loop's reliable publishers (ros/qos.py)


class RosClock:
    """The loop's :class:`~adbsmc_ros.fci.bridge_loop.Clock` on rclpy: wall time, and waits that spin the
    executor (so the subscription and service callbacks run inside ``wait``)."""

    now_ns = staticmethod(time.perf_counter_ns)

    def __init__(self, context):
        import rclpy

        self._ok = rclpy.ok
        self._context = context
        self.executor = None  # set by the node's loop once the executor exists
        #: ends the loop at its next wait when true (mujoco_bridge: a signal's stop request; fci_bridge keeps it
        #: false and stops through BridgeLoop.request_stop, which ramps the torque first)
        self.stopped = lambda: False

    def wait(self, timeout_ns: int) -> None:
        from adbsmc_ros.fci.bridge_loop import LoopStop

        if self.stopped() or not self._ok(context=self._context):
            raise LoopStop
        self.executor.spin_once(timeout_sec=max(0, timeout_ns) * 1e-9)

    @staticmethod
    def sleep_until(t_ns: int) -> None:
        while time.perf_counter_ns() < t_ns:
            pass


def qos(depth: int, reliable: bool = True):
    """KEEP_LAST ``depth``, RELIABLE (or BEST_EFFORT)."""
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

    return QoSProfile(depth=depth, history=HistoryPolicy.KEEP_LAST,
                      reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT)


def joint_state_message(names):
    """A JointState with ``names`` and position/velocity/effort arrays, plus numpy views writing into them."""
    from sensor_msgs.msg import JointState

    msg = JointState()
    msg.name = list(names)
    n = len(msg.name)
    msg.position = array.array("d", [0.0] * n)
    msg.velocity = array.array("d", [0.0] * n)
    msg.effort = array.array("d", [0.0] * n)
    return msg, tuple(np.frombuffer(getattr(msg, f), dtype=float) for f in ("position", "velocity", "effort"))


class BridgeFace:
    """What both bridge faces share; a face calls :meth:`open_face` once its backend and loop settings exist.

    The loop's hooks (:class:`~adbsmc_ros.fci.bridge_loop.LoopHooks`): :meth:`publish`, :meth:`command_matched`,
    :meth:`disturbance_ready` (none here), :meth:`on_errors`. A face adds its own through
    :meth:`after_state` (topics published between the state and the clock), :meth:`face_counters`
    (diagnostics and summary), :meth:`warnings` (WARN reasons), :meth:`summary_extra`, and may override
    :meth:`success_rate` and :meth:`on_errors`.
    """

    node_name = "bridge"
    time_key = "sim_time"  # the diagnostics key of the state's time

    def open_face(self, backend, cfg, *, joint_names, state_topic: str, command_topic: str, clock_topic: str | None,
                  diagnostics_topic: str, diagnostics_period_ns: int, command_reliable: bool = False,
                  write_filter=None, wall_stamps: bool = False) -> None:
        """Create the clock, the loop and the shared topics. ``clock_topic`` None: no /clock;
        ``wall_stamps``: stamp states with the node clock instead of the state's time."""
        from diagnostic_msgs.msg import DiagnosticArray
        from rosgraph_msgs.msg import Clock
        from sensor_msgs.msg import JointState
        from std_msgs.msg import Float64MultiArray
        from std_srvs.srv import Trigger

        from adbsmc_ros.fci.bridge_loop import BridgeLoop

        node = self.node
        self.backend = backend
        self.n = int(backend.n)
        self.control_dt = float(backend.control_dt)
        self.joint_names = list(joint_names)
        self.clock = RosClock(node.context)
        self.loop = BridgeLoop(backend, self.clock, cfg, hooks=self, write_filter=write_filter)
        self.loop.log_info = node.get_logger().info
        self._wall_stamps = bool(wall_stamps)
        self._diag_period_ns = int(diagnostics_period_ns)
        self._next_diag_ns = 0
        self._warned_sizes = 0
        # what the loop publishes (adbsmc_ros/ros/qos.py, docs/ros_graph.md "QoS of the loop"): realtime (both
        # bridges) best effort KEEP_LAST 1 — a lagging reader loses samples, the loop never waits or spins on
        # one; lockstep reliable with a deep history (complete bags)
        loop_qos = loop_publication_qos(cfg.timing)
        self.pub_state = node.create_publisher(JointState, state_topic, loop_qos)
        self.pub_clock = node.create_publisher(Clock, clock_topic, loop_qos) if clock_topic else None
        # (lockstep: as deep as the states, so that the bag holds every status of the run too)
        self.pub_diag = node.create_publisher(DiagnosticArray, diagnostics_topic, loop_qos)
        # commands: reliable depth 10 (no loss; a reliable publisher needed), or best effort depth 1: matches
        # reliable and best-effort publishers, never queues stale torques and, like FCI's UDP, a lost packet is
        # lost (a reliable reader would hold newer samples behind a gap)
        cmd_qos = qos(10) if command_reliable else qos(1, reliable=False)
        # commands as raw CDR, read in place at the layout adbsmc_controller sends (or one learned from the
        # publisher), any other decoded by rclpy (adbsmc_ros/ros/cdr.py)
        self.cmd_reader = Float64MultiArrayReader([([(STEP_LABEL, self.n, self.n)], self.n)])
        self.sub_cmd = node.create_subscription(Float64MultiArray, command_topic, self._on_raw_command, cmd_qos,
                                                raw=True)
        self.srv_recovery = node.create_service(Trigger, "~/error_recovery", self._on_error_recovery)
        # state and clock as prepared CDR buffers, reused every cycle: numpy views write the values in place,
        # the stamp is patched, the bytes are published
        self.msg_state = JointStateCodec(self.joint_names)
        self.v_q, self.v_dq, self.v_tau = self.msg_state.position, self.msg_state.velocity, self.msg_state.effort
        self.msg_clock = ClockCodec()
        self.last_stamp_ns = 0  # the stamp of the state published last
        self._DiagnosticArray = DiagnosticArray

    # -- callbacks (run inside the loop's clock.wait) ---------------------------------------------
    def _on_raw_command(self, raw: bytes) -> None:
        msg = self.cmd_reader.read(raw)
        if msg is None:  # not even rclpy decodes it: a command without usable values (counted wrong_size)
            self.node.get_logger().warning("a command rclpy cannot decode: ignored, counted as wrong_size",
                                           throttle_duration_sec=1.0)
            self.loop.offer_command((), None)
            return
        self._on_command(msg)

    def _on_command(self, msg) -> None:
        data = msg.data
        if len(data) != self.n and self._warned_sizes < 3:
            self._warned_sizes += 1
            self.node.get_logger().warning(
                f"command with {len(data)} values ignored (need {self.n}); counted as wrong_size")
        self.loop.offer_command(data, read_tag(msg.layout))

    def _on_error_recovery(self, request, response):
        """``~/error_recovery``: the backend's automatic error recovery (refused while a loop runs)."""
        response.success, response.message = self.loop.recover()
        if response.success:  # (rclpy: one severity per call site)
            self.node.get_logger().info(f"error recovery: {response.message}")
        else:
            self.node.get_logger().warning(f"error recovery: {response.message}")
        return response

    # -- the loop's hooks ---------------------------------------------------------------------------
    def publish(self, k: int, state, republish: bool) -> None:
        t_ns = self.node.get_clock().now().nanoseconds if self._wall_stamps else state.time_ns
        self.v_q[:] = state.q
        self.v_dq[:] = state.dq
        self.v_tau[:] = state.tau_J
        self.msg_state.set_stamp(t_ns)
        self.last_stamp_ns = t_ns
        self.pub_state.publish(self.msg_state.to_bytes())
        self.after_state(k, state, t_ns)
        if self.pub_clock is not None:
            self.msg_clock.set(t_ns)
            self.pub_clock.publish(self.msg_clock.to_bytes())
        if not republish and state.time_ns >= self._next_diag_ns:
            self._next_diag_ns = state.time_ns + self._diag_period_ns
            self._publish_diagnostics(state.time_ns, t_ns)

    def after_state(self, k: int, state, t_ns: int) -> None:
        """The face's own per-state work, after the state and before the clock (``t_ns``: the stamp)."""

    def command_matched(self) -> bool:
        return self.sub_cmd.get_publisher_count() > 0

    def disturbance_ready(self, k: int):
        return None

    def on_errors(self, k: int, errors: tuple[str, ...]) -> None:
        self.node.get_logger().error(
            f"FCI error at step {k}: {', '.join(errors)}; robot stopped (mode {self.backend.mode()})")

    # -- diagnostics -----------------------------------------------------------------------------
    def success_rate(self) -> float:
        """``control_command_success_rate``: the robot's own when it reports one, else the loop's packet rules'."""
        st = self.loop.state
        robot = st.success_rate if st is not None else math.nan
        return self.loop.success_rate() if math.isnan(robot) else float(robot)

    def warnings(self) -> list[str]:
        """Reasons for a WARN status (none: OK, unless there are errors)."""
        return []

    def face_counters(self) -> dict:
        """The face's own counters (JSON-ready), in /diagnostics and the summary."""
        return {}

    def counters(self) -> dict:
        loop = self.loop
        out = {"control_command_success_rate": round(self.success_rate(), 4), **loop.step_counters(),
               **self.face_counters()}
        out.update({f"fci.{k}": v for k, v in loop.fci_counters().items()})
        if loop.cfg.timing == "realtime":
            rt = loop.realtime_counters(percentiles=False)  # (called from the loop: no work over the rings)
            out.update({f"rt.{k}": (round(v, 1) if isinstance(v, float) else v) for k, v in rt.items()
                        if k not in ("jitter_p50_us", "jitter_p99_us")})
        return out

    def _publish_diagnostics(self, time_ns: int, t_ns: int) -> None:
        from diagnostic_msgs.msg import DiagnosticStatus, KeyValue

        status = DiagnosticStatus()
        errs = self.backend.errors()
        mode = self.backend.mode()
        status.name = f"{self.node_name}: FCI"
        status.hardware_id = self.backend.hardware_id
        warn = self.warnings()
        if errs:
            status.level = DiagnosticStatus.ERROR
            status.message = mode + ": " + ", ".join(errs)
        elif warn:
            status.level = DiagnosticStatus.WARN
            status.message = mode + ": " + "; ".join(warn)
        else:
            status.level = DiagnosticStatus.OK
            status.message = mode
        values = {"robot_mode": mode, "current_errors": ",".join(errs), "step": self.loop.k,
                  self.time_key: f"{time_ns * 1e-9:.3f}", **self.counters()}
        status.values = [KeyValue(key=str(k), value=str(v)) for k, v in values.items()]
        msg = self._DiagnosticArray()
        set_stamp(msg.header.stamp, t_ns)
        msg.status = [status]
        self.pub_diag.publish(msg)

    # -- summary ---------------------------------------------------------------------------------
    def summary(self) -> dict:
        """The common summary keys (docs/ros_graph.md "Summary file") and the face's :meth:`summary_extra`."""
        loop = self.loop
        end = loop.wall_end_ns or self.clock.now_ns()
        steps = loop.k
        if loop.t_first_command_ns is not None and end > loop.t_first_command_ns:
            loop_steps = steps - loop.first_command_step
            loop_wall = (end - loop.t_first_command_ns) * 1e-9
        else:
            loop_steps, loop_wall = 0, 0.0
        return {
            "node": self.node_name,
            "timing": loop.cfg.timing,
            "control_dt": self.control_dt,
            "steps": steps,
            "wall_time": self.wall_time(),
            "steps_per_second": loop_steps / loop_wall if loop_wall > 0 else None,
            "loop_wall_time": loop_wall,
            "cycles_since_first_command": max(loop_steps, 0),
            **loop.step_counters(),
            **self.face_counters(),
            "max_consecutive_misses": loop.packets.max_consecutive,
            "first_command_step": loop.first_command_step,
            "last_command_step": loop.last_command_step,
            "robot_mode": self.backend.mode(),
            "current_errors": list(self.backend.errors()),
            "error_events": loop.error_events,
            "control_command_success_rate": self.success_rate(),
            "fci": loop.fci_counters(),
            "realtime": loop.realtime_counters() if loop.cfg.timing == "realtime" else None,
            "latency": loop.latency_stats(),
            "joint_names": self.joint_names,
            # when the first command was taken and the loop ended (time.perf_counter_ns = CLOCK_MONOTONIC,
            # comparable across the processes of one machine: adbsmc bench cuts the nodes' CPU over it)
            "t_first_command_ns": loop.t_first_command_ns,
            "t_end_ns": loop.wall_end_ns,
            **self.summary_extra(),
        }

    def summary_extra(self) -> dict:
        return {}

    def wall_time(self) -> float:
        """Wall time [s] the loop ran (so far)."""
        loop = self.loop
        end = loop.wall_end_ns or self.clock.now_ns()
        return (end - (loop.wall_start_ns or end)) * 1e-9

    def write_summary(self, path: str) -> bool:
        """:meth:`summary` as JSON at ``path`` (written to a temporary file, then renamed: never half a file).
        False when it cannot be written (a full disk, ...): one error line naming the path, the temporary
        file removed, nothing at ``path`` (the node then exits :data:`EXIT_WRITE_FAILED`)."""
        if not path:
            return True
        tmp = path + ".tmp"
        try:
            os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
            with open(tmp, "w", encoding="utf-8") as fh:
                json.dump(self.summary(), fh, indent=1, default=float)
            os.replace(tmp, path)
            return True
        except OSError as exc:
            for p in (tmp, path):  # no half summary, and no previous run's under this run's name
                try:
                    os.unlink(p)
                except OSError:
                    pass
            try:  # (stderr may be a log on the same full disk)
                print(f"{self.node.get_name()}: error: cannot write the summary {os.path.abspath(path)}: "
                      f"{exc.strerror or exc} (errno {exc.errno}); the loop was not affected",
                      file=sys.stderr, flush=True)
            except OSError:
                pass
            return False
