"""``adbsmc bench``: the machine's floor and ours, measured in one run; a table and a JSON record.

::

    adbsmc bench [--json FILE] [--seconds S] [--out DIR] [--steps N] [--echo-seconds S]

In order (progress lines while it runs; about 3 min plus ``--seconds``):

1. controller steps on the 7-DOF Panda (every controller, ``--steps`` each, default 20 000) interleaved
   with the dynamics floor (Pinocchio crba + nle + gravity);
2. the offline runners' real-time factors of the stepping loop, and their set-up times apart (Panda
   impact 8 s, the paper's 2-DOF Case One 20 s);
3. the controller node's cycle without the middleware (``ControlLoop.answer``, ADBSMC);
   the echo floor: a bare two-process rclpy ping-pong at 1 kHz with our QoS and executor
   (EventsExecutor), and 5 s of the same with SingleThreadedExecutor for comparison;
4. lockstep: bridge + test controller (5 s sim) and the full ``adbsmc run`` graph (8 s sim);
5. realtime: the full graph with ADBSMC at 1 kHz wall clock for ``--seconds`` (default 60), with the
   memory of every node after start-up and at the end.

The record (``--json``, default ``DIR/bench.json``) holds every key of
:data:`~adbsmc_ros.experiments.measures.REQUIRED_KEYS` and ``targets``: the issue's targets as ratios to
the floor measured in the same run, each with its value, bound and pass/fail. Timings on shared
machines are noisy: a run is a sample (note the machine's load, recorded as ``host.loadavg``), and
the ratios are what compare across machines. The measurements live in
:mod:`adbsmc_ros.experiments.measures`; this is the command.
"""
from __future__ import annotations

import argparse
import datetime as _dt
import json
import os
import platform
import sys
import time
import traceback

from adbsmc_ros.experiments import measures

__all__ = ["run_bench", "register"]


def _loadavg():
    try:
        return list(os.getloadavg())
    except OSError:  # pragma: no cover
        return None


def run_bench(seconds: float = 60.0, out: str = "out/bench", json_path: str | None = None, steps: int = 20000,
              echo_seconds: float = 10.0, log=print) -> dict:
    """Run every measurement, write the JSON record, print the table; return the record. A failing
    measurement is recorded under ``errors`` and leaves its keys None (the others still run)."""
    out = os.path.abspath(out)
    os.makedirs(out, exist_ok=True)
    t_all = time.monotonic()
    errors: dict[str, str] = {}

    def stage(name, fn):
        t0 = time.monotonic()
        log(f"[{time.monotonic() - t_all:6.1f} s] {name} ...")
        try:
            res = fn()
        except Exception as exc:  # noqa: BLE001 - every failure is reported, the bench goes on
            errors[name] = f"{type(exc).__name__}: {exc}"
            log(f"  {name} FAILED: {errors[name]}")
            (open(os.path.join(out, f"{name}.error.txt"), "w", encoding="utf-8")
             .write(traceback.format_exc()))
            return None
        log(f"  {name}: {time.monotonic() - t0:.1f} s")
        return res

    record: dict = {
        "created": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "host": {"platform": platform.platform(), "python": platform.python_version(), "cpus": os.cpu_count(),
                 "loadavg_start": _loadavg()},
        "settings": {"seconds": seconds, "steps": steps, "echo_seconds": echo_seconds},
    }

    steps_s = stage("controller_steps", lambda: measures.time_controller_steps(
        steps, progress=lambda m: log("  " + m) if m.endswith(("5/20", "10/20", "15/20", "20/20")) else None))
    floor = {"dynamics_us": None, "echo_rtt_us": None, "echo_on_time": None}
    record["controller_step_us"] = {name: {"p50": None, "p99": None, "max": None} for name in measures.CONTROLLER_NAMES}
    if steps_s is not None:
        floor["dynamics_us"] = measures.percentiles_us(steps_s.pop("floor"))
        record["controller_step_us"] = {name: measures.percentiles_us(v) for name, v in steps_s.items()}

    cyc = stage("node_cycle", lambda: measures.time_node_cycle(min(steps, 10000)))
    record["node_cycle_us"] = {"adbsmc": None if cyc is None else measures.percentiles_us(cyc[100:])}

    record["offline_rtf"], record["offline_setup_s"] = {}, {}
    for which in ("panda", "twolink"):
        r = stage(f"offline_{which}", lambda which=which: measures.offline_rtf(which))
        record["offline_rtf"][which] = None if r is None else r["rtf"]
        record["offline_setup_s"][which] = None if r is None else r["setup_s"]

    echo = stage("echo_floor", lambda: measures.echo_floor(echo_seconds, os.path.join(out, "echo"),
                                                       log=lambda m: log("  " + m)))
    if echo is not None:
        floor["echo_rtt_us"], floor["echo_on_time"] = echo["rtt_us"], echo["on_time"]
        floor["echo_lost"] = echo["lost"]
    else:
        floor["echo_rtt_us"] = {"p50": None, "p99": None, "max": None}
    single = stage("echo_single_threaded", lambda: measures.echo_floor(
        min(echo_seconds, 5.0), os.path.join(out, "echo"), executor="single"))
    floor["echo_single_threaded"] = None if single is None else {"rtt_us": single["rtt_us"],
                                                                  "on_time": single["on_time"]}
    if floor["dynamics_us"] is None:
        floor["dynamics_us"] = {"p50": None, "p99": None, "max": None}
    record["floor"] = floor

    b = stage("bridge_lockstep", lambda: measures.bridge_lockstep(5.0, os.path.join(out, "bridge_lockstep")))
    g = stage("graph_lockstep", lambda: measures.graph_lockstep(8.0, os.path.join(out, "graph_lockstep"),
                                                             log=lambda m: log("  " + m)))
    record["lockstep"] = {
        "bridge_cycles_per_s": None if b is None else b.get("steps_per_second"),
        "graph_cycles_per_s": None if g is None else (g.get("bridge") or {}).get("steps_per_second"),
        "graph_wall_s": None if g is None else g.get("wall_s"),
    }

    rt = stage("graph_realtime", lambda: measures.graph_realtime(seconds, os.path.join(out, "graph_realtime"),
                                                              log=lambda m: log("  " + m)))
    if rt is not None:
        record["realtime"] = measures.realtime_record(rt, seconds)
    else:
        record["realtime"] = {k: None for k in ("duration_s", "success_rate", "missed", "max_consecutive_missed",
                                                "violations", "bridge_overruns")}
        record["realtime"]["rtt_us"] = {"p50": None, "p99": None, "max": None}
        record["realtime"]["rss_mb"] = {n: {"start": None, "end": None}
                                        for n in ("bridge", "controller", "injector", "recorder")}
    record["host"]["loadavg_end"] = _loadavg()
    record["wall_s"] = time.monotonic() - t_all
    record["errors"] = errors
    record["targets"] = measures.evaluate_targets(record)
    missing = measures.missing_keys(record)
    if missing:
        record["missing_keys"] = missing
    path = json_path or os.path.join(out, "bench.json")
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    with open(path, "w", encoding="utf-8") as fh:
        json.dump(record, fh, indent=1, default=str)
    log("")
    log(measures.format_table(record))
    la0, la1 = record["host"]["loadavg_start"], record["host"]["loadavg_end"]
    if la0 and la1:
        log(f"\nload average (1 min) at start {la0[0]:.2f}, at end {la1[0]:.2f} on {os.cpu_count()} CPUs")
    if errors:
        log(f"failed measurements: {', '.join(errors)} (tracebacks in {out})")
    log(f"written {path}")
    return record


def _cmd(args: argparse.Namespace) -> int:
    record = run_bench(args.seconds, args.out, args.json, args.steps, args.echo_seconds)
    return 1 if record["errors"] else 0


def register(subparsers) -> None:
    p = subparsers.add_parser("bench", help="measure the machine's floor and ours (table + JSON)",
                              description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--seconds", type=float, default=60.0,
                   help="length of the realtime full-graph run [s] (default 60)")
    p.add_argument("--json", default=None, help="write the record here (default: OUT/bench.json)")
    p.add_argument("--out", default=os.path.join("out", "bench"), help="working folder (default: out/bench)")
    p.add_argument("--steps", type=int, default=20000, help="controller steps per controller (default 20000)")
    p.add_argument("--echo-seconds", type=float, default=10.0, help="length of the echo floor [s] (default 10)")
    p.set_defaults(func=_cmd)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(run_bench())
