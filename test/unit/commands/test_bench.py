"""``adbsmc bench``'s pure parts: percentiles, targets as ratios to the floor, the record's schema, the
table. No timing is asserted (those figures belong to the bench itself, not to a test)."""
import numpy as np
import pytest

from adbsmc_ros.bench import measures as speed


NODES = ("bridge", "controller", "injector", "recorder")


def synthetic_record(step_p50=10.0, floor_p50=3.0, echo_p50=300.0, graph_rate=2500.0, success=0.99,
                     echo_on_time=0.99, rss_growth=0.2, cpu_total=700.0, echo_cpu=383.0, violations=0, stalls=0,
                     fifo=True, fci_answered=0.99, fci_violations=0, server_pace=1.0, make_run=12.0, node_cycle=20.0):
    fifo_sched = {"policy": "SCHED_FIFO" if fifo else "SCHED_OTHER", "priority": 80 if fifo else 0}
    return {
        "floor": {"dynamics_us": {"p50": floor_p50, "p99": 4.0, "max": 9.0}, "echo_on_time": echo_on_time,
                  "echo_rtt_us": {"p50": echo_p50, "p99": 900.0, "max": 5000.0},
                  "echo_cpu_us_per_round_trip": echo_cpu,
                  "wakeup_latency_us": {"p50": 10.0, "p99": 40.0, "max": 25000.0 if stalls else 900.0},
                  "stalls_over_20ms": stalls},
        "controller_step_us": {c: {"p50": step_p50, "p99": 30.0, "max": 300.0} for c in speed.CONTROLLER_NAMES},
        "node_cycle_us": {"adbsmc": {"p50": node_cycle, "p99": 80.0, "max": 500.0}},
        "offline_rtf": {"panda": 30.0, "twolink": 150.0},
        "offline_setup_s": {"panda": 0.4, "twolink": 0.1},
        "lockstep": {"graph_cycles_per_s": graph_rate, "bridge_cycles_per_s": 2800.0,
                     "cpu_us_per_step": {**{n: cpu_total / 4 for n in NODES}, "total": cpu_total}},
        "realtime": {"duration_s": 60.0, "success_rate": success, "missed": 600, "max_consecutive_missed": 3,
                     "violations": violations, "bridge_overruns": None,
                     "rtt_us": {"p50": 400.0, "p99": 1200.0, "max": 9000.0},
                     "rss_mb": {n: {"start": 100.0, "end": 100.0 + rss_growth} for n in NODES},
                     "cpu_us_per_step": {**{n: 100.0 for n in NODES}, "total": 400.0},
                     "scheduling": {"bridge": fifo_sched, "controller": fifo_sched}},
        "fci_peer": {"answered_in_cycle": fci_answered, "success_rate": 0.999, "lost": 3, "violations": fci_violations,
                     "rtt_us": {"p50": 300.0, "p99": 800.0, "max": 2000.0}, "server_pace": server_pace,
                     "server_pace_asked": 1.0, "server_held_pace": server_pace >= speed.SERVER_PACE_HELD},
        "make_run": {"wall_s": make_run, "after_last_step_s": 2.0},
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
    """Issue 15's targets: each bound is the issue's factor times the floor of the same record."""
    r = synthetic_record()
    t = speed.evaluate_targets(r)
    assert set(t) == set(speed.TARGETS)
    assert t["adbsmc_step_p50"]["bound"] == pytest.approx(4 * 3.0) and t["adbsmc_step_p50"]["pass"] is True
    assert t["adbsmc_step_p99"]["bound"] == pytest.approx(10 * 4.0) and t["adbsmc_step_p99"]["pass"] is True
    assert t["node_cycle_p50"]["bound"] == pytest.approx(8 * 3.0) and t["node_cycle_p50"]["pass"] is True
    assert t["cpu_per_step"]["bound"] == pytest.approx(2 * 383.0) and t["cpu_per_step"]["pass"] is True
    assert t["graph_lockstep"]["bound"] == pytest.approx(0.6 * 1e6 / 300.0) and t["graph_lockstep"]["pass"] is True
    assert t["realtime_success"]["bound"] == pytest.approx(0.985) and t["realtime_success"]["pass"] is True
    assert t["realtime_violations"]["pass"] is True
    assert t["offline_panda"]["bound"] == 25.0 and t["offline_panda"]["pass"] is True
    assert t["offline_twolink"]["bound"] == 200.0 and t["offline_twolink"]["pass"] is False  # 150x
    assert t["offline_setup"]["value"] == pytest.approx(0.4) and t["offline_setup"]["pass"] is True  # the slowest
    assert t["memory"]["value"] == pytest.approx(0.2) and t["memory"]["pass"] is True
    assert t["fci_peer_answered"]["bound"] == pytest.approx(0.985) and t["fci_peer_answered"]["pass"] is True
    assert t["fci_peer_violations"]["pass"] is True
    assert t["make_run"]["bound"] == 15.0 and t["make_run"]["pass"] is True
    # the same machine twice as slow: the same verdicts for what scales with the floor
    slow = speed.evaluate_targets(synthetic_record(step_p50=20.0, floor_p50=6.0, echo_p50=600.0, graph_rate=1250.0,
                                                   cpu_total=1400.0, echo_cpu=766.0))
    assert slow["adbsmc_step_p50"]["pass"] and slow["graph_lockstep"]["pass"] and slow["cpu_per_step"]["pass"]
    # and each can fail
    bad = speed.evaluate_targets(synthetic_record(step_p50=13.0, graph_rate=1000.0, success=0.9, rss_growth=3.0,
                                                  cpu_total=800.0, violations=1, fci_answered=0.98, fci_violations=2,
                                                  make_run=16.0, node_cycle=25.0))
    for name in ("adbsmc_step_p50", "node_cycle_p50", "cpu_per_step", "graph_lockstep", "realtime_success",
                 "realtime_violations", "memory", "fci_peer_answered", "fci_peer_violations", "make_run"):
        assert bad[name]["pass"] is False, name
    # a single number for the set-up is read as well as one per runner
    r["offline_setup_s"] = 1.5
    assert speed.evaluate_targets(r)["offline_setup"]["pass"] is False


def test_realtime_targets_speak_of_sched_fifo_and_our_own_stalls():
    """A violation in a window where the machine itself stalled >= 20 ms is not ours to judge; one
    without such a stall is; a run that did not get SCHED_FIFO is not the run the targets speak of."""
    ours = speed.evaluate_targets(synthetic_record(violations=1, stalls=0))["realtime_violations"]
    assert ours["pass"] is False and ours["note"] is None
    machine = speed.evaluate_targets(synthetic_record(violations=1, stalls=2))["realtime_violations"]
    assert machine["pass"] is None and "stall" in machine["note"] and machine["value"] == 1
    # a stall without a violation: nothing to excuse, the target passes
    assert speed.evaluate_targets(synthetic_record(violations=0, stalls=1))["realtime_violations"]["pass"] is True
    no_fifo = speed.evaluate_targets(synthetic_record(violations=0, fifo=False))
    assert no_fifo["realtime_violations"]["pass"] is None and "SCHED_FIFO" in no_fifo["realtime_violations"]["note"]
    assert no_fifo["realtime_success"]["pass"] is None
    # without the scheduling recorded the run is judged as it is
    r = synthetic_record(violations=1)
    del r["realtime"]["scheduling"]
    assert speed.evaluate_targets(r)["realtime_violations"]["pass"] is False


def test_fci_peer_targets_only_where_franka_sim_held_its_pace():
    slow = speed.evaluate_targets(synthetic_record(fci_answered=0.5, fci_violations=1, server_pace=0.9))
    for name in ("fci_peer_answered", "fci_peer_violations"):
        assert slow[name]["pass"] is None and "pace" in slow[name]["note"], name
    held = speed.evaluate_targets(synthetic_record(fci_answered=0.5, server_pace=speed.SERVER_PACE_HELD))
    assert held["fci_peer_answered"]["pass"] is False


def test_a_target_without_its_measurement_is_not_judged():
    r = synthetic_record()
    r["floor"]["echo_rtt_us"]["p50"] = None
    r["floor"]["echo_cpu_us_per_round_trip"] = None
    r["realtime"]["rss_mb"] = {}
    del r["offline_setup_s"]
    r["fci_peer"] = speed.fci_peer_record({"skipped": "franka-sim is not installed"})
    r["make_run"] = {"wall_s": None}
    t = speed.evaluate_targets(r)
    for name in ("graph_lockstep", "cpu_per_step", "memory", "offline_setup", "fci_peer_answered",
                 "fci_peer_violations", "make_run"):
        assert t[name]["pass"] is None and t[name]["value"] is None, name
    assert t["adbsmc_step_p50"]["pass"] is True


def test_schema_names_every_required_key():
    r = synthetic_record()
    r["targets"] = speed.evaluate_targets(r)
    assert speed.missing_keys(r) == []
    del r["realtime"]["rss_mb"]["injector"]
    del r["floor"]["echo_on_time"]
    del r["offline_setup_s"]["panda"]
    del r["lockstep"]["cpu_us_per_step"]["recorder"]
    del r["fci_peer"]["server_pace"]
    missing = speed.missing_keys(r)
    assert "floor.echo_on_time" in missing and "offline_setup_s.panda" in missing
    assert "realtime.rss_mb.injector.start" in missing and "realtime.rss_mb.injector.end" in missing
    assert "lockstep.cpu_us_per_step.recorder" in missing and "fci_peer.server_pace" in missing


def test_table_shows_floor_ratios_and_verdicts():
    r = synthetic_record()
    r["targets"] = speed.evaluate_targets(r)
    text = speed.format_table(r)
    assert "adbsmc step" in text and "3.3x" in text  # 10 / 3
    assert "PASS" in text and "FAIL" in text
    assert "offline Panda: loop [x real time] / set-up [s]" in text and "30.0 / 0.40" in text
    assert "1.83x" in text  # lockstep CPU per step 700 / echo CPU per round trip 383
    r = synthetic_record(violations=1, stalls=1)
    r["targets"] = speed.evaluate_targets(r)
    assert "not judged: the machine stalled" in speed.format_table(r)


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


@pytest.mark.parametrize("source", ["array", "cdr"])
def test_node_cycle_timing_runs_the_control_loop(source):
    out = speed.time_node_cycle(30, source=source)
    assert out.shape == (30,) and np.all(np.isfinite(out)) and np.all(out > 0)
    with pytest.raises(ValueError, match="source"):
        speed.time_node_cycle(3, source="bytes")
