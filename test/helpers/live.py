"""What the live-view tests share: the bags they serve and an independent reader of what a bag holds."""
from __future__ import annotations

import functools
import os

import numpy as np

from helpers.paths import DATA

BAG = os.path.join(DATA, "report", "adbsmc_impact", "bag")
GOLDEN = os.path.join(DATA, "golden", "adbsmc_joint_step", "bag")


def bag_states(bag):
    """{stamp_ns: (name, position, velocity)} and the raw CDR of /joint_states, via the mcap library."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    values, raw = {}, []
    path = os.path.join(bag, next(f for f in os.listdir(bag) if f.endswith(".mcap")))
    with open(path, "rb") as fh:
        for _s, _ch, msg, m in make_reader(fh, decoder_factories=[DecoderFactory()]).iter_decoded_messages(
                topics=["/joint_states"]):
            st = m.header.stamp.sec * 10**9 + m.header.stamp.nanosec
            if st not in values:
                values[st] = (tuple(m.name), np.array(m.position), np.array(m.velocity))
                raw.append((st, bytes(msg.data)))
    return values, raw


@functools.lru_cache(maxsize=1)
def typestore():
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_JAZZY)


def decode(payload):
    return typestore().deserialize_cdr(payload, "sensor_msgs/msg/JointState")


def check_equal(received, expected):
    for log_time, payload in received:
        m = decode(payload)
        st = m.header.stamp.sec * 10**9 + m.header.stamp.nanosec
        assert st in expected, f"a state with a stamp the bag does not have: {st}"
        name, q, dq = expected[st]
        assert tuple(m.name) == name
        np.testing.assert_array_equal(m.position, q, err_msg=f"q at {st} ns")
        np.testing.assert_array_equal(m.velocity, dq, err_msg=f"dq at {st} ns")
        assert log_time == st, "logged at the header stamp"


def message_count(bag, topics):
    from rosbags.rosbag2 import Reader

    with Reader(bag) as reader:
        return sum(c.msgcount for c in reader.connections if c.topic in topics)
