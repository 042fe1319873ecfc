"""``disturbance_injector``: the paper's disturbance scenarios (config/scenarios.yaml), timed by the state's stamp.

A thin rclpy face over :class:`~adbsmc_ros.core.injection.Injection`: per distinct state it publishes the
scenario's joint torque (step-tagged, held) and wrench (only when it changes, announced in the torque
message) to the bridge (``target: bridge``, sim), or their joint-space sum to the controller's
``~/virtual_disturbance`` (``target: controller``, hardware). Invalid or stale states get no answer
(counted, warned); invalid parameters stop it with exit 2. Topics and rules: docs/nodes.md.
"""
from __future__ import annotations

from adbsmc_ros.ros.shutdown import STOP  # first: SIGINT/SIGTERM only set the stop flag from here on

import sys

import numpy as np

from adbsmc_ros.core.params import Param, ParameterError, Schema
from adbsmc_ros.fci.step_tag import STEP_LABEL
from adbsmc_ros.ros.params import declare_schema, declare_value, ParameterGuard
from adbsmc_ros.ros.node_main import help_text, node_main
from adbsmc_ros.ros.stamps import stamp_ns
from adbsmc_ros.ros.cdr import Float64MultiArrayCodec, JointStateReader
from adbsmc_ros.ros.rt import RT_PARAMS, apply_realtime_params
from adbsmc_ros.core.injection import Injection
from adbsmc_ros.fci.step_tag import step_of_stamp, write_tag

__all__ = ["INJECTOR_SCHEMA", "Injection", "main"]

NODE_NAME = "disturbance_injector"
#: parameters applied at runtime when changed; every other one is read_only
DYNAMIC = ("warn_period",)
WRENCH, NO_WRENCH = "wrench", "no_wrench"  # layout.dim[1].label of the torque: a wrench for this state was sent / not

INJECTOR_SCHEMA = Schema(
    NODE_NAME,
    (
        Param("scenario", str, "impact", description="scenario of config/scenarios.yaml",
              choices=("random", "joint_step", "impact", "w_q")),
        Param("scenarios_file", str, "", description="scenarios file ('' = the package's config/scenarios.yaml)"),
        Param("target", str, "bridge", description="bridge: the bridge's disturbance inputs (sim); controller: the "
              "controller's virtual-disturbance input (hardware)", choices=("bridge", "controller")),
        Param("state_reliability", str, "auto", description="QoS reliability of the state subscription: reliable "
              "(depth 100: every state answered, lockstep), best_effort (depth 1: matches any publisher — the "
              "realtime bridge publishes best effort, adbsmc_ros/ros/qos.py), auto: reliable for target bridge, "
              "best_effort for target controller", choices=("auto", "reliable", "best_effort")),
        Param("robot", str, "panda", description="target controller: the arm whose model maps the impact wrench "
              "to joint torques (panda, fr3 or a .urdf path; the FR3 URDF has no hand: impact_body:=fr3_link8)"),
        Param("joint_names", str, [f"panda_joint{i}" for i in range(1, 8)], size=7,
              description="names of the 7 arm joints in the state, in model order (fer_joint* on franka_ros2)"),
        Param("control_dt", float, 0.001, "s", "control period (step tag = round(stamp / control_dt))",
              lo=1e-5, hi=0.1),
        Param("output_depth", int, 1000, "", "KEEP_LAST depth of the output publishers (RELIABLE): what a reliable "
              "reader lagging behind (the recorder) can still get resent; adbsmc run's lockstep graph sets 10000, as "
              "for the bridge's loop topics (adbsmc_ros/ros/qos.py)", lo=1, hi=100000),
        Param("wait_for_subscribers", int, 0, "", "answer no state until every output topic has at least this "
              "many subscribers (0: don't wait)", lo=0, hi=100),
        Param("wrench_on_change", bool, True, description="target bridge: publish the wrench only for the states "
              "where it changes (the torque message says which: layout.dim[1].label 'wrench' / 'no_wrench'); "
              "false: a wrench message answers every state"),
        Param("warn_period", float, 1.0, "s", "throttle period of warnings", lo=0.0),
        Param("state_topic", str, "/joint_states", description="sensor_msgs/JointState input"),
        Param("torque_topic", str, "/mujoco_bridge/disturbance_torque",
              description="target bridge: std_msgs/Float64MultiArray output (7 joint torques)"),
        Param("wrench_topic", str, "/mujoco_bridge/disturbance_wrench",
              description="target bridge: geometry_msgs/WrenchStamped output (world frame, at body frame_id)"),
        Param("virtual_topic", str, "/adbsmc_controller/virtual_disturbance",
              description="target controller: std_msgs/Float64MultiArray output (joint torques incl. Jᵀ·wrench)"),
        *RT_PARAMS,
    ),
)


class InjectorNode:
    def __init__(self):
        from geometry_msgs.msg import WrenchStamped
        from rclpy.node import Node
        from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
        from sensor_msgs.msg import JointState
        from std_msgs.msg import Float64MultiArray

        from adbsmc_ros.core.params import config_path
        from adbsmc_ros.core.scenarios import SCENARIO_SCHEMAS, load_scenario

        node = self.node = Node(NODE_NAME)
        overrides = getattr(node, "_parameter_overrides", {})
        name = overrides["scenario"].value if "scenario" in overrides else INJECTOR_SCHEMA["scenario"].default
        INJECTOR_SCHEMA["scenario"].validate(name, None)
        scen_keys = set(SCENARIO_SCHEMAS[name].names)
        self.p, extra = declare_schema(node, INJECTOR_SCHEMA, n_joints=7, extra_ok=lambda k: k in scen_keys,
                                       dynamic=DYNAMIC)
        p = self.p
        self.realtime = apply_realtime_params(p, node.get_logger())
        self.scenario = load_scenario(p.scenario, config_path(p.scenarios_file) if p.scenarios_file else None,
                                      extra or None)
        # the scenario's parameters in effect (file + overrides), read-only: the disturbance is fixed per run
        for prm in SCENARIO_SCHEMAS[p.scenario].params:
            if prm.name not in INJECTOR_SCHEMA.names:
                declare_value(node, prm.name, prm, self.scenario.params[prm.name], read_only=True)
        self.guard = ParameterGuard({k: (INJECTOR_SCHEMA[k], 7) for k in DYNAMIC}, {k: p[k] for k in DYNAMIC},
                                    self._apply_parameters).install(node)
        if abs(self.scenario.sample_dt - p.control_dt) > 1e-15:
            raise ParameterError(f"scenario parameter 'sample_dt' = {self.scenario.sample_dt} must equal "
                                 f"'control_dt' = {p.control_dt}")
        model = None
        if p.target == "controller":
            from adbsmc_ros.core.robots import robot_model, robot_spec

            model = robot_model(robot_spec(p.robot))
            body = getattr(self.scenario.params, "impact_body", None)
            if body is not None and not model.model.existFrame(body):
                raise ParameterError(f"scenario parameter 'impact_body' = {body!r} is not a frame of the Pinocchio model")
        self.inj = Injection(self.scenario, p.joint_names, model)
        self.dt_ns = int(round(p.control_dt * 1e9))
        self.log = node.get_logger()
        best_effort1 = QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT, history=HistoryPolicy.KEEP_LAST)
        reliable100 = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST)
        # outputs: a deep writer history, so that a reliable reader starved for a moment (the bag recorder) still
        # gets every sample resent; readers keep their own depth (the bridge 10, the controller 10)
        reliable_deep = QoSProfile(depth=p.output_depth, reliability=ReliabilityPolicy.RELIABLE,
                                   history=HistoryPolicy.KEEP_LAST)
        self.pubs = []
        # the torque as prepared CDR buffers, one per layout.dim[1] label (wrench / no_wrench: two sizes)
        self._tau_codecs = {label: Float64MultiArrayCodec([(STEP_LABEL, 7, 7), (label, 1, 1)], 7)
                            for label in (WRENCH, NO_WRENCH)}
        self.wrench_label = NO_WRENCH  # layout.dim[1].label of the torque message being answered
        self.tag = 0  # its step tag
        self.v_tau = np.zeros(7)
        self.msg_wrench = WrenchStamped()
        if p.target == "bridge":
            self.pub_tau = node.create_publisher(Float64MultiArray, p.torque_topic, reliable_deep)
            self.pub_wrench = node.create_publisher(WrenchStamped, p.wrench_topic, reliable_deep)
            self.pubs = [self.pub_tau, self.pub_wrench]
        else:
            self.pub_tau = node.create_publisher(Float64MultiArray, p.virtual_topic, reliable_deep)
            self.pub_wrench = None
            self.pubs = [self.pub_tau]
        # lockstep: a reliable, deep queue so that no state is skipped (each must be answered); raw CDR, read in
        # place at the layout of joint_names (or one learned from the publisher), else decoded (ros/cdr.py)
        self.state_reader = JointStateReader(p.joint_names)
        reliable = p.state_reliability == "reliable" or (p.state_reliability == "auto" and p.target == "bridge")
        self.sub = node.create_subscription(JointState, p.state_topic, self._on_raw_state,
                                            reliable100 if reliable else best_effort1, raw=True)
        self.ready = p.wait_for_subscribers == 0
        self.last_ns = None
        self._last_wrench = None  # the wrench last published, (body, fx, fy, fz, mx, my, mz), None: none / zero
        self.wrenches_sent = 0
        self.answered = 0
        self.invalid = 0
        self.stale = 0  # states older than the last one answered
        self.log.info(f"ready: scenario {self.scenario.describe()}; target {p.target}")

    def _apply_parameters(self, changes: dict) -> None:
        self.p = self.p.replace(**changes)

    def _publish(self) -> None:
        # the wrench first: the bridge, told by the torque message that a wrench for this state exists, waits for it
        if self.pub_wrench is not None and self.wrench_label == WRENCH:
            self.pub_wrench.publish(self.msg_wrench)
            self.wrenches_sent += 1
        codec = self._tau_codecs[self.wrench_label]
        codec.data[:] = self.v_tau
        write_tag(codec, self.tag)
        self.pub_tau.publish(codec.to_bytes())

    def _on_raw_state(self, raw: bytes) -> None:
        msg = self.state_reader.read(raw)
        if msg is None:
            self.invalid += 1
            self.log.warning("no disturbance for a state rclpy cannot decode", throttle_duration_sec=self.p.warn_period)
            return
        self._on_state(msg)

    def _on_state(self, msg) -> None:
        """A state: a sensor_msgs/JointState or its in-place view (cdr.JointStateView)."""
        if not self.ready:
            k = self.p.wait_for_subscribers
            if any(pub.get_subscription_count() < k for pub in self.pubs):
                return
            self.ready = True
            self.log.info(f"every output has {k} subscriber(s): answering states")
        t_ns = stamp_ns(msg.header.stamp)
        try:
            if t_ns == self.last_ns:
                # a republished state: the same answer again — if it is valid itself (the scenario is not
                # evaluated twice: its random part would advance)
                self.inj.check(msg.name, msg.position, msg.velocity)
                self._publish()
                return
            if self.last_ns is not None and t_ns < self.last_ns:
                self.stale += 1
                self.log.warning("state older than the last one answered: ignored",
                                 throttle_duration_sec=self.p.warn_period)
                return
            tau, wrench, q = self.inj.answer(msg.name, t_ns, msg.position, msg.velocity)
        except ValueError as exc:
            self.invalid += 1
            self.log.warning(f"no disturbance for an invalid state: {exc}", throttle_duration_sec=self.p.warn_period)
            return
        self.last_ns = t_ns
        self.tag = step_of_stamp(t_ns, self.dt_ns)
        if self.p.target == "bridge":
            self.v_tau[:] = tau
            key = None
            if wrench is not None:
                body, force, torque = wrench
                key = (body, float(force[0]), float(force[1]), float(force[2]),
                       float(torque[0]), float(torque[1]), float(torque[2]))
                if not any(key[1:]):
                    key = None  # an all-zero wrench is no wrench (the bridge applies none)
            if key != self._last_wrench or not self.p.wrench_on_change:
                w = self.msg_wrench
                w.header.stamp = msg.header.stamp
                f, m = w.wrench.force, w.wrench.torque
                if key is None:
                    w.header.frame_id = ""
                    f.x = f.y = f.z = m.x = m.y = m.z = 0.0
                else:
                    w.header.frame_id = key[0]
                    f.x, f.y, f.z, m.x, m.y, m.z = key[1:]
                self._last_wrench = key
                self.wrench_label = WRENCH
            else:
                self.wrench_label = NO_WRENCH
        else:
            self.v_tau[:] = self.inj.joint_space(tau, wrench, q)
        self._publish()
        self.answered += 1


def parameter_rows() -> list[tuple[str, Param, bool]]:
    """(declared name, Param, settable at runtime): the node's own, then every scenario's parameters
    (the node declares those of its ``scenario``)."""
    from adbsmc_ros.core.scenarios import SCENARIO_SCHEMAS

    rows = [(p.name, p, p.name in DYNAMIC) for p in INJECTOR_SCHEMA.params]
    seen = set(INJECTOR_SCHEMA.names)
    for schema in SCENARIO_SCHEMAS.values():
        for p in schema.params:
            if p.name not in seen:
                seen.add(p.name)
                rows.append((p.name, p, False))
    return rows


def _help() -> str:
    more = ("\nScenario parameters (config/scenarios.yaml, e.g. duration, seed, random_std, step_torque, impact_force) "
            "may be given with their plain names and override the file.\n")
    return help_text(NODE_NAME, __doc__, parameter_rows(), more)


def _loop(obj: InjectorNode, executor) -> None:
    import rclpy

    while rclpy.ok() and not STOP.requested:  # (a signal only sets the flag: seen within one spin timeout)
        executor.spin_once(timeout_sec=0.1)


def _finish(obj: InjectorNode) -> None:
    print(f"{NODE_NAME}: {obj.answered} states answered, {obj.invalid} invalid, {obj.stale} stale, {obj.wrenches_sent} wrench "
          f"messages; states read in place {obj.state_reader.fast}, decoded {obj.state_reader.decoded}", flush=True)


def main(argv=None) -> int:
    return node_main(NODE_NAME, argv, _help, InjectorNode, _loop, _finish)


if __name__ == "__main__":
    sys.exit(main())
