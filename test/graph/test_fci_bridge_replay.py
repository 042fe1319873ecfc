"""A bag recorded through fci_bridge (franka-sim), then ``adbsmc replay`` and ``adbsmc report`` on it.

What a robot user does (docs/hardware.md "Recording and reporting"): record /joint_states, the
controller's reference, internals and commands (plus /diagnostics and the bridge's /clock) while
ADBSMC closes the loop through the FCI bridge; then replay the bag open loop through a fresh
controller node and compute the metrics from it. The recorder is the project's ``bag_recorder``
on sim time (as ``ros2 bag record --use-sim-time``), in franka-sim's network namespace with the loop.
"""
from __future__ import annotations

import json
import os
import re

import numpy as np
from helpers.paths import DATA
from helpers.fci_graph import COMMAND_TIMEOUT, peer_graph, start_bridge, start_controller, start_loop_node


#: the topics a robot user records (docs/hardware.md), and the bridge's robot-time clock
TOPICS = ("/joint_states", "/adbsmc_controller/reference", "/adbsmc_controller/internals",
          "/effort_controller/commands", "/diagnostics", "/clock")


def test_fci_bridge_bag_replays_and_reports(tmp_path, franka_sim):
    from adbsmc_ros.report.bags import read_run, read_topics
    from adbsmc_ros.regression.replay import TAU_TOL, recorder_losses, replay_bag
    from adbsmc_ros.ros.qos import LOOP_DEPTH_LOCKSTEP
    from adbsmc_ros.cli import main as cli_main

    duration = 2.0  # s of robot time: the 1 s ramp-in and 1 s of the sinusoid
    tmp = tmp_path / "rec"
    bag = tmp / "bag"
    with peer_graph(tmp_path, franka_sim, "rec") as g:
        # the recorder at the loop's CPU priority (it shares the 2 cores with the 1 kHz loop)
        start_loop_node(g, "recorder", "adbsmc_ros.nodes.recorder_node", expect_exit=False,
                         params={"path": os.fspath(bag), "topics": ",".join(TOPICS), "use_sim_time": True,
                                 # fci_bridge's loop publishes best effort (adbsmc_ros/ros/qos.py)
                                 "best_effort_topics": "/joint_states,/clock,/diagnostics"})
        g.wait_for_output("recorder", "ready:", timeout=60)
        # the controller's outputs complete in the bag by design: it answers no state before the recorder
        # subscribed its reference and internals (wait_for_subscribers), its reliable writers keep the whole
        # run (command_depth, and 10000 for the reference and internals), and it lives until the recorder drained
        start_controller(g, wait_for_subscribers=1, command_depth=LOOP_DEPTH_LOCKSTEP)
        g.wait_for_output("controller", "ready:", timeout=60)
        # the recorder and the controller subscribe /joint_states: torque control starts once both see it
        start_bridge(g, tmp, duration=duration, command_timeout=COMMAND_TIMEOUT, wait_for_subscribers=2)
        g.wait("bridge", timeout=240)
        assert g.stop("recorder", timeout=60.0) == 0  # first: it drains while the controller's writers live
        g.stop("controller")
        summary = json.loads((tmp / "bridge.json").read_text())
        answered = int(re.search(r"adbsmc_controller: (\d+) commands", g.nodes["controller"].output()).group(1))
    assert summary["control_exceptions"] == 0 and summary["recoveries"] == 0, summary

    data = read_topics(os.fspath(bag), list(TOPICS))
    lost = recorder_losses(os.fspath(bag))
    assert lost is not None, "the recorder wrote no loss accounting into the bag"
    tags = {int(m.layout.data_offset) for m in data.get("/effort_controller/commands", [])}
    # every command the controller sent is in the bag (by design, above) and the recorder counted no loss of them
    assert len(tags) == answered > 0, (len(tags), answered)
    assert lost["lost"].get("/effort_controller/commands") == 0, lost
    # the states: best effort (the loop never waits for a reader); what the bag lacks the recorder counted
    n_states = len({(m.header.stamp.sec, m.header.stamp.nanosec) for m in data["/joint_states"]})
    assert n_states + lost["lost"]["/joint_states"] <= summary["states_published"], (n_states, lost, summary)
    assert data.get("/clock"), "fci_bridge's /clock was not recorded"

    res = replay_bag(os.fspath(bag), controller="adbsmc", config="fr3", log_dir=os.fspath(tmp_path / "replay"))
    print("\n" + res.text)
    assert res.missing == 0, res.text
    # every recorded command is compared, except those after a break of the recorded history (a state the
    # controller answered that the best-effort recording lost): only there may the replay stop comparing
    assert res.compared + res.not_comparable == len(tags), res.text
    if res.break_step is not None:
        assert lost["lost"]["/joint_states"] > 0, (res.text, lost)
    # same code, same libraries, same recorded doubles: the replay must reproduce each command
    # within replay's own tolerance (TAU_TOL, justified in adbsmc_ros/regression/replay.py)
    assert res.ok and np.all(res.max_dev <= TAU_TOL), res.text

    # adbsmc report (the command itself): metrics from the same bag (states and reference on equal stamps)
    out = tmp_path / "report"
    assert cli_main(["report", os.fspath(bag), "--out", os.fspath(out), "--settle-from", "1.0",
                     "--controller", "adbsmc", "--scenario", "smooth", "--no-plots"]) == 0
    saved = json.loads((out / "metrics.json").read_text())
    assert len(saved) == 1
    m = saved[0]
    assert read_run(os.fspath(bag)).info["aligned"] == "stamp"
    # the metrics recomputed independently from the bag's states and references at equal stamps
    st = {(int(s.header.stamp.sec), int(s.header.stamp.nanosec)): np.asarray(s.position) for s in data["/joint_states"]}
    refs = [(r.header.stamp.sec + 1e-9 * r.header.stamp.nanosec, st.get((int(r.header.stamp.sec),
             int(r.header.stamp.nanosec))), np.asarray(r.position)) for r in data["/adbsmc_controller/reference"]]
    t0 = next(t for t, q, _ in refs if q is not None)  # read_run's time 0: the first stamp of both
    e = np.array([q - qd for t, q, qd in refs if q is not None and t - t0 >= 1.0 - 1e-9])
    assert len(e) > 100
    np.testing.assert_allclose(m["settled"]["max_abs_pooled"], np.abs(e).max(), rtol=1e-12)
    # and the loop tracked (the bound of test_fci_bridge_graph.py: 5 % of the 0.2 rad amplitude)
    assert m["settled"]["max_abs_pooled"] < 0.01, m["settled"]


def test_replay_stops_at_a_state_the_bag_lost(tmp_path):
    """The failure a loaded recording once caused: the golden ADBSMC bag with one answered state removed
    (a best-effort recording losing it). The replay compares every command before it — exactly — and
    reports the later ones as not comparable; it does not compare answers to a history it never fed."""
    from rosbags.rosbag2 import Reader, StoragePlugin, Writer

    from adbsmc_ros.regression.replay import TAU_TOL, replay_bag

    import shutil

    from adbsmc_ros.report.bags import read_topics

    golden = os.path.join(DATA, "golden", "adbsmc_joint_step")
    folder = tmp_path / "adbsmc_joint_step"
    folder.mkdir()
    for f in ("provenance.json", "run.json"):  # the controller and config of the recording
        shutil.copy(os.path.join(golden, f), folder)
    lost_step = 40
    dst = folder / "bag"
    with Reader(os.path.join(golden, "bag")) as r, Writer(dst, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        conns = {c.id: w.add_connection(c.topic, c.msgtype, msgdef=c.msgdef.data, rihs01=c.digest,
                                        offered_qos_profiles=c.ext.offered_qos_profiles) for c in r.connections}
        for c, t, raw in r.messages():
            if c.topic == "/joint_states" and int.from_bytes(raw[4:8], "little") == 0 \
                    and int.from_bytes(raw[8:12], "little") == lost_step * 1_000_000:
                continue  # state 40 (stamp 0 s + 40 ms): lost
            w.write(conns[c.id], t, raw)
    tags = {int(m.layout.data_offset) for m in read_topics(os.fspath(dst), ["/effort_controller/commands"])[
        "/effort_controller/commands"]}
    res = replay_bag(os.fspath(dst), log=None, log_dir=os.fspath(tmp_path / "replay"))
    assert res.break_step == lost_step, res.text
    assert res.compared == lost_step and res.missing == 0, res.text  # states 0 .. 39, each reproduced
    assert res.ok and np.all(res.max_dev <= TAU_TOL), res.text
    assert res.compared + res.not_comparable == len(tags), res.text
