"""``read_topics(..., in_place=True)`` (what ``read_run`` uses) gives the same fields as rosbags' decoder,
message by message, also when a topic's layout changes mid-bag (other joint names, other array sizes, a
frame_id, another Float64MultiArray layout): those fall back to rosbags and are learned in turn.

The bag is written with rosbags' own Writer and serializer (MCAP), an independent producer of the bytes.
"""
from __future__ import annotations

import os

import numpy as np
import pytest

from adbsmc_ros.report.bags import read_topics
from helpers.paths import DATA
from adbsmc_ros.core.models import PANDA_ARM_JOINTS

JS, FA = "sensor_msgs/msg/JointState", "std_msgs/msg/Float64MultiArray"


def _write_bag(path):
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_JAZZY)
    T = ts.types
    rng = np.random.default_rng(4)

    def joint_state(k, names, frame="", sizes=None):
        n = len(names)
        sizes = sizes or (n, n, n)
        stamp = T["builtin_interfaces/msg/Time"](sec=k // 1000, nanosec=(k % 1000) * 1_000_000)
        return T[JS](header=T["std_msgs/msg/Header"](stamp=stamp, frame_id=frame), name=list(names),
                     position=rng.normal(size=sizes[0]), velocity=rng.normal(size=sizes[1]),
                     effort=rng.normal(size=sizes[2]))

    def multi_array(k, dims, n):
        dim = [T["std_msgs/msg/MultiArrayDimension"](label=lab, size=s, stride=st) for lab, s, st in dims]
        return T[FA](layout=T["std_msgs/msg/MultiArrayLayout"](dim=dim, data_offset=k), data=rng.normal(size=n))

    arm = list(PANDA_ARM_JOINTS)
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        cs = w.add_connection("/joint_states", JS, typestore=ts)
        cc = w.add_connection("/commands", FA, typestore=ts)
        for k in range(300):
            if k < 100:
                msg = joint_state(k, arm)
            elif k < 150:
                msg = joint_state(k, ["a", "bb", "ccc"])  # other names (and count)
            elif k < 200:
                msg = joint_state(k, arm, sizes=(7, 7, 0))  # no effort
            elif k < 250:
                msg = joint_state(k, arm, frame="base")  # a frame_id
            else:
                msg = joint_state(k, arm)  # the first layout again
            w.write(cs, k * 1_000_000, ts.serialize_cdr(msg, JS))
            dims = [("step", 7, 7)] if k % 3 else [("step", 7, 7), ("wrench", 1, 1)]
            w.write(cc, k * 1_000_000, ts.serialize_cdr(multi_array(k, dims, 7 if k < 280 else 5), FA))


def test_in_place_equals_rosbags_message_by_message(tmp_path):
    bag = tmp_path / "bag"
    _write_bag(bag)
    topics = ["/joint_states", "/commands"]
    fast = read_topics(str(bag), topics, in_place=True)
    slow = read_topics(str(bag), topics)
    assert [len(fast[t]) for t in topics] == [len(slow[t]) for t in topics] == [300, 300]
    for a, b in zip(fast["/joint_states"], slow["/joint_states"]):
        assert (a.header.stamp.sec, a.header.stamp.nanosec) == (b.header.stamp.sec, b.header.stamp.nanosec)
        assert a.header.frame_id == b.header.frame_id and list(a.name) == list(b.name)
        for f in ("position", "velocity", "effort"):
            np.testing.assert_array_equal(np.asarray(getattr(a, f)), np.asarray(getattr(b, f)))
    for a, b in zip(fast["/commands"], slow["/commands"]):
        assert a.layout.data_offset == b.layout.data_offset
        assert [(d.label, d.size, d.stride) for d in a.layout.dim] == [(d.label, d.size, d.stride) for d in b.layout.dim]
        np.testing.assert_array_equal(np.asarray(a.data), np.asarray(b.data))
    # most were read in place: only the first message of each layout went through rosbags
    kinds = {type(m).__name__ for m in fast["/joint_states"]}
    assert "JointStateView" in kinds
    decoded = sum(type(m).__name__ != "JointStateView" for m in fast["/joint_states"])
    assert decoded == 4, decoded  # four layouts (the fifth span repeats the first)
    decoded = sum(type(m).__name__ != "Float64MultiArrayView" for m in fast["/commands"])
    assert decoded == 4, decoded  # 1 or 2 dims, 7 or 5 values


def test_in_place_arrays_are_read_only(tmp_path):
    """The in-place arrays are views on the bag's bytes and refuse writes (read_run only reads them)."""
    bag = tmp_path / "bag"
    _write_bag(bag)
    msg = read_topics(str(bag), ["/joint_states"], in_place=True)["/joint_states"][5]
    assert type(msg).__name__ == "JointStateView"
    with pytest.raises(ValueError):
        msg.position[0] = 1.0


@pytest.mark.parametrize("in_place", [False, True])
def test_topics_the_bag_lacks_give_nothing(in_place):
    """Asked only for topics the bag does not hold, read_topics returns {} (rosbags reads every connection when
    given none: the report of two golden bags asked for their absent extra topics and failed on that)."""
    from adbsmc_ros.report.bags import read_topics

    bag = os.path.join(DATA, "golden", "adbsmc_impact", "bag")
    assert read_topics(bag, ["/no_such_topic"], in_place=in_place) == {}
    assert read_topics(bag, [], in_place=in_place) == {}
    got = read_topics(bag, ["/joint_states", "/no_such_topic"], in_place=in_place)
    assert set(got) == {"/joint_states"} and len(got["/joint_states"]) > 0
