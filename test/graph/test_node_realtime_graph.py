"""Realtime settings on real node processes: a bad cpu_affinity stops every node (exit 2, named); a refused priority is one warning and every node goes on (the in-process tests: test/unit/nodes/test_node_realtime.py)."""
from __future__ import annotations

import os
import re
import subprocess
import sys


from helpers.constants import START_TIMEOUT


WARNING = "realtime settings ignored"  # the start of apply_realtime's one warning


from helpers.constants import NODE_MODULES as MODULES  # noqa: E402


def _start_params(node: str, tmp_path) -> dict:
    """What each node needs to get past its own start-up checks (and not talk to the others)."""
    return {"mujoco_bridge": {"command_topic": "/rt_test/commands"},  # no controller matches: it waits
            "fci_bridge": {"robot_ip": "127.0.0.2"},  # nothing listens there (franka-sim binds 127.0.0.1)
            "adbsmc_controller": {}, "disturbance_injector": {},
            "bag_recorder": {"path": str(tmp_path / "bag")}}[node]


#: run "python -c NO_RT -m module ..." : RLIMIT_RTPRIO 0 and CAP_SYS_NICE out of the bounding set
#: (PR_CAPBSET_DROP = 24, CAP_SYS_NICE = 23; fails harmlessly without CAP_SETPCAP, i.e. not root, where
#: there is no CAP_SYS_NICE to drop), then exec: the kernel refuses SCHED_FIFO to the node
NO_RT = ("import ctypes, os, resource, sys; resource.setrlimit(resource.RLIMIT_RTPRIO, (0, 0)); "
         "ctypes.CDLL(None, use_errno=True).prctl(24, 23, 0, 0, 0); "
         "os.execv(sys.executable, [sys.executable, *sys.argv[1:]])")


def test_bad_cpu_affinity_stops_every_node_with_exit_2_naming_it(tmp_path):
    from adbsmc_ros.graph.supervisor import Graph, ros_param_args

    procs = []
    with Graph(log_dir=str(tmp_path / "logs")) as g:  # only for its private-domain environment
        for node, module in MODULES.items():
            args = ros_param_args({**_start_params(node, tmp_path), "cpu_affinity": "3-1"})
            procs.append((node, subprocess.Popen([g.python, "-m", module, *args], env=g.env, stdout=subprocess.PIPE,
                                                 stderr=subprocess.PIPE, text=True)))
        for node, p in procs:
            _, err = p.communicate(timeout=START_TIMEOUT)
            assert p.returncode == 2, (node, p.returncode, err[-1500:])
            assert "invalid parameter: parameter 'cpu_affinity' = '3-1'" in err, (node, err[-1500:])
    assert not (tmp_path / "bag").exists()  # the recorder stopped before creating its bag


def _threads(pid: int) -> list[int]:
    return [int(t) for t in os.listdir(f"/proc/{pid}/task")]


def test_refused_priority_is_one_warning_and_every_node_goes_on(tmp_path):
    """Each node started with rt_priority 10 where the kernel refuses SCHED_FIFO and cpu_affinity one
    allowed CPU: exactly one warning (the priority, not the affinity), the node goes on to its 'ready'
    (fci_bridge: to connecting to the robot, which is not there: exit 2 naming robot_ip), and every
    thread of the running node — the middleware's included — is on that CPU and not SCHED_FIFO."""
    from adbsmc_ros.graph.supervisor import Graph, ros_param_args

    from adbsmc_ros.ros.rt import fifo_permitted

    assert not fifo_permitted([sys.executable, "-c", NO_RT]), "the kernel must refuse SCHED_FIFO in the test's node processes"
    cpu = max(os.sched_getaffinity(0))
    ready = {"mujoco_bridge": r"ready: timing=", "adbsmc_controller": r"ready: controller=",
             "disturbance_injector": r"ready: scenario", "bag_recorder": r"ready: recording",
             "fci_bridge": r"connecting to 127\.0\.0\.2"}
    with Graph(log_dir=str(tmp_path / "logs")) as g:
        for node, module in MODULES.items():
            args = ros_param_args({**_start_params(node, tmp_path), "rt_priority": 10, "cpu_affinity": str(cpu)})
            g.start(node, [g.python, "-c", NO_RT, "-m", module, *args], expect_exit=node == "fci_bridge")
        g.forget_failure("fci_bridge")  # its exit 2 (no robot) is expected, not a failure of the graph
        for node in MODULES:
            g.wait_for_output(node, ready[node], timeout=START_TIMEOUT)
            if node == "fci_bridge":
                continue
            pid = g.nodes[node].pid
            tids = _threads(pid)
            assert len(tids) > 1, (node, "the middleware's threads exist by the time the node is ready")
            for tid in tids:
                try:
                    assert os.sched_getaffinity(tid) == {cpu}, (node, tid)
                    assert os.sched_getscheduler(tid) != os.SCHED_FIFO, (node, tid)
                except ProcessLookupError:  # a thread that ended meanwhile
                    pass
        assert g.wait("fci_bridge", timeout=START_TIMEOUT) == 2
        for node in MODULES:
            if node != "fci_bridge":
                g.stop(node)
    for node in MODULES:
        out = g.nodes[node].output()
        warnings = [line for line in out.splitlines() if WARNING in line]
        assert len(warnings) == 1, (node, warnings, out[-2000:])
        w = warnings[0]
        assert "WARN" in w and "SCHED_FIFO priority 10 not applied" in w and "Operation not permitted" in w, (node, w)
        assert "CPU affinity" not in w, (node, w)  # the affinity was permitted and applied
        assert re.search(ready[node], out[out.index(w):]), (node, "the node went on after the warning")
    assert "invalid parameter: parameter 'robot_ip' = '127.0.0.2': cannot connect" in g.nodes["fci_bridge"].output()
