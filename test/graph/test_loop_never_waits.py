"""The bridge's realtime loop never waits on a reader (issue 16, item 3; docs/ros_graph.md "QoS of the loop").

Real graphs (Graph: subprocesses, private domain). A realtime ``mujoco_bridge`` runs while the graph's
recorder — with the parameters ``adbsmc run`` gives it in realtime — is frozen with SIGSTOP and thawed again;
and while a controller drives it into an FCI error. Judged by the loop's own counters and step tags, never by
a wall-clock window: the recorder stays frozen until the bridge's /diagnostics count FROZEN_STEPS more steps
(a loop that waits on its reader never gets there), it is thawed and must record states stamped after the
thaw, and the bridge, stopped then, ends at once with exit 0 having published one state per step. Where
SCHED_FIFO is permitted, a second run puts the bridge at priority 80 pinned to one CPU with the starved
recorder on the same CPU (the topology of issue 16) under RLIMIT_RTTIME, so a loop that spins instead of
sleeping is killed by the kernel (a failure) instead of starving the machine.
"""
from __future__ import annotations

import json
import os
import re
import signal
import time

import pytest

from adbsmc_ros.graph.supervisor import Graph, ros_param_args
from adbsmc_ros.ros.rt import fifo_permitted
from helpers.paths import HELPERS
from helpers.constants import START_TIMEOUT
from adbsmc_ros.core.models import PANDA_ARM_JOINTS

PD_HOLD = {"env": {"PYTHONPATH": HELPERS}}
DT = 0.001
DURATION = 10.0  # s: only the graph description's duration for the recorder's parameters (the bridge runs until stopped)
RUN_TIMEOUT = 300.0  # s: a bound on each wait for the loop's steps; a loop that stalls never gets there (the old bug)
#: steps the loop must run while its reader is stopped (≥ 500 states it cannot take). Kept well under 1 s of
#: wall time: a reader frozen longer than Fast DDS's shared-memory port health check (healthy_check_timeout_ms,
#: 1000 ms by default) was once never delivered to again after its thaw (recorder at 132 states for the whole
#: 200 s run, 2026-12-25) — a middleware limit on a reader, not a wait of the loop (which this test judges)
FROZEN_STEPS = 500
#: RLIMIT_RTTIME for the SCHED_FIFO run [µs of CPU without a blocking call]: SIGXCPU, then SIGKILL. The loop
#: sleeps every cycle; start-up (MuJoCo, Pinocchio imports) runs before the priority is set
RTTIME_US = (500_000, 1_000_000)

#: run "python -c RTTIME -m module ...": RLIMIT_RTTIME set in the child only (a process cannot raise its own
#: hard limit again without CAP_SYS_RESOURCE), then exec
RTTIME = ("import os, resource, sys; resource.setrlimit(resource.RLIMIT_RTTIME, (%d, %d)); "
          "os.execv(sys.executable, [sys.executable, *sys.argv[1:]])" % RTTIME_US)


def _recorder_params(bag: str) -> dict:
    """The recorder exactly as ``adbsmc run`` starts it in realtime (graph description), on the bridge's topics."""
    from adbsmc_ros.graph.description import sim_graph

    spec = {s.key: s for s in sim_graph("adbsmc", "impact", DURATION, "realtime", DT, [0.0] * 7,
                                        list(PANDA_ARM_JOINTS), bag)}["recorder"]
    return {**spec.parameters, "topics": "/joint_states,/clock,/mujoco_bridge/external_torque_truth,/diagnostics",
            "drain_timeout": 10.0}


def _last_progress(g) -> float:
    found = re.findall(r"progress: sim time ([0-9.]+) s", g.nodes["recorder"].output())
    return float(found[-1]) if found else 0.0


def _run(tmp_path, fifo: bool, controller: dict | None = None):
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    run = tmp_path / "run"
    cpu = str(sorted(os.sched_getaffinity(0))[0])
    rt = {"rt_priority": 80, "cpu_affinity": cpu} if fifo else {}
    diag = []  # the bridge's own counters, one dict per /diagnostics status
    with Graph(log_dir=run / "logs") as g, g.participant("watch") as (node, ex):
        node.create_subscription(DiagnosticArray, "/diagnostics", lambda m: diag.extend(
            {kv.key: kv.value for kv in st.values} for st in m.status if st.name == "mujoco_bridge: FCI"),
            QoSProfile(depth=100, reliability=ReliabilityPolicy.BEST_EFFORT))  # as the loop offers it (qos.py)

        def until(cond, what, timeout=RUN_TIMEOUT):
            deadline = time.monotonic() + timeout
            while not cond():
                assert time.monotonic() < deadline, f"waited {timeout:.0f} s for {what}"
                g.check()  # a node that died (SIGXCPU/SIGKILL from RLIMIT_RTTIME: -24/-9) is a failure, not a timeout
                ex.spin_once(timeout_sec=0.02)

        def step():
            return int(diag[-1]["step"]) if diag else -1

        g.start_node("recorder", "adbsmc_ros.nodes.recorder_node", expect_exit=False,
                     params={**_recorder_params(str(run / "bag")), "progress_period": 0.2,
                             **({"cpu_affinity": cpu} if fifo else {})})  # starved: same CPU, ordinary priority
        g.wait_for_output("recorder", r"ready: recording", timeout=START_TIMEOUT)
        bridge = ros_param_args({"timing": "realtime", "duration": 0.0, "summary_path": str(run / "bridge.json"),
                                 **rt})
        g.start("bridge", [g.python, *(["-c", RTTIME] if fifo else []), "-m", "sim_bridge.mujoco_bridge", *bridge],
                expect_exit=False)
        if controller is not None:
            g.start_node("controller", "pd_hold_node", **PD_HOLD, params=controller, expect_exit=False)
        g.wait_for_output("recorder", r"publisher matched on /joint_states\n", timeout=START_TIMEOUT)
        g.wait_for_output("recorder", r"progress: sim time [0-9.]+ s", timeout=START_TIMEOUT)
        until(lambda: diag, "the bridge's /diagnostics", START_TIMEOUT)
        if controller is not None:  # the FCI error first, then the freeze: the loop must run on after both
            until(lambda: diag[-1]["current_errors"], "the FCI error the controller provokes", START_TIMEOUT)
        before = _last_progress(g)
        # the watcher may lag behind its queue of statuses (one per spin): the recorder's /clock progress is a lower
        # bound of the bridge's step too — else a stale step lets the freeze "pass" on statuses from before it
        k_freeze = max(step(), int(before / DT))
        g.signal("recorder", signal.SIGSTOP)
        until(lambda: step() >= k_freeze + FROZEN_STEPS,
              f"the bridge's step to pass {k_freeze} + {FROZEN_STEPS} with its reader frozen (it waits on it?)")
        k_thaw = step()
        g.signal("recorder", signal.SIGCONT)
        g.wait_for_output("recorder", r"progress: sim time [0-9.]+ s", timeout=START_TIMEOUT)
        until(lambda: _last_progress(g) > (k_thaw + 100) * DT,
              f"the thawed recorder to record states stamped after the thaw (step {k_thaw} + 100)")
        rc = g.stop("bridge", timeout=30.0)
        assert rc == 0, (f"bridge exit code {rc} (a negative code is a signal: -24 SIGXCPU, -9 SIGKILL = RLIMIT_RTTIME)"
                         f"\n--- bridge log ---\n{g.nodes['bridge'].tail()}")
        assert g.stop("recorder", timeout=30.0) == 0
    summary = json.loads((run / "bridge.json").read_text())
    from adbsmc_ros.report.bags import read_topics

    states = read_topics(str(run / "bag"), ["/joint_states"])["/joint_states"]
    import yaml

    meta = yaml.safe_load((run / "bag" / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    return summary, states, before, meta, (k_freeze, k_thaw)


def _check(summary, states, before, meta, freeze):
    k_freeze, k_thaw = freeze
    n = summary["steps"]
    # the loop ran on through the freeze and after it, one state per cycle, and ended when asked (exit 0 above);
    # a stop that ends the loop while it waits for a command leaves that cycle's state published, not stepped
    assert n >= k_thaw >= k_freeze + FROZEN_STEPS and summary["states_published"] in (n, n + 1), (freeze, summary)
    assert summary["all_finite"] and not summary["diverged"]
    # the reader only lost samples (the ones before it matched, and what overflowed while it was stopped) and
    # recorded again once thawed
    stamps = sorted(m.header.stamp.sec + m.header.stamp.nanosec * 1e-9 for m in states)
    assert 0 < len(states) < summary["states_published"], (len(states), summary["states_published"])
    assert stamps[-1] > k_thaw * DT and stamps[-1] > before + 0.1, (stamps[-1], k_thaw, before)
    # what the loop publishes is offered best effort (adbsmc_ros/ros/qos.py): nothing the loop must wait for
    topic = {t["topic_metadata"]["name"]: t["topic_metadata"] for t in meta["topics_with_message_count"]}
    offered = topic["/joint_states"]["offered_qos_profiles"]
    assert offered and all(q["reliability"] == "best_effort" for q in offered), offered


def test_realtime_loop_finishes_while_its_reader_is_frozen(tmp_path):
    _check(*_run(tmp_path, fifo=False))


#: a PD that jumps by ~3 N·m in its second command (kp · amplitude · 2π f · 1 ms): the bridge raises
#: controller_torque_discontinuity (FCI's 1 N·m per cycle) and brakes; the loop must still run to its end
JUMPER = {"kp": [1000.0] * 7, "kd": [0.0] * 7, "amplitude": [0.5] * 7, "frequency": 1.0, "max_torque_step": 5.0}


def test_realtime_loop_finishes_after_an_fci_error_with_its_reader_frozen(tmp_path):
    summary, states, before, meta, freeze = _run(tmp_path, fifo=False, controller=JUMPER)
    _check(summary, states, before, meta, freeze)
    _check_error(summary, freeze)


def _check_error(summary, freeze):
    # an FCI error stopped the robot (which one depends on the load) before the freeze, and the loop ran on
    events = summary["error_events"]
    assert events and all(e["step"] < freeze[0] for e in events), (freeze, events)
    assert summary["robot_mode"] == "Reflex", summary["robot_mode"]


def test_realtime_loop_at_sched_fifo_finishes_with_a_starved_reader_on_its_cpu(tmp_path):
    """Issue 16's topology: bridge SCHED_FIFO 80 pinned to one CPU, the recorder on the same CPU, an FCI
    error, the recorder stopped and thawed. Under RLIMIT_RTTIME a spinning loop is killed (exit -24/-9)."""
    if not fifo_permitted():
        pytest.skip("SCHED_FIFO is not permitted here (no CAP_SYS_NICE / rtprio limit): the SIGSTOP tests cover it")
    summary, states, before, meta, freeze = _run(tmp_path, fifo=True, controller=JUMPER)
    _check(summary, states, before, meta, freeze)
    _check_error(summary, freeze)
