"""``adbsmc soak`` (issue 16, item 7): its judgements on constructed data, and a short lockstep phase of the
real graph (the full soak, 10 + 30 min, is ``make soak``, not part of the suite)."""
from __future__ import annotations

import numpy as np
import pytest

from adbsmc_ros.bench.soak import TARGETS, cpu_per_step_steady, rss_slope


def test_rss_slope_is_the_least_squares_slope_after_warm_up():
    t = np.arange(0.0, 600.0, 10.0)  # s
    rss = 200.0 + 0.05 * t / 60.0  # MB: 0.05 MB/min
    rss[:6] += 30.0  # a start-up bump inside the warm-up must not count
    assert rss_slope(t, rss, warmup_s=60.0) == pytest.approx(0.05, rel=1e-9)
    assert rss_slope(t[:8], rss[:8], warmup_s=60.0) is None  # fewer than 4 samples after the warm-up


def test_cpu_per_step_windows_and_the_steady_verdict():
    t = np.arange(0.0, 300.0, 10.0)
    steps = 300.0 * t  # 300 steps/s
    cpu = 2.5e-3 * steps  # 2.5 ms per step, constant
    out = cpu_per_step_steady(t, cpu, steps, warmup_s=60.0)
    assert np.allclose(out["windows_ms"], 2.5) and out["ratio"] == pytest.approx(1.0) and out["steady"]
    cpu_growing = cpu * (1.0 + t / 100.0)  # cost per step grows: a leak in time, not memory
    out = cpu_per_step_steady(t, cpu_growing, steps, warmup_s=60.0)
    assert out["ratio"] > TARGETS["cpu_per_step_ratio"] and out["steady"] is False
