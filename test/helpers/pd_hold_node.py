"""``test_controller``: a small joint PD hold for graph tests and benchmarks (not a real controller).

Subscribes ``/joint_states``; answers every distinct state (by stamp) once on
``/effort_controller/commands`` (a repeat of the first state — the lockstep bridge republishes state 0
until a command for it arrives, and the first answer may be lost while discovery settles — gets the
same answer again; counted in ``n_repeats``, not in ``n_commands``) with ``τ = K (q_ref − q) − D q̇`` around the first measured pose q₀
(``q_ref = q₀ + a·sin(2π f t)``, t the state's stamp; a = 0 by default: a pure hold),
torques WITHOUT gravity (the bridge adds it), the first command exactly 0, each joint's change
limited to ``max_torque_step`` per answer (below FCI's 1 N·m per 1 ms) and clipped to τ_max.
Commands are tagged with the step they answer (``layout.dim[0].label = "step"``,
``layout.data_offset = round(stamp / control_dt)``; see :mod:`sim_bridge.mujoco_bridge`).
The command publisher is RELIABLE, KEEP_LAST 1 (what ros2_control's forward controllers need).

With ``publish:=false`` it only listens. ``record_path`` (``.npz``) stores every distinct state
received (stamp [ns], CLOCK_MONOTONIC receive time [ns], position, velocity, effort) and the
commands sent, written on exit (Ctrl-C
or ``max_states`` reached)::

    PYTHONPATH=test python -m pd_hold_node --ros-args -p record_path:=/tmp/run.npz
"""
from __future__ import annotations

import argparse
import array
import gc
import os
import time
import sys

import numpy as np

from adbsmc_ros.core.params import Param, ParameterError, Schema

__all__ = ["TEST_CONTROLLER_SCHEMA", "PdHold", "main"]

NODE_NAME = "test_controller"
TAU_MAX = np.array([87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0])

TEST_CONTROLLER_SCHEMA = Schema(
    NODE_NAME,
    (
        Param("kp", float, [50.0] * 4 + [10.0] * 3, "N·m/rad", "PD stiffness", lo=0.0, size=7),
        Param("kd", float, [5.0] * 4 + [1.0] * 3, "N·m·s/rad", "PD damping", lo=0.0, size=7),
        Param("amplitude", float, [0.0] * 7, "rad", "optional sine around the first pose: "
              "q_ref = q0 + amplitude·sin(2π·frequency·t), t = state stamp", size=7),
        Param("frequency", float, 0.5, "Hz", "frequency of the optional sine", lo=0.0),
        Param("max_torque_step", float, 0.9, "N·m", "largest change of a joint torque per answer",
              lo=0.0, lo_open=True),
        Param("control_dt", float, 0.001, "s", "the bridge's control period (stamp → step index)",
              lo=0.0, lo_open=True),
        Param("state_topic", str, "/joint_states"),
        Param("command_topic", str, "/effort_controller/commands"),
        Param("publish", bool, True, description="false: listen (and record) only"),
        Param("tag_step", bool, True, description="tag commands with the step they answer"),
        Param("record_path", str, "", description="write received states to this .npz on exit ('' = none)"),
        Param("max_states", int, 0, "", "exit after this many distinct states (0: never)", lo=0),
        Param("listen_reliability", str, "reliable", description="QoS reliability of a listener's (publish:=false, "
              "record_path set) state subscription: reliable (every state of a lockstep bridge) or best_effort (a "
              "realtime bridge publishes best effort: a reliable reader does not match)",
              choices=("reliable", "best_effort")),
    ),
)


class PdHold:
    """Joint PD hold around the first pose, first output 0, rate-limited. Plain object, no ROS."""

    def __init__(self, kp, kd, max_step: float, tau_max=TAU_MAX, amplitude=None, frequency: float = 0.0):
        self.amplitude = np.zeros(len(kp)) if amplitude is None else np.asarray(amplitude, float)
        self.omega = 2.0 * np.pi * float(frequency)
        self.kp = np.asarray(kp, float)
        self.kd = np.asarray(kd, float)
        self.max_step = float(max_step)
        self.tau_max = np.asarray(tau_max, float)
        self.q_hold = None
        self.tau = np.zeros_like(self.kp)

    def step(self, q: np.ndarray, dq: np.ndarray, t: float = 0.0) -> np.ndarray:
        """τ [N·m] for the state (q [rad], dq [rad/s]) at time t [s]; the first call returns zeros."""
        if self.q_hold is None:
            self.q_hold = np.array(q, float)
            self.t0 = float(t)
            self.tau[:] = 0.0
            return self.tau
        q_ref = self.q_hold + self.amplitude * np.sin(self.omega * (t - self.t0))
        target = self.kp * (q_ref - q) - self.kd * dq
        np.clip(target, self.tau - self.max_step, self.tau + self.max_step, out=target)
        np.clip(target, -self.tau_max, self.tau_max, out=self.tau)
        return self.tau


class TestController:
    __test__ = False  # not a pytest class

    def __init__(self):
        from rclpy.node import Node
        from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
        from sensor_msgs.msg import JointState
        from std_msgs.msg import Float64MultiArray, MultiArrayDimension

        self.node = Node(NODE_NAME)
        values = {}
        for p in TEST_CONTROLLER_SCHEMA.params:
            from rcl_interfaces.msg import ParameterDescriptor

            default = list(p.default) if isinstance(p.default, (list, tuple)) else p.default
            self.node.declare_parameter(p.name, default, ParameterDescriptor(dynamic_typing=True))
            v = self.node.get_parameter(p.name).value
            values[p.name] = list(v) if isinstance(v, (list, tuple, array.array)) else v
        self.p = TEST_CONTROLLER_SCHEMA.resolve(values, n_joints=7)
        p = self.p
        self.law = PdHold(p.kp, p.kd, p.max_torque_step, amplitude=p.amplitude, frequency=p.frequency)
        self.dt_ns = int(round(p.control_dt * 1e9))
        self.last_stamp = None
        self.n_states = 0
        self.n_commands = 0  # distinct states answered
        self.n_repeats = 0  # re-answers of a republished first state
        self.done = False
        rec = bool(p.record_path)
        self._rec = {"stamp_ns": [], "recv_ns": [], "position": [], "velocity": [], "effort": [], "command": []} if rec else None
        best_effort1 = QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT, history=HistoryPolicy.KEEP_LAST)
        reliable1 = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST)
        listen = QoSProfile(depth=100, history=HistoryPolicy.KEEP_LAST, reliability=ReliabilityPolicy.RELIABLE
                            if p.listen_reliability == "reliable" else ReliabilityPolicy.BEST_EFFORT)
        # a recorder wants every state; a controller only the newest
        self.sub = self.node.create_subscription(JointState, p.state_topic, self._on_state,
                                                 listen if (rec and not p.publish) else best_effort1)
        self.pub = self.node.create_publisher(Float64MultiArray, p.command_topic, reliable1) if p.publish else None
        self.msg = Float64MultiArray()
        if p.tag_step:
            self.msg.layout.dim = [MultiArrayDimension(label="step", size=7, stride=7)]
        self.msg.data = array.array("d", [0.0] * 7)
        self.v_cmd = np.frombuffer(self.msg.data, dtype=float)

    def _on_state(self, msg) -> None:
        t_recv = time.monotonic_ns()
        st = msg.header.stamp
        stamp = st.sec * 1_000_000_000 + st.nanosec
        if stamp == self.last_stamp:
            # a republished state: answer each state once — except the first one, whose answer may have been
            # lost before the bridge's subscription matched (the bridge republishes only state 0, until it
            # gets a command for it): send the same answer again
            if self.pub is not None and self.n_commands == 1:
                self.pub.publish(self.msg)
                self.n_repeats += 1
            return
        self.last_stamp = stamp
        self.n_states += 1
        q = np.frombuffer(msg.position, dtype=float) if isinstance(msg.position, array.array) else np.asarray(msg.position)
        dq = np.frombuffer(msg.velocity, dtype=float) if isinstance(msg.velocity, array.array) else np.asarray(msg.velocity)
        if self.pub is not None:
            self.v_cmd[:] = self.law.step(q, dq, stamp * 1e-9)
            if self.p.tag_step:
                self.msg.layout.data_offset = (int(round(stamp / self.dt_ns))) & 0xFFFFFFFF
            self.pub.publish(self.msg)
            self.n_commands += 1
        if self._rec is not None:
            self._rec["stamp_ns"].append(stamp)
            self._rec["recv_ns"].append(t_recv)
            self._rec["position"].append(q.copy())
            self._rec["velocity"].append(dq.copy())
            self._rec["effort"].append(np.array(msg.effort, float))
            self._rec["command"].append(self.v_cmd.copy())
        if self.p.max_states and self.n_states >= self.p.max_states:
            self.done = True

    def save(self) -> None:
        if self._rec is None:
            return
        path = self.p.record_path
        os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
        r = self._rec
        n = len(r["stamp_ns"])
        tmp = path + ".tmp.npz"
        np.savez(tmp, stamp_ns=np.array(r["stamp_ns"], dtype=np.int64), recv_ns=np.array(r["recv_ns"], dtype=np.int64),
                 position=np.array(r["position"]).reshape(n, 7), velocity=np.array(r["velocity"]).reshape(n, 7),
                 effort=np.array(r["effort"]).reshape(n, 7), command=np.array(r["command"]).reshape(n, 7),
                 n_commands=self.n_commands, n_repeats=self.n_repeats)
        os.replace(tmp, path)


def main(argv=None) -> int:
    argv = list(sys.argv if argv is None else argv)
    from rclpy.utilities import remove_ros_args

    parser = argparse.ArgumentParser(prog=NODE_NAME, description=__doc__.split("\n\n")[0])
    parser.parse_args(remove_ros_args(argv)[1:])

    import rclpy
    from rclpy.executors import ExternalShutdownException
    from rclpy.experimental import EventsExecutor

    rclpy.init(args=argv)
    ctrl = None
    try:
        ctrl = TestController()
        ex = EventsExecutor()
        ex.add_node(ctrl.node)
        gc.collect()
        gc.freeze()  # see sim_bridge.mujoco_bridge.main
        ctrl.node.get_logger().info("ready")
        announced = False
        while rclpy.ok() and not ctrl.done:
            ex.spin_once(timeout_sec=0.1)
            if not announced and ctrl.n_states:
                announced = True
                ctrl.node.get_logger().info("first state received")
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except ParameterError as exc:
        print(f"{NODE_NAME}: invalid parameter: {exc}", file=sys.stderr)
        return 2
    finally:
        if ctrl is not None:
            ctrl.save()
            print(f"{NODE_NAME}: {ctrl.n_states} states, {ctrl.n_commands} commands, {ctrl.n_repeats} repeated "
                  "answers to state 0", flush=True)
            ctrl.node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
