"""The FR3 over ROS 2: ``mujoco_bridge -p robot:=fr3`` with the ADBSMC controller on config/fr3.yaml
(``adbsmc run --config fr3``), lockstep, the impact scenario on the flange ``fr3_link8`` — equal to
:func:`run_offline` with the FR3 setup (the independent slow path), as test_closed_loop_graph.py checks
for the Panda. The bridge's summary names the FR3's joints."""
from __future__ import annotations

import json

import numpy as np
from numpy.testing import assert_allclose

from adbsmc_ros.core.robots import FR3_ARM_JOINTS


DURATION = 3.4  # s: the impact pulse (3.1 .. 3.15 s) lies inside
Q_TOL = 1e-9  # rad: lockstep vs offline are the same floating-point pipeline (0 in practice), as for the Panda


def _recorder_lost(bag) -> dict:
    """The recorder's own loss accounting, from the bag's custom data (``adbsmc.lost``)."""
    import yaml

    meta = yaml.safe_load((bag / "metadata.yaml").read_text(encoding="utf-8"))["rosbag2_bagfile_information"]
    return json.loads(meta["custom_data"]["adbsmc.lost"])


def test_fr3_lockstep_graph_equals_offline(tmp_path):
    """Every one of the 3400 steps must be in the bag, whatever the load — complete by design: every reliable
    writer of the run keeps the whole run in its history (10000 samples: the bridge's states, the controller's
    commands, reference and internals), so a recorder running seconds behind is repaired from it; the
    controller lives until the recorder drained, and the lockstep bridge exits only once its readers
    acknowledged every state. The recorder's own loss counter says nothing was lost."""
    from adbsmc_ros.offline.panda import run_offline
    from adbsmc_ros.graph.run import run_graph

    g = run_graph("adbsmc", "impact", DURATION, "lockstep", str(tmp_path), config="fr3", log=None, plots_on=False)
    o = run_offline("adbsmc", "impact", duration=DURATION, config="fr3")
    lost = _recorder_lost(tmp_path / "bag")
    assert lost["lost_total"] == 0, lost  # (topics with several writers, /diagnostics, are not judged by it)
    assert g.info["complete"], (g.info["problems"], lost)
    summary = json.loads((tmp_path / "bridge.json").read_text())
    assert summary["joint_names"] == list(FR3_ARM_JOINTS)
    assert summary["current_errors"] == [] and summary["all_finite"] and summary["misses_timeout"] == 0
    assert g.q.shape == o.q.shape
    dq = np.abs(g.q - o.q).max()
    assert dq <= Q_TOL, f"FR3 lockstep graph vs offline: max |Δq| = {dq:.3e} rad"
    assert_allclose(g.tau, o.tau, rtol=0, atol=1e-7)
    assert_allclose(g.xi[:-1], o.xi[:-1], rtol=0, atol=1e-9)
    k = int(3.12 / 0.001)
    assert np.abs(o.xi[k, :2]).max() > 1.0  # the 10 N pulse on fr3_link8 reached the joints


def test_bridge_robot_fr3_defaults_follow_the_robot(monkeypatch):
    """``mujoco_bridge -p robot:=fr3`` with nothing else: the FR3 plant, its joint names, FCI limits and
    the flange as the default wrench body (in-process node on a reserved private domain; not spun)."""
    import rclpy
    from rclpy.context import Context

    from adbsmc_ros.core.robots import robot_spec
    from adbsmc_ros.graph.supervisor import domain_id_reserved
    from sim_bridge.mujoco_bridge import MujocoBridge

    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    monkeypatch.delenv("ROS_LOCALHOST_ONLY", raising=False)
    spec = robot_spec("fr3")
    with domain_id_reserved() as dom:
        ctx = Context()
        rclpy.init(args=["--ros-args", "-p", "robot:=fr3"], context=ctx, domain_id=dom)
        try:
            b = MujocoBridge(context=ctx)
            assert b.backend.plant.robot == "fr3" and b.backend.hardware_id == "mujoco_fr3"
            assert tuple(b.params.joint_names) == FR3_ARM_JOINTS
            assert b.params.wrench_default_body == "fr3_link8"
            assert_allclose(b.backend.fci.params.q_min, spec.q_min, rtol=0, atol=0)
            assert_allclose(b.backend.fci.params.dq_max, spec.dq_max, rtol=0, atol=0)
            b.node.destroy_node()
        finally:
            rclpy.shutdown(context=ctx)
