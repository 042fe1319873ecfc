"""FCI fault semantics on a real graph: the bridge in a subprocess (lockstep), and in this process a
crafted controller that answers each state with a chosen command, calls the bridge's services and
reads /diagnostics. One test per semantic: a NaN command stops at once with its name; a jump as sent
is a discontinuity; recovery is refused while a loop runs; a position-limit stop is left by the
guiding move; reflexes are on by default (a 60 N push on the hand); the controller frozen (SIGSTOP)
and resumed (SIGCONT) — the bridge brakes on the 20th lost packet, WARN before — and after recovery
and the controller's restart the loop runs again.

No verdict depends on this process keeping pace: where the crafted controller answers, the lockstep bridge
waits up to ANSWERED for each answer (a stall only delays the step); where a test stops answering on
purpose, the error events' step tags (the step of the abort, the last command used) say which steps went
unanswered, and every wait is an event (an error in /diagnostics, a step counter), bounded by TIMEOUT."""
from __future__ import annotations

import contextlib
import json
import signal
import time

import numpy as np

from adbsmc_ros.graph.supervisor import Graph

TIMEOUT = 120.0  # s: generous, discovery on a loaded 2-core machine; never a rate assertion
#: lockstep command_timeout [s] where the crafted controller answers every state: the bridge waits this long
#: for the answer before a step counts as lost, so a stall of this process (GC, the other xdist worker, load)
#: only delays a step; a miss needs a stall of a minute (the parameter's maximum): a bound, not a window
ANSWERED = 60.0
#: command_timeout [s] where a test stops answering on purpose: each lost packet costs one timeout, so the
#: aborting streak takes max_consecutive_misses × this; an unwanted streak would need the controller silent
#: that long (10 s) while it answers
SILENT = 0.5


@contextlib.contextmanager
def crafted(g, monkeypatch, policy):
    """Answer every new state k with ``policy(k, q)`` (7 torques, or None: no answer), tagged k."""
    import array

    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import WrenchStamped
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray, MultiArrayDimension
    from std_srvs.srv import Trigger

    with g.participant("crafted_controller") as (node, ex):
        rel = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
        pub = node.create_publisher(Float64MultiArray, "/effort_controller/commands", rel)
        wpub = node.create_publisher(WrenchStamped, "/mujoco_bridge/disturbance_wrench", rel)
        box = {"k": -1, "q": None, "diag": [], "cdiag": [], "policy": policy, "answered": set()}

        def on_state(msg):
            k = round((msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec) / 1_000_000)
            box["q"] = np.array(msg.position)
            if k == box["k"] and k != 0:
                return
            box["k"] = k
            cmd = box["policy"](k, box["q"])
            if cmd is None:
                return
            out = Float64MultiArray()
            out.layout.dim = [MultiArrayDimension(label="step", size=7, stride=7)]
            out.layout.data_offset = k & 0xFFFFFFFF
            out.data = array.array("d", [float(v) for v in cmd])
            pub.publish(out)
            box["answered"].add(k)

        def on_diag(msg):
            for st in msg.status:
                entry = (st.level, st.message, {kv.key: kv.value for kv in st.values})
                if st.name == "mujoco_bridge: FCI":
                    box["diag"].append(entry)
                elif st.name == "adbsmc_controller: control loop":
                    box["cdiag"].append(entry)

        node.create_subscription(JointState, "/joint_states", on_state, rel)
        node.create_subscription(DiagnosticArray, "/diagnostics", on_diag, rel)
        clients = {}

        def until(cond, timeout=TIMEOUT):
            end = time.monotonic() + timeout
            while not cond():
                assert time.monotonic() < end, "condition not reached"
                g.check()
                ex.spin_once(timeout_sec=0.005)

        def call(service, enable=None):
            from std_srvs.srv import SetBool

            typ = Trigger if enable is None else SetBool
            if service not in clients:
                clients[service] = node.create_client(typ, service)
            cli = clients[service]
            until(cli.service_is_ready)
            fut = cli.call_async(Trigger.Request() if enable is None else SetBool.Request(data=enable))
            until(fut.done)
            return fut.result()

        def push(force, body="panda_hand"):
            w = WrenchStamped()
            w.header.frame_id = body
            w.wrench.force.x, w.wrench.force.y, w.wrench.force.z = force
            wpub.publish(w)

        tpub = node.create_publisher(Float64MultiArray, "/mujoco_bridge/disturbance_torque", rel)

        def push_torque(values):
            tpub.publish(Float64MultiArray(data=array.array("d", values)))

        box["push_torque"] = push_torque
        yield box, until, call, push


def _bridge(g, tmp_path, **params):
    base = {"timing": "lockstep", "command_reliability": "reliable", "command_timeout": ANSWERED,
            "diagnostics_period": 0.01, "summary_path": str(tmp_path / "bridge.json")}
    base.update(params)
    g.start_node("bridge", "sim_bridge.mujoco_bridge", params=base, expect_exit=False)


def _errors(box):
    return box["diag"][-1][2].get("current_errors", "") if box["diag"] else ""


def _summary(g, tmp_path):
    g.stop("bridge")
    return json.load(open(tmp_path / "bridge.json", encoding="utf-8"))


ZERO = [0.0] * 7


def test_nan_command_stops_at_once_named_and_not_a_lost_packet(tmp_path, monkeypatch):
    with Graph(log_dir=str(tmp_path / "logs")) as g:
        _bridge(g, tmp_path)
        nan_at = 30
        with crafted(g, monkeypatch, lambda k, q: [np.nan] + [0.0] * 6 if k == nan_at else ZERO) as (box, until, *_):
            until(lambda: "command_not_finite" in _errors(box))
        s = _summary(g, tmp_path)
    assert [(e["error"], e["step"]) for e in s["error_events"]] == [("command_not_finite", nan_at)]
    # no lost packet: every step up to the NaN had its answer (tagged; the bridge waits ANSWERED for it)
    assert set(range(nan_at + 1)) <= box["answered"] and s["fci"]["lost"] == 0 and s["all_finite"]


def test_jump_as_sent_is_a_discontinuity_even_beyond_tau_max(tmp_path, monkeypatch):
    """Ramp joint 1 legally (0.9 N·m per step) to its τ_max — tightened to 10 N·m, so that the arm hardly
    moves before the jump — then send 500: both clamp to 10, the robot still sees the jump. (The robot's
    87 N·m would swing joint 1 past its speed limit first, and the simulated robot's limits may not be
    looser than the real one's: docs/safety.md, "Bounds".)"""
    jump_at = 20
    tau1 = 10.0  # N·m, joint 1's τ_max here

    def policy(k, q):
        if k >= jump_at:
            return [500.0] + [0.0] * 6
        return [min(0.9 * k, tau1)] + [0.0] * 6

    with Graph(log_dir=str(tmp_path / "logs")) as g:
        _bridge(g, tmp_path, reflex=False, tau_max=[tau1, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0])
        with crafted(g, monkeypatch, policy) as (box, until, *_):
            until(lambda: "controller_torque_discontinuity" in _errors(box))
        s = _summary(g, tmp_path)
    assert [(e["error"], e["step"]) for e in s["error_events"]] == [("controller_torque_discontinuity", jump_at)]
    assert s["fci"]["clamped"] == 0  # every command before the jump was legal and within τ_max


def test_recovery_refused_while_running_then_accepted_after_an_error(tmp_path, monkeypatch):
    """The crafted controller stops answering at a step it chose: the 20th lost packet in a row aborts, and
    the bridge's error event must be explained by the step tags: 20 steps after its last command used, which
    is the answer to the step before the chosen one (or, had this process stalled SILENT just then, an earlier
    one, and the answers between counted as stale: late, not missing)."""
    with Graph(log_dir=str(tmp_path / "logs")) as g:
        _bridge(g, tmp_path, command_timeout=SILENT)  # the 20 lost packets take 20 × SILENT = 10 s
        stop = {"at": None}
        with crafted(g, monkeypatch, lambda k, q: None if stop["at"] is not None and k >= stop["at"] else ZERO) as (
                box, until, call, _p):
            until(lambda: box["k"] > 20)
            r = call("/mujoco_bridge/error_recovery")
            assert not r.success and "control loop is running" in r.message, r.message
            stop["at"] = box["k"] + 2  # a state not received yet (the one in hand may be answered already)
            until(lambda: "communication_constraints_violation" in _errors(box))
            r = call("/mujoco_bridge/error_recovery")
            assert r.success and "communication_constraints_violation" in r.message, r.message
            stop_at, stop["at"] = stop["at"], None
            until(lambda: box["diag"] and box["diag"][-1][2].get("robot_mode") == "Move" and not _errors(box))
        s = _summary(g, tmp_path)
    assert [e["error"] for e in s["error_events"]] == ["communication_constraints_violation"], s["error_events"]
    ev = s["error_events"][0]
    last = ev["last_command_step"]
    assert ev["step"] == last + 20 and last <= stop_at - 1 and last in box["answered"], (stop_at, ev)
    assert s["commands_stale"] >= stop_at - 1 - last, (stop_at, ev, s["commands_stale"])
    assert s["current_errors"] == [] and s["all_finite"]


def test_guiding_brings_the_arm_back_from_a_position_limit_stop(tmp_path, monkeypatch):
    """Joint 1's window tightened to ±0.05 rad: +2 N·m drives it out → joint_position_limits_violation,
    braked outside; a recovery alone re-trips at the next start; ~/guiding_recovery moves it back to
    the margin inside, then recovery and a new loop run."""
    from adbsmc_ros.fci.rules import FCI_SCHEMA

    q_min = FCI_SCHEMA.defaults().q_min.tolist()
    q_max = FCI_SCHEMA.defaults().q_max.tolist()
    q_min[0], q_max[0] = -0.05, 0.05
    phase = {"push": True}

    def policy(k, q):
        return [min(0.5 * k, 2.0) if phase["push"] else 0.0] + [0.0] * 6

    with Graph(log_dir=str(tmp_path / "logs")) as g:
        _bridge(g, tmp_path, q_min=q_min, q_max=q_max, limit_recovery_margin=0.02)
        with crafted(g, monkeypatch, policy) as (box, until, call, _p):
            until(lambda: "joint_position_limits_violation" in _errors(box))
            assert box["q"][0] > 0.05
            phase["push"] = False
            assert call("/mujoco_bridge/error_recovery").success
            until(lambda: "joint_position_limits_violation" in _errors(box))  # still outside: re-trips
            r = call("/mujoco_bridge/guiding_recovery")
            assert r.success and "joint(s) 1" in r.message
            until(lambda: abs(box["q"][0] - 0.03) < 1e-9)  # q_max - margin, exactly: a kinematic move
            assert call("/mujoco_bridge/error_recovery").success
            until(lambda: box["diag"] and box["diag"][-1][2].get("robot_mode") == "Move" and not _errors(box))


def test_reflexes_are_on_by_default_a_hard_push_trips_the_cartesian_reflex(tmp_path, monkeypatch):
    with Graph(log_dir=str(tmp_path / "logs")) as g:
        _bridge(g, tmp_path)
        with crafted(g, monkeypatch, lambda k, q: ZERO) as (box, until, call, push):
            until(lambda: box["k"] > 20)
            push((60.0, 0.0, 0.0))  # 60 N on the hand: above the 40 N cartesian upper threshold
            until(lambda: "reflex" in _errors(box))
        s = _summary(g, tmp_path)
    assert "cartesian_reflex" in s["current_errors"], s["current_errors"]


def test_controller_frozen_then_resumed_bridge_brakes_and_the_loop_runs_again(tmp_path, monkeypatch):
    """SIGSTOP the real controller node mid-run: each lockstep step times out (WARN), the 20th lost
    packet raises communication_constraints_violation and the arm brakes (ERROR). SIGCONT; as with
    ros2_control, the controller is deactivated (~/enable false: its command ramps to 0), the error
    recovered, the controller activated again (~/enable true: a new loop from t = 0): it runs again."""
    from diagnostic_msgs.msg import DiagnosticStatus

    with Graph(log_dir=str(tmp_path / "logs")) as g:
        _bridge(g, tmp_path, command_timeout=SILENT)  # the 20 lost packets take 20 × SILENT = 10 s
        g.start_node("controller", "adbsmc_ros.nodes.controller_node", expect_exit=False,
                     params={"use_sim_time": True, "state_reliability": "reliable"})
        with crafted(g, monkeypatch, lambda k, q: None) as (box, until, call, _p):
            until(lambda: box["diag"] and box["diag"][-1][2].get("robot_mode") == "Move")
            until(lambda: int(box["diag"][-1][2].get("step", 0)) > 200)
            g.signal("controller", signal.SIGSTOP)
            until(lambda: "communication_constraints_violation" in _errors(box))
            levels = [lv for lv, _m, _v in box["diag"]]
            assert DiagnosticStatus.WARN in levels  # timeouts before the abort
            assert box["diag"][-1][0] == DiagnosticStatus.ERROR and box["diag"][-1][2]["robot_mode"] == "Reflex"
            g.signal("controller", signal.SIGCONT)
            assert call("/adbsmc_controller/enable", enable=False).success
            n_c = len(box["cdiag"])
            until(lambda: len(box["cdiag"]) > n_c and box["cdiag"][-1][2]["tau_max_abs"] == "0.000")
            assert call("/mujoco_bridge/error_recovery").success
            until(lambda: box["diag"][-1][2].get("robot_mode") == "Move" and not _errors(box))  # zeros run
            assert call("/adbsmc_controller/enable", enable=True).success
            n_err = len([1 for _l, m, _v in box["diag"] if "Reflex" in m])
            step = int(box["diag"][-1][2]["step"])
            until(lambda: int(box["diag"][-1][2]["step"]) > step + 100 and box["diag"][-1][2]["robot_mode"] == "Move")
        s = _summary(g, tmp_path)
    assert [e["error"] for e in s["error_events"]] == ["communication_constraints_violation"], s["error_events"]
    # the abort is the 20th step in a row without a command after the last one used (the step tags)
    ev = s["error_events"][0]
    assert ev["step"] == ev["last_command_step"] + 20, ev
    assert n_err >= 1 and s["all_finite"]


def test_bad_disturbances_are_rejected_counted_and_warned_within_bounds(tmp_path, monkeypatch):
    """200 wrenches on 200 unknown bodies, a 10⁶-value torque, NaN, an absurd force: all ignored and
    counted; unknown-body warnings stop at 16 (bounded memory); the loop runs on without an error."""
    with Graph(log_dir=str(tmp_path / "logs")) as g:
        _bridge(g, tmp_path)  # (ANSWERED: our own publishing between answers must not look like a dead controller)
        with crafted(g, monkeypatch, lambda k, q: ZERO) as (box, until, call, push):
            until(lambda: box["k"] > 20)
            n_bodies = 200
            for i in range(n_bodies):  # one per few steps: the bridge's subscription keeps the last 10
                k = box["k"]
                push((1.0, 0.0, 0.0), body=f"no_such_body_{i}")
                until(lambda k=k: box["k"] > k + 2)
            for send in (lambda: push((1e9, 0.0, 0.0)), lambda: push((float("nan"), 0.0, 0.0)),
                         lambda: box["push_torque"]([0.0] * 10**6),
                         lambda: box["push_torque"]([float("inf")] + [0.0] * 6)):
                k = box["k"]
                send()
                until(lambda k=k: box["k"] > k + 2)
            n = n_bodies + 4
            until(lambda: box["diag"] and int(box["diag"][-1][2].get("disturbances_rejected", 0)) == n)
            k = box["k"]
            until(lambda: box["k"] > k + 50)
            assert box["diag"][-1][2]["robot_mode"] == "Move" and not _errors(box)
        s = _summary(g, tmp_path)
    log = open(g.nodes["bridge"].log_path, encoding="utf-8").read()
    # exactly 16 first-time warnings (they list the model's bodies); the rest go through the throttled path
    assert log.count("; bodies: ") == 16
    assert s["disturbances_rejected"] == n and s["current_errors"] == [] and s["all_finite"]
