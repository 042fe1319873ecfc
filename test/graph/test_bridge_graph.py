"""The bridge in a real rclpy graph: separate processes, private ROS domain, localhost-only discovery.

* lockstep: the test controller closes the loop for 2 s of sim time — exactly 2000 states and 2000
  commands on both sides — and a second run reproduces the trajectory bit for bit;
* lockstep, controller gone mid-run (it exits after a fixed number of states): ``communication_constraints_
  violation`` exactly at the 20th missed step, then the bridge stops waiting and finishes ``duration``;
* realtime: SIGKILL of the controller mid-run ends in ``communication_constraints_violation`` with the
  arm braked and every published state finite (nothing about when: that depends on the load);

No verdict here depends on how fast the machine runs: the tests wait for events (a node's log line, the
states a listener received) and judge the nodes' summaries; a wall-clock timeout only bounds a wait.
* invalid parameters stop the node with a non-zero exit code and a message naming the parameter.

Each test runs its processes inside :class:`adbsmc_ros.graph.supervisor.Graph`, which stops them
all when the test ends, also on failure.
"""
from __future__ import annotations

import os
import json
import re
import signal
import time

import numpy as np
import pytest
from numpy.testing import assert_array_equal

from adbsmc_ros.graph.supervisor import Graph, NodeFailed
from helpers.paths import HELPERS, REPO


BRIDGE = "sim_bridge.mujoco_bridge"
CONTROLLER = "pd_hold_node"  # test/helpers/pd_hold_node.py, a joint PD hold (a test helper, not shipped)
PD_HOLD = {"env": {"PYTHONPATH": HELPERS}}
DT = 0.001
FCI_MAX_MISSES = 20  # libfranka: 20 lost packets in a row abort the motion
#: A sine reference so that the trajectory compared between runs is not a rest pose.
MOVING = {"amplitude": [0.1] * 7, "frequency": 0.5}


def _lockstep_run(tmp_path, tag: str) -> tuple[dict, dict]:
    run = tmp_path / tag
    with Graph(log_dir=run / "logs") as g:
        g.start_node("bridge", BRIDGE, params={
            "timing": "lockstep", "duration": 2.0, "summary_path": str(run / "bridge.json"),
            "start_timeout": 60.0})
        g.start_node("controller", CONTROLLER, **PD_HOLD, params={"record_path": str(run / "controller.npz"), **MOVING},
                     expect_exit=False)
        g.wait("bridge", timeout=120)
        g.stop("controller")
    summary = json.loads((run / "bridge.json").read_text())
    rec = dict(np.load(run / "controller.npz"))
    return summary, rec


def test_lockstep_exact_counts_and_deterministic(tmp_path):
    n = 2000  # 2 s at 1 kHz
    runs = [_lockstep_run(tmp_path, tag) for tag in ("run1", "run2")]
    for summary, rec in runs:
        assert summary["timing"] == "lockstep"
        assert summary["steps"] == n
        assert summary["states_published"] == n, summary
        assert summary["commands_used"] == n, summary
        # every state answered once; only a repeated answer to a republished state 0 (discovery) can come
        # in twice, and is then dropped as stale
        assert summary["commands_received"] == n + summary["commands_stale"], summary
        assert summary["commands_stale"] <= int(rec["n_repeats"]), summary
        assert summary["commands_wrong_size"] == 0
        assert summary["misses_timeout"] == 0 and summary["fci"]["lost"] == 0
        assert summary["current_errors"] == [] and summary["robot_mode"] == "Move"
        assert summary["all_finite"]
        # the controller saw every state once, in order, and answered each
        assert_array_equal(rec["stamp_ns"], np.arange(n, dtype=np.int64) * 1_000_000)
        assert int(rec["n_commands"]) == n
        assert np.isfinite(rec["position"]).all() and np.isfinite(rec["velocity"]).all()
    (s1, r1), (s2, r2) = runs
    moved = np.ptp(r1["position"], axis=0)
    assert moved.max() > 0.05, f"the reference should move the arm, range {moved}"
    assert_array_equal(r1["position"], r2["position"], err_msg="lockstep runs differ (positions)")
    assert_array_equal(r1["velocity"], r2["velocity"], err_msg="lockstep runs differ (velocities)")
    assert_array_equal(r1["effort"], r2["effort"], err_msg="lockstep runs differ (tau_J)")
    assert s1["final"] == s2["final"]


def test_lockstep_controller_killed_stops_waiting(tmp_path):
    """Lockstep, the controller gone mid-run: the violation on exactly the 20th missed step, then no waiting.

    The deterministic counterpart of the realtime kill test: lockstep counts one miss per step (each
    after ``command_timeout``), so the error is raised 20 steps after the last command used; the
    remaining steps then run without waiting (counted in misses_without_wait), not 0.05 s per step.
    The controller leaves after answering ``stop_after`` states (pd_hold ``max_states``: it exits): where
    it stops is fixed by the node, not by when this test would act — a kill after a wall-clock sleep
    could come after the bridge's last step on a loaded machine (or an idle one).
    """
    duration, timeout = 4.0, 0.05
    n = round(duration / DT)
    stop_after = 500  # states the controller answers, then exits (well before n - 2 * FCI_MAX_MISSES)
    run = tmp_path / "lockstep_kill"
    with Graph(log_dir=run / "logs") as g:
        g.start_node("bridge", BRIDGE, params={
            "timing": "lockstep", "duration": duration, "command_timeout": timeout, "start_timeout": 60.0,
            "summary_path": str(run / "bridge.json")})
        g.start_node("controller", CONTROLLER, **PD_HOLD, params={"max_states": stop_after})
        assert g.wait("controller", timeout=300) == 0  # it answered stop_after states and left
        counts = re.search(r"(\d+) states, (\d+) commands", g.nodes["controller"].output())
        assert counts, g.nodes["controller"].tail()
        answered = int(counts.group(2))
        assert int(counts.group(1)) == answered >= stop_after, counts.group(0)
        g.wait("bridge", timeout=300)
    s = json.loads((run / "bridge.json").read_text())
    assert s["steps"] == n and s["states_published"] == n, s
    last = s["last_command_step"]
    # it answered states 0 .. answered - 1; its last answer may die with its process undelivered: one step earlier
    assert last is not None and answered - 2 <= last <= answered - 1 < n - 2 * FCI_MAX_MISSES, (answered, s)
    events = s["error_events"]
    assert [e["error"] for e in events] == ["communication_constraints_violation"], events
    assert events[0]["step"] - events[0]["last_command_step"] == FCI_MAX_MISSES, events
    assert events[0]["last_command_step"] == last
    missed = n - 1 - last  # every step after the last command
    assert s["misses_timeout"] == missed, s
    assert s["misses_without_wait"] == missed - FCI_MAX_MISSES, s
    assert s["fci"]["consecutive_misses"] >= FCI_MAX_MISSES and s["max_consecutive_misses"] >= FCI_MAX_MISSES
    assert s["robot_mode"] == "Reflex" and s["current_errors"] == ["communication_constraints_violation"]
    assert s["all_finite"]
    assert "disturbance_timeouts" in s and s["disturbance_timeouts"] == 0
    # (that the steps after the 20th ran without waiting is misses_without_wait above — counted, not timed;
    # the exact fake-clock time of it is in test_fci_loop.py)


def _realtime_kill_run(run) -> tuple[dict, dict]:
    """A realtime bridge that runs until stopped, a controller SIGKILLed once the bridge says (/diagnostics)
    that it runs on its commands, states recorded here (best effort, as the realtime bridge publishes them)
    until one stamped after the FCI error came: the bridge is stopped only then. Every step of it waits for
    an event, none for a time (the timeouts bound the waits)."""
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState

    rec = {"stamp_ns": [], "position": [], "velocity": [], "effort": []}
    status = {}
    best_effort = QoSProfile(depth=1000, reliability=ReliabilityPolicy.BEST_EFFORT, history=HistoryPolicy.KEEP_LAST)
    with Graph(log_dir=run / "logs") as g:
        with g.participant("listener") as (node, ex):
            def on_state(m):
                rec["stamp_ns"].append(m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec)
                for key in ("position", "velocity", "effort"):
                    rec[key].append(np.array(getattr(m, key), dtype=float))

            def on_diag(m):
                for st in m.status:
                    if st.name == "mujoco_bridge: FCI":
                        status.update({kv.key: kv.value for kv in st.values})

            def spin_until(done, what, timeout=120.0):
                deadline = time.monotonic() + timeout
                while not done():
                    assert time.monotonic() < deadline, f"waited {timeout:g} s for {what}"
                    g.check()
                    ex.spin_once(timeout_sec=0.05)

            node.create_subscription(JointState, "/joint_states", on_state, best_effort)
            node.create_subscription(DiagnosticArray, "/diagnostics", on_diag, best_effort)
            # duration 0: until stopped — the kill can never come after the bridge's last step
            g.start_node("bridge", BRIDGE, params={
                "timing": "realtime", "duration": 0.0, "summary_path": str(run / "bridge.json")}, expect_exit=False)
            g.start_node("controller", CONTROLLER, **PD_HOLD, expect_exit=False)
            spin_until(lambda: status.get("robot_mode") == "Move" and int(status.get("commands_used", 0)) > 0,
                       "the bridge's /diagnostics to report mode Move with commands used")
            g.forget_failure("controller")
            g.signal("controller", signal.SIGKILL)
            k_error = int(g.wait_for_output("bridge", r"FCI error at step (\d+)", timeout=120).group(1))
            spin_until(lambda: rec["stamp_ns"] and rec["stamp_ns"][-1] > (k_error + 10) * 1_000_000,
                       f"a state stamped after the FCI error (step {k_error})")
        g.stop("bridge")  # SIGINT: the bridge writes its summary
    out = {k: np.array(v) for k, v in rec.items()}
    return json.loads((run / "bridge.json").read_text()), out


def last_error_step(s: dict) -> int:
    return max([e["step"] for e in s["error_events"]] or [0])


def test_realtime_controller_killed_raises_communication_violation(tmp_path):
    """SIGKILL of the controller in realtime: the run ends in communication_constraints_violation, the arm
    braked, nothing non-finite — whatever came before.

    Only what holds under any machine load is asserted. How many cycles after the last command the error
    comes, or whether a loaded machine already lost 20 packets in a row before the kill, depends on the
    load (the exact 20th-miss rule is unit-tested with a fake clock in test_fci_loop.py, and lockstep
    checks it in a real graph above); throughput and on-time figures belong to ``adbsmc bench``.
    """
    s, rec = _realtime_kill_run(tmp_path / "run")
    # stopped by SIGINT: state k may be out while step k has not run yet (one more state than steps)
    assert s["steps"] > last_error_step(s) and s["steps"] <= s["states_published"] <= s["steps"] + 1, s
    assert s["first_command_step"] is not None, s
    events = s["error_events"]
    assert events and all(e["error"] == "communication_constraints_violation" for e in events), events
    assert s["current_errors"] == ["communication_constraints_violation"], s
    assert s["robot_mode"] == "Reflex"
    assert s["max_consecutive_misses"] >= FCI_MAX_MISSES
    last_error = events[-1]

    # every published state finite, in order; after the error the arm is braked (q held, q̇ = 0)
    for key in ("position", "velocity", "effort"):
        assert np.isfinite(rec[key]).all(), f"non-finite {key} published"
    stamps = rec["stamp_ns"]
    assert np.all(np.diff(stamps) > 0), "states out of order or repeated"
    after = stamps > last_error["step"] * 1_000_000
    assert after.any(), "no state received after the error"
    assert_array_equal(rec["velocity"][after], 0.0, err_msg="arm not braked after the error")
    assert_array_equal(rec["position"][after], np.broadcast_to(rec["position"][after][0], rec["position"][after].shape))
    np.testing.assert_allclose(s["final"]["dq"], 0.0, atol=0.0)
    assert s["all_finite"]


@pytest.mark.parametrize(
    "params, needle",
    [
        ({"timing": "bogus"}, "timing"),
        ({"n_substeps": 0}, "n_substeps"),
        ({"no_such_parameter": 1.0}, "no_such_parameter"),
        ({"joint_names": ["j1", "j2", "j3", "j4", "j5", "j6", "j6"]}, "joint_names"),
        ({"q0": [0.0, 0.0, 0.0]}, "q0"),
    ],
    ids=["timing", "n_substeps", "unknown", "joint_names", "q0_size"],
)
def test_invalid_parameter_exits_nonzero_naming_it(tmp_path, params, needle):
    with Graph(log_dir=tmp_path / "logs") as g:
        g.start_node("bridge", BRIDGE, params=params)
        with pytest.raises(NodeFailed) as info:
            g.wait("bridge", timeout=60)
    err = info.value
    assert err.returncode not in (0, None)
    assert "invalid parameter" in err.tail and f"'{needle}" in err.tail, err.tail
    assert "Traceback" not in err.tail, err.tail


_PROBE = r'''
import json, sys, time
import numpy as np
import rclpy
from geometry_msgs.msg import WrenchStamped
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import Trigger

rclpy.init()
node = rclpy.create_node("probe")
seen = []
from rclpy.qos import qos_profile_sensor_data  # the realtime bridge publishes best effort
node.create_subscription(JointState, "/mujoco_bridge/external_torque_truth", lambda m: seen.append(np.array(m.effort)),
                         qos_profile_sensor_data)
pub_tau = node.create_publisher(Float64MultiArray, "/mujoco_bridge/disturbance_torque", 10)
pub_w = node.create_publisher(WrenchStamped, "/mujoco_bridge/disturbance_wrench", 10)
cli = node.create_client(Trigger, "/mujoco_bridge/error_recovery")
out = {}
t_end = time.monotonic() + 120  # bounds the waits below (a hang), decides nothing
while time.monotonic() < t_end and not (pub_tau.get_subscription_count() and pub_w.get_subscription_count() and seen):
    rclpy.spin_once(node, timeout_sec=0.05)
tau = Float64MultiArray(data=[1.5, 0.0, 0.0, 0.0, 0.0, 0.0, -0.5])
pub_tau.publish(tau)
bad = WrenchStamped(); bad.header.frame_id = "no_such_body"; bad.wrench.force.z = -10.0
pub_w.publish(bad)
seen.clear()
while time.monotonic() < t_end and not (seen and abs(seen[-1][0] - 1.5) < 1e-12):
    rclpy.spin_once(node, timeout_sec=0.05)
out["torque_only"] = seen[-1].tolist()
w = WrenchStamped(); w.header.frame_id = "panda_hand"; w.wrench.force.z = -10.0
pub_w.publish(w)
ref = seen[-1].copy()
while time.monotonic() < t_end and np.allclose(seen[-1], ref):
    rclpy.spin_once(node, timeout_sec=0.05)
out["with_wrench"] = seen[-1].tolist()
cli.wait_for_service(timeout_sec=60)
fut = cli.call_async(Trigger.Request())
rclpy.spin_until_future_complete(node, fut, timeout_sec=60)
out["recovery"] = [fut.result().success, fut.result().message]
print("PROBE " + json.dumps(out), flush=True)
node.destroy_node(); rclpy.shutdown()
'''


def test_disturbances_truth_and_error_recovery(tmp_path):
    """Disturbance torque and wrench reach the plant (truth topic); unknown body warns; recovery answers."""
    import sys

    with Graph(log_dir=tmp_path / "logs") as g:
        g.start_node("bridge", BRIDGE, params={"timing": "realtime", "duration": 0.0}, expect_exit=False)
        g.start("probe", [sys.executable, "-c", _PROBE])
        g.wait("probe", timeout=240)
        out = json.loads(re.search(r"^PROBE (.*)$", g.nodes["probe"].output(), re.M).group(1))
        g.wait_for_output("bridge", "unknown body 'no_such_body'", timeout=60)
    tau_only = np.array(out["torque_only"])
    np.testing.assert_allclose(tau_only, [1.5, 0, 0, 0, 0, 0, -0.5], atol=1e-12,
                               err_msg="joint disturbance not applied as published (the bad wrench must be ignored)")
    jtf = np.array(out["with_wrench"]) - tau_only
    assert np.abs(jtf).max() > 0.5, f"wrench on panda_hand did not show in the truth: {jtf}"
    assert out["recovery"][0] is True, out["recovery"]


def test_graph_reports_a_crash_and_stops_the_others(tmp_path):
    import sys

    with pytest.raises(NodeFailed) as info:
        with Graph(log_dir=tmp_path) as g:
            g.start("sleeper", [sys.executable, "-c", "import time; time.sleep(60)"], expect_exit=False)
            g.start("crasher", [sys.executable, "-c", "print('boom', flush=True); raise SystemExit(7)"])
            g.wait("sleeper", timeout=30)
    assert info.value.name == "crasher" and info.value.returncode == 7
    assert "boom" in info.value.tail
    assert not g.nodes["sleeper"].running()


def test_graph_children_die_with_a_killed_parent(tmp_path):
    """PR_SET_PDEATHSIG: a parent killed outright (no cleanup) takes its nodes with it."""
    import subprocess
    import sys

    code = (
        "import sys, time\n"
        "from adbsmc_ros.graph.supervisor import Graph\n"
        f"g = Graph(log_dir={str(tmp_path)!r})\n"
        "n = g.start('sleeper', [sys.executable, '-c', 'import time; time.sleep(60)'])\n"
        "print(n.pid, flush=True)\n"
        "time.sleep(60)\n"
    )
    parent = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    try:
        child = int(parent.stdout.readline())
        parent.kill()
        parent.wait(10)
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline:
            try:
                os.kill(child, 0)
            except ProcessLookupError:
                break
            # a zombie re-parented to init is reaped soon; check its state
            try:
                with open(f"/proc/{child}/stat") as fh:
                    if fh.read().split(")")[-1].split()[0] == "Z":
                        break
            except FileNotFoundError:
                break
            time.sleep(0.05)
        else:
            os.kill(child, signal.SIGKILL)
            pytest.fail("node survived its killed parent")
    finally:
        if parent.poll() is None:
            parent.kill()


def test_docs_parameter_table_is_generated():
    """docs/ros_graph.md lists exactly the parameters (names, defaults, ranges) of the schemas."""
    from pathlib import Path

    from sim_bridge.mujoco_bridge import parameter_table

    doc = (Path(REPO) / "docs" / "ros_graph.md").read_text(encoding="utf-8")
    marker = "<!-- parameter table: generated -->\n"
    assert marker in doc, "the generated-table marker is missing from docs/ros_graph.md"
    table = doc.split(marker, 1)[1].split("\n\n", 1)[0].strip()
    assert table == parameter_table().strip(), (
        "docs/ros_graph.md parameter table is stale; regenerate it with\n"
        ".venv/bin/python -c \"from sim_bridge.mujoco_bridge import parameter_table; print(parameter_table())\"")
