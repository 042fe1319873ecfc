"""The golden set replayed open loop through a fresh controller node (adbsmc replay), and the sensitivity of both checks (the closed-loop check and the set itself: test/unit/commands/test_golden.py; docs/testing.md §3-5)."""
from __future__ import annotations

import os
import shutil

import numpy as np
import pytest

from adbsmc_ros.regression import golden
from adbsmc_ros.regression.replay import TAU_TOL, replay_bag


BAGS = golden.golden_bags()


NAMES = [os.path.basename(os.path.dirname(b)) for b in BAGS]


PREFIX = 300  # states replayed per bag in make test (0.3 s: smooth start, first answers of each law)


PERTURB_STEP = 250  # the step whose recorded command / state the sensitivity tests move


@pytest.mark.parametrize("bag", BAGS, ids=NAMES)
def test_replay_prefix_of_every_golden_bag(bag):
    res = replay_bag(bag, max_states=PREFIX, log=None)
    assert res.compared == PREFIX and res.missing == 0, res.text
    assert res.ok, res.text


def test_replay_adbsmc_joint_step_in_full():
    bag = [b for b in BAGS if b.endswith(os.path.join("adbsmc_joint_step", "bag"))][0]
    res = replay_bag(bag, log=None)
    assert res.compared == res.states_fed == 3300 and res.ok, res.text


def _copy_with(src_bag: str, dst_root, topic: str, k: int, change) -> str:
    """A copy of a golden folder whose bag has message k (after repeats) of ``topic`` changed by ``change(msg)``."""
    from rosbags.rosbag2 import Reader, StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_JAZZY)
    folder = os.path.join(str(dst_root), os.path.basename(os.path.dirname(src_bag)))
    os.makedirs(folder)
    for f in ("provenance.json", "run.json", "metrics.json"):
        shutil.copy(os.path.join(os.path.dirname(src_bag), f), folder)
    dst = os.path.join(folder, "bag")
    seen = 0
    with Reader(src_bag) as r, Writer(dst, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        conns = {c.id: w.add_connection(c.topic, c.msgtype, msgdef=c.msgdef.data, rihs01=c.digest,
                                        offered_qos_profiles=c.ext.offered_qos_profiles) for c in r.connections}
        for c, t, raw in r.messages():
            if c.topic == topic:
                if seen == k:
                    msg = ts.deserialize_cdr(raw, c.msgtype)
                    change(msg)
                    raw = ts.serialize_cdr(msg, c.msgtype)
                seen += 1
            w.write(conns[c.id], t, raw)
    return dst


def _bump(field, i, by):
    def change(msg):
        a = np.array(getattr(msg, field), dtype=float)
        a[i] += by
        setattr(msg, field, a)
    return change


@pytest.fixture(scope="module")
def adbsmc_bag():
    return [b for b in BAGS if b.endswith(os.path.join("adbsmc_joint_step", "bag"))][0]


def test_a_command_moved_by_1e3_Nm_fails_both_checks(adbsmc_bag, tmp_path, capsys):
    bag = _copy_with(adbsmc_bag, tmp_path, "/effort_controller/commands", PERTURB_STEP, _bump("data", 0, 1e-3))
    assert golden.check([bag]) == 1
    assert "REGRESSION" in capsys.readouterr().out
    res = replay_bag(bag, max_states=PERTURB_STEP + 1, log=None)
    assert not res.ok and abs(res.max_dev[0] - 1e-3) < 1e-9 and res.worst_step[0] == PERTURB_STEP, res.text


def test_a_state_moved_by_1e6_rad_fails_both_checks(adbsmc_bag, tmp_path):
    bag = _copy_with(adbsmc_bag, tmp_path, "/joint_states", PERTURB_STEP, _bump("position", 0, 1e-6))
    assert golden.check([bag]) == 1
    res = replay_bag(bag, max_states=PERTURB_STEP + 1, log=None)
    assert not res.ok and res.worst_step[0] == PERTURB_STEP and res.max_dev.max() > 10 * TAU_TOL, res.text


def _config_with(tmp_path, old: str, new: str) -> str:
    from adbsmc_ros.core.params import config_path

    text = open(config_path("panda"), encoding="utf-8").read()
    assert text.count(old) == 1, old
    path = tmp_path / "panda_changed.yaml"
    path.write_text(text.replace(old, new), encoding="utf-8")
    return str(path)


@pytest.mark.parametrize("old,new", [
    ("      c: [10.0, 5.0, 5.0, 5.0, 5.0, 5.0, 5.0]\n      k: 0.03", "      c: [10.5, 5.0, 5.0, 5.0, 5.0, 5.0, 5.0]\n      k: 0.03"),
    ("      epsilon: [18.0, 20.0, 22.0]", "      epsilon: [18.0, 20.0, 23.0]"),
], ids=["c1_10_to_10.5", "eps2_22_to_23"])
def test_a_gain_change_fails_both_checks(adbsmc_bag, tmp_path, old, new):
    cfg = _config_with(tmp_path, old, new)
    assert golden.check([adbsmc_bag], config=cfg) == 1
    res = replay_bag(adbsmc_bag, config=cfg, max_states=PREFIX, log=None)
    assert res.compared == PREFIX and res.missing == 0, res.text  # answered, but differently
    assert res.max_dev.max() > 10 * TAU_TOL, res.text


def test_replay_a_robot_like_bag(adbsmc_bag, tmp_path):
    """What `ros2 bag record` gives on the robot (docs/hardware.md): states on /franka/joint_states named
    fer_joint1..7 and stamped in wall time, no /clock, the controller's reference naming the joints (the
    replay reads only its names), its
    commands tagged round(stamp / dt). Built from a golden bag by renaming and shifting the stamps by a
    wall-clock epoch: the controller's time is stamp − first stamp, so the replay must still answer with
    the recorded commands exactly as a replay of the golden bag itself does, bit for bit."""
    from rosbags.rosbag2 import Reader, StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_JAZZY)
    epoch = 1_797_000_000_123_000_000  # ns, a wall time (and a whole number of control periods)
    fer = [f"fer_joint{i}" for i in range(1, 8)]
    dst = str(tmp_path / "robot_bag")
    JS, FA = "sensor_msgs/msg/JointState", "std_msgs/msg/Float64MultiArray"
    with Reader(adbsmc_bag) as r, Writer(dst, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        c_state = w.add_connection("/franka/joint_states", JS, typestore=ts)
        c_ref = w.add_connection("/adbsmc_controller/reference", JS, typestore=ts)
        c_cmd = w.add_connection("/effort_controller/commands", FA, typestore=ts)
        for c, t, raw in r.messages():
            msg = ts.deserialize_cdr(raw, c.msgtype)
            if c.topic == "/joint_states":
                stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec + epoch
                msg.header.stamp.sec, msg.header.stamp.nanosec = stamp // 1_000_000_000, stamp % 1_000_000_000
                msg.name = fer
                w.write(c_state, t + epoch, ts.serialize_cdr(msg, JS))
                ref = ts.types[JS](header=msg.header, name=fer, position=msg.position, velocity=msg.velocity,
                                   effort=np.zeros(7))
                w.write(c_ref, t + epoch, ts.serialize_cdr(ref, JS))
            else:
                msg.layout.data_offset = (msg.layout.data_offset + epoch // 1_000_000) & 0xFFFFFFFF
                w.write(c_cmd, t + epoch, ts.serialize_cdr(msg, FA))
    res = replay_bag(dst, controller="adbsmc", state_topic="/franka/joint_states", max_states=PREFIX, log=None)
    assert res.joint_names == fer and res.compared == PREFIX and res.missing == 0, res.text
    # bit for bit the replay of the golden bag itself: renaming, the wall epoch and the missing /clock
    # change no command (the golden bag's own last-bit deviation from today's code, when the code's
    # floating-point order changed since it was recorded, is the golden check's business, not this test's)
    plain = replay_bag(adbsmc_bag, controller="adbsmc", max_states=PREFIX, log=None)
    assert plain.compared == PREFIX and plain.ok, plain.text
    np.testing.assert_array_equal(res.max_dev, plain.max_dev, err_msg=res.text)
    hit = plain.max_dev > 0.0  # (a joint without deviation has no worst step)
    np.testing.assert_array_equal(res.worst_step[hit], (plain.worst_step[hit] + epoch // 1_000_000) & 0xFFFFFFFF)
