"""The bag recorder's batches on the wire: reception order, log times, overflow counted; a depth too small for the take period stops the node (the writer's bytes: test/unit/nodes/test_recorder_batch.py)."""
from __future__ import annotations

import json
import sys

import pytest

from adbsmc_ros.graph.supervisor import Graph, NodeFailed
from helpers.constants import START_TIMEOUT


DEPTH = 50  # the smallest depth the check admits at take_period 0.005 (1 kHz × 0.005 s × 10)


EXTRA = 250  # published beyond the depth between two takes: lost, and counted


SCRIPT = r'''
import json, sys
import rclpy
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from adbsmc_ros.nodes import recorder_node as rn

bag, depth, extra = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
rclpy.init(args=["x", "--ros-args", "-p", f"path:={bag}", "-p", f"depth:={depth}", "-p", "take_period:=0.005",
                 "-p", "use_sim_time:=true", "-p", "topics:=/joint_states,/clock"])
rec = rn.Recorder()
node = rclpy.create_node("batch_talker")
rel = QoSProfile(depth=10 * depth + extra, reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST)
states = node.create_publisher(JointState, "/joint_states", rel)
clock = node.create_publisher(Clock, "/clock", rel)
for sub, _, _ in rec.subs.values():
    while sub.get_publisher_count() == 0:
        rclpy.spin_once(node, timeout_sec=0.01)

def state(k):
    msg = JointState(name=["j0"], position=[float(k)], velocity=[0.0], effort=[0.0])
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(k * 1_000_000, 1_000_000_000)
    return msg

def tick(k):
    msg = Clock()
    msg.clock.sec, msg.clock.nanosec = divmod(k * 1_000_000, 1_000_000_000)
    return msg

# 1. order and log time: tick k, state k, state k + 1000 (a second state between two ticks), k = 1..20
for k in range(1, 21):
    clock.publish(tick(k)); states.publish(state(k)); states.publish(state(k + 1000))
first = rec.take(final=True)
# 2. overflow: depth + extra states between two takes (the history keeps the newest depth)
for k in range(2000, 2000 + depth + extra):
    states.publish(state(k))
second = rec.take(final=True)
print(json.dumps({"first": first, "second": second, "lost": rec.lost_report()}), flush=True)
rn._finish(rec)
node.destroy_node(); rec.node.destroy_node(); rclpy.shutdown()
'''


def _run(tmp_path):
    bag = tmp_path / "bag"
    with Graph(log_dir=tmp_path / "logs") as g:
        g.start("batch", [sys.executable, "-c", SCRIPT, str(bag), str(DEPTH), str(EXTRA)])
        assert g.wait("batch", timeout=START_TIMEOUT) == 0, g.nodes["batch"].tail()
        out = g.nodes["batch"].output()
    line = next(ln for ln in out.splitlines() if ln.startswith("{"))
    return bag, json.loads(line), out


def test_batches_keep_reception_order_log_time_and_count_what_overflowed(tmp_path):
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_typestore

    import yaml

    bag, res, out = _run(tmp_path)
    ts = get_typestore(Stores.ROS2_JAZZY)
    seq = []  # (topic, value, log time ns) in bag order
    with Reader(str(bag)) as reader:
        for conn, t, raw in reader.messages():
            msg = ts.deserialize_cdr(raw, conn.msgtype)
            if conn.topic == "/clock":
                seq.append(("clock", msg.clock.sec * 1_000_000_000 + msg.clock.nanosec, t))
            else:
                seq.append(("state", int(msg.position[0]), t))
    first = [s for s in seq if s[0] == "clock" or s[1] < 2000]
    expect = []
    for k in range(1, 21):
        expect += [("clock", k * 1_000_000, k * 1_000_000), ("state", k, k * 1_000_000), ("state", k + 1000, k * 1_000_000)]
    assert first == expect  # publication order across the two topics, each logged at the last tick before it
    assert res["first"] == 60
    # overflow: the newest DEPTH of the DEPTH + EXTRA states are in the bag, the rest counted lost — exactly
    burst = [s[1] for s in seq if s[0] == "state" and s[1] >= 2000]
    assert burst == list(range(2000 + EXTRA, 2000 + EXTRA + DEPTH))
    assert res["lost"]["lost"]["/joint_states"] == EXTRA and res["lost"]["lost"]["/clock"] == 0
    assert res["lost"]["lost_total"] == EXTRA and res["lost"]["unchecked"] == []
    assert res["lost"]["queue_full_takes"] == {"/joint_states": 1}
    assert res["lost"]["last_stamp_s"] == {"/clock": pytest.approx(0.020, abs=1e-12),
                                           "/joint_states": pytest.approx((2000 + EXTRA + DEPTH - 1) * 1e-3, abs=1e-12)}
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert json.loads(meta["custom_data"]["adbsmc.lost"])["lost_total"] == EXTRA
    assert f"lost {EXTRA} (publication sequence gaps): /joint_states {EXTRA}" in out


def test_a_depth_too_small_for_the_take_period_stops_the_node(tmp_path):
    with Graph(log_dir=tmp_path / "logs") as g:
        g.start_node("recorder", "adbsmc_ros.nodes.recorder_node", expect_exit=True,
                     params={"path": str(tmp_path / "bag"), "depth": 199, "take_period": 0.02})
        with pytest.raises(NodeFailed) as failed:
            g.wait("recorder", timeout=START_TIMEOUT)
        assert failed.value.returncode == 2
        text = g.nodes["recorder"].output()
    assert "invalid parameter" in text and "'depth' = 199" in text and "need ≥ 200" in text
    assert not (tmp_path / "bag").exists()
