"""A short lockstep soak on a real graph: every node recorded, a complete bag (docs/safety.md, Soak; the soak's pure parts: test/unit/commands/test_soak.py)."""
from __future__ import annotations

import numpy as np
import pytest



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
