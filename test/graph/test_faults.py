"""Faults on real rclpy graphs (subprocesses, private domains): isolation of concurrent runs, and what
the controller, bridge and injector do when one of them freezes or dies. Nothing here asserts a
wall-clock rate: only orders, counts and end states."""
from __future__ import annotations

import contextlib
import json
import signal
import threading
import time

import numpy as np

from adbsmc_ros.graph.supervisor import Graph


def test_two_adbsmc_runs_at_once_never_see_each_other(tmp_path):
    """Two `adbsmc run`s at the same time (two threads, each its own Graph): each bag holds exactly its
    own steps, each bridge received exactly one command per step — a shared domain would double both."""
    from adbsmc_ros.graph.run import run_graph

    results, errors = {}, []

    def one(key, controller):
        try:
            results[key] = run_graph(controller, "joint_step", 0.2, "lockstep", str(tmp_path / key), log=None,
                                     plots_on=False)
        except BaseException as exc:  # reported below, with the run's name
            errors.append((key, exc))

    threads = [threading.Thread(target=one, args=("a", "adbsmc")), threading.Thread(target=one, args=("b", "ctpd"))]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=600)
    assert not errors, errors
    steps = round(0.2 / 0.001)
    domains = set()
    for key in ("a", "b"):
        res = results[key]
        assert res.info["complete"], (key, res.info["problems"])
        summary = json.load(open(tmp_path / key / "bridge.json", encoding="utf-8"))
        assert summary["steps"] == steps and res.t.size == steps
        # one command per step; the only extras are the controller's repeated answers to state 0, which
        # the bridge republishes while discovery settles — another run's controller would add ~steps more
        assert summary["commands_used"] == steps, (key, summary)
        assert summary["commands_received"] <= steps + summary["state_republishes"], (key, summary)
        log = (tmp_path / key / "logs" / "bridge.log").read_text(encoding="utf-8")
        domains.add(log.split("ROS_DOMAIN_ID=", 1)[1].split()[0])
    assert len(domains) == 2
    assert results["a"].controller == "adbsmc" and results["b"].controller == "ctpd"


@contextlib.contextmanager
def listener(g, monkeypatch, topics):
    """In-process rclpy participant on the graph's domain recording (wall time, data) per topic."""
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    with g.participant("fault_listener") as (node, ex):
        got = {t: [] for t in topics}
        for topic, typ in topics.items():
            node.create_subscription(typ, topic, lambda m, t=topic: got[t].append((time.monotonic(), m)),
                                     QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE))

        def spin_until(cond, timeout):
            end = time.monotonic() + timeout
            while not cond():
                assert time.monotonic() < end, "condition not reached"
                g.check()
                ex.spin_once(timeout_sec=0.01)

        def spin_for(seconds):
            end = time.monotonic() + seconds
            while time.monotonic() < end:
                ex.spin_once(timeout_sec=0.01)

        yield got, spin_until, spin_for, node, ex


RAMP_STEP = 0.9  # N·m per watchdog tick: the smooth start's default rate bound 900 N·m/s · 1 ms
RAMP_TOL = 1e-9  # float subtraction


def test_bridge_killed_controller_ramps_to_zero_and_goes_quiet(tmp_path, monkeypatch):
    """SIGKILL the bridge mid-run: the controller's wall-clock watchdog ramps its command to exactly 0
    at the rate bound, then publishes nothing more (a forward controller would hold a stale torque)."""
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
    from std_msgs.msg import Float64MultiArray

    with Graph(log_dir=str(tmp_path)) as g:
        g.start_node("bridge", "sim_bridge.mujoco_bridge", expect_exit=False,
                     params={"timing": "lockstep", "command_reliability": "reliable"})
        g.start_node("controller", "adbsmc_ros.nodes.controller_node", expect_exit=False,
                     params={"use_sim_time": True, "state_reliability": "reliable", "watchdog_timeout": 0.05,
                             "controller": "impedance"})
        topics = {"/effort_controller/commands": Float64MultiArray, "/diagnostics": DiagnosticArray}
        with listener(g, monkeypatch, topics) as (got, until, spin_for, node, _e):
            from rclpy.qos import QoSProfile, ReliabilityPolicy

            cmds = got["/effort_controller/commands"]
            # a 5 N·m virtual disturbance on joints 1-2 is added to the law's output: the command is
            # then clearly non-zero whatever the law does (the impedance law holds the arm against it)
            vpub = node.create_publisher(Float64MultiArray, "/adbsmc_controller/virtual_disturbance",
                                         QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE))

            def loaded():
                vpub.publish(Float64MultiArray(data=[5.0, 5.0, 0.0, 0.0, 0.0, 0.0, 0.0]))
                # a clearly non-zero torque to ramp down from (0.5 N·m, > half a ramp step); not a fixed
                # level: how fast the held torque builds up depends on when the first disturbance lands
                return len(cmds) > 50 and np.abs(np.array(cmds[-1][1].data)).max() > 0.5
            until(loaded, timeout=120)
            g.signal("bridge", signal.SIGKILL)
            g.forget_failure("bridge")
            t_kill = time.monotonic()
            until(lambda: cmds and cmds[-1][0] > t_kill and not np.any(np.array(cmds[-1][1].data)), timeout=30)
            n_at_zero = len(cmds)
            spin_for(0.5)  # ≫ watchdog_timeout: nothing more may come
            assert len(cmds) == n_at_zero, "the controller kept publishing after reaching 0"
        assert g.nodes["controller"].running()

    def controller_levels(after):
        return [st.level for t, m in got["/diagnostics"] if t > after for st in m.status
                if st.name == "adbsmc_controller: control loop"]
    before = [lv for t, m in got["/diagnostics"] if t < t_kill for st in m.status
              if st.name == "adbsmc_controller: control loop" for lv in [st.level]]
    assert DiagnosticStatus.OK in before  # running normally: OK (at least once before the kill)
    assert DiagnosticStatus.WARN in controller_levels(t_kill)  # the watchdog acted: WARN
    tau = np.array([c[1].data for c in cmds])
    after = [i for i, c in enumerate(cmds) if c[0] > t_kill]
    ramp = tau[after[0] - 1:]
    steps = np.abs(np.diff(ramp, axis=0))
    assert np.all(steps <= RAMP_STEP + RAMP_TOL), steps.max()
    assert np.all(ramp[-1] == 0.0)
    # the ramp is as short as the rate bound allows from the torque held when the states stopped
    # (in-flight answers sent just after the kill may add a few non-ramp commands)
    assert len(ramp) - 1 >= int(np.ceil(np.abs(ramp[0]).max() / RAMP_STEP))


def test_injector_killed_has_no_effect_on_safety(tmp_path, monkeypatch):
    """Kill the injector mid-run (lockstep, waiting for its disturbance): the bridge runs to the end
    with no FCI error, finite state and the arm still on the reference."""
    with Graph(log_dir=str(tmp_path)) as g:
        g.start_node("bridge", "sim_bridge.mujoco_bridge", params={
            "timing": "lockstep", "duration": 1.0, "command_reliability": "reliable", "command_timeout": 0.5,
            "lockstep_wait_disturbance": True, "summary_path": str(tmp_path / "bridge.json")})
        g.start_node("injector", "adbsmc_ros.nodes.injector_node", expect_exit=False,
                     params={"scenario": "random", "use_sim_time": True})
        g.start_node("controller", "adbsmc_ros.nodes.controller_node", expect_exit=False,
                     params={"use_sim_time": True, "state_reliability": "reliable"})
        g.wait_for_output("injector", r"ready", timeout=120)
        g.wait_for_output("controller", r"first state answered", timeout=120)
        time.sleep(0.1)  # a few steps in (1000 steps take > 0.5 s wall: lockstep runs ≲ 2000 steps/s)
        g.signal("injector", signal.SIGKILL)
        g.forget_failure("injector")
        assert g.wait("bridge", timeout=300) == 0
    s = json.load(open(tmp_path / "bridge.json", encoding="utf-8"))
    assert s["current_errors"] == [] or s["current_errors"] == "", s["current_errors"]
    assert s["all_finite"] and not s["diverged"] and s["steps"] == 1000
    assert s["misses_timeout"] == 0  # the controller answered every step
    assert 0 < s["disturbances_waited"] < s["steps"], s["disturbances_waited"]  # killed mid-run
    from adbsmc_ros.core.config import load_panda_setup

    q_d = load_panda_setup(None).reference(1.0).q_d
    # tracking after 1 s without the disturbance: well inside 0.05 rad (errors are ~1e-3 rad in every run)
    assert np.abs(np.array(s["final"]["q"]) - q_d).max() < 0.05
