"""What ``adbsmc bench`` measures on graphs of processes: the echo floor, the lockstep rates, the realtime
run (success, memory, CPU and wake-ups per step, scheduling, the wake-up probe) and its record block.
docs/speed.md.
"""
from __future__ import annotations

import json
import os
import re
import time
from collections.abc import Callable, Mapping, Sequence


from adbsmc_ros.bench.targets import GRAPH_NODES, first_of, percentiles_us, under_fifo


# -- graphs ------------------------------------------------------------------------------------------

def rss_mb(pid: int) -> float | None:
    """Resident set size [MB = 2^20 bytes] of a process from ``/proc/<pid>/status`` (None if gone)."""
    try:
        with open(f"/proc/{pid}/status", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1]) / 1024.0
    except (OSError, ValueError):
        return None
    return None


def echo_floor(seconds: float, workdir: str, log: Callable[[str], None] | None = None,
               executor: str = "events") -> dict:
    """The two-process ping-pong (:mod:`adbsmc_ros.bench.echo`) on a private domain, with our
    nodes' EventsExecutor (``executor="single"``: SingleThreadedExecutor, for comparison)."""
    from adbsmc_ros.bench.accounting import ProcSampler
    from adbsmc_ros.graph.supervisor import Graph

    out = os.path.join(os.path.abspath(workdir), f"echo_{executor}.json")
    sampler = ProcSampler(period=SAMPLE_PERIOD).start()
    with Graph(log_dir=os.path.join(workdir, "logs")) as g:
        node = g.start_node("pong", "adbsmc_ros.bench.echo", args=["pong", "--executor", executor],
                            expect_exit=False)
        sampler.add("pong", node.pid)
        g.wait_for_output("pong", r"pong: ready", timeout=60)
        node = g.start_node("ping", "adbsmc_ros.bench.echo", args=["ping", "--seconds", str(seconds), "--out",
                                                                         out, "--executor", executor])
        sampler.add("ping", node.pid)
        deadline = time.monotonic() + 90.0 + 3.0 * seconds
        last = ""
        while True:
            try:
                g.wait("ping", timeout=1.0)
                break
            except Exception as exc:
                if type(exc).__name__ == "NodeFailed" or time.monotonic() > deadline:
                    raise
            found = re.findall(r"ping: (\d+) / (\d+)", g.nodes["ping"].output()[-500:])
            if log and found and found[-1] != last:
                last = found[-1]
                log(f"echo floor: {last[0]} / {last[1]} round trips")
        g.stop("pong")
    sampler.stop()
    with open(out, encoding="utf-8") as fh:
        e = json.load(fh)
    cpu = None
    if e.get("t_first_ns") and e.get("t_last_ns"):
        cpu = echo_cpu(sampler.samples, e["t_first_ns"], e["t_last_ns"], e["pings"])
    return {"rtt_us": percentiles_us(e["rtt_ns"], 1e-9), "on_time": e["on_time"], "pings": e["pings"],
            "lost": e["lost"], "cpu_us_per_round_trip": cpu}


#: s between two CPU samples of a node process (/proc/<pid>/stat; its own resolution is 10 ms)
SAMPLE_PERIOD = 0.02
#: ns a window's edge may lie beyond a process's last (or before its first) CPU sample: the bridge
#: exits a few ms after its last step, possibly before the next sample; what it spent in between
#: (< SAMPLE_PERIOD of CPU) is then missing from the window
WINDOW_SLACK_NS = int(3 * SAMPLE_PERIOD * 1e9)


def echo_cpu(samples: Mapping, t0_ns: int, t1_ns: int, round_trips: int) -> dict:
    """{ping, pong, total}: CPU µs per round trip of the two echo processes over the measured window."""
    from adbsmc_ros.bench.accounting import per_step

    return per_step({k: samples.get(k, []) for k in ("ping", "pong")}, t0_ns, t1_ns, round_trips,
                    slack=WINDOW_SLACK_NS)


def bridge_lockstep(seconds: float, workdir: str) -> dict:
    """Bridge + the controller node running the lightest law (joint impedance) in lockstep: the bridge's
    summary (the two-process loop without injector and recorder)."""
    from adbsmc_ros.graph.supervisor import Graph

    summary_path = os.path.join(os.path.abspath(workdir), "bridge.json")
    with Graph(log_dir=os.path.join(workdir, "logs")) as g:
        g.start_node("bridge", "sim_bridge.mujoco_bridge", params={
            "timing": "lockstep", "duration": seconds, "summary_path": summary_path, "start_timeout": 60.0})
        g.start_node("controller", "adbsmc_ros.nodes.controller_node", expect_exit=False,
                     params={"use_sim_time": True, "controller": "impedance"})
        g.wait("bridge", timeout=120.0 + 20.0 * seconds)
        g.stop("controller")
    with open(summary_path, encoding="utf-8") as fh:
        return json.load(fh)


_SIM_RX = re.compile(r"progress: sim time ([0-9.]+) s")


class _RssMonitor:
    """Samples VmRSS of every node of the graph: ``start`` once the controller has answered its first
    state and ``settle`` [s wall] more have passed (start-up done: model built, first allocations of the
    1 kHz path made), ``end`` from the last sample of each live process, and the maximum in between."""

    def __init__(self, settle: float = 2.0, log=None):
        self.settle = float(settle)
        self.rss: dict[str, dict] = {}
        self.started = False
        self._first_answer = None
        self.log = log

    def _sample(self, graph) -> dict:
        return {name: rss_mb(node.pid) for name, node in graph.nodes.items()}

    def __call__(self, graph, when: str) -> None:
        if not self.started:
            if when != "poll" or "controller" not in graph.nodes:
                return
            if self._first_answer is None:
                if "first state answered" in graph.nodes["controller"].output()[-20000:]:
                    self._first_answer = time.monotonic()
                return
            if time.monotonic() - self._first_answer < self.settle:
                return
            self.started = True
            sample = self._sample(graph)
            self.rss = {name: {"start": v, "end": v, "max": v} for name, v in sample.items()}
            if self.log:
                self.log("RSS after start-up [MB]: " + ", ".join(f"{k} {v:.1f}" for k, v in sample.items() if v))
            return
        # the latest sample of a live process is its "end" (the bridge has exited by the "end" call)
        for name, v in self._sample(graph).items():
            r = self.rss.setdefault(name, {"start": None, "end": None, "max": None})
            if v is not None:
                r["end"] = v
                r["max"] = v if r["max"] is None else max(r["max"], v)


def _threads_fifo(pid: int) -> tuple[int, int]:
    """(threads at SCHED_FIFO, threads) of a process."""
    try:
        tids = [int(t) for t in os.listdir(f"/proc/{pid}/task")]
    except OSError:
        return 0, 0
    fifo = 0
    for tid in tids:
        try:
            fifo += os.sched_getscheduler(tid) == os.SCHED_FIFO
        except OSError:
            pass
    return fifo, len(tids)


class GraphMonitor:
    """What the bench watches while a graph runs (``run_graph``'s ``monitor``): every node's CPU and
    threads from its start (:class:`~adbsmc_ros.bench.accounting.ProcSampler`), its memory
    (:class:`_RssMonitor`, optional), each node's scheduling once the controller has answered its
    first state, and — with ``probe_path`` — the wake-up probe from then to the bridge's end."""

    def __init__(self, rss: _RssMonitor | None = None, probe_path: str | None = None, log=None):
        from adbsmc_ros.bench.accounting import ProcSampler

        self.sampler = ProcSampler(period=SAMPLE_PERIOD).start()
        self.rss = rss
        self.probe_path = probe_path
        self.probe = None
        self.probe_window_ns: list[int | None] = [None, None]
        self.scheduling: dict = {}
        self.answered = False
        self.log = log

    def __call__(self, graph, when: str) -> None:
        from adbsmc_ros.bench.accounting import WakeupProbe, scheduling_of

        for name, node in graph.nodes.items():
            self.sampler.add(name, node.pid)
        if self.rss is not None:
            self.rss(graph, when)
        if not self.answered and "controller" in graph.nodes and \
                "first state answered" in graph.nodes["controller"].output()[-20000:]:
            self.answered = True
            for name, node in graph.nodes.items():
                sch = scheduling_of(node.pid)
                if sch is not None:
                    sch["threads_fifo"], sch["threads"] = _threads_fifo(node.pid)
                self.scheduling[name] = sch
            if self.probe_path:
                self.probe = WakeupProbe(self.probe_path).start()
                self.probe_window_ns[0] = time.perf_counter_ns()
                if self.log:
                    self.log(f"wake-up probe: {self.probe.used} at SCHED_FIFO {self.probe.priority}, every "
                             f"{self.probe.interval_us} µs")
        if when == "end":
            self.stop_probe()

    def stop_probe(self) -> None:
        if self.probe is not None and self.probe_window_ns[1] is None:
            self.probe_window_ns[1] = time.perf_counter_ns()
            self.probe.stop()

    def close(self) -> None:
        self.stop_probe()
        self.sampler.stop()

    def wakeup(self) -> dict | None:
        if self.probe is None:
            return None
        w = self.probe_window_ns
        return {**self.probe.result(), "window_s": (w[1] - w[0]) * 1e-9 if None not in w else None}


def graph_accounting(samples: Mapping, thread_samples: Mapping, summary: Mapping,
                     nodes: Sequence[str] = GRAPH_NODES) -> dict:
    """Per-step accounting of a graph run from the bridge summary's window (``t_first_command_ns``,
    ``t_end_ns``: the stepping interval) and the samplers' series:

    * ``cpu_us_per_step.{node,total}`` — utime + stime over the window / steps in it
      (``cycles_since_first_command``);
    * ``wakeups_per_step.{node}`` — voluntary context switches of all the node's threads / steps;
    * ``threads.{node}.{thread name}`` — the same per thread name (``cpu_us``, ``wakeups``, ``threads``);
    * ``cpu_s_after_last_step.{node}`` — CPU from the last step to the process's end: what the steps
      left behind (a recorder's backlog drained after the bridge stopped) and the shutdown.

    Keys are None when the summary has no window (a bridge that does not report it)."""
    from adbsmc_ros.bench.accounting import CLK_TCK, per_step, threads_per_step, value_at

    t0, t1 = summary.get("t_first_command_ns"), summary.get("t_end_ns")
    steps = summary.get("cycles_since_first_command") or 0
    empty = {"cpu_us_per_step": {**{n: None for n in nodes}, "total": None},
             "wakeups_per_step": {n: None for n in nodes}, "threads": {}, "cpu_s_after_last_step": {},
             "steps": steps, "window_s": None}
    if not (t0 and t1 and steps and t1 > t0):
        return {**empty, "note": "the bridge summary holds no stepping window (t_first_command_ns, t_end_ns)"}
    cpu = per_step({n: samples.get(n, []) for n in nodes}, t0, t1, steps, slack=WINDOW_SLACK_NS)
    tslack = WINDOW_SLACK_NS * 5
    threads = {n: threads_per_step(thread_samples.get(n, []), t0, t1, steps, slack=tslack) for n in nodes}
    after = {}
    for n in nodes:
        series = samples.get(n, [])
        v = value_at(series, t1, WINDOW_SLACK_NS)
        after[n] = None if v is None else (series[-1][1] - v) / CLK_TCK
    return {"cpu_us_per_step": cpu,
            "wakeups_per_step": {n: (threads[n].get("_all") or {}).get("wakeups") for n in nodes},
            "threads": threads, "cpu_s_after_last_step": after, "steps": steps, "window_s": (t1 - t0) * 1e-9}


def graph_lockstep(seconds: float, workdir: str, log=None) -> dict:
    """The full ``adbsmc run`` graph (bridge, ADBSMC, injector, recorder) in lockstep, impact scenario;
    ``info["accounting"]``: :func:`graph_accounting` of the run."""
    from adbsmc_ros.graph.run import run_graph

    mon = GraphMonitor(log=log)
    try:
        res = run_graph("adbsmc", "impact", seconds, "lockstep", workdir, log=log, plots_on=False, monitor=mon)
    finally:
        mon.close()
    with open(os.path.join(workdir, "bridge.json"), encoding="utf-8") as fh:
        summary = json.load(fh)
    info = dict(res.info)
    info["accounting"] = graph_accounting(mon.sampler.samples, mon.sampler.thread_samples, summary)
    return info


#: s of realtime bridge time added for the controller's start-up (it answers from its first state on;
#: the statistics count from the first command, see :func:`realtime_record`)
REALTIME_STARTUP = 10.0


#: SCHED_FIFO priorities of the realtime run where the OS permits them (libfranka's 80 for the FCI
#: loop, the controller just below it); the wake-up probe runs above both (accounting.WakeupProbe)
RT_PRIORITIES = {"bridge": 80, "controller": 70}
#: RLIMIT_RTTIME [s] of every process the realtime stages start (soft: SIGXCPU, hard: SIGKILL): a
#: FIFO thread that runs this long without blocking is spinning (the 1 kHz loops block every cycle;
#: a node's start-up, FIFO from its parameters on, stays well below it)
RT_TIME_LIMIT_S = (2.0, 3.0)


def graph_realtime(seconds: float, workdir: str, log=None, rt_priorities: Mapping[str, int] | None = RT_PRIORITIES,
                   probe: bool = True) -> dict:
    """The full graph with ADBSMC in realtime (1 kHz wall clock): the bridge runs ``seconds`` +
    :data:`REALTIME_STARTUP`; bridge and controller at ``rt_priorities`` (``rt_priority``; None or {}:
    default scheduling), every process bounded by :data:`RT_TIME_LIMIT_S`; with ``probe`` the
    machine's wake-up latency over the same window. Returns the bridge's summary, the RSS of every
    node, the per-step accounting, what scheduling each node got and the probe's result."""
    from adbsmc_ros.bench.accounting import rt_time_limit
    from adbsmc_ros.graph.run import run_graph

    rtp = dict(rt_priorities or {})
    mon = GraphMonitor(rss=_RssMonitor(log=log), probe_path=os.path.join(workdir, "wakeup.txt") if probe else None,
                        log=log)
    bp = {"rt_priority": rtp["bridge"]} if rtp.get("bridge") else None
    cp = {"rt_priority": rtp["controller"]} if rtp.get("controller") else None
    os.makedirs(workdir, exist_ok=True)
    try:
        with rt_time_limit(*RT_TIME_LIMIT_S):
            res = run_graph("adbsmc", "impact", seconds + REALTIME_STARTUP, "realtime", workdir, log=log,
                            plots_on=False, monitor=mon, bridge_params=bp, controller_params=cp)
    finally:
        mon.close()
    with open(os.path.join(workdir, "bridge.json"), encoding="utf-8") as fh:
        summary = json.load(fh)
    return {"summary": summary, "rss_mb": mon.rss.rss, "info": res.info,
            "accounting": graph_accounting(mon.sampler.samples, mon.sampler.thread_samples, summary),
            "scheduling": {"requested": rtp, **mon.scheduling}, "wakeup": mon.wakeup()}


def realtime_record(rt: Mapping, seconds: float) -> dict:
    """The ``realtime`` block of the record from :func:`graph_realtime`'s result (tolerant of the
    bridge summary's layout: ``bridge_overruns`` is None when the bridge does not report it)."""
    s = rt["summary"]
    dt = float(s.get("control_dt") or 0.001)
    cycles = first_of(s, "cycles_since_first_command")
    errors = s.get("error_events") or []
    lat = s.get("latency") or {}
    return {
        "duration_s": cycles * dt if cycles else float(seconds),
        "success_rate": first_of(s, "commands_in_time_fraction"),
        "missed": first_of(s, "fci.lost", "missed"),
        "max_consecutive_missed": first_of(s, "max_consecutive_misses"),
        "violations": len(errors),
        "violation_names": sorted({e.get("error", "?") for e in errors}),
        "bridge_overruns": first_of(s, "bridge_overruns", "realtime.bridge_overruns"),
        "bridge_overruns_reported": first_of(s, "bridge_overruns", "realtime.bridge_overruns") is not None,
        "late_commands": first_of(s, "realtime.late_commands"),
        "rate_limited": first_of(s, "fci.rate_limited"),
        "rate_limited_after_loss": first_of(s, "fci.rate_limited_after_loss"),
        "rtt_us": {"p50": lat.get("p50_us"), "p99": lat.get("p99_us"), "max": lat.get("max_us")},
        "rss_mb": {k: {"start": v.get("start"), "end": v.get("end"), "max": v.get("max")}
                   for k, v in rt["rss_mb"].items()},
        "cpu_us_per_step": (rt.get("accounting") or {}).get("cpu_us_per_step"),
        "wakeups_per_step": (rt.get("accounting") or {}).get("wakeups_per_step"),
        "scheduling": rt.get("scheduling"),
        "under_fifo": under_fifo(rt.get("scheduling")),
        "wakeup": rt.get("wakeup"),
    }
