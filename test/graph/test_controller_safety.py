"""What keeps a torque from lingering on the arm: the smooth start's absolute bound and ramp-down, a
failing law, and the controller node's watchdog (a real node in a subprocess, crafted states)."""
from __future__ import annotations

import numpy as np
from numpy.testing import assert_allclose

from adbsmc_ros.core.smooth_start import PANDA_TAU_MAX, SmoothStart
from adbsmc_ros.graph.supervisor import Graph

STEP = 0.9  # N·m per 1 ms cycle: SmoothStart's default rate bound (0.9 · FCI's 1000 N·m/s)


def test_absolute_bound_holds_and_is_approached_at_the_rate_bound():
    ss = SmoothStart(7, 0.001, tau_max=PANDA_TAU_MAX)
    ss.filter(np.zeros(7))
    outs = np.array([ss.filter(np.full(7, 500.0))[0] for _ in range(200)])
    assert np.all(np.abs(np.diff(outs, axis=0)) <= STEP + 1e-12)
    assert_allclose(outs[-1], PANDA_TAU_MAX)  # 87 N·m needs 97 cycles at 0.9 N·m per cycle
    assert ss.state.limited == 200


def test_ramp_down_reaches_exact_zero_at_the_rate_bound():
    ss = SmoothStart(7, 0.001)
    ss.filter(np.zeros(7))
    for _ in range(10):
        ss.filter(np.array([5.0, -5.0, 2.0, 0.0, 1.0, -1.0, 0.3]))
    start = ss.state.tau.copy()
    outs = [ss.ramp_down() for _ in range(10)]
    assert np.all(np.abs(np.diff(np.vstack([start] + outs), axis=0)) <= STEP + 1e-12)
    n_needed = int(np.ceil(np.abs(start).max() / STEP))
    assert np.all(outs[n_needed - 1] == 0.0) and np.any(outs[n_needed - 2] != 0.0)


def test_watchdog_ramps_the_command_to_zero_when_states_stop(tmp_path, monkeypatch):
    """Answer a burst of states far from the reference (the output ramps up), then stop: with
    watchdog_timeout = 50 ms the node itself ramps its command to exactly 0 at the rate bound, and then
    stays silent."""
    from sensor_msgs.msg import JointState

    from test_closed_loop_graph import CONTROLLER, _state, answer_state0, crafted_client

    with Graph(log_dir=tmp_path / "logs") as g:
        g.start_node("controller", CONTROLLER, expect_exit=False,
                     params={"max_state_age": 0.0, "warn_period": 0.0, "watchdog_timeout": 0.05})
        g.wait_for_output("controller", "ready", timeout=60)
        got = []
        with crafted_client(g, monkeypatch, lambda m: got.append(np.array(m.data)), command_depth=1000) as (
                publish, spin_for):
            answer_state0(publish, spin_for, got)
            off = _state(JointState, 0).position.tolist()
            off[0] += 0.3  # 0.3 rad off the reference on joint 1: the law asks for a large torque
            for k in range(1, 21):  # ~1 ms apart (well inside the 50 ms watchdog)
                publish(_state(JointState, k, q=off))
                spin_for(0.0)
            spin_for(1.0)
    taus = np.array(got)
    peak = np.abs(taus).max()
    assert peak > 2 * STEP, f"the burst must build up a torque to ramp down (peak {peak:.2f} N·m)"
    assert np.all(np.abs(np.diff(taus, axis=0)) <= STEP + 1e-9), "a step above the rate bound"
    assert np.all(taus[-1] == 0.0), f"the last command is not zero: {taus[-1]}"
    i_peak = int(np.argmax(np.abs(taus).max(axis=1)))
    tail = np.abs(taus[i_peak:]).max(axis=1)
    assert np.all(np.diff(tail) <= 1e-12), "the ramp to zero is not monotone"
    assert "ramping the torque to 0" in g.nodes["controller"].output()
