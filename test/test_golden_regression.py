"""Bag-based regression: the golden bag in test/data/golden/ (recorded by tools/make_golden_bag.py from
a lockstep ROS 2 graph run) against today's code.

This is a *change detector*, not a correctness proof: correctness is tested elsewhere against physics
and identities. A lockstep graph run equals the offline run bit for bit (test_closed_loop_graph.py),
so today's offline run must reproduce the recorded trajectory. When a change to the controller, the
plant or a scenario is intended, regenerate the bag with the command in its provenance.json and say
so in the commit.
"""
import json
import os
import subprocess
import sys

import numpy as np
import pytest

from adbsmc_ros.experiments.bags import read_run
from adbsmc_ros.experiments.offline_panda import run_offline

GOLDEN = os.path.join(os.path.dirname(__file__), "data", "golden", "adbsmc_random_2s")
BAG = os.path.join(GOLDEN, "bag")
# Same code, same pinned libraries, same machine kind: the trajectory is reproduced exactly; 1e-9 rad
# leaves room for a BLAS/CPU-dispatch difference in the last bits, far below any control effect (the
# tracking error itself is ~1e-4 rad).
REGRESSION_TOL = 1e-9


@pytest.fixture(scope="module")
def golden():
    with open(os.path.join(GOLDEN, "provenance.json"), encoding="utf-8") as fh:
        prov = json.load(fh)
    return prov, read_run(BAG, prov["controller"], prov["scenario"])


def test_golden_bag_reads_with_both_readers(golden):
    prov, run = golden
    assert run.t.size == round(prov["duration_s"] / 0.001)
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    counts = {}
    with open(os.path.join(BAG, "bag.mcap"), "rb") as fh:
        for _schema, channel, _message, decoded in make_reader(fh, decoder_factories=[DecoderFactory()]).iter_decoded_messages():
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
            if channel.topic == "/joint_states":
                assert len(decoded.position) == 7 and np.all(np.isfinite(decoded.position))
    assert counts == prov["messages"]


def test_golden_metrics_recompute_from_the_bag(golden):
    _, run = golden
    with open(os.path.join(GOLDEN, "metrics.json"), encoding="utf-8") as fh:
        stored = json.load(fh)[0]
    again = run.metrics(stored["settled"]["from_s"])
    for part in ("whole", "settled"):
        np.testing.assert_allclose(again[part]["rmse"], stored[part]["rmse"], rtol=0, atol=1e-15)
        np.testing.assert_allclose(again[part]["max_abs"], stored[part]["max_abs"], rtol=0, atol=1e-15)


def test_todays_code_reproduces_the_golden_trajectory(golden):
    prov, run = golden
    now = run_offline(prov["controller"], prov["scenario"], duration=prov["duration_s"])
    assert now.t.size == run.t.size
    dq = np.abs(now.q - run.q).max()
    assert dq <= REGRESSION_TOL, (
        f"the trajectory moved by {dq:.3e} rad from the golden bag ({prov['commit']}); if intended, "
        f"regenerate with: {prov['command']}")
    # torques: 1e-7 N·m, the same last-bits allowance scaled by the loop gain (~1e3 N·m/rad)
    np.testing.assert_allclose(now.tau, run.tau, rtol=0, atol=1e-7, err_msg="commanded torques moved")


def test_report_cli_on_the_golden_bag(tmp_path):
    res = subprocess.run([os.path.join(os.path.dirname(sys.executable), "adbsmc"), "report", BAG, "--out", str(tmp_path),
                          "--joints", "1,2", "--no-plots"], capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    out = json.loads((tmp_path / "metrics.json").read_text())
    assert out[0]["joints"] == ["panda_joint1", "panda_joint2"]
