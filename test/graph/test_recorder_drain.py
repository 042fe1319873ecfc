"""The recorder's drain ends when the run's own topics have gone quiet, not on the first quiet moment of
any topic (issue 16, item 2) — judged by what the drain took and what the bag lacks, never by wall time.

A talker process publishes N stamped states (RELIABLE, a writer history deep enough for all of them)
while the recorder is frozen (SIGSTOP), then keeps publishing /diagnostics at 10 Hz — a status
heartbeat, as the controller's is after a run. The recorder is asked to stop while frozen and thawed: its
drain must take all N states (the bag lacks none) and end on its own ("quiet") although /diagnostics
never stops — not on ``drain_timeout`` (set far above any wait here, so that a drain held open by the
heartbeat would show as "timeout").

Every step of these tests waits for the event that proves what it needs — a node's own line ("matched",
"published", "acked"; the recorder's "publisher matched on" / "no publisher left on", its readers' own
matching) — and every verdict is the recorder's report (``adbsmc.drain``: counts, why it ended, which topics
held the last step) and the step tags in the bag. The waits' timeouts only bound them.
"""
from __future__ import annotations

import json
import signal
import sys

import pytest

from adbsmc_ros.graph.supervisor import Graph
from helpers.constants import START_TIMEOUT

N = 1000  # states published while the recorder is frozen (1 s of a 1 kHz run): more than its queue holds
DRAIN_TIMEOUT = 60.0  # s: far above the drain's real length; reaching it is the failure being tested

TALKER = r'''
import os, sys, time
import rclpy
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from sensor_msgs.msg import JointState
n, go = int(sys.argv[1]), sys.argv[2]
rclpy.init()
node = rclpy.create_node("drain_talker")
rel = lambda depth: QoSProfile(depth=depth, reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST)
pub = node.create_publisher(JointState, "/joint_states", rel(n))  # keeps every sample for a late reader
diag = node.create_publisher(DiagnosticArray, "/diagnostics", rel(10))
while pub.get_subscription_count() == 0 or diag.get_subscription_count() == 0:
    rclpy.spin_once(node, timeout_sec=0.05)
print("matched", flush=True)
while not os.path.exists(go):
    time.sleep(0.02)
msg = JointState(name=[f"j{i}" for i in range(7)], position=[0.0] * 7, velocity=[0.0] * 7, effort=[0.0] * 7)
for k in range(n):
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(k * 1_000_000, 1_000_000_000)
    msg.position[0] = float(k)
    pub.publish(msg)
print("published", n, flush=True)
status = DiagnosticArray(status=[DiagnosticStatus(name="drain_talker: heartbeat", message="alive")])
while True:  # a status heartbeat that never stops (until the test stops this process)
    diag.publish(status)
    rclpy.spin_once(node, timeout_sec=0.1)
'''


def test_drain_takes_the_runs_topics_and_ends_while_a_heartbeat_goes_on(tmp_path):
    from adbsmc_ros.report.bags import read_topics

    bag = tmp_path / "bag"
    go = tmp_path / "go"
    with Graph(log_dir=tmp_path / "logs") as g:
        g.start_node("recorder", "adbsmc_ros.nodes.recorder_node", expect_exit=False, params={
            "path": str(bag), "topics": "/joint_states,/diagnostics", "drain_timeout": DRAIN_TIMEOUT})
        g.wait_for_output("recorder", r"ready: recording", timeout=START_TIMEOUT)
        g.start("talker", [sys.executable, "-c", TALKER, str(N), str(go)], expect_exit=False)
        g.wait_for_output("talker", r"matched", timeout=START_TIMEOUT)
        g.wait_for_output("recorder", r"publisher matched on /joint_states\n", timeout=START_TIMEOUT)
        g.signal("recorder", signal.SIGSTOP)
        go.write_text("")
        g.wait_for_output("talker", r"published", timeout=START_TIMEOUT)
        # the stop is asked while the recorder is frozen (SIGINT stays pending) and comes with the thaw: its loop
        # sees it before another take, so every state is the drain's to take — by order, not by how fast we are
        g.signal("recorder", signal.SIGINT)
        g.signal("recorder", signal.SIGCONT)
        assert g.stop("recorder", timeout=DRAIN_TIMEOUT + 30) == 0
        log = g.nodes["recorder"].output()
        assert g.nodes["talker"].running(), "the heartbeat must still be going while the recorder drains"
    states = read_topics(str(bag), ["/joint_states"])["/joint_states"]
    # nothing dropped: every state the talker published is in the bag, each once, in order
    assert [int(m.position[0]) for m in states] == list(range(N))
    import yaml

    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    report = json.loads(meta["custom_data"]["adbsmc.drain"])
    # what the drain took: every state (none came before the freeze; the loop takes nothing once the stop is
    # asked), and it ended on its own
    assert report["before"]["/joint_states"] + report["taken"]["/joint_states"] == N, report
    assert report["taken"]["/joint_states"] > N // 2, report
    assert report["reason"] == "quiet", report
    assert "/diagnostics" in report["ignored"]
    assert "drain: took" in log and "ended: every run topic quiet" in log


STEPPED = r'''
import os, sys, time
import rclpy
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension
role, n, go = sys.argv[1], int(sys.argv[2]), sys.argv[3]
rclpy.init()
node = rclpy.create_node("stepped_" + role)
rel = QoSProfile(depth=max(n, 1), reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST)
if role == "bridge":
    pubs = [node.create_publisher(JointState, "/joint_states", rel)]
else:
    pubs = [node.create_publisher(JointState, "/adbsmc_controller/reference", rel),
            node.create_publisher(Float64MultiArray, "/effort_controller/commands", rel)]
while any(p.get_subscription_count() == 0 for p in pubs):
    rclpy.spin_once(node, timeout_sec=0.05)
print("matched", flush=True)
while not os.path.exists(go):
    time.sleep(0.02)
state = JointState(name=[f"j{i}" for i in range(7)], position=[0.0] * 7, velocity=[0.0] * 7, effort=[0.0] * 7)
cmd = Float64MultiArray(data=[0.0] * 7)
cmd.layout.dim = [MultiArrayDimension(label="step", size=7, stride=7)]
for k in range(n):
    state.header.stamp.sec, state.header.stamp.nanosec = divmod(k * 1_000_000, 1_000_000_000)
    state.position[0] = float(k)
    pubs[0].publish(state)
    if role != "bridge":
        cmd.layout.data_offset = k
        cmd.data[0] = float(k)
        pubs[1].publish(cmd)
print("published", n, flush=True)
# every sample in the recorder's reader before anything else happens (a writer that exits takes its unacknowledged
# samples with it; the controller's, acknowledged, make the drain's verdict one of what the recorder holds)
from rclpy.duration import Duration
if not all(p.wait_for_all_acked(Duration(seconds=120)) for p in pubs):
    print("not acknowledged by the recorder within 120 s", flush=True)
    sys.exit(1)
print("acked", flush=True)
while role != "bridge":  # the controller lives on after the run (as in adbsmc run, stopped after the recorder)
    rclpy.spin_once(node, timeout_sec=0.1)
'''


TOPICS = ("/joint_states", "/adbsmc_controller/reference", "/effort_controller/commands")


@pytest.mark.parametrize("answered", ["every step", "all but the last"])
def test_drain_ends_at_the_last_step_while_the_controller_lives(tmp_path, answered):
    """The bridge (the steps' publisher) is gone; the controller still runs, so its topics can only be judged
    by what they hold: with the reference and the commands of every step the drain ends without waiting
    ``drain_quiet`` (listed in ``complete_at_last_step``); without the last step's it waits (not listed). The
    bag holds everything either way."""
    from adbsmc_ros.report.bags import read_topics

    bag = tmp_path / "bag"
    go = tmp_path / "go"
    n_ctrl = N if answered == "every step" else N - 1
    with Graph(log_dir=tmp_path / "logs") as g:
        g.start_node("recorder", "adbsmc_ros.nodes.recorder_node", expect_exit=False, params={
            "path": str(bag), "topics": ",".join(TOPICS), "drain_timeout": DRAIN_TIMEOUT})
        g.wait_for_output("recorder", r"ready: recording", timeout=START_TIMEOUT)
        g.start("bridge", [sys.executable, "-c", STEPPED, "bridge", str(N), str(go)], expect_exit=True)
        g.start("controller", [sys.executable, "-c", STEPPED, "controller", str(n_ctrl), str(go)], expect_exit=False)
        for key in ("bridge", "controller"):
            g.wait_for_output(key, r"matched", timeout=START_TIMEOUT)
        # matched on both sides: the writers see the recorder, and the recorder's readers see the writers (a sample
        # sent before the reader matched its writer is never delivered: a volatile reader does not ask for it)
        for topic in TOPICS:
            g.wait_for_output("recorder", f"publisher matched on {topic}\n", timeout=START_TIMEOUT)
        go.write_text("")
        for key in ("bridge", "controller"):
            g.wait_for_output(key, r"acked", timeout=START_TIMEOUT)  # every sample is in the recorder's reader
        g.wait("bridge", timeout=START_TIMEOUT)
        # the steps' publisher is gone as the recorder's reader sees it: the drain can judge by the last step at once
        g.wait_for_output("recorder", r"no publisher left on /joint_states\n", timeout=START_TIMEOUT)
        assert g.stop("recorder", timeout=DRAIN_TIMEOUT + 30) == 0
        assert g.nodes["controller"].running()
    topics = read_topics(str(bag), list(TOPICS))
    assert [int(m.position[0]) for m in topics["/joint_states"]] == list(range(N))
    assert [int(m.position[0]) for m in topics["/adbsmc_controller/reference"]] == list(range(n_ctrl))
    assert [int(m.data[0]) for m in topics["/effort_controller/commands"]] == list(range(n_ctrl))
    import yaml

    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    report = json.loads(meta["custom_data"]["adbsmc.drain"])
    assert report["reason"] == "quiet", report
    assert "/joint_states" in report["publishers_gone"], report
    want = ["/adbsmc_controller/reference", "/effort_controller/commands"] if n_ctrl == N else []
    assert report["complete_at_last_step"] == want, report
    assert json.loads(meta["custom_data"]["adbsmc.lost"])["lost_total"] == 0
