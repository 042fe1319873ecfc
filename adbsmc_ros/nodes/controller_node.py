"""``adbsmc_controller``: any core controller (ADBSMC or a baseline) closing the 1 kHz torque loop over ROS 2.

A thin rclpy face over :class:`~adbsmc_ros.core.control_loop.ControlLoop` (the offline runner drives the
same object): per state on ``/joint_states`` (raw CDR, mapped by joint name) it answers one command on
``/effort_controller/commands`` (torques without gravity, step-tagged, what ros2_control's forward
controller takes), plus ``~/reference`` and ``~/internals``; ``~/virtual_disturbance`` adds joint torques.
Promises: invalid or stale states get no command; the output is clipped to ``tau_max`` (≤ the robot's
rated torque), rate limited, starts at 0, ramps to 0 when the law fails or the wall-clock watchdog fires,
and is never non-finite; invalid parameters stop the node with exit 2. Per message, the topics, the
internals' labels and the safety rules: docs/nodes.md; on hardware: docs/hardware.md.
"""
from __future__ import annotations

from adbsmc_ros.ros.shutdown import STOP  # first: SIGINT/SIGTERM only set the stop flag from here on

import sys
import time
from typing import Any

import numpy as np

from adbsmc_ros.core.controllers import CONTROLLERS
from adbsmc_ros.core.params import Param, ParameterError, Schema
from adbsmc_ros.core.smooth_start import PANDA_TAU_MAX
from adbsmc_ros.ros.params import (
    ROS_RESERVED,
    declare_schema,
    declare_value,
    ParameterGuard,
    plain,
    shared_only_names,
)
from adbsmc_ros.fci.step_tag import STEP_LABEL, U32
from adbsmc_ros.ros.node_main import help_text, node_main
from adbsmc_ros.ros.stamps import stamp_ns
from adbsmc_ros.ros.cdr import Float64MultiArrayCodec, Float64MultiArrayReader, JointStateCodec, JointStateReader
from adbsmc_ros.core.timebase import time_of_stamp
from adbsmc_ros.ros.rt import RT_PARAMS, apply_realtime_params
from adbsmc_ros.core.control_loop import ControlLoop, StateRejected
from adbsmc_ros.fci.step_tag import step_of_stamp, write_tag

__all__ = ["CONTROLLER_NODE_SCHEMA", "ControlLoop", "StateRejected", "main", "declare_schema", "stamp_ns",
    "time_of_stamp", "U32", "STEP_LABEL", "node_main"]

NODE_NAME = "adbsmc_controller"

CONTROLLER_NODE_SCHEMA = Schema(
    NODE_NAME,
    (
        Param("controller", str, "adbsmc", description="core controller: " + ", ".join(CONTROLLERS),
              choices=tuple(CONTROLLERS)),
        Param("config", str, "", description="panda setup file (ROS 2 layout; '' = the package's config/panda.yaml); "
              "gains, reference, joint_names, control_dt; keys given to this node (e.g. with --params-file "
              "config/panda.yaml, or -p adbsmc.c:=[...]) override it"),
        Param("joint_names", str, [f"panda_joint{i}" for i in range(1, 8)], size=7,
              description="names of the controlled joints in model order (fer_joint*/fr3_joint* on franka_ros2); "
                          "default: the config's"),
        Param("robot_adds_gravity", bool, True, description="the robot adds G(q) (FCI): commands exclude gravity; "
              "default: the config's"),
        Param("control_dt", float, 0.001, "s", "control period (step tag = round(stamp / control_dt), smooth-start "
              "rate per cycle); default: the config's", lo=1e-5, hi=0.1),
        Param("smooth_start_rate", float, 900.0, "N·m/s", "torque-rate bound of the smooth start (FCI: 1000)",
              lo=0.0, lo_open=True, hi=1000.0),
        Param("max_state_age", float, 0.1, "s", "states older than this against the node clock get no command "
              "(0: no age check; at most 1 s: FCI stops after 20 lost cycles, a state 1000 cycles old answers "
              "nothing)", lo=0.0, hi=1.0),
        Param("tau_max", float, list(PANDA_TAU_MAX), "N·m", "absolute torque bound per joint, applied before the "
              "rate limit (FCI's recommended bound; the robot does not clip for you); default and upper bound per "
              "joint: the robot's rated torque (Panda, FR3: 87, 87, 87, 87, 12, 12, 12; refused above, also at "
              "runtime)", lo=0.0, lo_open=True, size=7),
        Param("watchdog_timeout", float, -1.0, "s", "wall time without an answered state after which the command "
              "ramps to 0 at the rate bound (a forward controller holds the last torque forever); "
              "-1: 0.01 s with use_sim_time false, off with sim time; 0: off", lo=-1.0, hi=10.0),
        Param("max_start_error", float, 0.1, "rad", "warn when the first state is farther than this from the "
              "reference's start (move the arm there first)", lo=0.0),
        Param("state_reliability", str, "best_effort", "", "QoS reliability of the state subscription "
              "(best_effort matches every publisher; reliable: no lost state in a lockstep graph)",
              choices=("best_effort", "reliable")),
        Param("tag_step", bool, True, description="tag commands with the step they answer (the bridge's lockstep)"),
        Param("command_depth", int, 1, "", "KEEP_LAST depth of the command publisher (RELIABLE): 1 on hardware (no "
              "stale torque queued); a lockstep graph with a recorder sets 10000, so that a recorder lagging behind "
              "still gets every command", lo=1, hi=100000),
        Param("record_depth", int, 1000, "", "KEEP_LAST depth of the reference and internals publishers (RELIABLE): "
              "what a reliable reader lagging behind (the recorder) can still get resent; adbsmc run's lockstep graph "
              "sets 10000, as for the bridge's loop topics (adbsmc_ros/ros/qos.py)", lo=1, hi=100000),
        Param("wait_for_subscribers", int, 0, "", "answer no state until the reference and internals topics have at "
              "least this many subscribers (a recorder; 0: don't wait)", lo=0, hi=100),
        Param("warn_period", float, 1.0, "s", "throttle period of warnings about rejected states", lo=0.0),
        Param("diagnostics_period", float, 0.1, "s", "period (wall) of this node's /diagnostics status: WARN for as "
              "long as no state has been answered within watchdog_timeout (within one period with the watchdog "
              "off), when the watchdog ramped or the law failed since the last status, OK otherwise (0: none)",
              lo=0.0, hi=60.0),
        Param("diagnostics_topic", str, "/diagnostics", description="diagnostic_msgs/DiagnosticArray output"),
        Param("state_topic", str, "/joint_states", description="sensor_msgs/JointState input"),
        Param("command_topic", str, "/effort_controller/commands",
              description="std_msgs/Float64MultiArray output, torques in joint_names order"),
        Param("reference_topic", str, "~/reference", description="sensor_msgs/JointState output: q_d, dq_d, ddq_d"),
        Param("internals_topic", str, "~/internals", description="sensor_msgs/JointState output: labelled internals"),
        Param("virtual_disturbance_topic", str, "~/virtual_disturbance",
              description="std_msgs/Float64MultiArray input, joint torques added to the output ('' = none)"),
        *RT_PARAMS,
    ),
)
#: parameters whose default comes from the panda setup (config) when not given to the node
FROM_SETUP = ("joint_names", "robot_adds_gravity", "control_dt")
#: parameters a running node applies when changed (``ros2 param set``); every other one is read_only
DYNAMIC = ("smooth_start_rate", "tau_max", "max_state_age", "max_start_error", "warn_period")


def _setup_knows(name: str) -> bool:
    """A key of the panda setup file (config/panda.yaml)."""
    from adbsmc_ros.core.controllers import CONTROLLERS
    from adbsmc_ros.core.config import PANDA_SCHEMA

    head = name.split(".", 1)[0]
    return name in PANDA_SCHEMA.names or name == "controllers" or ("." in name and head in CONTROLLERS + ("reference",))


def setup_parameters(setup, model, skip=()) -> list[tuple[str, Param, Any]]:
    """(declared name, Param, value in effect) of every panda-setup parameter the controller node reads.

    Gains come resolved by each controller's own schema (defaults filled in, ADBSMC's X_inv as the
    observer rule computed it), the reference from its schema, then ``observer_bandwidth`` and
    ``controllers``. Names in ``skip`` (the node's own) are left out.
    """
    from adbsmc_ros.core.controllers import CONTROLLERS
    from adbsmc_ros.core.references import JOINT_SINUSOID_SCHEMA
    from adbsmc_ros.core.config import PANDA_SCHEMA

    out = []
    for prm in PANDA_SCHEMA.params:
        if prm.name not in skip:
            out.append((prm.name, prm, setup.params[prm.name]))
    out.append(("controllers", Param("controllers", str, list(setup.controllers), "",
                                     "controllers the setup lists (all are validated at start)",
                                     size=len(setup.controllers)), list(setup.controllers)))
    for prm in JOINT_SINUSOID_SCHEMA.params:
        out.append((f"reference.{prm.name}", prm, setup.reference_params[prm.name]))
    for name in CONTROLLERS:
        ctrl = setup.make_controller(name, model)
        for prm in ctrl.schema.params:
            out.append((f"{name}.{prm.name}", prm, ctrl.params[prm.name]))
    return out


def declare_setup(node, setup, model, skip=()) -> int:
    """Declare :func:`setup_parameters` on ``node``, read_only (a gain change needs a restart: the
    controller's state and observer are built from them); returns how many."""
    entries = setup_parameters(setup, model, skip)
    for name, prm, value in entries:
        declare_value(node, name, prm, value, read_only=True)
    return len(entries)


# -- the plain control loop (no rclpy) --------------------------------------------------------------


# -- the node --------------------------------------------------------------------------------------

class ControllerNode:
    """Owns the rclpy node, the ControlLoop and the publishers; converts messages only."""

    def __init__(self):
        from rclpy.node import Node
        from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
        from sensor_msgs.msg import JointState
        from std_msgs.msg import Float64MultiArray

        from adbsmc_ros.core.params import config_path
        from adbsmc_ros.core.config import load_panda_setup

        node = self.node = Node(NODE_NAME)
        # pass 1: the panda setup, from the config file plus every override that is not the node's own;
        # robot_adds_gravity and control_dt given to the node go to the setup too (one value for both)
        overrides = {k: plain(v.value) for k, v in getattr(node, "_parameter_overrides", {}).items()}
        own = set(CONTROLLER_NODE_SCHEMA.names)
        shared = shared_only_names(NODE_NAME)  # /** keys of a graph-wide file: only those the setup knows
        setup_overrides = {k: v for k, v in overrides.items()
                           if k not in own and k not in ROS_RESERVED and not k.startswith("qos_overrides.")
                           and (k not in shared or _setup_knows(k))}
        for k in ("robot_adds_gravity", "control_dt"):
            if k in overrides:
                setup_overrides[k] = overrides[k]
        cfg = overrides.get("config", "")
        if not isinstance(cfg, str):
            raise ParameterError(f"parameter 'config' must be a string (a path), got {cfg!r}")
        self.setup = load_panda_setup(config_path(cfg) if cfg else None, setup_overrides or None)
        defaults = {"joint_names": list(self.setup.joint_names), "robot_adds_gravity": bool(self.setup.robot_adds_gravity),
                    "control_dt": float(self.setup.control_dt), "tau_max": list(self.setup.robot.tau_max)}
        # pass 2: the node's own parameters, declared and validated (unknown names were rejected by the setup)
        self.p, _ = declare_schema(node, CONTROLLER_NODE_SCHEMA, n_joints=7, defaults=defaults,
                                   extra_ok=lambda name: name in setup_overrides, dynamic=DYNAMIC)
        p = self.p
        names = list(p.joint_names)
        if len(set(names)) != len(names) or any(not nm for nm in names):
            raise ParameterError(f"parameter 'joint_names' = {names} must hold 7 distinct, non-empty names")
        self._check_rated(dict(p))  # tau_max ≤ the robot's rating per joint (a ROS range cannot say it)
        self.realtime = apply_realtime_params(p, node.get_logger())
        # the robot's model (setup.robot: panda, fr3 or a URDF) keeps its URDF joint names
        # (setup.joint_names); joint_names maps the messages onto it
        self.ctrl = self.setup.make_controller(p.controller, self.setup.model)
        model = self.setup.model
        self.loop = ControlLoop(self.ctrl, self.setup.reference, names, p.control_dt, p.smooth_start_rate,
                                p.max_state_age, p.tau_max)
        # pass 3: every setup value in effect (gains of every controller, reference, observer rule), read-only
        declare_setup(node, self.setup, model, skip=own)
        self.guard = ParameterGuard({k: (CONTROLLER_NODE_SCHEMA[k], 7) for k in DYNAMIC},
                                    {k: p[k] for k in DYNAMIC}, self._apply_parameters, check=self._check_rated).install(node)
        self.dt_ns = int(round(p.control_dt * 1e9))
        self.log = node.get_logger()

        best_effort1 = QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT, history=HistoryPolicy.KEEP_LAST)
        reliable1 = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST)
        reliable10 = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST)
        # reference and internals: a deep writer history, so that a reliable reader starved for a moment (the bag
        # recorder while Python writes) still gets every sample resent
        reliable_deep = QoSProfile(depth=p.record_depth, reliability=ReliabilityPolicy.RELIABLE,
                                   history=HistoryPolicy.KEEP_LAST)
        cmd_qos = QoSProfile(depth=p.command_depth, reliability=ReliabilityPolicy.RELIABLE,
                             history=HistoryPolicy.KEEP_LAST)
        self.pub_cmd = node.create_publisher(Float64MultiArray, p.command_topic, cmd_qos)
        self.pub_ref = node.create_publisher(JointState, p.reference_topic, reliable_deep)
        self.pub_int = node.create_publisher(JointState, p.internals_topic, reliable_deep)
        state_qos = reliable1 if p.state_reliability == "reliable" else best_effort1
        # states as raw CDR, read in place at the layout of our joint_names (or one learned from the publisher);
        # another layout goes to rclpy's decoder (adbsmc_ros/ros/cdr.py)
        self.state_reader = JointStateReader(names)
        self.states_undecodable = 0
        self.sub_state = node.create_subscription(JointState, p.state_topic, self._on_raw_state, state_qos, raw=True)
        # the injector's (target controller) layout is read in place; any other is decoded
        nj = len(names)
        self.virtual_reader = Float64MultiArrayReader([([(STEP_LABEL, nj, nj), ("no_wrench", 1, 1)], nj)])
        self.sub_virtual = (node.create_subscription(Float64MultiArray, p.virtual_disturbance_topic,
                                                     self._on_raw_virtual, reliable10, raw=True)
                            if p.virtual_disturbance_topic else None)
        from std_srvs.srv import SetBool

        self.restarts = 0
        self.virtual_rejected = 0
        self.enabled = True
        self.srv_enable = node.create_service(SetBool, "~/enable", self._on_enable)

        n = len(names)
        # the outputs as prepared CDR buffers: values patched in place, published as bytes
        self.msg_cmd = Float64MultiArrayCodec([(STEP_LABEL, n, n)] if p.tag_step else [], n)
        self.v_cmd = self.msg_cmd.data
        self.msg_ref = JointStateCodec(names)
        self.v_ref = [self.msg_ref.position, self.msg_ref.velocity, self.msg_ref.effort]
        self.msg_int = None  # laid out at the first answer (the controller's internals are known then)
        self.ready_to_answer = p.wait_for_subscribers == 0
        self.commands = 0
        self.published = 0  # every command message sent: answers, repeats, watchdog ramp, disabled answers
        self.watchdog_cycles = 0
        self.last_answer_wall = None
        use_sim_time = bool(node.get_parameter("use_sim_time").value)
        self.watchdog_timeout = (0.0 if use_sim_time else 0.01) if p.watchdog_timeout < 0 else p.watchdog_timeout
        # the status calls the state stream lost after this much wall time without an answered state: the
        # watchdog's timeout, or with the watchdog off one status period (a 1 kHz loop that skipped ~100 cycles)
        self.stale_after = self.watchdog_timeout if self.watchdog_timeout > 0.0 else p.diagnostics_period
        if self.watchdog_timeout > 0.0:
            from rclpy.clock import Clock, ClockType

            # wall (steady) clock: the watchdog must fire when the state stream, and with it ROS time, stalls
            self.watchdog = node.create_timer(p.control_dt, self._on_watchdog, clock=Clock(clock_type=ClockType.STEADY_TIME))
        self._diag_last = (0, 0)
        if p.diagnostics_period > 0.0:
            from diagnostic_msgs.msg import DiagnosticArray
            from rclpy.clock import Clock as _Clock, ClockType as _ClockType

            self._DiagnosticArray = DiagnosticArray
            self.pub_diag = node.create_publisher(DiagnosticArray, p.diagnostics_topic, reliable10)
            self.diag_timer = node.create_timer(p.diagnostics_period, self._publish_diagnostics,
                                                clock=_Clock(clock_type=_ClockType.STEADY_TIME))
        self.log.info(f"ready: controller={p.controller}, joints {names[0]}..{names[-1]}, robot_adds_gravity="
                      f"{p.robot_adds_gravity}, state {p.state_topic}, command {p.command_topic}")

    def _check_rated(self, values: dict) -> None:
        """At start-up and for every ``ros2 param set``: ``tau_max`` within the robot's rated torque per joint."""
        from adbsmc_ros.core.robots import check_per_joint_bound

        spec = self.setup.robot
        check_per_joint_bound("tau_max", values["tau_max"], spec.tau_max, "N·m",
                              f"the rated torque of the robot '{spec.name}' ({spec.limits_source})", self.p.joint_names)

    def _apply_parameters(self, changes: dict) -> None:
        """Runtime changes of the DYNAMIC parameters (validated by the guard): applied from the next state on."""
        sm = self.loop.smooth
        if "smooth_start_rate" in changes:
            sm.rate_max = float(changes["smooth_start_rate"])
            sm.max_step = sm.rate_max * sm.control_dt
        if "tau_max" in changes:
            sm.tau_max = np.array(changes["tau_max"], dtype=float)
        if "max_state_age" in changes:
            self.loop.max_age_ns = int(round(float(changes["max_state_age"]) * 1e9))
        self.p = self.p.replace(**changes)
        self.log.info("parameters changed: " + ", ".join(f"{k}={np.asarray(v).tolist()}" for k, v in changes.items()))

    def _on_watchdog(self) -> None:
        """No state answered for watchdog_timeout (wall): ramp the command to 0 at the rate bound."""
        if self.last_answer_wall is None or time.monotonic() - self.last_answer_wall < self.watchdog_timeout:
            return
        if not np.any(self.loop.smooth.state.tau):
            return  # already at zero: the forward controller holds 0, nothing more to send
        self.v_cmd[:] = self.loop.smooth.ramp_down()
        self.pub_cmd.publish(self.msg_cmd.to_bytes())
        self.published += 1
        self.watchdog_cycles += 1
        self.log.warning(f"no state answered for {self.watchdog_timeout * 1e3:.0f} ms: ramping the torque to 0",
                         throttle_duration_sec=self.p.warn_period)

    def stream_status(self, now: float | None = None) -> tuple[float | None, bool, str]:
        """(state age [s] or None before the first answer, lost, ramp) of the state stream, wall clock.

        ``lost``: no state answered for ``stale_after`` (the watchdog's timeout; one status period with
        the watchdog off). ``ramp``: ``none`` while states arrive; once lost, ``ramping`` (the watchdog
        is taking the held torque to 0), ``at_zero`` (it did: 0 is held) or ``off`` (no watchdog: the
        robot holds the last torque)."""
        if self.last_answer_wall is None:
            return None, False, "none"
        age = (time.monotonic() if now is None else now) - self.last_answer_wall
        if age < self.stale_after:
            return age, False, "none"
        if self.watchdog_timeout <= 0.0:
            return age, True, "off"
        return age, True, "ramping" if np.any(self.loop.smooth.state.tau) else "at_zero"

    def _publish_diagnostics(self) -> None:
        """/diagnostics: ``adbsmc_controller: control loop`` — WARN for as long as the state stream is
        lost (:meth:`stream_status`), and when the watchdog ramped or the law failed since the last
        status; OK otherwise (docs/nodes.md "Status")."""
        from diagnostic_msgs.msg import DiagnosticStatus, KeyValue

        now = (self.watchdog_cycles, self.loop.law_failures)
        ramped, failed = now[0] > self._diag_last[0], now[1] > self._diag_last[1]
        self._diag_last = now
        age, lost, ramp = self.stream_status()
        tau = self.loop.smooth.state.tau
        st = DiagnosticStatus(name=f"{NODE_NAME}: control loop", hardware_id=self.p.controller)
        problems = []
        if lost:
            held = {"ramping": "the watchdog ramps the torque to 0", "at_zero": "the watchdog holds 0 N·m",
                    "off": f"watchdog off: the last torque ({float(np.linalg.norm(tau)):.3f} N·m) is held"}[ramp]
            problems.append(f"no state answered for {age:.3f} s: {held}")
        elif ramped:
            problems.append("watchdog: no state answered for a while, torque ramped towards 0 (states resumed)")
        if failed:
            problems.append("control law failed: torque ramped towards 0")
        if problems:
            st.level = DiagnosticStatus.WARN
            st.message = ", ".join(problems)
        else:
            st.level = DiagnosticStatus.OK
            st.message = "running" if self.commands else "waiting for states"
        rej = self.loop.rejected
        last = self.loop.last_ns
        values = {"commands": self.commands, "commands_published": self.published,
                  "last_step": "none" if last is None else step_of_stamp(last, self.dt_ns),
                  "state_age_s": "never" if age is None else f"{age:.3f}", "ramp": ramp,
                  "watchdog_timeout_s": f"{self.watchdog_timeout:g}", "tau_held_norm": f"{float(np.linalg.norm(tau)):.3f}",
                  "watchdog_cycles": now[0], "law_failures": now[1],
                  "states_invalid": rej["invalid"], "states_stale": rej["stale"], "states_repeated": rej["duplicate"],
                  "virtual_rejected": self.virtual_rejected, "restarts": self.restarts,
                  "tau_max_abs": f"{float(np.abs(tau).max()):.3f}"}
        st.values = [KeyValue(key=k, value=str(v)) for k, v in values.items()]
        msg = self._DiagnosticArray()
        msg.header.stamp = self.node.get_clock().now().to_msg()
        msg.status = [st]
        self.pub_diag.publish(msg)

    def _on_enable(self, request, response):
        """``~/enable`` (std_srvs/SetBool), as ros2_control's deactivate / activate of a controller.

        ``false``: the law stops; every state is answered with the command ramping to 0 at the rate
        bound, then exactly 0 (the loop a stopped robot needs before its error recovery: zeros are a
        legal first command). ``true``: a new control loop, as a libfranka user calls
        ``robot.control()`` again after ``automaticErrorRecovery()``: the next state is t = 0 (the
        reference starts over, the law and its observer are reset there) and the command starts from
        the torque now being sent (0 after a disable) at the rate bound."""
        if request.data:
            self.loop.t0_ns = None
            self.loop.last_ns = None
            if self.enabled:
                self.loop.smooth.reset()
            else:  # continue from what is being sent, never a jump
                self.loop.smooth.state.started = True
            self.restarts += 1
            self.enabled = True
            response.message = "enabled: a new control loop from the next state (t = 0)"
        else:
            self.enabled = False
            response.message = "disabled: the command ramps to 0 and stays there"
        response.success = True
        self.log.info(response.message)
        return response

    def _answer_disabled(self, msg) -> None:
        """Disabled: answer the state with the ramp towards 0 (same tag convention as a command)."""
        self.v_cmd[:] = self.loop.smooth.ramp_down()
        if self.p.tag_step:
            write_tag(self.msg_cmd, step_of_stamp(stamp_ns(msg.header.stamp), self.dt_ns))
        self.pub_cmd.publish(self.msg_cmd.to_bytes())
        self.published += 1
        self.last_answer_wall = time.monotonic()

    def _on_raw_virtual(self, raw: bytes) -> None:
        msg = self.virtual_reader.read(raw)
        if msg is None:
            self.virtual_rejected += 1
            self.log.warning(f"virtual disturbance ignored ({self.virtual_rejected} so far): rclpy cannot decode it",
                             throttle_duration_sec=self.p.warn_period)
            return
        self._on_virtual(msg)

    def _on_virtual(self, msg) -> None:
        try:
            self.loop.set_virtual_disturbance(msg.data)
        except ValueError as exc:
            self.virtual_rejected += 1
            self.log.warning(f"virtual disturbance ignored ({self.virtual_rejected} so far): {exc}",
                             throttle_duration_sec=self.p.warn_period)

    def _subscribers_ready(self) -> bool:
        k = self.p.wait_for_subscribers
        if self.pub_ref.get_subscription_count() >= k and self.pub_int.get_subscription_count() >= k:
            self.ready_to_answer = True
            self.log.info(f"reference and internals have {k} subscriber(s): answering states")
        return self.ready_to_answer

    def _on_raw_state(self, raw: bytes) -> None:
        msg = self.state_reader.read(raw)
        if msg is None:
            self.states_undecodable += 1
            self.loop.rejected["invalid"] += 1
            self.log.warning(f"no command: a state rclpy cannot decode ({self.states_undecodable} so far)",
                             throttle_duration_sec=self.p.warn_period)
            return
        self._on_state(msg)

    def _on_state(self, msg) -> None:
        """A state: a sensor_msgs/JointState or its in-place view (cdr.JointStateView)."""
        if not self.ready_to_answer and not self._subscribers_ready():
            return
        if not self.enabled:
            self._answer_disabled(msg)
            return
        t_ns = stamp_ns(msg.header.stamp)
        now_ns = self.node.get_clock().now().nanoseconds if self.loop.max_age_ns > 0 else None
        try:
            tau, ref, internals = self.loop.answer(msg.name, t_ns, msg.position, msg.velocity, now_ns)
        except StateRejected as exc:
            if exc.kind == "duplicate":
                # the lockstep bridge republishes a state whose answer it misses (state 0 before its
                # subscription matched; later a state or command lost over a best-effort link): the same
                # command again, the law not stepped twice (counted in states_repeated; the recorder skips
                # the byte-identical repeat)
                self.pub_cmd.publish(self.msg_cmd.to_bytes())
                self.published += 1
                if self.loop.answered == 1:
                    self.pub_ref.publish(self.msg_ref.to_bytes())
                    self.pub_int.publish(self.msg_int.to_bytes())
                return
            self.log.warning(f"no command: {exc} ({self.loop.rejected[exc.kind]} {exc.kind} so far)",
                             throttle_duration_sec=self.p.warn_period)
            return
        self.v_cmd[:] = tau
        if self.p.tag_step:
            write_tag(self.msg_cmd, step_of_stamp(t_ns, self.dt_ns))
        self.pub_cmd.publish(self.msg_cmd.to_bytes())
        self.published += 1
        self.commands += 1
        self.last_answer_wall = time.monotonic()
        if self.commands == 1 and self.loop.start_error > self.p.max_start_error:
            self.log.warning(f"the arm starts {self.loop.start_error:.3f} rad from the reference's start (max_start_error "
                             f"{self.p.max_start_error:g} rad): expect a large transient; move it to reference.q0 first")
        self.v_ref[0][:], self.v_ref[1][:], self.v_ref[2][:] = ref.q_d, ref.dq_d, ref.ddq_d
        self.msg_ref.set_stamp(t_ns)
        self.pub_ref.publish(self.msg_ref.to_bytes())
        if self.msg_int is None:  # velocity and effort stay zero (non-empty: every CDR reader accepts them)
            self.msg_int = JointStateCodec(self.loop.labels)
            self.v_int = self.msg_int.position
        self.v_int[:] = internals
        self.msg_int.set_stamp(t_ns)
        self.pub_int.publish(self.msg_int.to_bytes())


def parameter_rows() -> list[tuple[str, Param, bool]]:
    """(declared name, Param, settable at runtime) of every parameter the node declares: its own, the
    setup file's (config/panda.yaml), the reference's and every controller's gains."""
    from adbsmc_ros.core.config import PANDA_SCHEMA
    from adbsmc_ros.core.controllers import CONTROLLERS
    from adbsmc_ros.core.references import JOINT_SINUSOID_SCHEMA

    own = CONTROLLER_NODE_SCHEMA
    rows = [(p.name, p, p.name in DYNAMIC) for p in own.params]
    rows += [(p.name, p, False) for p in PANDA_SCHEMA.params if p.name not in own.names]
    rows.append(("controllers", Param("controllers", str, list(CONTROLLERS), "",
                                      "controllers the setup lists (all are validated at start)", size="n"), False))
    rows += [(f"reference.{p.name}", p, False) for p in JOINT_SINUSOID_SCHEMA.params]
    for name, cls in CONTROLLERS.items():
        rows += [(f"{name}.{p.name}", p, False) for p in cls.schema.params]
    return rows


def _help() -> str:
    more = ("\nAny key of the panda setup file (config/panda.yaml: e.g. adbsmc.alpha, reference.amplitude, "
            "observer_bandwidth) may also be given and overrides the file.\n")
    return help_text(NODE_NAME, __doc__, parameter_rows(), more)


def _loop(obj: ControllerNode, executor) -> None:
    """EventsExecutor, one ``spin_once`` at a time (its ``spin()`` dispatches nothing in these wheels).
    Start-up objects are moved out of the garbage collector's reach (``gc.freeze``) before the first
    state and again once the first answer has laid out the internals message, so the cyclic collector
    only ever scans what the 1 kHz path allocates."""
    import gc

    import rclpy

    gc.collect()
    gc.freeze()
    announced = False
    spin_once = executor.spin_once
    while rclpy.ok() and not STOP.requested:  # (a signal only sets the flag: seen within one spin timeout)
        spin_once(timeout_sec=0.1)
        if not announced and obj.commands:
            announced = True
            obj.log.info("first state answered")
            gc.collect()
            gc.freeze()


def _finish(obj: ControllerNode) -> None:
    rej = obj.loop.rejected
    print(f"{NODE_NAME}: {obj.commands} commands, rejected states: {rej['invalid']} invalid, {rej['stale']} stale, "
          f"{rej['duplicate']} repeats; law failures {obj.loop.law_failures}, watchdog ramp cycles {obj.watchdog_cycles}, "
          f"virtual disturbances rejected {obj.virtual_rejected}, restarts {obj.restarts}; states read in place "
          f"{obj.state_reader.fast}, decoded {obj.state_reader.decoded}, undecodable {obj.states_undecodable}",
          flush=True)


def main(argv=None) -> int:
    return node_main(NODE_NAME, argv, _help, ControllerNode, _loop, _finish)


if __name__ == "__main__":
    sys.exit(main())
