"""``adbsmc soak``: the full graph for a long time — realtime, then lockstep — watching memory, FCI
violations, the bag and the CPU each step costs.

::

    adbsmc soak [--realtime-minutes 10] [--lockstep-minutes 30] [--minutes M] [--out out/soak]
                [--controller adbsmc] [--scenario random] [--sample-period 10] [--no-rt]

Per phase: :func:`~adbsmc_ros.graph.description.sim_graph`'s nodes (the bridge until stopped; realtime at
SCHED_FIFO where permitted, bounded by ``RLIMIT_RTTIME``), RSS and CPU per node every sample period, then
the verdicts (RSS slope after warm-up ≤ 0.1 MB/min, no violation, the bag complete, CPU per step steady);
``soak.json``, ``soak.md``, ``soak.png``; exit 1 when a criterion fails. docs/safety.md, "Soak".
"""
from __future__ import annotations

import json
import os
import re
import resource
import sys
import time

import numpy as np

from adbsmc_ros.report import outputs
from adbsmc_ros.ros.rt import fifo_permitted

__all__ = ["command", "soak_phase", "rss_slope", "cpu_per_step_steady", "TARGETS"]

#: the soak's criteria (issue 16, item 7)
TARGETS = {"rss_slope_mb_per_min": 0.1, "cpu_per_step_ratio": 1.25, "warmup_fraction": 0.2, "warmup_min_s": 60.0,
           "memory_min_s": 300.0, "cpu_min_windows": 6}
#: (a slope over less than 5 min after the warm-up is allocator noise and the recorder's reader history filling
#: — depth 10000 per topic — not a trend: no memory verdict then; likewise fewer than 6 CPU windows)
#: RLIMIT_RTTIME for the realtime phase's nodes [µs of CPU without a blocking call]: SIGXCPU, then SIGKILL
RTTIME_US = (1_000_000, 2_000_000)
RT = {"bridge": (80, "first"), "controller": (70, "last"), "injector": (60, "last")}
NODES = ("bridge", "controller", "injector", "recorder")
_PROGRESS = re.compile(r"progress: sim time ([0-9.]+) s")


def _proc(pid: int) -> tuple[float, float] | None:
    """(RSS [MB], CPU time user+system [s]) of a process, None when it is gone."""
    try:
        with open(f"/proc/{pid}/status", encoding="utf-8") as fh:
            rss_kb = next(int(line.split()[1]) for line in fh if line.startswith("VmRSS:"))
        with open(f"/proc/{pid}/stat", encoding="utf-8") as fh:
            fields = fh.read().rsplit(")", 1)[1].split()
        tick = os.sysconf("SC_CLK_TCK")
        return rss_kb / 1024.0, (int(fields[11]) + int(fields[12])) / tick
    except (OSError, StopIteration, ValueError, IndexError):
        return None


def rss_slope(t_s, rss_mb, warmup_s: float, min_span_s: float = 0.0) -> float | None:
    """Least-squares slope [MB/min] of RSS over the samples after ``warmup_s``; None with fewer than 4 of them
    or when they span less than ``min_span_s``."""
    t = np.asarray(t_s, float)
    y = np.asarray(rss_mb, float)
    keep = t >= warmup_s
    if keep.sum() < 4 or t[keep][-1] - t[keep][0] < min_span_s:
        return None
    return float(np.polyfit(t[keep] / 60.0, y[keep], 1)[0])


def cpu_per_step_steady(t_s, cpu_s, steps, warmup_s: float) -> dict:
    """CPU time of all nodes per step [ms] per sample window after ``warmup_s``; steady when the median of the
    last third of the windows is within ``TARGETS["cpu_per_step_ratio"]`` of the first third's."""
    t, c, k = (np.asarray(a, float) for a in (t_s, cpu_s, steps))
    win = []
    for i in range(1, t.size):
        if t[i - 1] >= warmup_s and k[i] > k[i - 1]:
            win.append(1e3 * (c[i] - c[i - 1]) / (k[i] - k[i - 1]))
    out = {"windows_ms": [round(w, 4) for w in win], "ratio": None, "steady": None}
    if len(win) >= 3:  # (the ratio from 3 windows on; a verdict needs TARGETS["cpu_min_windows"])
        third = max(1, len(win) // 3)
        first, last = float(np.median(win[:third])), float(np.median(win[-third:]))
        out.update({"first_ms": round(first, 4), "last_ms": round(last, 4), "ratio": round(last / first, 3),
                    "steady": bool(max(last / first, first / last) <= TARGETS["cpu_per_step_ratio"])})
    return out


def soak_phase(timing: str, minutes: float, out: str, controller: str = "adbsmc", scenario: str = "random",
               sample_period: float = 10.0, rt: bool = True, log=print) -> dict:
    """One soak phase (``timing`` lockstep | realtime) for ``minutes`` of wall time; returns its record."""
    from adbsmc_ros.core.config import load_panda_setup
    from adbsmc_ros.graph.description import SIM_PRE_TOPICS, sim_graph

    from adbsmc_ros.graph.supervisor import Graph, NodeFailed

    log = log or (lambda *a, **k: None)
    setup = load_panda_setup(None)
    outputs.makedirs(out)
    bag = os.path.join(out, "bag")
    if os.path.exists(bag):
        import shutil

        shutil.rmtree(bag)
    summary_path = os.path.join(out, "bridge.json")
    specs = {s.key: s for s in sim_graph(controller, scenario, 1.0, timing, setup.control_dt, setup.reference(0.0).q_d,
                                         setup.joint_names, bag, summary_path=summary_path)}
    params = {k: dict(s.parameters) for k, s in specs.items()}
    params["bridge"]["duration"] = 0.0  # until stopped
    fifo = timing == "realtime" and rt and fifo_permitted()
    cpus = sorted(os.sched_getaffinity(0))
    if fifo:  # (the soak process's own RLIMIT_RTTIME is inherited by the nodes; it is not realtime itself)
        resource.setrlimit(resource.RLIMIT_RTTIME, RTTIME_US)
        for key, (prio, where) in RT.items():
            params[key].update({"rt_priority": prio, "cpu_affinity": str(cpus[0] if where == "first" else cpus[-1])})
    rec = {"timing": timing, "minutes": minutes, "sched_fifo": fifo, "rt": {k: params[k].get("rt_priority", 0)
                                                                             for k in NODES},
           "samples": {"t_s": [], "sim_s": [], **{f"rss_{k}": [] for k in NODES}, **{f"cpu_{k}": [] for k in NODES}},
           "failed": None}
    log(f"soak {timing}: {minutes:g} min of wall time, {controller} on {scenario}"
        + (", SCHED_FIFO 80/70/60 under RLIMIT_RTTIME" if fifo else "") + f"; output {out}")
    with Graph(log_dir=os.path.join(out, "logs")) as g:
        def start(key):
            g.start_node(key, specs[key].module, params=params[key], remap=dict(specs[key].remappings) or None,
                         expect_exit=False)

        start("recorder")
        g.wait_for_output("recorder", r"ready: recording", timeout=120)
        start("bridge")
        start("injector")
        for topic in SIM_PRE_TOPICS:
            g.wait_for_output("recorder", f"publisher matched on {re.escape(topic)}\n", timeout=120)
        start("controller")
        g.wait_for_output("controller", r"first state answered", timeout=120)
        t0 = time.monotonic()
        end = t0 + 60.0 * minutes
        next_sample = t0
        s = rec["samples"]
        while True:
            now = time.monotonic()
            if now >= next_sample:
                sim = _PROGRESS.findall(g.nodes["recorder"].output()[-4000:])
                s["t_s"].append(round(now - t0, 2))
                s["sim_s"].append(float(sim[-1]) if sim else 0.0)
                for k in NODES:
                    got = _proc(g.nodes[k].pid) or (float("nan"), float("nan"))
                    s[f"rss_{k}"].append(round(got[0], 2))
                    s[f"cpu_{k}"].append(round(got[1], 3))
                log(f"  {timing} {(now - t0) / 60:5.1f}/{minutes:g} min: sim {s['sim_s'][-1]:8.1f} s; RSS MB "
                    + " ".join(f"{k} {s[f'rss_{k}'][-1]:.1f}" for k in NODES))
                next_sample += sample_period
            if now >= end:
                break
            try:
                g.check()
            except NodeFailed as exc:
                rec["failed"] = {"node": exc.name, "exit": exc.returncode, "log": exc.log_path}
                log(f"  {exc.name} failed (exit {exc.returncode}): the phase ends here; log {exc.log_path}")
                g.forget_failure(exc.name)
                break
            time.sleep(min(0.5, max(0.0, min(next_sample, end) - time.monotonic())))
        for key in ("bridge", "recorder", "controller", "injector"):  # the step source first
            rec.setdefault("exit", {})[key] = g.stop(key, timeout=60.0 if key == "recorder" else None)
    return _judge(rec, summary_path, bag, setup.control_dt)


def _judge(rec: dict, summary_path: str, bag: str, dt: float) -> dict:
    s = rec["samples"]
    t = np.asarray(s["t_s"], float)
    warm = max(TARGETS["warmup_min_s"], TARGETS["warmup_fraction"] * (t[-1] if t.size else 0.0))
    rec["warmup_s"] = warm
    rec["rss_slope_mb_per_min"] = {k: rss_slope(t, s[f"rss_{k}"], warm) for k in NODES}
    rec["memory_verdict"] = bool(t.size) and t[-1] - warm >= TARGETS["memory_min_s"]
    rec["rss_mb"] = {k: {"start": s[f"rss_{k}"][0] if s[f"rss_{k}"] else None,
                         "end": s[f"rss_{k}"][-1] if s[f"rss_{k}"] else None} for k in NODES}
    cpu_total = np.sum([np.asarray(s[f"cpu_{k}"], float) for k in NODES], axis=0) if t.size else []
    rec["cpu_per_step"] = cpu_per_step_steady(t, cpu_total, np.asarray(s["sim_s"], float) / dt, warm)
    summary = {}
    try:
        with open(summary_path, encoding="utf-8") as fh:
            summary = json.load(fh)
    except (OSError, ValueError):
        pass
    rec["bridge"] = {k: summary.get(k) for k in ("steps", "states_published", "misses_timeout", "bridge_overruns",
                                                 "current_errors", "control_command_success_rate")}
    events = summary.get("error_events") or []
    rec["violations"] = {"count": len(events), "first": events[0] if events else None,
                         "by_error": {e: sum(1 for x in events if x["error"] == e) for e in {x["error"] for x in events}}}
    meta_path = os.path.join(bag, "metadata.yaml")
    bag_rec = {"closed": os.path.isfile(meta_path)}
    if bag_rec["closed"]:
        import yaml

        with open(meta_path, encoding="utf-8") as fh:
            meta = yaml.safe_load(fh)["rosbag2_bagfile_information"]
        bag_rec["messages"] = int(meta["message_count"])
        steps = _state_steps(bag, dt)
        published = summary.get("states_published")
        bag_rec["states"] = int(steps.size)
        bag_rec["states_fraction"] = (steps.size / published) if published else None
        # every state from step 0 to the last one recorded, none missing (lockstep's reliable links: all of them;
        # realtime is best effort, so there it only counts); what the bridge published after the recorder's last
        # state was in flight when the bridge was stopped (a writer that exits takes its unsent samples along)
        last = int(steps[-1]) if steps.size else -1
        bag_rec["gaps"] = int(last + 1 - steps.size)
        bag_rec["in_flight_at_stop"] = (int(published) - (last + 1)) if published else None
        bag_rec["complete"] = bool(steps.size) and steps[0] == 0 and bag_rec["gaps"] == 0
    rec["bag"] = bag_rec
    slopes = [v for v in rec["rss_slope_mb_per_min"].values() if v is not None]
    cpu_ok = rec["cpu_per_step"]["steady"] if len(rec["cpu_per_step"]["windows_ms"]) >= TARGETS["cpu_min_windows"] \
        else None
    checks = {
        "memory": (all(v <= TARGETS["rss_slope_mb_per_min"] for v in slopes) if slopes and rec["memory_verdict"]
                   else None),
        "violations": rec["violations"]["count"] == 0 and rec["failed"] is None,
        "bag": bag_rec["closed"] and (bag_rec.get("complete") or rec["timing"] == "realtime"),
        "cpu_per_step": cpu_ok,
    }
    rec["checks"] = checks
    rec["pass"] = all(v is not False for v in checks.values())
    return rec


def _state_steps(bag: str, dt: float) -> np.ndarray:
    """The distinct steps of the bag's /joint_states, from the raw CDR header stamps (no decoding: fast)."""
    import struct

    from adbsmc_ros.report.bags import open_bag

    dt_ns = int(round(dt * 1e9))
    out = []
    with open_bag(bag) as reader:
        conns = [c for c in reader.connections if c.topic == "/joint_states"]
        for _, _, raw in reader.messages(connections=conns):
            sec, nsec = struct.unpack_from("<iI" if raw[1] == 1 else ">iI", raw, 4)
            out.append((sec * 1_000_000_000 + nsec + dt_ns // 2) // dt_ns)
    return np.unique(np.asarray(out, dtype=np.int64))


def _table(phases: list[dict]) -> str:
    rows = ["| | " + " | ".join(p["timing"] for p in phases) + " |", "|---|" + "---|" * len(phases)]

    def row(name, fn):
        rows.append(f"| {name} | " + " | ".join(fn(p) for p in phases) + " |")

    def fmt(v, f="{:.3f}"):
        return "–" if v is None else f.format(v)

    row("wall minutes / sim seconds", lambda p: f"{p['minutes']:g} / {p['samples']['sim_s'][-1]:.1f}"
        if p["samples"]["sim_s"] else "–")
    row("SCHED_FIFO (bridge/controller/injector)", lambda p: "80/70/60" if p["sched_fifo"] else "no")
    for k in NODES:
        row(f"RSS {k} start → end [MB], slope after warm-up [MB/min]",
            lambda p, k=k: f"{p['rss_mb'][k]['start']} → {p['rss_mb'][k]['end']}, "
                           f"{fmt(p['rss_slope_mb_per_min'][k])}")
    row("FCI violations (first)", lambda p: f"{p['violations']['count']}"
        + (f" ({p['violations']['first']['error']} at step {p['violations']['first']['step']})"
           if p["violations"]["first"] else "") + (f"; {p['failed']['node']} failed" if p["failed"] else ""))
    row("bag closed; states in bag / published; gaps; in flight at the stop",
        lambda p: f"{p['bag']['closed']}; {p['bag'].get('states')} / {p['bridge'].get('states_published')}; "
                  f"{p['bag'].get('gaps')}; {p['bag'].get('in_flight_at_stop')}")
    row("CPU per step, all nodes: first → last third [ms] (ratio)",
        lambda p: (f"{p['cpu_per_step']['first_ms']:.3f} → {p['cpu_per_step']['last_ms']:.3f} "
                   f"({p['cpu_per_step']['ratio']:.2f})") if p["cpu_per_step"]["ratio"] is not None else "n/a (too short)")
    row("checks", lambda p: ", ".join(f"{k} {'ok' if v else ('n/a' if v is None else 'FAIL')}"
                                       for k, v in p["checks"].items()))
    return "\n".join(rows)


def _plot(phases: list[dict], path: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, len(phases), figsize=(6 * len(phases), 6), squeeze=False)
    for j, p in enumerate(phases):
        s = p["samples"]
        t = np.asarray(s["t_s"]) / 60.0
        for k in NODES:
            axes[0, j].plot(t, s[f"rss_{k}"], label=k)
        axes[0, j].axvline(p["warmup_s"] / 60.0, color="grey", ls=":", lw=1)
        axes[0, j].set(title=f"{p['timing']}: RSS per node", xlabel="wall time [min]", ylabel="RSS [MB]")
        axes[0, j].legend(fontsize=8)
        w = p["cpu_per_step"]["windows_ms"]
        axes[1, j].plot(np.arange(len(w)), w, marker=".")
        axes[1, j].set(title="CPU per step, all nodes (windows after warm-up)", xlabel="window",
                       ylabel="CPU [ms / step]")
    fig.tight_layout()
    try:
        outputs.save_figure(fig, path, dpi=100)
    finally:
        plt.close(fig)


def command(args) -> int:
    rt_min = args.minutes if args.minutes is not None else args.realtime_minutes
    ls_min = args.minutes if args.minutes is not None else args.lockstep_minutes
    out = os.path.abspath(args.out)
    outputs.makedirs(out)
    phases = []
    host = {"loadavg_start": os.getloadavg(), "cpus": os.cpu_count()}
    try:
        for timing, minutes in (("realtime", rt_min), ("lockstep", ls_min)):
            if minutes > 0:
                phases.append(soak_phase(timing, minutes, os.path.join(out, timing), args.controller, args.scenario,
                                         args.sample_period, rt=not args.no_rt))
    except KeyboardInterrupt:
        print("adbsmc soak: interrupted", file=sys.stderr)
        return 130
    host["loadavg_end"] = os.getloadavg()
    table = _table(phases)
    record = {"command": " ".join(["adbsmc", "soak", *sys.argv[2:]]), "host": host, "targets": TARGETS,
              "phases": phases}
    outputs.write_json(os.path.join(out, "soak.json"), record, indent=1, default=float)
    outputs.write_text(os.path.join(out, "soak.md"), table + "\n")
    _plot(phases, os.path.join(out, "soak.png"))
    print(table)
    print(f"load average {host['loadavg_start'][0]:.1f} at the start, {host['loadavg_end'][0]:.1f} at the end "
          f"({host['cpus']} CPUs); wrote {out}/soak.json, soak.md, soak.png")
    return 0 if all(p["pass"] for p in phases) else 1
