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


@pytest.mark.graph
@pytest.mark.slow
def test_a_short_lockstep_soak_records_every_node_and_a_complete_bag(tmp_path):
    from adbsmc_ros.bench.soak import NODES, soak_phase

    rec = soak_phase("lockstep", 0.25, str(tmp_path / "lockstep"), sample_period=3.0, log=None)
    s = rec["samples"]
    assert len(s["t_s"]) >= 4 and all(len(s[f"rss_{k}"]) == len(s["t_s"]) for k in NODES)
    assert all(np.isfinite(s[f"rss_{k}"]).all() and min(s[f"rss_{k}"]) > 10.0 for k in NODES)  # MB: real processes
    assert s["sim_s"][-1] > 0.0 and rec["failed"] is None
    assert rec["bag"]["closed"] and rec["bag"]["complete"], rec["bag"]  # every state the bridge published
    assert rec["violations"]["count"] == 0 and rec["bridge"]["misses_timeout"] == 0
    assert rec["checks"]["memory"] is None  # 15 s is all warm-up: no verdict, rather than a false one
    assert set(rec["exit"]) == set(NODES) and all(v == 0 for v in rec["exit"].values()), rec["exit"]
