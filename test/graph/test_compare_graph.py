"""`adbsmc compare --runner graph` goes through the lockstep ROS 2 graph and gives the offline numbers."""
import json

import pytest

from adbsmc_ros.studies.compare import run_compare


def test_graph_runner_equals_offline_runner(tmp_path):
    kw = dict(scenario="joint_step", duration=1.5, controllers=("adbsmc",), plots_on=False, log=lambda *a: None)
    run_compare(out=str(tmp_path / "off"), runner="offline", **kw)
    run_compare(out=str(tmp_path / "graph"), runner="graph", **kw)
    off = json.loads((tmp_path / "off" / "metrics.json").read_text())
    graph = json.loads((tmp_path / "graph" / "metrics.json").read_text())
    assert (tmp_path / "graph" / "graph_runs" / "adbsmc" / "bag").is_dir()
    # lockstep is bit-identical to offline and the bag stores float64 exactly, so the metrics agree;
    # 1e-12 rad leaves room only for summation-order round-off in the metric itself
    for part in ("whole", "settled"):
        assert off[0][part]["rmse"] == pytest.approx(graph[0][part]["rmse"], abs=1e-12)
        assert off[0][part]["max_abs"] == pytest.approx(graph[0][part]["max_abs"], abs=1e-12)
