"""``adbsmc bench``'s pure parts: percentiles, targets as ratios to the floor, the record's schema, the
table. No timing is asserted (those figures belong to the bench itself, not to a test)."""
import numpy as np
import pytest

from adbsmc_ros.experiments import measures as speed


def synthetic_record(step_p50=20.0, floor_p50=3.0, echo_p50=300.0, graph_rate=2500.0, success=0.99,
                     echo_on_time=0.99, rss_growth=0.2):
    nodes = ("bridge", "controller", "injector", "recorder")
    return {
        "floor": {"dynamics_us": {"p50": floor_p50, "p99": 4.0, "max": 9.0}, "echo_on_time": echo_on_time,
                  "echo_rtt_us": {"p50": echo_p50, "p99": 900.0, "max": 5000.0}},
        "controller_step_us": {c: {"p50": step_p50, "p99": 60.0, "max": 300.0} for c in speed.CONTROLLER_NAMES},
        "offline_rtf": {"panda": 25.0, "twolink": 80.0},
        "offline_setup_s": {"panda": 0.9, "twolink": 0.05},
        "lockstep": {"graph_cycles_per_s": graph_rate, "bridge_cycles_per_s": 2800.0},
        "realtime": {"duration_s": 60.0, "success_rate": success, "missed": 600, "max_consecutive_missed": 3,
                     "violations": 0, "bridge_overruns": None, "rtt_us": {"p50": 400.0, "p99": 1200.0, "max": 9000.0},
                     "rss_mb": {n: {"start": 100.0, "end": 100.0 + rss_growth} for n in nodes}},
    }


def test_percentiles_match_the_definition():
    """Linear-interpolated percentiles of 0..100 µs (given in seconds) are the values themselves."""
    s = np.arange(101) * 1e-6
    p = speed.percentiles_us(np.random.default_rng(0).permutation(s))
    assert p["p50"] == pytest.approx(50.0) and p["p99"] == pytest.approx(99.0) and p["max"] == pytest.approx(100.0)
    assert p["count"] == 101
    assert speed.percentiles_us(np.array([2000, 1000]), unit_s=1e-9)["max"] == pytest.approx(2.0)
    assert speed.percentiles_us([])["p50"] is None


def test_targets_are_ratios_to_the_floor():
    r = synthetic_record()
    t = speed.evaluate_targets(r)
    assert set(t) == set(speed.TARGETS)
    assert t["adbsmc_step_p50"]["bound"] == pytest.approx(8 * 3.0) and t["adbsmc_step_p50"]["pass"] is True
    assert t["adbsmc_step_p99"]["bound"] == pytest.approx(20 * 4.0) and t["adbsmc_step_p99"]["pass"] is True
    assert t["graph_lockstep"]["bound"] == pytest.approx(0.6 * 1e6 / 300.0) and t["graph_lockstep"]["pass"] is True
    assert t["realtime_success"]["bound"] == pytest.approx(0.985) and t["realtime_success"]["pass"] is True
    assert t["offline_panda"]["pass"] is True and t["offline_twolink"]["pass"] is False
    assert t["memory"]["value"] == pytest.approx(0.2) and t["memory"]["pass"] is True
    # the same machine twice as slow: the same verdicts for what scales with the floor
    slow = speed.evaluate_targets(synthetic_record(step_p50=40.0, floor_p50=6.0, echo_p50=600.0, graph_rate=1250.0))
    assert slow["adbsmc_step_p50"]["pass"] and slow["graph_lockstep"]["pass"]
    # and each can fail
    bad = speed.evaluate_targets(synthetic_record(step_p50=25.0, graph_rate=1000.0, success=0.9, rss_growth=3.0))
    for name in ("adbsmc_step_p50", "graph_lockstep", "realtime_success", "memory"):
        assert bad[name]["pass"] is False, name


def test_a_target_without_its_measurement_is_not_judged():
    r = synthetic_record()
    r["floor"]["echo_rtt_us"]["p50"] = None
    r["realtime"]["rss_mb"] = {}
    t = speed.evaluate_targets(r)
    assert t["graph_lockstep"]["pass"] is None and t["memory"]["pass"] is None
    assert t["adbsmc_step_p50"]["pass"] is True


def test_schema_names_every_required_key():
    r = synthetic_record()
    r["targets"] = speed.evaluate_targets(r)
    assert speed.missing_keys(r) == []
    del r["realtime"]["rss_mb"]["injector"]
    del r["floor"]["echo_on_time"]
    del r["offline_setup_s"]["panda"]
    missing = speed.missing_keys(r)
    assert "floor.echo_on_time" in missing and "offline_setup_s.panda" in missing
    assert "realtime.rss_mb.injector.start" in missing and "realtime.rss_mb.injector.end" in missing


def test_table_shows_floor_ratios_and_verdicts():
    r = synthetic_record()
    r["targets"] = speed.evaluate_targets(r)
    text = speed.format_table(r)
    assert "adbsmc step" in text and "6.7x" in text  # 20 / 3
    assert "PASS" in text and "FAIL" in text
    assert "offline Panda: loop [x real time] / set-up [s]" in text and "25.0 / 0.90" in text


def test_realtime_record_reads_a_bridge_summary():
    """From the bridge summary layout (today's keys); bridge_overruns is None when not reported."""
    summary = {"control_dt": 0.001, "cycles_since_first_command": 5000, "commands_in_time_fraction": 0.98,
               "fci": {"lost": 100}, "max_consecutive_misses": 4,
               "error_events": [{"error": "communication_constraints_violation", "step": 10}],
               "realtime": {"late_commands": 7}, "latency": {"p50_us": 400.0, "p99_us": 900.0, "max_us": 5e3}}
    rt = speed.realtime_record({"summary": summary, "rss_mb": {"bridge": {"start": 1.0, "end": 1.5, "max": 1.5}}},
                               60.0)
    assert rt["duration_s"] == pytest.approx(5.0) and rt["missed"] == 100 and rt["violations"] == 1
    assert rt["violation_names"] == ["communication_constraints_violation"]
    assert rt["bridge_overruns"] is None and rt["bridge_overruns_reported"] is False
    summary["bridge_overruns"] = 3
    rt = speed.realtime_record({"summary": summary, "rss_mb": {}}, 60.0)
    assert rt["bridge_overruns"] == 3 and rt["bridge_overruns_reported"] is True


def test_controller_step_timing_runs_every_controller():
    """A tiny in-process run: every controller and the floor give one sample per step, all finite > 0."""
    out = speed.time_controller_steps(40, blocks=2)
    assert set(out) == {"floor", *speed.CONTROLLER_NAMES}
    for name, v in out.items():
        assert v.shape == (40,) and np.all(np.isfinite(v)) and np.all(v > 0), name


@pytest.mark.parametrize("which", ["panda", "twolink"])
def test_offline_rtf_times_the_loop_apart_from_the_set_up(which):
    """A 50 ms run: the loop's and the set-up's wall times are separate parts of the whole (no value asserted)."""
    r = speed.offline_rtf(which, duration=0.05)
    assert r["sim_s"] == 0.05 and r["setup_s"] > 0 and r["loop_s"] > 0
    assert r["setup_s"] + r["loop_s"] <= r["wall_s"]
    assert r["rtf"] == r["sim_s"] / r["loop_s"]


def test_node_cycle_timing_runs_the_control_loop():
    out = speed.time_node_cycle(30)
    assert out.shape == (30,) and np.all(np.isfinite(out)) and np.all(out > 0)
