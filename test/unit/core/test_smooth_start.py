"""What keeps a torque from lingering on the arm, without a node: the smooth start's absolute bound and its
ramp-down, at the rate bound (the controller node's watchdog on a real node: test/graph/test_controller_safety.py)."""
from __future__ import annotations

import numpy as np
from numpy.testing import assert_allclose

from adbsmc_ros.core.smooth_start import PANDA_TAU_MAX, SmoothStart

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
