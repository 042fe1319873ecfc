"""The prepared CDR buffers of adbsmc_ros/ros/cdr.py against rclpy's own (de)serializer.

* what a codec publishes is, byte for byte, what ``rclpy.serialization.serialize_message`` writes for the
  same message — outside the alignment padding, which rclpy leaves unwritten (it differs run to run);
  that those bytes are padding is rclpy's word, not the codec's: garbage written there decodes to the
  same message with ``deserialize_message``;
* what a reader gets from a buffer rclpy wrote (garbage padding included) is the message
  ``deserialize_message`` decodes, value for value and bit for bit (±0.0, ±inf, NaN payloads,
  subnormals), at the expected layout and at every other (other names, order, sizes, frame_id,
  labels: the full decoder, then the learned layout); a damaged buffer is never read as a wrong message;
* rclpy's ``Publisher.publish`` takes the bytes, a ``raw=True`` subscription delivers them unchanged,
  an ordinary one decodes them.

Hypothesis draws the values, names (any length, so that the padding changes), orders and sizes.
"""
from __future__ import annotations

import math
import struct

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from adbsmc_ros.ros import cdr

pytest.importorskip("rclpy")
from rclpy.serialization import deserialize_message, serialize_message  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from std_msgs.msg import Float64MultiArray, MultiArrayDimension  # noqa: E402
from adbsmc_ros.core.models import PANDA_ARM_JOINTS
from helpers import msgs

PROFILE = settings(max_examples=80, deadline=None, derandomize=True,
                   suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
PANDA = list(PANDA_ARM_JOINTS)
MATCH_TIMEOUT = 120.0  # s: bounds the waits for matching and delivery (a loaded 2-core machine); never a verdict


def _from_bits(u: int) -> float:
    return struct.unpack("<d", struct.pack("<Q", u))[0]


SPECIAL = [0.0, -0.0, math.inf, -math.inf, 5e-324, -5e-324, 2.225073858507201e-308, 1.7976931348623157e308,
           _from_bits(0x7FF8000000000001), _from_bits(0xFFF0000000000ABC), _from_bits(0x7FF4000000000000)]
#: any float64 bit pattern (NaN payloads, signalling NaNs, subnormals), the special values, ordinary floats
f64 = st.one_of(st.sampled_from(SPECIAL), st.integers(0, 2**64 - 1).map(_from_bits),
                st.floats(allow_nan=True, allow_infinity=True, allow_subnormal=True))
text = st.text(st.characters(blacklist_categories=("Cs",), blacklist_characters="\x00"), max_size=24)
stamp_ns = st.integers(0, (2**31 - 1) * 1_000_000_000 + 999_999_999)


def bits(a) -> bytes:
    return np.asarray(a, dtype=np.float64).tobytes()


def joint_state(names, frame_id, t_ns, pos, vel, eff) -> JointState:
    return msgs.joint_state(names, t_ns, pos, vel, eff, frame_id=frame_id)


def multi_array(dims, offset, data) -> Float64MultiArray:
    m = Float64MultiArray()
    m.layout.dim = [MultiArrayDimension(label=lab, size=size, stride=stride) for lab, size, stride in dims]
    m.layout.data_offset = offset
    m.data = list(data)
    return m


def same_joint_state(got, want: JointState) -> None:
    assert (got.header.stamp.sec, got.header.stamp.nanosec) == (want.header.stamp.sec, want.header.stamp.nanosec)
    assert got.header.frame_id == want.header.frame_id
    assert list(got.name) == list(want.name)
    for f in ("position", "velocity", "effort"):
        assert bits(getattr(got, f)) == bits(getattr(want, f)), f


def same_multi_array(got, want: Float64MultiArray) -> None:
    assert [(d.label, d.size, d.stride) for d in got.layout.dim] == [(d.label, d.size, d.stride) for d in want.layout.dim]
    assert got.layout.data_offset == want.layout.data_offset
    assert bits(got.data) == bits(want.data)


def check_against_rclpy(codec, ours: bytes, msg, msg_type, same, rng_bytes: bytes) -> None:
    """Ours and rclpy's buffer of ``msg``: equal outside the codec's padding (zero in ours); garbage in
    that padding — and in the slack serialize_message reserves after an empty float64 array — is
    ignored by rclpy's decoder and by the codec's parser."""
    theirs = serialize_message(msg)
    assert len(ours) == codec.size and len(theirs) == codec.reserved_size >= codec.size
    differ = [i for i in range(len(ours)) if ours[i] != theirs[i]]
    assert set(differ) <= set(codec.padding), f"bytes differ outside the padding at {differ}"
    assert all(ours[i] == 0 for i in codec.padding)
    same(deserialize_message(ours, msg_type), msg)  # the written length is enough (DDS carries no more)
    garbled = bytearray(theirs)
    for j, i in enumerate(list(codec.padding) + list(range(codec.size, codec.reserved_size))):
        garbled[i] = rng_bytes[j % len(rng_bytes)] if rng_bytes else 0xA5
    garbled = bytes(garbled)
    same(deserialize_message(garbled, msg_type), msg)  # rclpy's word: those bytes are padding and slack
    for raw in (ours, theirs, garbled, garbled[:codec.size]):
        same(codec.parse(raw), msg)


# -- JointState -------------------------------------------------------------------------------------------

@PROFILE
@given(data=st.data(), names=st.lists(text, max_size=12), frame_id=text, t_ns=stamp_ns,
       garbage=st.binary(min_size=1, max_size=16))
def test_joint_state_codec_writes_and_reads_what_rclpy_does(data, names, frame_id, t_ns, garbage):
    n = len(names)
    sizes = data.draw(st.one_of(st.just((n, n, n)), st.tuples(*[st.integers(0, 9)] * 3)), label="sizes")
    pos, vel, eff = (data.draw(st.lists(f64, min_size=s, max_size=s), label=f) for s, f in zip(sizes, "pve"))
    codec = cdr.JointStateCodec(names, frame_id, sizes)
    codec.position[:], codec.velocity[:], codec.effort[:] = pos, vel, eff
    codec.set_stamp(t_ns)
    msg = joint_state(names, frame_id, t_ns, pos, vel, eff)
    check_against_rclpy(codec, codec.to_bytes(), msg, JointState, same_joint_state, garbage)


@PROFILE
@given(data=st.data(), t_ns=stamp_ns)
def test_a_robot_state_in_any_joint_order_is_read_fast_at_its_layout_else_decoded(data, t_ns):
    """The reader expects PANDA in order; a state in another order, with extra or fewer joints, other
    sizes or a frame_id is decoded in full (right values), then read fast at its learned layout."""
    names = data.draw(st.permutations(PANDA) | st.lists(st.sampled_from(PANDA + ["panda_finger_joint1", "x"]),
                                                        max_size=9), label="names")
    frame_id = data.draw(st.sampled_from(["", "", "base", "panda_link0"]), label="frame_id")
    n = len(names)
    sizes = data.draw(st.one_of(st.just((n, n, n)), st.tuples(*[st.integers(0, 9)] * 3)), label="sizes")
    pos, vel, eff = (data.draw(st.lists(f64, min_size=s, max_size=s), label=f) for s, f in zip(sizes, "pve"))
    msg = joint_state(names, frame_id, t_ns, pos, vel, eff)
    raw = serialize_message(msg)
    reader = cdr.JointStateReader(PANDA)
    expected_layout = list(names) == PANDA and frame_id == "" and sizes == (7, 7, 7)
    first = reader.read(raw)
    same_joint_state(first, msg)
    assert isinstance(first, cdr.JointStateView) is expected_layout
    assert (reader.fast, reader.decoded) == ((1, 0) if expected_layout else (0, 1))
    second = reader.read(raw)  # the same layout again: read in place now
    same_joint_state(second, msg)
    assert isinstance(second, cdr.JointStateView)
    # and the next state of that layout, other values: still right
    pos2 = data.draw(st.lists(f64, min_size=sizes[0], max_size=sizes[0]), label="p2")
    msg2 = joint_state(names, frame_id, t_ns + 1_000_000 if t_ns < 2**31 * 10**9 - 10**7 else 0, pos2, vel, eff)
    same_joint_state(reader.read(serialize_message(msg2)), msg2)


@PROFILE
@given(data=st.data())
def test_a_damaged_or_foreign_buffer_is_never_read_as_a_wrong_message(data):
    """Any byte changed, the buffer cut or extended: the reader gives what rclpy's decoder gives, or None
    (counted) where that decoder refuses it — never other values at the fast layout."""
    names = data.draw(st.sampled_from([PANDA, PANDA[::-1], ["a", "bc", "def"]]), label="names")
    n = len(names)
    msg = joint_state(names, "", data.draw(stamp_ns), *(data.draw(st.lists(f64, min_size=n, max_size=n))
                                                         for _ in range(3)))
    raw = bytearray(serialize_message(msg))
    edit = data.draw(st.sampled_from(["flip", "cut", "extend"]), label="edit")
    if edit == "flip":
        i = data.draw(st.integers(0, len(raw) - 1), label="i")
        raw[i] ^= data.draw(st.integers(1, 255), label="xor")
    elif edit == "cut":
        raw = raw[:data.draw(st.integers(0, len(raw) - 1), label="cut")]
    else:
        raw += bytes(data.draw(st.integers(1, 16), label="extend"))
    raw = bytes(raw)
    reader = cdr.JointStateReader(names)
    got = reader.read(raw)
    try:
        want = deserialize_message(raw, JointState)
    except Exception:
        want = None
    if want is None:
        assert got is None and reader.failed == 1
    else:
        same_joint_state(got, want)


def test_an_empty_joint_state_and_the_stamp_bounds():
    for t_ns in (0, 1, 999_999_999, 1_000_000_000, (2**31 - 1) * 1_000_000_000 + 999_999_999):
        codec = cdr.JointStateCodec([])
        codec.set_stamp(t_ns)
        check_against_rclpy(codec, codec.to_bytes(), joint_state([], "", t_ns, [], [], []), JointState,
                            same_joint_state, b"\xff")


# -- Float64MultiArray ------------------------------------------------------------------------------------

dims_strategy = st.lists(st.tuples(text, st.integers(0, 2**32 - 1), st.integers(0, 2**32 - 1)), max_size=4)


@PROFILE
@given(dims=dims_strategy, offset=st.integers(0, 2**32 - 1), data=st.lists(f64, max_size=12),
       garbage=st.binary(min_size=1, max_size=16))
def test_multi_array_codec_writes_and_reads_what_rclpy_does(dims, offset, data, garbage):
    codec = cdr.Float64MultiArrayCodec(dims, len(data))
    codec.data[:] = data
    codec.data_offset = offset
    assert codec.data_offset == offset
    msg = multi_array(dims, offset, data)
    check_against_rclpy(codec, codec.to_bytes(), msg, Float64MultiArray, same_multi_array, garbage)


@PROFILE
@given(dims=dims_strategy, offset=st.integers(0, 2**32 - 1), data=st.lists(f64, max_size=9))
def test_the_command_reader_decodes_other_layouts_and_learns_them(dims, offset, data):
    """Expecting the controller's command (step, 7, 7; 7 values): that layout is read in place, any other
    (untagged, other labels, sizes, a second dimension, the wrong number of values) decoded, then learned."""
    reader = cdr.Float64MultiArrayReader([([("step", 7, 7)], 7)])
    msg = multi_array(dims, offset, data)
    raw = serialize_message(msg)
    expected = [tuple(d) for d in dims] == [("step", 7, 7)] and len(data) == 7
    first = reader.read(raw)
    same_multi_array(first, msg)
    assert isinstance(first, cdr.Float64MultiArrayView) is expected
    second = reader.read(raw)
    same_multi_array(second, msg)
    assert isinstance(second, cdr.Float64MultiArrayView)
    assert reader.decoded == (0 if expected else 1)


def test_the_injector_torque_layouts_and_the_learned_layouts_are_bounded():
    """The injector's two labels (wrench / no_wrench) are two sizes, both read in place; at most
    MAX_LAYOUTS layouts are kept (the oldest learned one is forgotten)."""
    layouts = [([("step", 7, 7), (label, 1, 1)], 7) for label in ("wrench", "no_wrench")]
    reader = cdr.Float64MultiArrayReader(layouts)
    for label in ("wrench", "no_wrench", "wrench"):
        msg = multi_array([("step", 7, 7), (label, 1, 1)], 9, [0.5] * 7)
        got = reader.read(serialize_message(msg))
        assert isinstance(got, cdr.Float64MultiArrayView)
        same_multi_array(got, msg)
    for k in range(cdr.MAX_LAYOUTS + 3):
        reader.read(serialize_message(multi_array([("x" * k, 1, 1)], 0, [1.0])))
    assert reader.layouts == cdr.MAX_LAYOUTS and reader.decoded == cdr.MAX_LAYOUTS + 3


def test_empty_multi_array():
    codec = cdr.Float64MultiArrayCodec([], 0)
    check_against_rclpy(codec, codec.to_bytes(), multi_array([], 0, []), Float64MultiArray, same_multi_array, b"\x01")


# -- Clock ------------------------------------------------------------------------------------------------

@PROFILE
@given(t_ns=stamp_ns)
def test_clock_codec_is_rclpys_clock(t_ns):
    codec = cdr.ClockCodec()
    codec.set(t_ns)
    msg = Clock()
    msg.clock.sec, msg.clock.nanosec = t_ns // 1_000_000_000, t_ns % 1_000_000_000
    assert codec.to_bytes() == serialize_message(msg)  # no padding in a Clock: every byte


# -- through rclpy's publisher and subscriptions ------------------------------------------------------------

def test_publish_bytes_and_raw_subscriptions_through_rclpy(monkeypatch):
    """``Publisher.publish(bytes)`` sends the codec's buffer; a ``raw=True`` subscription receives exactly
    those bytes, an ordinary one the message they encode."""
    import time

    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    from adbsmc_ros.graph.supervisor import reserve_domain_id

    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    monkeypatch.setenv("ROS_STATIC_PEERS", "")
    monkeypatch.delenv("ROS_LOCALHOST_ONLY", raising=False)
    domain, lock = reserve_domain_id()
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain)
    try:
        node = rclpy.create_node("cdr_probe", context=context)
        qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        raw_got, msg_got = [], []
        pub = node.create_publisher(JointState, "/cdr_probe", qos)
        node.create_subscription(JointState, "/cdr_probe", raw_got.append, qos, raw=True)
        node.create_subscription(JointState, "/cdr_probe", msg_got.append, qos)
        ex = SingleThreadedExecutor(context=context)
        ex.add_node(node)
        deadline = time.monotonic() + MATCH_TIMEOUT
        while pub.get_subscription_count() < 2:
            assert time.monotonic() < deadline, "the subscriptions never matched"
            ex.spin_once(timeout_sec=0.05)
        codec = cdr.JointStateCodec(PANDA)
        sent = []
        for k in range(3):
            codec.position[:] = np.arange(7) + k
            codec.velocity[:] = -0.0
            codec.effort[:] = SPECIAL[6:6 + 1] * 7
            codec.set_stamp(k * 1_000_000)
            sent.append(codec.to_bytes())
            pub.publish(sent[-1])
        while len(raw_got) < 3 or len(msg_got) < 3:
            assert time.monotonic() < deadline, f"got {len(raw_got)} raw, {len(msg_got)} messages of 3"
            ex.spin_once(timeout_sec=0.05)
        assert [type(r) for r in raw_got] == [bytes] * 3
        assert raw_got == sent
        for k, m in enumerate(msg_got):
            same_joint_state(m, joint_state(PANDA, "", k * 1_000_000, np.arange(7) + k, [-0.0] * 7, SPECIAL[6:7] * 7))
        with pytest.raises(TypeError):
            pub.publish(bytearray(sent[0]))  # rclpy takes bytes, not other buffers: to_bytes() it is
        # what an ordinary rclpy publisher puts on the wire: a codec's layout, of the written length (no
        # slack after empty float64 arrays), read in place by a reader that learned it from the first one
        reader = cdr.JointStateReader(PANDA)
        layouts = [(PANDA, "", (7, 7, 7)), (["a", "bc"], "base", (2, 0, 0)), (["x"], "", (0, 1, 0)), ([], "", (0, 0, 0))]
        raw_got.clear()
        for names, frame_id, sizes in layouts:
            for k in range(2):
                pub.publish(joint_state(names, frame_id, k, *([float(k)] * s for s in sizes)))
        while len(raw_got) < 2 * len(layouts):
            assert time.monotonic() < deadline, f"got {len(raw_got)} of {2 * len(layouts)}"
            ex.spin_once(timeout_sec=0.05)
        for j, (names, frame_id, sizes) in enumerate(layouts):
            codec = cdr.JointStateCodec(names, frame_id, sizes)
            for k in range(2):
                raw = raw_got[2 * j + k]
                assert len(raw) == codec.size, (names, sizes, len(raw), codec.size, codec.reserved_size)
                msg = joint_state(names, frame_id, k, *([float(k)] * s for s in sizes))
                same_joint_state(codec.parse(raw), msg)  # parse: None (a failure here) unless the layout bytes match
                got_msg = reader.read(raw)
                same_joint_state(got_msg, msg)
                assert isinstance(got_msg, cdr.JointStateView) is (k == 1 or j == 0)
        ex.shutdown()
        node.destroy_node()
    finally:
        rclpy.shutdown(context=context)
        lock.release()
