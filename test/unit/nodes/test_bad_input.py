"""Bad input at every entry has a defined reaction (docs/safety.md): rejected + counted (+ a throttled
warning in the nodes), or a start-up error naming the parameter (exit 2)."""
from __future__ import annotations


import numpy as np
import pytest

from adbsmc_ros.core.control_loop import ControlLoop, StateRejected
from adbsmc_ros.core.models import PANDA_ARM_JOINTS
from helpers import msgs


HOME = [0.0, -0.785398163397, 0.0, -2.356194490192, 0.0, 1.570796326795, 0.785398163397]


PANDA = list(PANDA_ARM_JOINTS)


@pytest.fixture(scope="module")
def loop_factory():
    from adbsmc_ros.core.models import PinocchioModel
    from adbsmc_ros.core.config import load_panda_setup

    model = PinocchioModel()
    setup = load_panda_setup(None, model=model)

    def make():
        return ControlLoop(setup.make_controller("adbsmc", model), setup.reference, PANDA, 0.001, 900.0, 0.0,
                           [87.0] * 4 + [12.0] * 3)

    return make


def _ms(k):
    return k * 1_000_000


@pytest.mark.parametrize("case, names, q, dq, kind", [
    ("NaN position", PANDA, [np.nan] + HOME[1:], [0.0] * 7, "invalid"),
    ("Inf velocity", PANDA, HOME, [0.0] * 6 + [np.inf], "invalid"),
    ("short arrays", PANDA, HOME[:6], [0.0] * 6, "invalid"),
    ("wrong names", [f"fr3_joint{i}" for i in range(1, 8)], HOME, [0.0] * 7, "invalid"),
    ("a joint missing", PANDA[:6], HOME[:6], [0.0] * 6, "invalid"),
    ("repeated name", PANDA[:6] + ["panda_joint1", "panda_joint7"], HOME + [0.0], [0.0] * 8, "invalid"),
])
def test_invalid_states_are_rejected_and_counted(loop_factory, case, names, q, dq, kind):
    loop = loop_factory()
    loop.answer(PANDA, _ms(0), HOME, [0.0] * 7)
    with pytest.raises(StateRejected) as info:
        loop.answer(names, _ms(1), q, dq)
    assert info.value.kind == kind
    assert loop.rejected[kind] == 1 and loop.answered == 1


def test_stamps_duplicate_and_backwards(loop_factory):
    loop = loop_factory()
    loop.answer(PANDA, _ms(5), HOME, [0.0] * 7)
    with pytest.raises(StateRejected) as dup:
        loop.answer(PANDA, _ms(5), HOME, [0.0] * 7)
    with pytest.raises(StateRejected) as back:
        loop.answer(PANDA, _ms(4), HOME, [0.0] * 7)
    assert (dup.value.kind, back.value.kind) == ("duplicate", "stale")
    assert loop.rejected == {"invalid": 0, "stale": 1, "duplicate": 1}


def test_reordered_names_with_extra_joints_are_mapped_by_name(loop_factory):
    a, b = loop_factory(), loop_factory()
    tau_a = a.answer(PANDA, _ms(0), HOME, [0.0] * 7)[0]
    names = PANDA[::-1] + ["panda_finger_joint1"]
    tau_b = b.answer(names, _ms(0), HOME[::-1] + [0.04], [0.0] * 8)[0]
    for k in range(1, 20):
        q = np.array(HOME) + 0.01 * np.sin(k)
        tau_a = a.answer(PANDA, _ms(k), q, [0.1] * 7)[0]
        tau_b = b.answer(names, _ms(k), list(q[::-1]) + [0.04], [0.1] * 8)[0]
    np.testing.assert_array_equal(tau_a, tau_b)  # identical arithmetic after the name mapping


@pytest.mark.parametrize("values, words", [
    ([np.nan] * 7, "finite"), ([1.0] * 6, "7 values, got 6"), (np.zeros(10**6), "got 1000000")])
def test_bad_virtual_disturbance_is_rejected(loop_factory, values, words):
    loop = loop_factory()
    loop.set_virtual_disturbance([1.0] * 7)
    with pytest.raises(ValueError, match=words) as info:
        loop.set_virtual_disturbance(values)
    assert len(str(info.value)) < 200  # an absurd message is not copied into the log
    assert np.all(loop.tau_virtual == 1.0)  # the last valid one is kept


def test_disturbance_torque_checks():
    from sim_bridge.inputs import InputRejected, check_disturbance_torque

    assert check_disturbance_torque([]) is None  # clears
    np.testing.assert_array_equal(check_disturbance_torque([2.0, 2.0, 0, 0, 0, 0, 0]), [2.0, 2.0, 0, 0, 0, 0, 0])
    for bad, words in (([1.0] * 6, "7 values, got 6"), (np.zeros(10**6), "got 1000000"),
                       ([np.nan] + [0.0] * 6, "non-finite"), ([1e4] + [0.0] * 6, "disturbance_torque_max")):
        with pytest.raises(InputRejected, match=words) as info:
            check_disturbance_torque(bad)
        assert len(str(info.value)) < 200


def test_wrench_checks():
    from sim_bridge.inputs import InputRejected, check_wrench

    bodies = {"panda_hand", "panda_link7"}
    body, f, m = check_wrench("panda_hand", [10.0, 0, 0], [0, 0, 0.5], bodies)
    assert body == "panda_hand" and f.tolist() == [10.0, 0, 0] and m.tolist() == [0, 0, 0.5]
    assert check_wrench("panda_hand", [0, 0, 0], [0, 0, 0], bodies) is None  # clears
    for args, words in ((("gripper", [1.0, 0, 0], [0, 0, 0]), "unknown body"),
                        (("x" * 10**5, [1.0, 0, 0], [0, 0, 0]), "unknown body"),
                        (("panda_hand", [np.inf, 0, 0], [0, 0, 0]), "non-finite"),
                        (("panda_hand", [1e5, 0, 0], [0, 0, 0]), "disturbance_force_max"),
                        (("panda_hand", [0, 0, 0], [0, 0, 1e4]), "disturbance_moment_max")):
        with pytest.raises(InputRejected, match=words) as info:
            check_wrench(*args, bodies)
        assert len(str(info.value)) < 200


def test_warned_body_names_are_bounded():
    from sim_bridge.inputs import WarnOnce

    w = WarnOnce(capacity=16)
    firsts = [w.first(f"body{i}") for i in range(1000)]
    assert sum(firsts) == 16 and len(w) == 16 and w.overflow == 1000 - 16
    assert not w.first("body0")  # already warned: not again


@pytest.fixture
def injector(monkeypatch):
    """An ``InjectorNode`` (joint_step, target bridge) on a private domain; its publishing and its logger
    replaced by recorders: ``(obj, published, warnings)``."""
    import rclpy

    from adbsmc_ros.graph.supervisor import reserve_domain_id
    from adbsmc_ros.nodes.injector_node import InjectorNode

    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    monkeypatch.setenv("ROS_STATIC_PEERS", "")
    monkeypatch.delenv("ROS_LOCALHOST_ONLY", raising=False)
    domain, lock = reserve_domain_id()
    rclpy.init(args=["disturbance_injector", "--ros-args", "-p", "scenario:=joint_step", "-p", "warn_period:=2.5"],
               domain_id=domain)
    obj = None
    try:
        obj = InjectorNode()
        published, warnings = [], []

        class Log:
            def warning(self, text, throttle_duration_sec=None):
                warnings.append((text, throttle_duration_sec))

            def info(self, text, **kw):
                pass

        obj.log = Log()
        obj._publish = lambda: published.append((obj.tag, obj.v_tau.copy()))
        yield obj, published, warnings
    finally:
        if obj is not None:
            obj.node.destroy_node()
        rclpy.shutdown()
        lock.release()


def _state(names, t_ns, q, dq):
    return msgs.joint_state(names, t_ns, q, dq)


@pytest.mark.parametrize("case, names, q, dq, words", [
    ("NaN position", PANDA, [np.nan] + HOME[1:], [0.0] * 7, "non-finite"),
    ("Inf velocity", PANDA, HOME, [0.0] * 6 + [np.inf], "non-finite"),
    ("short arrays", PANDA, HOME[:6], [0.0] * 6, "7 names, 6 positions"),
    ("no velocities", PANDA, HOME, [], "0 velocities"),
    ("unknown names", [f"fr3_joint{i}" for i in range(1, 8)], HOME, [0.0] * 7, "joint_names"),
    ("a joint missing", PANDA[:6], HOME[:6], [0.0] * 6, "without joint"),
    ("repeated name", PANDA[:6] + ["panda_joint1", "panda_joint7"], HOME + [0.0], [0.0] * 8, "repeats"),
])
@pytest.mark.parametrize("entry", ["message", "raw CDR"])
def test_injector_rejects_invalid_states(injector, case, names, q, dq, words, entry):
    """Rejected, counted (``invalid``), a warning throttled by ``warn_period``, and no disturbance
    published for it — neither as the first state, nor later, nor as a repeat of an answered stamp.
    Given as a message or as the CDR bytes its raw subscription takes (PANDA in order is read in place,
    any other layout decoded in full by rclpy: the same rejections)."""
    obj, published, warnings = injector
    if entry == "raw CDR":
        from rclpy.serialization import serialize_message

        def give(msg):
            obj._on_raw_state(serialize_message(msg))
    else:
        give = obj._on_state
    give(_state(names, _ms(0), q, dq))  # as the first state: the time base does not start on it
    assert obj.invalid == 1 and published == [] and obj.inj.t0_ns is None
    give(_state(PANDA, _ms(1), HOME, [0.0] * 7))
    assert obj.answered == 1 and [tag for tag, _ in published] == [1] and obj.inj.t0_ns == _ms(1)
    give(_state(names, _ms(1), q, dq))  # the answered stamp again, invalid
    give(_state(names, _ms(2), q, dq))  # a later one
    assert obj.invalid == 3 and obj.answered == 1 and len(published) == 1, (obj.invalid, published)
    assert len(warnings) == 3 and all(words in w and period == 2.5 for w, period in warnings), warnings
    # a valid repeat of the answered stamp gets its answer again (the bridge republishing a state)
    give(_state(PANDA, _ms(1), HOME, [0.0] * 7))
    assert [tag for tag, _ in published] == [1, 1]
    if entry == "raw CDR":  # the valid states were read in place, the others (but the NaN/Inf ones) decoded
        fast = obj.state_reader.fast
        assert fast >= 2 and obj.state_reader.fast + obj.state_reader.decoded == 5


def test_injector_ignores_and_counts_backwards_stamps(injector):
    obj, published, warnings = injector
    obj._on_state(_state(PANDA, _ms(5), HOME, [0.0] * 7))
    obj._on_state(_state(PANDA, _ms(4), HOME, [0.0] * 7))
    assert obj.stale == 1 and obj.invalid == 0 and [tag for tag, _ in published] == [5]
    assert len(warnings) == 1 and "older" in warnings[0][0] and warnings[0][1] == 2.5


def test_injector_counts_an_undecodable_state_buffer_as_invalid(injector):
    """Bytes that are no JointState (cut, damaged) reach the raw subscription: counted invalid, warned,
    nothing published, and the next good state is answered."""
    from rclpy.serialization import serialize_message

    obj, published, warnings = injector
    msg = _state(PANDA, _ms(3), HOME, [0.0] * 7)
    msg.effort = [0.0] * 7  # the bridge's layout: read in place
    good = serialize_message(msg)
    obj._on_raw_state(good[:40])
    obj._on_raw_state(b"\x00\x01\x00\x00" + b"\xff" * 60)
    assert obj.invalid == 2 and published == [] and len(warnings) == 2 and "cannot decode" in warnings[0][0]
    obj._on_raw_state(good)
    assert [tag for tag, _ in published] == [3] and obj.state_reader.fast == 1


def test_states_older_than_max_state_age_get_no_command():
    """``max_state_age`` = 0.1 s: a state stamped more than 0.1 s before the node clock's now is
    rejected as stale (no command, counted); exactly 0.1 s old is still answered (the rule is
    "older than"); a loop without a clock reading (``now_ns`` None) or with the rule off (0) answers."""
    from adbsmc_ros.core.models import PinocchioModel
    from adbsmc_ros.core.config import load_panda_setup

    model = PinocchioModel()
    setup = load_panda_setup(None, model=model)

    def make(age):
        return ControlLoop(setup.make_controller("adbsmc", model), setup.reference, PANDA, 0.001, 900.0, age,
                           [87.0] * 4 + [12.0] * 3)

    age_ns = 100_000_000
    loop = make(0.1)
    now = 50 * 1_000_000_000
    with pytest.raises(StateRejected, match="max_state_age") as info:  # as the first state: no time base yet
        loop.answer(PANDA, now - age_ns - 1, HOME, [0.0] * 7, now_ns=now)
    assert info.value.kind == "stale" and loop.t0_ns is None and loop.answered == 0
    loop.answer(PANDA, now - age_ns, HOME, [0.0] * 7, now_ns=now)  # exactly max_state_age old: answered
    assert loop.answered == 1 and loop.t0_ns == now - age_ns
    with pytest.raises(StateRejected, match="max_state_age") as info:  # later: the clock ran on, the stream lags
        loop.answer(PANDA, now - age_ns + _ms(1), HOME, [0.0] * 7, now_ns=now + _ms(2))
    assert info.value.kind == "stale" and loop.rejected == {"invalid": 0, "stale": 2, "duplicate": 0}
    assert loop.answered == 1
    # fresh again: answered, and its time is measured from the first answered state
    _, ref, _ = loop.answer(PANDA, now - age_ns + _ms(3), HOME, [0.0] * 7, now_ns=now + _ms(3))
    assert loop.answered == 2
    np.testing.assert_array_equal(ref.q_d, setup.reference(0.003).q_d)
    # no clock reading or the rule off: an old state is answered
    make(0.1).answer(PANDA, 0, HOME, [0.0] * 7, now_ns=None)
    make(0.0).answer(PANDA, 0, HOME, [0.0] * 7, now_ns=now)


def test_the_controller_answers_a_repeated_state_with_the_same_command(monkeypatch):
    """The lockstep bridge republishes a state whose answer it misses (lost over a best-effort link): a real
    ``ControllerNode`` (in process, its publishers replaced by recorders) sends the same command bytes again,
    without stepping the law a second time, counted in ``states_repeated``; the next state is answered anew."""
    import rclpy

    from adbsmc_ros.graph.supervisor import reserve_domain_id
    from adbsmc_ros.nodes.controller_node import ControllerNode

    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    monkeypatch.setenv("ROS_STATIC_PEERS", "")
    monkeypatch.delenv("ROS_LOCALHOST_ONLY", raising=False)
    domain, lock = reserve_domain_id()
    rclpy.init(args=["adbsmc_controller", "--ros-args", "-p", "controller:=adbsmc", "-p", "watchdog_timeout:=0.0",
                     "-p", "max_state_age:=0.0"],
               domain_id=domain)
    obj = None
    try:
        obj = ControllerNode()
        sent = {"cmd": [], "ref": [], "int": []}

        class Rec:
            def __init__(self, key):
                self.key = key

            def publish(self, raw):
                sent[self.key].append(bytes(raw))

            def get_subscription_count(self):
                return 1

        obj.pub_cmd, obj.pub_ref, obj.pub_int = Rec("cmd"), Rec("ref"), Rec("int")
        for k in (0, 1, 1, 1, 2):
            obj._on_state(_state(PANDA, _ms(k), HOME, [0.0] * 7))
        assert obj.loop.answered == 3 and obj.loop.rejected["duplicate"] == 2
        assert len(sent["cmd"]) == 5 and sent["cmd"][2] == sent["cmd"][1] and sent["cmd"][3] == sent["cmd"][1]
        assert sent["cmd"][4] != sent["cmd"][1]  # tagged with step 2
        assert len(sent["ref"]) == 3  # reference and internals once per answered state
    finally:
        if obj is not None:
            obj.node.destroy_node()
        rclpy.shutdown()
        lock.release()
