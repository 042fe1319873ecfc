"""`adbsmc paper` end to end through the console script: files, the metrics.json contract, figures."""
import json
import os
import subprocess
import sys

import pytest

from adbsmc_ros.core.metrics import METRIC_KEYS

BIN = os.path.join(os.path.dirname(sys.executable), "adbsmc")


def run(*args, **kw):
    return subprocess.run([BIN, *args], capture_output=True, text=True, timeout=300, **kw)


@pytest.fixture(scope="module")
def paper_out(tmp_path_factory):
    out = tmp_path_factory.mktemp("paper")
    res = run("paper", "--case", "two", "--duration", "6", "--out", str(out))
    assert res.returncode == 0, res.stderr
    return out, res.stdout


def test_writes_table_metrics_and_figures(paper_out):
    out, stdout = paper_out
    assert "[4/4]" in stdout  # progress lines
    table = (out / "table.md").read_text()
    assert "| ADBSMC | 0.0121 |" in table  # the paper's Case Two RMSE beside ours
    for f in ("case_two_tracking.png", "case_two_torques.png", "case_two_h_hat.png", "case_two_observer.png"):
        assert (out / f).stat().st_size > 10_000, f
    runs = json.loads((out / "metrics.json").read_text())
    assert [r["controller"] for r in runs] == ["smc", "t2f_sfosmc", "aismc", "adbsmc"]
    for r in runs:
        assert r["scenario"] == "case_two"
        assert r["joints"] == ["joint1", "joint2"]
        assert r["duration_s"] == pytest.approx(6.0)
        for part in ("whole", "settled"):
            for k in METRIC_KEYS:
                assert k in r[part]
            assert len(r[part]["rmse"]) == 2
            assert r[part]["max_abs_pooled"] >= r[part]["rmse_pooled"] >= 0
        assert r["settled"]["from_s"] == 5.0


def test_bad_arguments_give_clear_errors(tmp_path):
    res = run("paper", "--duration", "2", "--out", str(tmp_path))
    assert res.returncode == 2 and "settle_from" in res.stderr
    bad = tmp_path / "bad.yaml"
    bad.write_text("/**:\n  ros__parameters:\n    adbsmc:\n      gamma2: 3.0\n")
    res = run("paper", "--config", str(bad), "--out", str(tmp_path))
    assert res.returncode == 2 and "adbsmc.gamma2" in res.stderr
