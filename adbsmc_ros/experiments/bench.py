"""``adbsmc bench``: named benchmarks, a readable table and a JSON record.

Each benchmark is a :class:`Benchmark` in :data:`BENCHMARKS` (add more with the :func:`benchmark`
decorator): a name, a group for ``--what``, a default length and a function returning
``{"metrics": {name: (value, unit)}, "details": {...}}``. Timings on these machines are noisy
(two cores): the ROS benchmarks report medians and p99, and a single run is a sample, not a spec.

Bridge benchmarks (group ``bridge``) run real processes through :class:`~adbsmc_ros.experiments.graph.Graph`
on a private ROS domain: ``sim_bridge.bridge_node`` and ``sim_bridge.test_controller`` (joint PD hold).

* ``bridge_lockstep`` — lockstep cycles per wall second over ROS 2 (state → command → step).
* ``bridge_realtime`` — the 1 kHz wall-clock loop: share of cycles answered in time, missed
  cycles, late commands, overruns, jitter, and the command round trip (state published → its
  command received, measured in the bridge) p50/p99/max.
"""
from __future__ import annotations

import argparse
import datetime as _dt
import json
import os
import platform
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

__all__ = ["BENCHMARKS", "Benchmark", "benchmark", "register", "run_benchmarks"]


@dataclass(frozen=True)
class Benchmark:
    """One named benchmark; ``func(seconds, workdir) -> {"metrics": {...}, "details": {...}}``."""

    name: str
    group: str
    description: str
    default_seconds: float
    func: Callable[[float, str], dict]


BENCHMARKS: list[Benchmark] = []


def benchmark(name: str, group: str, description: str, default_seconds: float):
    """Decorator: register ``func(seconds, workdir)`` as a benchmark."""
    def deco(func):
        if any(b.name == name for b in BENCHMARKS):
            raise ValueError(f"benchmark {name!r} registered twice")
        BENCHMARKS.append(Benchmark(name, group, description, float(default_seconds), func))
        return func
    return deco


# -- bridge benchmarks ---------------------------------------------------------------------------

def _bridge_run(workdir: str, timing: str, duration: float, timeout: float) -> dict:
    from .graph import Graph

    summary_path = os.path.join(workdir, "bridge.json")
    with Graph(log_dir=os.path.join(workdir, "logs")) as g:
        g.start_node("bridge", "sim_bridge.bridge_node", params={
            "timing": timing, "duration": duration, "summary_path": summary_path, "start_timeout": 60.0})
        g.start_node("controller", "sim_bridge.test_controller", expect_exit=False)
        g.wait("bridge", timeout=timeout)
        g.stop("controller")
    with open(summary_path, encoding="utf-8") as fh:
        return json.load(fh)


@benchmark("bridge_lockstep", "bridge", "lockstep bridge + test controller over ROS 2: cycles per second", 5.0)
def bench_bridge_lockstep(seconds: float, workdir: str) -> dict:
    s = _bridge_run(workdir, "lockstep", seconds, timeout=120 + 20 * seconds)
    lat = s["latency"]
    return {
        "metrics": {
            "cycles_per_second": (s["steps_per_second"], "1/s"),
            "realtime_factor": (s["steps_per_second"] * s["control_dt"], "×"),
            "round_trip_p50": (lat.get("p50_us"), "µs"),
            "round_trip_p99": (lat.get("p99_us"), "µs"),
            "round_trip_max": (lat.get("max_us"), "µs"),
            "steps": (s["steps"], ""),
            "commands_used": (s["commands_used"], ""),
            "misses": (s["fci"]["lost"], ""),
        },
        "details": s,
    }


@benchmark("bridge_realtime", "bridge", "realtime 1 kHz bridge + test controller: success rate, misses, latency",
           10.0)
def bench_bridge_realtime(seconds: float, workdir: str) -> dict:
    startup = 2.0  # idle sim time while discovery settles; the statistics start at the first command
    s = _bridge_run(workdir, "realtime", seconds + startup, timeout=60 + 3 * seconds)
    lat, rt = s["latency"], s["realtime"]
    cycles = s["cycles_since_first_command"]
    return {
        "metrics": {
            "cycles_with_controller": (cycles, ""),
            "success_rate": (s["commands_in_time_fraction"], ""),
            "missed_cycles": (s["fci"]["lost"], ""),
            "max_consecutive_misses": (s["max_consecutive_misses"], ""),
            "late_commands": (rt["late_commands"], ""),
            "overruns": (rt["overruns"], ""),
            "jitter_p50": (rt["jitter_p50_us"], "µs"),
            "jitter_p99": (rt["jitter_p99_us"], "µs"),
            "max_jitter": (rt["max_jitter_us"], "µs"),
            "round_trip_p50": (lat.get("p50_us"), "µs"),
            "round_trip_p99": (lat.get("p99_us"), "µs"),
            "round_trip_max": (lat.get("max_us"), "µs"),
            "errors": (",".join(s["current_errors"]) or "none", ""),
            "first_error_after": ((s["error_events"][0]["step"] - s["first_command_step"]) * s["control_dt"]
                                  if s["error_events"] else None, "s"),
        },
        "details": s,
    }


# -- driver ----------------------------------------------------------------------------------------

def _fmt(value: Any) -> str:
    if value is None:
        return "-"
    if isinstance(value, float):
        if value != 0 and abs(value) < 1:
            return f"{value:.4f}"
        return f"{value:.1f}" if abs(value) < 1e5 else f"{value:.3g}"
    return str(value)


def format_table(results: dict) -> str:
    rows = [("benchmark", "metric", "value", "unit")]
    for name, res in results.items():
        if "error" in res:
            rows.append((name, "ERROR", res["error"].splitlines()[0][:60], ""))
            continue
        for i, (metric, (value, unit)) in enumerate(res["metrics"].items()):
            rows.append((name if i == 0 else "", metric, _fmt(value), unit))
    widths = [max(len(r[i]) for r in rows) for i in range(4)]
    lines = ["  ".join(c.ljust(w) if i != 2 else c.rjust(w) for i, (c, w) in enumerate(zip(r, widths, strict=True)))
             for r in rows]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)


def select(what: str) -> list[Benchmark]:
    if what == "all":
        return list(BENCHMARKS)
    chosen = [b for b in BENCHMARKS if what in (b.group, b.name)]
    if not chosen:
        known = sorted({b.group for b in BENCHMARKS} | {b.name for b in BENCHMARKS})
        raise SystemExit(f"adbsmc bench: unknown --what {what!r}; known: all, {', '.join(known)}")
    return chosen


def run_benchmarks(what: str = "all", seconds: float | None = None, out: str = "out/bench",
                   stream=sys.stdout) -> dict:
    """Run the selected benchmarks; write ``<out>/bench.json``; return the record."""
    os.makedirs(out, exist_ok=True)
    results: dict[str, dict] = {}
    for b in select(what):
        secs = b.default_seconds if seconds is None else float(seconds)
        workdir = os.path.join(out, b.name)
        os.makedirs(workdir, exist_ok=True)
        print(f"running {b.name} ({secs:g} s): {b.description}", file=stream, flush=True)
        t0 = time.perf_counter()
        try:
            res = b.func(secs, workdir)
        except Exception as exc:  # a failing benchmark is reported, the others still run
            res = {"error": f"{type(exc).__name__}: {exc}"}
        res["seconds"] = secs
        res["wall_time"] = time.perf_counter() - t0
        results[b.name] = res
    record = {
        "created": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "host": {"platform": platform.platform(), "python": platform.python_version(), "cpus": os.cpu_count()},
        "results": {k: {**v, "metrics": {m: {"value": val, "unit": u} for m, (val, u) in v.get("metrics", {}).items()}}
                    for k, v in results.items()},
    }
    path = os.path.join(out, "bench.json")
    with open(path, "w", encoding="utf-8") as fh:
        json.dump(record, fh, indent=1, default=str)
    print(format_table(results), file=stream)
    print(f"written {path}", file=stream, flush=True)
    return record


def _cmd(args: argparse.Namespace) -> int:
    if args.list:
        for b in BENCHMARKS:
            print(f"{b.name:<20} group {b.group:<8} {b.default_seconds:>5g} s  {b.description}")
        return 0
    record = run_benchmarks(args.what, args.seconds, args.out)
    return 1 if any("error" in r for r in record["results"].values()) else 0


def register(subparsers) -> None:
    groups = sorted({b.group for b in BENCHMARKS})
    p = subparsers.add_parser(
        "bench", help="measure the bridge and the ROS graph (table + JSON)",
        description=__doc__.split("\n\n")[0] + " Benchmarks: " + ", ".join(b.name for b in BENCHMARKS) + ".")
    p.add_argument("--what", default="all", metavar="|".join(["all", *groups]),
                   help="a group or a benchmark name (default: all)")
    p.add_argument("--seconds", type=float, default=None,
                   help="length of each benchmark [s sim]; default per benchmark (lockstep 5, realtime 10)")
    p.add_argument("--out", default=os.path.join("out", "bench"), help="output folder (default: out/bench)")
    p.add_argument("--list", action="store_true", help="list the benchmarks and exit")
    p.set_defaults(func=_cmd)
