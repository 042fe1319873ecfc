"""FCI torque-loop rules, one test per rule (pure Python: no ROS, no MuJoCo).

The lost-packet rules (20 misses in a row, the 100-cycle success rate) are the loop's: test_fci_loop.py.
"""
from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose

from adbsmc_ros.core.params import ParameterError
from adbsmc_ros.fci.rules import (
    COMMUNICATION_CONSTRAINTS_VIOLATION,
    CONTROLLER_TORQUE_DISCONTINUITY,
    FCI_SCHEMA,
    JOINT_POSITION_LIMITS_VIOLATION,
    JOINT_REFLEX,
    JOINT_VELOCITY_VIOLATION,
    FciRules,
    RobotMode,
)

Q_HOME = np.array([0.0, -np.pi / 4, 0.0, -3 * np.pi / 4, 0.0, np.pi / 2, np.pi / 4])
DQ0 = np.zeros(7)
ZERO = np.zeros(7)
# One cycle may change each torque by τ̇_max·dt = 1000 N·m/s · 1 ms = 1 N·m; steps of 0.5 N·m are legal.
STEP = 0.5


def started(params=None):
    fci = FciRules(params)
    out = fci.cycle(ZERO, Q_HOME, DQ0)
    assert out.mode is RobotMode.Move and not out.stopped
    return fci


def ramp_to(fci, target, step=STEP):
    """Walk the command to ``target`` in legal steps; returns the last output."""
    tau = fci.state.tau_d.copy()
    target = np.asarray(target, float)
    while True:
        tau = tau + np.clip(target - tau, -step, step)
        out = fci.cycle(tau, Q_HOME, DQ0)
        assert not out.errors, out.errors
        if np.array_equal(tau, target):
            return out


def test_idle_until_the_first_command():
    fci = FciRules()
    for _ in range(50):
        out = fci.cycle(None, Q_HOME, DQ0)
    assert out.mode is RobotMode.Idle and out.stopped and not out.errors and not fci.running
    assert_allclose(out.tau_d, 0.0)
    out = fci.cycle(ZERO, Q_HOME, DQ0)
    assert out.mode is RobotMode.Move and out.command_ok and fci.running


def test_first_command_must_be_near_zero():
    tol = FCI_SCHEMA.defaults()["first_command_tol"]
    ok = FciRules().cycle(np.full(7, 0.9 * tol), Q_HOME, DQ0)
    assert not ok.errors and not ok.stopped
    bad = FciRules().cycle(np.array([0, 0, 0, 5.0, 0, 0, 0]), Q_HOME, DQ0)
    assert bad.errors == (CONTROLLER_TORQUE_DISCONTINUITY,) and bad.stopped and bad.mode is RobotMode.Reflex
    assert_allclose(bad.tau_d, 0.0)
    # with the rate limiter the first command is ramped from τ_d = 0 instead
    limited = FciRules({"rate_limiter": True}).cycle(np.array([0, 0, 0, 5.0, 0, 0, 0]), Q_HOME, DQ0)
    assert not limited.errors
    assert_allclose(limited.tau_d, [0, 0, 0, 1.0, 0, 0, 0], atol=1e-12)


def test_torque_above_tau_max_is_clamped_and_counted():
    fci = started({"rate_limiter": True, "tau_rate_max": 1e6})  # isolate the clamp from the rate rule
    out = fci.cycle(np.array([100.0, -100.0, 0, 0, 20.0, -20.0, 5.0]), Q_HOME, DQ0)
    assert not out.errors
    assert_allclose(out.tau_d, [87.0, -87.0, 0, 0, 12.0, -12.0, 5.0])
    assert out.clamped == 1
    out = fci.cycle(np.array([1.0, 0, 0, 0, 0, 0, 0]), Q_HOME, DQ0)
    assert out.clamped == 1


def test_rate_above_limit_is_a_torque_discontinuity():
    fci = started()
    ramp_to(fci, [3.0, 0, 0, 0, 0, 0, 0])
    legal = fci.cycle(np.array([4.0, 0, 0, 0, 0, 0, 0]), Q_HOME, DQ0)  # exactly τ̇_max·dt
    assert not legal.errors
    out = fci.cycle(np.array([4.0, 0, 0, 0, 0, 0, 1.5]), Q_HOME, DQ0)  # joint 7 jumps 1.5 N·m
    assert out.new_errors == (CONTROLLER_TORQUE_DISCONTINUITY,)
    assert out.stopped and out.mode is RobotMode.Reflex
    assert_allclose(out.tau_d, 0.0)
    after = fci.cycle(np.array([4.0, 0, 0, 0, 0, 0, 0]), Q_HOME, DQ0)
    assert after.stopped and not after.command_ok and not fci.running


def test_rate_limiter_clips_to_tau_rate_max_dt():
    fci = started({"rate_limiter": True})
    out = fci.cycle(np.array([10.0, -10.0, 0.3, 0, 0, 0, 0]), Q_HOME, DQ0)
    assert not out.errors
    assert_allclose(out.tau_d, [1.0, -1.0, 0.3, 0, 0, 0, 0], atol=1e-12)  # 1000 N·m/s · 1 ms
    out = fci.cycle(np.array([10.0, -10.0, 0.3, 0, 0, 0, 0]), Q_HOME, DQ0)
    assert_allclose(out.tau_d, [2.0, -2.0, 0.3, 0, 0, 0, 0], atol=1e-12)
    assert out.rate_limited == 2


@pytest.mark.parametrize("rate_limiter", [False, True])
def test_a_lost_command_then_a_smooth_ramp(rate_limiter):
    """A controller ramping at 0.9 N·m per cycle (its smooth start: 900 N·m/s) loses one command: the robot
    reuses the last torque, and the next command is 1.8 N·m from it. Strict FCI raises the discontinuity;
    with the limiter (what fci_bridge's guard and franka_ros2 apply against τ_J_d) the robot moves 1 N·m
    (τ̇_max·dt) and the cycle counts as rate limited after a loss; a limited cycle without a loss does not."""
    fci = started({"rate_limiter": rate_limiter})
    e1 = np.eye(7)[0]
    assert not fci.cycle(0.9 * e1, Q_HOME, DQ0).errors  # 0 → 0.9: legal
    out = fci.cycle(None, Q_HOME, DQ0)  # 1.8 lost: 0.9 reused
    assert_allclose(out.tau_d, 0.9 * e1)
    out = fci.cycle(2.7 * e1, Q_HOME, DQ0)  # 1.8 N·m from what the robot applies
    if not rate_limiter:
        assert out.new_errors == (CONTROLLER_TORQUE_DISCONTINUITY,)
        return
    assert not out.errors
    assert_allclose(out.tau_d, 1.9 * e1, atol=1e-12)  # 0.9 + 1000 N·m/s · 1 ms
    assert (fci.state.rate_limited, fci.state.rate_limited_after_loss) == (1, 1)
    fci.cycle(4.5 * e1, Q_HOME, DQ0)  # 2.6 N·m away, no loss before it: limited, not after a loss
    assert (fci.state.rate_limited, fci.state.rate_limited_after_loss) == (2, 1)


def test_lost_packet_reuses_the_last_torque():
    fci = started()
    ramp_to(fci, [2.0, 0, 0, 0, 0, 0, -1.0])
    out = fci.cycle(None, Q_HOME, DQ0)
    assert not out.stopped and not out.command_ok
    assert_allclose(out.tau_d, [2.0, 0, 0, 0, 0, 0, -1.0])
    # however many: the robot side never aborts on its own (the loop's PacketRules does)
    for _ in range(100):
        out = fci.cycle(None, Q_HOME, DQ0)
    assert not out.errors and not out.stopped


def test_abort_raises_the_named_error_and_stops():
    fci = started()
    ramp_to(fci, [2.0, 0, 0, 0, 0, 0, 0])
    fci.abort(COMMUNICATION_CONSTRAINTS_VIOLATION)
    assert fci.state.errors == (COMMUNICATION_CONSTRAINTS_VIOLATION,) and fci.state.mode is RobotMode.Reflex
    assert not fci.running
    out = fci.cycle(np.array([2.0, 0, 0, 0, 0, 0, 0]), Q_HOME, DQ0)
    assert out.stopped and not out.command_ok
    assert_allclose(out.tau_d, 0.0)
    with pytest.raises(ValueError, match="unknown FCI error"):
        fci.abort("no_such_error")


@pytest.mark.parametrize("bad", [np.zeros(6), np.zeros(8), "garbage", [[0.0] * 7]])
def test_wrong_size_command_is_rejected(bad):
    fci = started()
    ramp_to(fci, [1.0, 0, 0, 0, 0, 0, 0])
    out = fci.cycle(bad, Q_HOME, DQ0)
    assert out.rejected == 1 and not out.command_ok and not out.errors and not out.stopped
    assert_allclose(out.tau_d, [1.0, 0, 0, 0, 0, 0, 0])
    assert np.isfinite(out.tau_d).all()


@pytest.mark.parametrize("value", [np.nan, np.inf, -np.inf])
def test_non_finite_command_stops_the_motion_at_once(value):
    """libfranka's checkFinite throws ("Commanding value is infinite or NaN.") before sending: the
    motion ends with that error on the first such command — no 20-miss grace."""
    from adbsmc_ros.fci.rules import COMMAND_NOT_FINITE

    fci = started()
    ramp_to(fci, [1.0, 0, 0, 0, 0, 0, 0])
    bad = np.array([1.0, 0, value, 0, 0, 0, 0])
    out = fci.cycle(bad, Q_HOME, DQ0)
    assert out.new_errors == (COMMAND_NOT_FINITE,) and out.stopped and out.mode is RobotMode.Reflex
    assert out.rejected == 1 and np.all(out.tau_d == 0.0)
    # also as the first command of a loop
    idle = FciRules()
    assert idle.cycle(bad, Q_HOME, DQ0).new_errors == (COMMAND_NOT_FINITE,)
    # recovery clears it, like any error
    assert fci.recover()[0] and fci.cycle(ZERO, Q_HOME, DQ0).mode is RobotMode.Move


def test_position_limit_violation_stops():
    fci = started()
    p = FCI_SCHEMA.defaults()
    q = Q_HOME.copy()
    q[3] = p.q_max[3] + 1e-3  # joint 4 upper limit is -0.0698 rad
    out = fci.cycle(ZERO, q, DQ0)
    assert out.new_errors == (JOINT_POSITION_LIMITS_VIOLATION,) and out.stopped
    q = Q_HOME.copy()
    q[5] = p.q_min[5] - 1e-3
    fci2 = started()
    assert fci2.cycle(ZERO, q, DQ0).errors == (JOINT_POSITION_LIMITS_VIOLATION,)


def test_velocity_limit_violation_stops():
    fci = started()
    dq = DQ0.copy()
    dq[4] = -2.62  # joint 5 limit 2.61 rad/s
    out = fci.cycle(ZERO, Q_HOME, dq)
    assert out.new_errors == (JOINT_VELOCITY_VIOLATION,) and out.stopped
    ok = started()
    dq[4] = -2.60
    assert not ok.cycle(ZERO, Q_HOME, dq).errors


def test_reflex_on_external_torque_estimate():
    tau_hat = np.array([0, 0, 0, 0, 0, 0, 20.0])  # joint 7: lower 14, upper 24 N·m
    off = started()
    out = off.cycle(ZERO, Q_HOME, DQ0, tau_hat)
    assert not out.errors and out.joint_contact[6] and not out.joint_contact[:6].any()
    on = started({"reflex": True})
    assert not on.cycle(ZERO, Q_HOME, DQ0, tau_hat).errors  # contact, no reflex below upper
    out = on.cycle(ZERO, Q_HOME, DQ0, np.array([0, 0, 0, 0, 0, 0, -25.0]))
    assert out.new_errors == (JOINT_REFLEX,) and out.mode is RobotMode.Reflex and out.stopped


def test_recovery_returns_to_idle_and_reapplies_the_first_command_rule():
    fci = started()
    ramp_to(fci, [3.0, 0, 0, 0, 0, 0, 0])
    fci.abort(COMMUNICATION_CONSTRAINTS_VIOLATION)
    assert fci.cycle(None, Q_HOME, DQ0).errors == (COMMUNICATION_CONSTRAINTS_VIOLATION,)
    fci.recover()
    out = fci.cycle(None, Q_HOME, DQ0)
    assert out.mode is RobotMode.Idle and not out.errors and out.stopped
    # restarting with the old torque (3 N·m) violates the first-command rule
    out = fci.cycle(np.array([3.0, 0, 0, 0, 0, 0, 0]), Q_HOME, DQ0)
    assert out.errors == (CONTROLLER_TORQUE_DISCONTINUITY,)
    fci.recover()
    out = fci.cycle(ZERO, Q_HOME, DQ0)
    assert out.mode is RobotMode.Move and not out.stopped and out.command_ok


def test_state_is_explicit_and_copyable():
    fci = started()
    ramp_to(fci, [1.0, 0, 0, 0, 0, 0, 0])
    snapshot = fci.state.copy()
    fci.cycle(np.full(7, np.nan), Q_HOME, DQ0)
    assert snapshot.rejected == 0 and fci.state.rejected == 1
    fci.state = snapshot.copy()
    assert fci.cycle(np.full(7, np.nan), Q_HOME, DQ0).rejected == 1


def test_nothing_non_finite_comes_out():
    rng = np.random.default_rng(0)
    for limiter in (False, True):
        fci = FciRules({"rate_limiter": limiter, "reflex": True})
        for k in range(3000):
            r = rng.random()
            if r < 0.1:
                cmd = None
            elif r < 0.2:
                cmd = rng.choice([np.nan, np.inf, -np.inf], size=7)
            elif r < 0.25:
                cmd = rng.normal(0, 1e6, size=7)
            else:
                cmd = fci.state.tau_d + rng.normal(0, 0.3, size=7)
            q = Q_HOME + rng.normal(0, 0.01, 7)
            dq = rng.normal(0, 0.5, 7) if rng.random() > 0.01 else np.full(7, np.nan)
            tau_hat = rng.normal(0, 5, 7)
            out = fci.cycle(cmd, q, dq, tau_hat)
            assert np.isfinite(out.tau_d).all()
            assert np.all(np.abs(out.tau_d) <= fci.params.tau_max)
            if out.errors and k % 50 == 0:
                fci.recover()


def test_non_finite_state_counts_as_limit_violation():
    fci = started()
    q = Q_HOME.copy()
    q[0] = np.nan
    assert fci.cycle(ZERO, q, DQ0).errors == (JOINT_POSITION_LIMITS_VIOLATION,)


def test_schema_rejects_inconsistent_parameters():
    with pytest.raises(ParameterError, match="reflex_lower"):
        FciRules({"reflex_lower": [40.0] * 7})
    with pytest.raises(ParameterError, match="q_min"):
        FciRules({"q_min": [3.0] * 7})
    with pytest.raises(ParameterError, match="tau_max"):
        FciRules({"tau_max": [87.0] * 6})
    with pytest.raises(ParameterError, match="unknown"):
        FciRules({"tau_limit": 1.0})


# -- issue 10: FCI fault semantics as libfranka has them ----------------------------------------------

def test_rate_check_sees_the_command_as_sent_before_the_clamp():
    # at τ = 87 N·m (the bound) a jump to 500 N·m clamps to 87 as well — the robot still sees a
    # 413 N·m step in the commanded torque and raises controller_torque_discontinuity
    fci = started()
    ramp_to(fci, [87.0, 0, 0, 0, 0, 0, 0])  # legal 0.5 N·m steps up to the bound
    out = fci.cycle(np.array([500.0, 0, 0, 0, 0, 0, 0]), Q_HOME, DQ0)
    assert out.new_errors == (CONTROLLER_TORQUE_DISCONTINUITY,) and out.stopped
    # commands just above the bound that change by less than 1 N·m per cycle are legal (and clamped)
    ok = started()
    ramp_to(ok, [87.0, 0, 0, 0, 0, 0, 0])
    for sent in (87.5, 88.0, 88.9):
        out = ok.cycle(np.array([sent, 0, 0, 0, 0, 0, 0]), Q_HOME, DQ0)
        assert not out.errors and out.tau_d[0] == 87.0
    # and coming back from 88.9 (as sent) to 86.5 is a 2.4 N·m step, although the applied torque moves 0.5
    out = ok.cycle(np.array([86.5, 0, 0, 0, 0, 0, 0]), Q_HOME, DQ0)
    assert out.new_errors == (CONTROLLER_TORQUE_DISCONTINUITY,)


def test_rate_limiter_clips_the_command_as_sent_then_clamps():
    fci = started({"rate_limiter": True})
    out = fci.cycle(np.array([500.0, 0, 0, 0, 0, 0, -500.0]), Q_HOME, DQ0)
    assert not out.errors and out.rate_limited == 1
    assert_allclose(out.tau_d, [1.0, 0, 0, 0, 0, 0, -1.0], atol=1e-12)


def test_recovery_is_refused_while_a_control_loop_runs():
    fci = started()
    ramp_to(fci, [2.0, 0, 0, 0, 0, 0, 0])
    before = fci.state.copy()
    ok, why = fci.recover()
    assert not ok and "control loop is running" in why
    # nothing changed: the loop keeps running with its torque, and the next legal command is taken
    assert fci.state.mode is RobotMode.Move
    assert_allclose(fci.state.tau_d, before.tau_d)
    out = fci.cycle(np.array([2.5, 0, 0, 0, 0, 0, 0]), Q_HOME, DQ0)
    assert not out.errors and out.command_ok
    # after an abort (the loop's 20th lost packet) it is accepted and names what it cleared
    fci.abort(COMMUNICATION_CONSTRAINTS_VIOLATION)
    ok, why = fci.recover()
    assert ok and COMMUNICATION_CONSTRAINTS_VIOLATION in why and fci.state.mode is RobotMode.Idle
    assert fci.recover() == (True, "no error to recover from")


def test_guiding_moves_the_arm_back_inside_the_limits():
    fci = started()
    p = fci.params
    q = Q_HOME.copy()
    q[3] = p.q_max[3] + 0.02  # joint 4 beyond its upper limit (-0.0698 rad)
    q[5] = p.q_min[5] - 0.01  # joint 6 below its lower limit
    out = fci.cycle(ZERO, q, DQ0)
    assert out.errors == (JOINT_POSITION_LIMITS_VIOLATION,)
    # recovering without moving re-trips at the next start: the arm is still outside
    assert fci.recover()[0]
    assert fci.cycle(ZERO, q, DQ0).errors == (JOINT_POSITION_LIMITS_VIOLATION,)
    ok, why, target = fci.guide(q)
    assert ok and "4, 6" in why and fci.state.mode is RobotMode.Guiding
    m = p.limit_recovery_margin
    expect = q.copy()
    expect[3] = p.q_max[3] - m
    expect[5] = p.q_min[5] + m
    assert_allclose(target, expect, rtol=0, atol=0)
    assert fci.inside_limits(target) and not fci.inside_limits(q)
    # in Guiding no command is taken
    assert fci.cycle(ZERO, target, DQ0).stopped
    assert fci.recover()[0]
    out = fci.cycle(ZERO, target, DQ0)
    assert out.mode is RobotMode.Move and not out.errors


def test_guiding_is_refused_while_running():
    fci = started()
    ok, why, target = fci.guide(Q_HOME)
    assert not ok and target is None and "running" in why and fci.state.mode is RobotMode.Move


def test_reflexes_are_on_by_default_with_franka_ros2_thresholds():
    p = FCI_SCHEMA.defaults()
    assert p.reflex is True
    assert_allclose(p.reflex_upper, [35.0, 35.0, 32.0, 30.0, 29.0, 27.0, 24.0])
    assert_allclose(p.cartesian_reflex_lower, [30.0, 30.0, 30.0, 25.0, 25.0, 25.0])
    assert_allclose(p.cartesian_reflex_upper, [40.0, 40.0, 40.0, 35.0, 35.0, 35.0])
    out = started().cycle(ZERO, Q_HOME, DQ0, np.array([0, 0, 0, 0, 0, 0, -25.0]))
    assert out.new_errors == (JOINT_REFLEX,)


def test_cartesian_reflex_on_the_wrench_estimate():
    from adbsmc_ros.fci.rules import CARTESIAN_REFLEX

    fci = started()
    w = np.array([0.0, 0.0, 35.0, 0.0, 0.0, 0.0])  # above the 30 N contact level, below 40 N
    out = fci.cycle(ZERO, Q_HOME, DQ0, ZERO, w)
    assert not out.errors and out.cartesian_contact.tolist() == [False, False, True, False, False, False]
    out = fci.cycle(ZERO, Q_HOME, DQ0, ZERO, np.array([0.0, 0.0, 0.0, 0.0, -36.0, 0.0]))  # torque y > 35 N·m
    assert out.new_errors == (CARTESIAN_REFLEX,) and out.stopped and out.mode is RobotMode.Reflex
    off = started({"reflex": False})
    assert not off.cycle(ZERO, Q_HOME, DQ0, ZERO, np.full(6, 1e3)).errors
    with pytest.raises(ValueError, match="wrench_ext_hat"):
        off.cycle(ZERO, Q_HOME, DQ0, ZERO, np.zeros(7))


def test_recovery_margin_must_leave_room():
    with pytest.raises(ParameterError, match="limit_recovery_margin"):
        FciRules({"q_min": [-0.1] * 7, "q_max": [0.1] * 7, "limit_recovery_margin": 0.1})
    with pytest.raises(ParameterError, match="cartesian_reflex_lower"):
        FciRules({"cartesian_reflex_lower": [50.0] * 6})
