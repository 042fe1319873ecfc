"""The closed loop over ROS 2: bridge, adbsmc_controller, disturbance_injector and bag_recorder as processes.

* a lockstep graph run of ``impact`` (4 s, ADBSMC) and :func:`run_offline` of the same scenario give
  the same trajectory (max |Δq| ≤ 1e-9 rad) — the offline runner is the independent slow path;
* the bag holds every topic at 1 kHz × duration, each step once (message counts against the bridge's
  summary; the pre-discovery republishes are skipped and counted), reads back with rosbags and with
  the independent reader (``mcap`` + ``mcap_ros2``) identically, its log time is sim time and its
  metadata is rosbag2 v9 as Jazzy writes it; the metrics recomputed from it equal the run's
  metrics.json and the offline run's;
* invalid controller or injector parameters stop the node at start, naming them (exit code != 0);
* a NaN, wrong-size, wrong-name or stale state gets no command (crafted states from this process);
* the recorder closes a readable bag on SIGTERM.

Every process runs inside :class:`~adbsmc_ros.graph.supervisor.Graph`, which stops it when the test ends,
also on failure.
"""
from __future__ import annotations

import contextlib
import json
import os
import signal
import time

import numpy as np
import pytest
from numpy.testing import assert_allclose

from adbsmc_ros.core.models import PANDA_ARM_JOINTS
from adbsmc_ros.graph.supervisor import Graph, NodeFailed
from helpers.msgs import home_state


DURATION = 4.0
N = int(round(DURATION / 0.001))
Q_TOL = 1e-9  # rad: lockstep vs offline (both are the same floating-point pipeline; 0 in practice)
CONTROLLER = "adbsmc_ros.nodes.controller_node"
INJECTOR = "adbsmc_ros.nodes.injector_node"
RECORDER = "adbsmc_ros.nodes.recorder_node"
PANDA = list(PANDA_ARM_JOINTS)


@pytest.fixture(scope="module")
def graph_run(tmp_path_factory):
    from adbsmc_ros.graph.run import run_graph

    out = tmp_path_factory.mktemp("run")
    result = run_graph("adbsmc", "impact", DURATION, "lockstep", str(out), log=None, plots_on=False)
    return out, result


@pytest.fixture(scope="module")
def offline_run():
    from adbsmc_ros.offline.panda import run_offline

    return run_offline("adbsmc", "impact", duration=DURATION)


def test_lockstep_graph_equals_offline(graph_run, offline_run):
    out, g = graph_run
    o = offline_run
    assert g.info["complete"], g.info["problems"]
    assert g.q.shape == o.q.shape == (N, 7)
    assert_allclose(g.t, o.t, rtol=0, atol=0, err_msg="sample times differ")
    dq = np.abs(g.q - o.q).max()
    assert dq <= Q_TOL, f"lockstep graph vs offline: max |Δq| = {dq:.3e} rad"
    assert_allclose(g.dq, o.dq, rtol=0, atol=1e-7, err_msg="joint velocities differ")
    assert_allclose(g.tau, o.tau, rtol=0, atol=1e-7, err_msg="commanded torques differ")
    assert_allclose(g.internals["xi_hat"], o.internals["xi_hat"], rtol=0, atol=1e-7, err_msg="observer differs")
    assert_allclose(g.xi[:-1], o.xi[:-1], rtol=0, atol=1e-9, err_msg="applied disturbance (truth) differs")
    # the impact really happened in both (10 N at 3.1 s on the hand)
    k = int(3.12 / 0.001)
    assert np.abs(o.xi[k, :2]).max() > 1.0
    summary = json.loads((out / "bridge.json").read_text())
    # a stale command can only be a repeated answer to a republished state 0 (how many: load-dependent)
    assert summary["misses_timeout"] == 0 and summary["commands_stale"] <= summary["state_republishes"], summary
    assert summary["current_errors"] == [] and summary["all_finite"]


def _status_counts(bag):
    """/diagnostics statuses by name (the bridge's and the controller's share the topic)."""
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_JAZZY)
    out = {}
    with Reader(bag) as r:
        conns = [c for c in r.connections if c.topic == "/diagnostics"]
        for conn, _t, raw in r.messages(connections=conns):
            for status in ts.deserialize_cdr(raw, conn.msgtype).status:
                out[status.name] = out.get(status.name, 0) + 1
    return out


def _rosbags_counts(bag):
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_JAZZY)
    counts, stamps, tags, first, logs = {}, {}, {}, {}, {}
    with Reader(bag) as r:
        for conn, t_log, raw in r.messages():
            msg = ts.deserialize_cdr(raw, conn.msgtype)
            counts[conn.topic] = counts.get(conn.topic, 0) + 1
            if hasattr(msg, "header"):
                st = msg.header.stamp
                stamp = st.sec * 1_000_000_000 + st.nanosec
                stamps.setdefault(conn.topic, set()).add(stamp)
                logs.setdefault(conn.topic, []).append((t_log, stamp))
            if hasattr(msg, "layout") and len(msg.layout.dim):
                tags.setdefault(conn.topic, set()).add(int(msg.layout.data_offset))
            if conn.topic == "/joint_states" and conn.topic not in first:
                first[conn.topic] = np.asarray(msg.position, dtype=float).copy()
    return counts, stamps, tags, first, logs


def test_bag_topics_counts_and_independent_reader(graph_run):
    """Every step once (the bridge's pre-discovery republishes of state 0 are skipped by the recorder
    and counted in the bag's custom_data), every message read by rosbags and by mcap_ros2 alike."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    out, _ = graph_run
    bag = str(out / "bag")
    summary = json.loads((out / "bridge.json").read_text())
    rep = summary["state_republishes"]
    assert summary["states_published"] == N and summary["commands_used"] == N
    counts, stamps, tags, first, _ = _rosbags_counts(bag)
    for topic in ("/joint_states", "/mujoco_bridge/external_torque_truth", "/clock"):
        assert counts[topic] == N, f"{topic}: {counts[topic]} messages, expected {N} (republishes: {rep})"
    assert len(stamps["/joint_states"]) == N
    assert _status_counts(bag)["mujoco_bridge: FCI"] == N // 100  # every 0.1 s of sim time
    for topic in ("/effort_controller/commands", "/mujoco_bridge/disturbance_torque"):
        assert tags[topic] == set(range(N)) and counts[topic] == N, f"{topic}: answers missing or repeated"
    for topic in ("/adbsmc_controller/reference", "/adbsmc_controller/internals"):
        assert stamps[topic] == stamps["/joint_states"], f"{topic}: stamps differ from the states'"
        assert counts[topic] == N
    meta = _metadata(bag)
    skipped = json.loads(meta["custom_data"]["adbsmc.repeats_skipped"])
    assert skipped["/joint_states"] == rep and skipped["/clock"] == rep, (skipped, rep)
    # the wrench travels only when it changes (wrench_on_change): exactly at the steps where the scenario's
    # wrench, evaluated here independently, differs from the step before (an all-zero wrench is none)
    from adbsmc_ros.core.scenarios import load_scenario

    scen = load_scenario("impact")

    def applied(k):
        w = scen.wrench(k * 0.001)
        return None if w is None or not (np.any(w[1]) or np.any(w[2])) else (w[0], *w[1], *w[2])

    changes = {k * 1_000_000 for k in range(N) if applied(k) != (applied(k - 1) if k else None)}
    assert len(changes) == 50, "the 50 ms impact pulse: 49 nonzero samples after its zero start, then off"
    assert stamps["/mujoco_bridge/disturbance_wrench"] == changes
    # the independent reader sees the same messages
    mcap_files = [f for f in os.listdir(bag) if f.endswith(".mcap")]
    assert len(mcap_files) == 1
    mcounts, mfirst = {}, None
    with open(os.path.join(bag, mcap_files[0]), "rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        for _schema, channel, _message, msg in reader.iter_decoded_messages():
            mcounts[channel.topic] = mcounts.get(channel.topic, 0) + 1
            if channel.topic == "/joint_states" and mfirst is None:
                mfirst = np.asarray(msg.position, dtype=float)
    assert mcounts == counts, "mcap_ros2 and rosbags disagree on the bag's messages"
    np.testing.assert_array_equal(mfirst, first["/joint_states"])


def _metadata(bag):
    import yaml

    with open(os.path.join(bag, "metadata.yaml"), encoding="utf-8") as fh:
        return yaml.safe_load(fh)["rosbag2_bagfile_information"]


def test_bag_log_time_is_sim_time_and_metadata_is_jazzys(graph_run):
    """``ros2 bag record --use-sim-time`` semantics: a message's log time is the recorder's sim time when
    it arrived — the state of step k is published just before the clock tick of step k, so its log time
    is t_k or t_(k−1); an answer to it races the tick of step k+1 (never wall time: the whole bag spans
    the run's sim duration). Metadata v9 as
    Jazzy writes it, with the publishers' offered QoS on every recorded topic."""
    out, _ = graph_run
    bag = str(out / "bag")
    _, _, _, _, logs = _rosbags_counts(bag)
    # What holds under any load: every log time is a sim time of this run (never wall time). How far a log time trails its header stamp is not asserted: the recorder's
    # /clock and each topic are separate DDS readers, so on a starved machine one queue is serviced ahead
    # of another (624 ms seen at load 12) — rosbag2's --use-sim-time receive time behaves the same.
    T_ns = int(round(DURATION * 1e9))
    for topic, pairs in logs.items():
        t_log = np.array([t for t, _ in pairs], dtype=np.int64)
        assert t_log.min() >= 0 and t_log.max() <= T_ns, f"{topic}: log time outside the run's sim time [0, {T_ns}] ns"
    meta = _metadata(bag)
    assert meta["version"] == 9 and meta["ros_distro"] == "jazzy" and meta["storage_identifier"] == "mcap"
    assert meta["duration"]["nanoseconds"] <= int(DURATION * 1e9), "the bag spans more than the run's sim time"
    for entry in meta["topics_with_message_count"]:
        tm = entry["topic_metadata"]
        if entry["message_count"] == 0:
            continue
        profiles = tm["offered_qos_profiles"]
        assert profiles, f"{tm['name']}: no offered QoS profile"
        for q in profiles:
            # DDS discovery does not carry history/depth: rosbag2 records "unknown", 0 from it too
            assert q["reliability"] in ("reliable", "best_effort") and q["history"] in ("keep_last", "keep_all", "unknown")
            assert q["durability"] in ("volatile", "transient_local") and q["depth"] >= 0
        assert tm["type_description_hash"].startswith("RIHS01_")
    cmd = [e for e in meta["topics_with_message_count"] if e["topic_metadata"]["name"] == "/effort_controller/commands"]
    assert cmd[0]["topic_metadata"]["offered_qos_profiles"][0]["reliability"] == "reliable"  # what ros2_control needs


def test_metrics_from_bag_equal_the_runs(graph_run, offline_run):
    from adbsmc_ros.report.bags import read_run
    from adbsmc_ros.core.scenarios import load_scenario

    out, result = graph_run
    settle = load_scenario("impact").settle_from
    written = json.loads((out / "metrics.json").read_text())
    assert len(written) == 1
    again = read_run(str(out / "bag")).metrics(settle)
    assert again == written[0], "metrics recomputed from the bag differ from metrics.json"
    assert again["controller"] == "adbsmc" and again["scenario"] == "impact"
    off = offline_run.metrics(settle)
    for part in ("whole", "settled"):
        for key in ("rmse", "mean_abs", "max_abs"):
            assert_allclose(again[part][key], off[part][key], rtol=0, atol=1e-12, err_msg=f"{part}.{key}")


# -- start-up validation ---------------------------------------------------------------------------

def _start_fails(tmp_path, module, params, must_name):
    with Graph(log_dir=tmp_path / "logs") as g:
        g.start_node("node", module, params=params)
        with pytest.raises(NodeFailed) as info:
            g.wait("node", timeout=60)
    assert info.value.returncode not in (0, None)
    text = g.nodes["node"].output()
    assert must_name in text, f"the error does not name {must_name!r}:\n{text}"
    return text


@pytest.mark.parametrize("module,params,name", [
    (CONTROLLER, {"controller": "pid"}, "controller"),
    (CONTROLLER, {"adbsmc.alpha": [-1.0] * 7}, "adbsmc.alpha"),
    (CONTROLLER, {"smooth_start_rate": 5000.0}, "smooth_start_rate"),
    (CONTROLLER, {"no_such_param": 1.0}, "no_such_param"),
    (INJECTOR, {"scenario": "earthquake"}, "scenario"),
    (INJECTOR, {"scenario": "impact", "impact_force": -1.0}, "impact_force"),
    (INJECTOR, {"target": "robot"}, "target"),
])
def test_invalid_parameters_stop_the_node(tmp_path, module, params, name):
    text = _start_fails(tmp_path, module, params, name)
    assert "invalid parameter" in text


# -- bad states get no command ---------------------------------------------------------------------

#: s: bounds every wait of the crafted-state test (a generous bound, never a window: each wait ends on its event)
EVENT_TIMEOUT = 120.0


@contextlib.contextmanager
def crafted_participant(g, on_command, command_depth=100):
    """An rclpy participant in this process on the graph's domain, localhost-only like the nodes:
    yields (node, executor, state publisher); ``on_command(msg)`` gets every command received."""
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray

    with g.participant("crafted_states") as (node, ex):
        node.create_subscription(Float64MultiArray, "/effort_controller/commands", on_command,
                                 QoSProfile(depth=command_depth, reliability=ReliabilityPolicy.RELIABLE))
        pub = node.create_publisher(JointState, "/joint_states",
                                    QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE))
        yield node, ex, pub


def _waiter(ex):
    """wait_until(what, done, every=None): spin ``ex`` until ``done()`` (calling ``every()`` between turns), failing
    after :data:`EVENT_TIMEOUT` with a message naming ``what``."""
    def wait_until(what, done, every=None):
        deadline = time.monotonic() + EVENT_TIMEOUT
        while not done():
            assert time.monotonic() < deadline, f"waited {EVENT_TIMEOUT:g} s for {what}"
            if every is not None:
                every()
            for _ in range(10):
                ex.spin_once(timeout_sec=0.01)
    return wait_until


def test_bad_states_get_no_command_and_recorder_closes_on_sigterm(tmp_path, monkeypatch):
    """Invalid and stale states get no command — judged by the controller's own rejection counts (its log) and
    by the order of its commands (one reliable writer delivers in order: once the answer to a later valid state
    is here, an answer to an earlier state can no longer come), never by a quiet window."""
    from rclpy.duration import Duration

    bag = tmp_path / "bag"
    with Graph(log_dir=tmp_path / "logs") as g:
        # the wall-clock watchdog (test_controller_safety.py) would ramp between the spaced states here
        # (command_depth: the recorder can still get a command resent after the next one, as in adbsmc run)
        g.start_node("controller", CONTROLLER, params={"max_state_age": 0.0, "warn_period": 0.0,
                                                       "watchdog_timeout": 0.0, "command_depth": 100}, expect_exit=False)
        g.start_node("recorder", RECORDER, expect_exit=False, params={
            "path": str(bag), "topics": "/joint_states,/effort_controller/commands"})
        g.wait_for_output("controller", "ready", timeout=EVENT_TIMEOUT)
        g.wait_for_output("recorder", "ready", timeout=EVENT_TIMEOUT)
        got = []
        ctrl = g.nodes["controller"]

        def rejected(kind, n):  # the controller's own count, from its log ("no command: … (n kind so far)")
            return f"({n} {kind} so far)" in ctrl.output()

        with crafted_participant(g, lambda m: got.append(int(m.layout.data_offset))) as (_node, ex, pub):
            wait_until = _waiter(ex)
            # the recorder must see our state publisher before the first state (volatile: no late joiners)
            g.wait_for_output("recorder", r"publisher matched on /joint_states", timeout=EVENT_TIMEOUT)
            # state 0 until the controller answers (discovery settles); its repeats are answered again (tag 0)
            wait_until("the controller's answer to a valid state 0", lambda: bool(got),
                       every=lambda: pub.publish(home_state(0)))
            got.clear()
            bad = [
                home_state(1, q=[float("nan")] + [0.0] * 6),                 # NaN
                home_state(2, n=6),                                           # wrong size
                home_state(3, names=[f"fer_joint{i}" for i in range(1, 8)]),  # wrong names
                home_state(4, names=PANDA[:6]),                               # a joint missing
            ]
            for i, msg in enumerate(bad, 1):  # one at a time: the controller's state queue is KEEP_LAST 1
                pub.publish(msg)
                wait_until(f"the controller's rejection of bad state {i} (its log: '({i} invalid so far)')",
                           lambda i=i: rejected("invalid", i))
            # valid: shuffled order with extra (finger) joints → answered; its answer comes after any answer to
            # the bad states would have
            names = PANDA[::-1] + ["panda_finger_joint1"]
            home = home_state(0).position.tolist()
            pub.publish(home_state(5, names=names, q=home[::-1] + [0.04]))
            wait_until("the answer to valid state 5", lambda: 5 in got)
            assert [t for t in got if t != 0] == [5], f"commands for invalid states, or 5 not once (tags {got})"
            # an older stamp → rejected as stale, then a newer valid one → answered, and nothing between
            pub.publish(home_state(2))
            wait_until("the controller's rejection of stale state 2 (its log: '(1 stale so far)')",
                       lambda: rejected("stale", 1))
            pub.publish(home_state(6))
            wait_until("the answer to valid state 6", lambda: 6 in got)
            assert [t for t in got if t != 0] == [5, 6], f"a stale state was answered: {got}"
            # the recorder has every state we sent before our writer goes (one that exits takes its unacked samples)
            assert pub.wait_for_all_acked(Duration(seconds=EVENT_TIMEOUT)), "the recorder never acknowledged our states"
        g.signal("recorder", signal.SIGTERM)
        assert g.wait("recorder", timeout=EVENT_TIMEOUT) == 0
    counts, _, tags, _, _ = _rosbags_counts(str(bag))
    assert tags["/effort_controller/commands"] == {0, 5, 6}
    assert counts["/joint_states"] >= 8  # state 0 (its repeats skipped), the 4 bad ones, 5, stale 2, 6


def test_report_on_a_minimal_bag(graph_run, tmp_path):
    """What `ros2 bag record /joint_states /adbsmc_controller/reference` gives is enough for `adbsmc report`."""
    from rosbags.rosbag2 import Reader, StoragePlugin, Writer

    from adbsmc_ros.cli import main as adbsmc

    out, result = graph_run
    small = tmp_path / "small_bag"
    keep = ("/joint_states", "/adbsmc_controller/reference")
    with Reader(str(out / "bag")) as r, Writer(str(small), version=9, storage_plugin=StoragePlugin.MCAP) as w:
        conns = {c.topic: w.add_connection(c.topic, c.msgtype, msgdef=c.msgdef.data, rihs01=c.digest)
                 for c in r.connections if c.topic in keep}
        for c, t, raw in r.messages(connections=[c for c in r.connections if c.topic in keep]):
            w.write(conns[c.topic], t, raw)
    rep = tmp_path / "report"
    assert adbsmc(["report", str(small), "--out", str(rep), "--settle-from", "1.0", "--joints", "1,2",
                   "--controller", "adbsmc", "--scenario", "impact", "--no-plots"]) == 0
    m = json.loads((rep / "metrics.json").read_text())[0]
    assert m == result.metrics(1.0, joints=[0, 1])
    assert m["joints"] == ["panda_joint1", "panda_joint2"]
