"""FCI torque-loop rules, one test per rule (pure Python: no ROS, no MuJoCo).

The lost-packet rules (20 misses in a row, the 100-cycle success rate) are the loop's: test_fci_loop.py.
"""
from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose

from adbsmc_ros.core.params import ParameterError
from sim_bridge.fci import (
    COMMUNICATION_CONSTRAINTS_VIOLATION,
    CONTROLLER_TORQUE_DISCONTINUITY,
    FCI_SCHEMA,
    JOINT_POSITION_LIMITS_VIOLATION,
    JOINT_REFLEX,
    JOINT_VELOCITY_VIOLATION,
    FciLoop,
    RobotMode,
)

Q_HOME = np.array([0.0, -np.pi / 4, 0.0, -3 * np.pi / 4, 0.0, np.pi / 2, np.pi / 4])
DQ0 = np.zeros(7)
ZERO = np.zeros(7)
# One cycle may change each torque by τ̇_max·dt = 1000 N·m/s · 1 ms = 1 N·m; steps of 0.5 N·m are legal.
STEP = 0.5


def started(params=None):
    fci = FciLoop(params)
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
    fci = FciLoop()
    for _ in range(50):
        out = fci.cycle(None, Q_HOME, DQ0)
    assert out.mode is RobotMode.Idle and out.stopped and not out.errors and not fci.running
    assert_allclose(out.tau_d, 0.0)
    out = fci.cycle(ZERO, Q_HOME, DQ0)
    assert out.mode is RobotMode.Move and out.command_ok and fci.running


def test_first_command_must_be_near_zero():
    tol = FCI_SCHEMA.defaults()["first_command_tol"]
    ok = FciLoop().cycle(np.full(7, 0.9 * tol), Q_HOME, DQ0)
    assert not ok.errors and not ok.stopped
    bad = FciLoop().cycle(np.array([0, 0, 0, 5.0, 0, 0, 0]), Q_HOME, DQ0)
    assert bad.errors == (CONTROLLER_TORQUE_DISCONTINUITY,) and bad.stopped and bad.mode is RobotMode.Reflex
    assert_allclose(bad.tau_d, 0.0)
    # with the rate limiter the first command is ramped from τ_d = 0 instead
    limited = FciLoop({"rate_limiter": True}).cycle(np.array([0, 0, 0, 5.0, 0, 0, 0]), Q_HOME, DQ0)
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


@pytest.mark.parametrize("bad", [np.array([0, 0, np.nan, 0, 0, 0, 0]), np.array([0, 0, np.inf, 0, 0, 0, 0]),
                                 np.zeros(6), np.zeros(8), "garbage", [[0.0] * 7]])
def test_non_finite_or_wrong_size_command_is_rejected(bad):
    fci = started()
    ramp_to(fci, [1.0, 0, 0, 0, 0, 0, 0])
    out = fci.cycle(bad, Q_HOME, DQ0)
    assert out.rejected == 1 and not out.command_ok and not out.errors and not out.stopped
    assert_allclose(out.tau_d, [1.0, 0, 0, 0, 0, 0, 0])
    assert np.isfinite(out.tau_d).all()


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
        fci = FciLoop({"rate_limiter": limiter, "reflex": True})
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
        FciLoop({"reflex_lower": [40.0] * 7})
    with pytest.raises(ParameterError, match="q_min"):
        FciLoop({"q_min": [3.0] * 7})
    with pytest.raises(ParameterError, match="tau_max"):
        FciLoop({"tau_max": [87.0] * 6})
    with pytest.raises(ParameterError, match="unknown"):
        FciLoop({"tau_limit": 1.0})
