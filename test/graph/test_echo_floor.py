"""The echo floor of `adbsmc bench` on a real graph: two processes answering each other (the unit tests of the accounting: test/unit/commands/test_accounting.py)."""

import pytest

from adbsmc_ros.bench import measures


def test_echo_floor_reports_its_window_and_both_processes_cpu(tmp_path):
    """The real two-process echo for 1 s: every ping is accounted (answered or lost), the JSON carries
    the measured window, and both processes' CPU over it is found (> 0: they ran). No timing judged."""
    import json

    e = measures.echo_floor(1.0, str(tmp_path))
    assert e["pings"] == 1000
    raw = json.loads((tmp_path / "echo_events.json").read_text())
    assert raw["answered"] + raw["lost"] == raw["pings"] == 1000
    assert raw["t_first_ns"] < raw["t_last_ns"]
    cpu = e["cpu_us_per_round_trip"]
    assert cpu["ping"] > 0 and cpu["pong"] > 0 and cpu["total"] == pytest.approx(cpu["ping"] + cpu["pong"])
