"""Bad parameter files stop each node at start-up, naming the parameter (exit 2): real node processes (docs/safety.md; the in-process bad-input tests: test/unit/nodes/test_bad_input.py)."""
from __future__ import annotations

import subprocess
import sys




BRIDGE, CONTROLLER, INJECTOR = "sim_bridge.mujoco_bridge", "adbsmc_ros.nodes.controller_node", \
    "adbsmc_ros.nodes.injector_node"


CASES = [
    ("bridge unknown key", BRIDGE, "mujoco_bridge", {"timing_mode": "lockstep"}, "'timing_mode'"),
    ("bridge wrong type", BRIDGE, "mujoco_bridge", {"n_substeps": "two"}, "'n_substeps'"),
    ("bridge out of range", BRIDGE, "mujoco_bridge", {"control_dt": 0.5}, "'control_dt'"),
    ("bridge wrong length", BRIDGE, "mujoco_bridge", {"q0": [0.0] * 6}, "'q0'"),
    ("bridge inconsistent limits", BRIDGE, "mujoco_bridge", {"q_min": [3.0] * 7}, "'q_min'"),
    ("bridge q0 outside limits", BRIDGE, "mujoco_bridge", {"q0": [0.0] * 7}, "'q0'"),
    ("bridge physics_dt", BRIDGE, "mujoco_bridge", {"physics_dt": 0.0003}, "physics_dt"),
    ("bridge reflex thresholds", BRIDGE, "mujoco_bridge", {"cartesian_reflex_lower": [50.0] * 6},
     "cartesian_reflex_lower"),
    ("bridge unknown body", BRIDGE, "mujoco_bridge", {"wrench_default_body": "gripper"}, "'wrench_default_body'"),
    ("controller unknown key", CONTROLLER, "adbsmc_controller", {"adbsmc": {"alpah": [1.0] * 7}}, "adbsmc.alpah"),
    ("controller wrong type", CONTROLLER, "adbsmc_controller", {"tau_max": "87"}, "'tau_max'"),
    ("controller gain out of range", CONTROLLER, "adbsmc_controller", {"adbsmc": {"gamma2": 2.0}}, "gamma"),
    ("controller duplicate joints", CONTROLLER, "adbsmc_controller", {"joint_names": ["a"] * 7}, "'joint_names'"),
    ("injector inconsistent dt", INJECTOR, "disturbance_injector", {"control_dt": 0.002}, "sample_dt"),
    ("injector unknown scenario key", INJECTOR, "disturbance_injector",
     {"scenario": "impact", "impact_forse": 1.0}, "'impact_forse'"),
]


def test_bad_parameter_files_stop_each_node_naming_the_parameter(tmp_path):
    import yaml

    from adbsmc_ros.graph.supervisor import Graph

    procs = []
    with Graph(log_dir=str(tmp_path / "logs")) as g:  # only for its private-domain environment
        for i, (case, module, node, params, words) in enumerate(CASES):
            path = tmp_path / f"case{i}.yaml"
            path.write_text(yaml.safe_dump({node: {"ros__parameters": params}}), encoding="utf-8")
            procs.append((case, words, subprocess.Popen([sys.executable, "-m", module, "--ros-args", "--params-file",
                                                         str(path)], env=g.env, stdout=subprocess.PIPE,
                                                        stderr=subprocess.PIPE, text=True)))
            if len(procs) % 4 == 0:  # a few at a time: 2 cores
                for p in procs[-4:]:
                    p[2].wait(timeout=120)
        for case, words, p in procs:
            out, err = p.communicate(timeout=120)
            assert p.returncode == 2, (case, p.returncode, err[-1500:])
            assert words in err and "invalid parameter" in err, (case, err[-1500:])
