"""``adbsmc bench``'s accounting (adbsmc_ros/bench/accounting.py, the per-step blocks of
measures.py): window cuts of sampled counters, per-step and per-thread figures, the wake-up probe's
reduction, py-spy's reduction, the fci_peer block, the stage selection. Constructed inputs with known
answers; the readers of /proc and the probe run for real but no timing is asserted."""
import os
import resource
import subprocess
import sys

import pytest

from adbsmc_ros.bench import accounting as acc
from adbsmc_ros.bench import record as bench
from adbsmc_ros.bench import measures


MS = 1_000_000  # ns


def test_value_at_interpolates_a_counter_and_refuses_outside_its_samples():
    series = [(0, 0), (10 * MS, 100), (20 * MS, 100), (30 * MS, 400)]
    assert acc.value_at(series, 5 * MS) == pytest.approx(50.0)
    assert acc.value_at(series, 15 * MS) == pytest.approx(100.0)
    assert acc.value_at(series, 25 * MS) == pytest.approx(250.0)
    assert acc.value_at(series, 30 * MS) == pytest.approx(400.0)
    assert acc.value_at(series, 31 * MS) is None and acc.value_at(series, -1) is None
    assert acc.value_at(series, 31 * MS, slack=2 * MS) == 400.0  # the process ended just before
    assert acc.value_at([], 0) is None
    assert acc.window_delta(series, 5 * MS, 25 * MS) == pytest.approx(200.0)


def test_per_step_is_cpu_over_the_window_divided_by_its_steps():
    """Two processes burning 0.5 and 0.25 CPU-s per wall s; 1000 steps in a 2 s window → 1000 and 500 µs."""
    tick = 0.01  # s per counter unit (USER_HZ 100)
    a = [(t * 100 * MS, 5 * t) for t in range(0, 51)]      # 50 ticks = 0.5 s CPU per 1 s
    b = [(t * 100 * MS, 2.5 * t) for t in range(0, 51)]
    out = acc.per_step({"a": a, "b": b}, 1000 * MS, 3000 * MS, 1000, tick_s=tick)
    assert out["a"] == pytest.approx(1000.0) and out["b"] == pytest.approx(500.0)
    assert out["total"] == pytest.approx(1500.0)
    short = acc.per_step({"a": a, "b": b[:5]}, 1000 * MS, 3000 * MS, 1000, tick_s=tick)
    assert short["b"] is None and short["total"] is None  # b's samples end before the window does
    assert acc.per_step({"a": a}, 0, MS, 0)["total"] is None


def test_threads_per_step_sums_threads_of_one_name_and_counts_late_and_ended_threads():
    # tid 1 main: 1 tick and 2 switches per 100 ms; tid 2/3 "dds.ev" (a pool): 3 starts at t = 100 ms,
    # 2 ends after t = 200 ms (its counters then stay)
    samples = []
    for k in range(5):
        t = k * 100 * MS
        th = {1: ("main", k, 2 * k)}
        if k <= 2:
            th[2] = ("dds.ev", 2 * k, 10 * k)
        if k >= 1:
            th[3] = ("dds.ev", k - 1, 5 * (k - 1))
        samples.append((t, th))
    out = acc.threads_per_step(samples, 0, 400 * MS, 100, tick_s=0.01)
    assert out["main"]["cpu_us"] == pytest.approx(4 * 0.01 * 1e6 / 100)
    assert out["main"]["wakeups"] == pytest.approx(8 / 100)
    assert out["dds.ev"]["threads"] == 2
    assert out["dds.ev"]["cpu_us"] == pytest.approx((4 + 3) * 0.01 * 1e6 / 100)  # 2: 0→4 ticks, 3: 0→3
    assert out["dds.ev"]["wakeups"] == pytest.approx((20 + 15) / 100)
    assert out["_all"]["cpu_us"] == pytest.approx(out["main"]["cpu_us"] + out["dds.ev"]["cpu_us"])


def test_proc_readers_see_this_process():
    assert isinstance(acc.read_proc_cpu(os.getpid()), int)
    th = acc.read_threads(os.getpid())
    assert th[os.getpid()][0] == "main" and all(len(v) == 3 for v in th.values())
    sched = acc.scheduling_of(os.getpid())
    assert sched["policy"] in ("SCHED_OTHER", "SCHED_FIFO", "SCHED_RR", "SCHED_BATCH", "SCHED_IDLE")
    sampler = acc.ProcSampler(period=0.01)
    sampler.add("me", os.getpid())
    sampler.sample(threads=True)
    sampler.sample(threads=True)
    assert len(sampler.samples["me"]) == 2 and sampler.samples["me"][0][0] < sampler.samples["me"][1][0]
    gone = subprocess.Popen([sys.executable, "-c", "pass"])
    gone.wait()
    assert acc.read_proc_cpu(gone.pid) is None and acc.read_threads(gone.pid) is None


CYCLICTEST_V = """Max CPUs = 2
Online CPUs = 2
Thread 0 Interval: 1500
       0:       0:      17
       0:       1:      15
       0:       2:   25000
       0:       3:   24000
       0:       4:      12
       0:       5:   30000
       0:       6:      11
T: 0 (26334) P:90 I:1000 C:      7 Min:      6 Act:   11 Avg:   21 Max:   30000
"""


def test_wakeup_latencies_parse_and_count_stalls_as_episodes():
    lat = acc.parse_latencies(CYCLICTEST_V)
    assert lat == [17, 15, 25000, 24000, 12, 30000, 11]
    assert acc.count_stalls(lat) == 2  # 25000, 24000 is one stall (caught up period by period), 30000 another
    st = acc.wakeup_stats(lat)
    assert st["max"] == 30000 and st["count"] == 7 and st["stalls_over_20ms"] == 2
    assert st["p50"] == 17
    assert acc.wakeup_stats([])["p99"] is None


def test_own_wakeup_probe_writes_what_the_parser_reads():
    """Our fallback probe (no cyclictest): 0.2 s at SCHED_OTHER; one line per wake-up, its policy."""
    out = subprocess.run([sys.executable, "-m", "adbsmc_ros.bench.wakeup_probe", "--priority", "0",
                          "--seconds", "0.2"], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert "# policy SCHED_OTHER 0" in out.stdout
    lat = acc.parse_latencies(out.stdout)
    assert len(lat) >= 1 and all(v >= 0 for v in lat)


def test_rt_time_limit_bounds_the_processes_started_inside():
    before = resource.getrlimit(resource.RLIMIT_RTTIME)
    with acc.rt_time_limit(0.5, 1.0) as lim:
        child = subprocess.run([sys.executable, "-c", "import resource; print(*resource.getrlimit(resource.RLIMIT_RTTIME))"],
                               capture_output=True, text=True, timeout=60)
    soft, hard = (int(v) for v in child.stdout.split())
    assert (soft, hard) == lim.limit  # inherited
    if before[1] == resource.RLIM_INFINITY:
        assert soft == 500000  # µs
    assert resource.getrlimit(resource.RLIMIT_RTTIME) == before  # given back (the hard limit only where it may)


PYSPY_RAW = """thread (11): MainThread;0x7f (libc.so.6);main (node.py:5);spin (rclpy.py:9);pthread_cond_timedwait (libc.so.6);0x7e (libc.so.6) 60
thread (11): MainThread;0x7f (libc.so.6);main (node.py:5);spin (rclpy.py:9);on_state (node.py:20);step (law.py:3) 25
thread (11): MainThread;0x7f (libc.so.6);main (node.py:5);spin (rclpy.py:9);on_state (node.py:20);publish (publisher.py:70) 10
thread (11): MainThread;0x7f (libc.so.6);main (node.py:5);spin (rclpy.py:9);take (rclpy.py:30) 5
thread (12): Thread-1;run (x.py:1) 99
"""


def test_pyspy_top_takes_out_waiting_and_ranks_the_rest():
    t = acc.pyspy_top(PYSPY_RAW, n=5)
    assert t["samples"] == 100 and t["active"] == 40 and t["idle_fraction"] == pytest.approx(0.6)
    assert t["self"][0] == ("step (law.py)", pytest.approx(25 / 40))
    assert dict(t["self"])["publish (publisher.py)"] == pytest.approx(10 / 40)
    incl = dict(t["inclusive"])
    assert incl["on_state (node.py)"] == pytest.approx(35 / 40)
    # on every active stack, or unresolved native: not an item
    assert "main (node.py)" not in incl and "spin (rclpy.py)" not in incl and "[libc.so.6]" not in incl
    assert acc.pyspy_top(PYSPY_RAW, thread="Thread-1")["active"] == 99
    assert acc.pyspy_top("")["samples"] == 0


def test_graph_accounting_needs_the_bridge_window():
    s = [(t * 100 * MS, 10 * t) for t in range(0, 31)]  # 100 ticks per s = 1 CPU-s per s
    samples = {n: s for n in measures.GRAPH_NODES}
    summary = {"t_first_command_ns": 1000 * MS, "t_end_ns": 2000 * MS, "cycles_since_first_command": 500}
    a = measures.graph_accounting(samples, {}, summary)
    tick_us = 1e6 / acc.CLK_TCK
    for n in measures.GRAPH_NODES:
        assert a["cpu_us_per_step"][n] == pytest.approx(100 * tick_us / 500)
        assert a["cpu_s_after_last_step"][n] == pytest.approx(100 / acc.CLK_TCK)  # 2 s → 3 s
    assert a["cpu_us_per_step"]["total"] == pytest.approx(4 * 100 * tick_us / 500)
    assert a["window_s"] == pytest.approx(1.0)
    none = measures.graph_accounting(samples, {}, {"cycles_since_first_command": 500})
    assert none["cpu_us_per_step"]["total"] is None and "window" in none["note"]


def test_echo_cpu_is_both_processes_per_round_trip():
    s = [(t * 100 * MS, 10 * t) for t in range(0, 31)]
    out = measures.echo_cpu({"ping": s, "pong": s}, 0, 2000 * MS, 1000)
    per = 200 * 1e6 / acc.CLK_TCK / 1000
    assert out["ping"] == pytest.approx(per) and out["total"] == pytest.approx(2 * per)


def test_fci_peer_record_from_a_bridge_summary_and_the_server_stats():
    res = {"real_time_factor": 1.0, "scheduling": {"bridge": {"policy": "SCHED_FIFO", "priority": 80}},
           "summary": {"cycles": 30000, "answered_in_cycle": 29700, "robot_time_start": 1.0, "robot_time": 31.0,
                       "error_events": [{"errors": ["communication_constraints_violation"], "robot_time": 12.0}],
                       "missed_cycles": 2},
           "server": {"active_cycles": 30010, "lost_cycles": 25, "violations": 1, "pace": 0.995,
                      "rtt_us": {"p50": 400.0, "p99": 900.0, "max": 5000.0}}}
    r = measures.fci_peer_record(res)
    assert r["answered_in_cycle"] == pytest.approx(0.99) and r["cycles"] == 30000
    assert r["success_rate"] == pytest.approx((30010 - 25) / 30010) and r["lost"] == 25
    assert r["violations"] == 1 and r["violation_names"] == ["communication_constraints_violation"]
    assert r["duration_s"] == pytest.approx(30.0) and r["rtt_us"]["p99"] == 900.0
    assert r["server_pace"] == 0.995 and r["server_held_pace"] is True
    res["server"]["pace"] = 0.5
    assert measures.fci_peer_record(res)["server_held_pace"] is False
    # a summary without the error list (another bridge layout): not a count of 0
    del res["summary"]["error_events"]
    assert measures.fci_peer_record(res)["violations"] is None
    skipped = measures.fci_peer_record({"skipped": "franka-sim is not installed"})
    assert skipped["skipped"] and skipped["answered_in_cycle"] is None and skipped["rtt_us"]["p50"] is None


def test_under_fifo_reads_the_scheduling_record():
    fifo = {"policy": "SCHED_FIFO", "priority": 80}
    other = {"policy": "SCHED_OTHER", "priority": 0}
    assert measures.under_fifo({"bridge": fifo, "controller": fifo}) is True
    assert measures.under_fifo({"bridge": fifo, "controller": other}) is False
    assert measures.under_fifo({"bridge": fifo}) is None and measures.under_fifo(None) is None


def test_what_selects_stages_and_groups_in_run_order():
    assert bench.parse_what("fci_peer") == ("fci_peer",)
    assert bench.parse_what("make_run,echo") == ("echo_floor", "echo_single_threaded", "make_run")
    assert "profile" not in bench.parse_what(None) and bench.parse_what("all")[-1] == "profile"
    assert set(bench.parse_what("default")) == set(bench.STAGES) - {"profile"}
    with pytest.raises(ValueError, match="unknown stage 'nope'"):
        bench.parse_what("echo,nope")
