"""Every node refuses a bound above the robot's rating at start-up: real node processes (issue 16 item 1; the bounds' unit tests: test/unit/commands/test_bounds.py)."""
from __future__ import annotations

import subprocess
import sys




BRIDGE, CONTROLLER, RECORDER = "sim_bridge.mujoco_bridge", "adbsmc_ros.nodes.controller_node", \
    "adbsmc_ros.nodes.recorder_node"


START_CASES = [
    ("controller 500 N·m", CONTROLLER, ["tau_max:=[500.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0]"],
     ["'tau_max'", "rated torque of the robot 'panda'", "500"]),
    ("controller fr3 wrist", CONTROLLER, ["config:=fr3", "tau_max:=[87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 13.0]"],
     ["'tau_max'", "rated torque of the robot 'fr3'", "fr3_joint7 13 N·m"]),
    ("controller state age", CONTROLLER, ["max_state_age:=5.0"], ["'max_state_age'", "out of range"]),
    ("bridge torque", BRIDGE, ["tau_max:=[100.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0]"], ["'tau_max'", "rated torque"]),
    ("bridge fr3 speed", BRIDGE, ["robot:=fr3", "dq_max:=[2.62, 2.62, 2.62, 2.62, 5.26, 4.18, 6.0]"],
     ["'dq_max'", "rated joint speed"]),
    ("bridge misses", BRIDGE, ["max_consecutive_misses:=50"], ["'max_consecutive_misses'", "out of range"]),
    ("recorder flush", RECORDER, ["path:=/tmp/adbsmc_bounds_never_created", "flush_period:=5.0"],
     ["'flush_period'", "out of range"]),
]


def test_nodes_refuse_bounds_above_the_robot_at_start_up(tmp_path):
    from adbsmc_ros.graph.supervisor import Graph

    with Graph(log_dir=str(tmp_path / "logs")) as g:  # only for its private-domain environment
        procs = []
        for case, module, params, words in START_CASES:
            argv = [sys.executable, "-m", module, "--ros-args"] + [a for p in params for a in ("-p", p)]
            procs.append((case, words, subprocess.Popen(argv, env=g.env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                                        text=True)))
            if len(procs) % 4 == 0:  # a few at a time: 2 cores
                for p in procs[-4:]:
                    p[2].wait(timeout=120)
        for case, words, p in procs:
            _, err = p.communicate(timeout=120)
            assert p.returncode == 2, (case, p.returncode, err[-1500:])
            for w in words:
                assert w in err, (case, w, err[-1500:])
