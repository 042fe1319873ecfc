"""``adbsmc bench``: the machine's floor and ours, measured in one run; a table and a JSON record.

::

    adbsmc bench [--json FILE] [--seconds S] [--out DIR] [--steps N] [--echo-seconds S]
                 [--what STAGE[,STAGE...]] [--fci-seconds S] [--profile-seconds S]

Runs the stages of :mod:`adbsmc_ros.bench.measures` in order with progress lines (controller
steps and the dynamics floor, the offline runners, the node cycle, the echo floor, lockstep, realtime
as deployed with the wake-up probe, ``fci_peer``, ``make_run``; ``profile`` only when asked) and writes
a record holding every key of :data:`~adbsmc_ros.bench.measures.REQUIRED_KEYS` and ``targets``
(the issue's targets as ratios to the floor of the same run). Keys of stages not run are None; the
targets that need them are not judged. The stages, the keys and the targets: docs/speed.md.
"""
from __future__ import annotations

import argparse
import datetime as _dt
import os
import platform
import sys
import time
import traceback

from adbsmc_ros.bench import measures
from adbsmc_ros.report import outputs

__all__ = ["run_bench", "command", "STAGES", "parse_what"]

#: every stage, in the order they run
STAGES = ("controller_steps", "node_cycle", "offline_panda", "offline_twolink", "echo_floor", "echo_single_threaded",
          "bridge_lockstep", "graph_lockstep", "graph_realtime", "realtime_default", "fci_peer", "make_run", "profile")
GROUPS = {
    "steps": ("controller_steps", "node_cycle"),
    "offline": ("offline_panda", "offline_twolink"),
    "echo": ("echo_floor", "echo_single_threaded"),
    "lockstep": ("bridge_lockstep", "graph_lockstep"),
    "realtime": ("graph_realtime", "realtime_default"),
    "default": tuple(st for st in STAGES if st != "profile"),
    "all": STAGES,
}


def parse_what(text: str | None) -> tuple[str, ...]:
    """The stages ``--what`` names (comma-separated stages or groups), in run order; ValueError on an
    unknown name."""
    names: set[str] = set()
    for part in (p.strip() for p in (text or "default").split(",")):
        if not part:
            continue
        if part in GROUPS:
            names.update(GROUPS[part])
        elif part in STAGES:
            names.add(part)
        else:
            raise ValueError(f"--what: unknown stage {part!r}; stages: {', '.join(STAGES)}; groups: {', '.join(GROUPS)}")
    return tuple(st for st in STAGES if st in names)


def _loadavg():
    try:
        return list(os.getloadavg())
    except OSError:  # pragma: no cover
        return None


class _Stages:
    """Runs the stages asked for, each with its progress lines; a failure is recorded under ``errors`` (its
    traceback in ``out``), a stage that cannot run here says why under ``skipped``."""

    def __init__(self, wanted: tuple[str, ...], out: str, log):
        self.wanted, self.out, self.log = wanted, out, log
        self.t_all = time.monotonic()
        self.errors: dict[str, str] = {}
        self.skipped: dict[str, str] = {}

    def __call__(self, name, fn):
        if name not in self.wanted:
            return None
        t0 = time.monotonic()
        self.log(f"[{time.monotonic() - self.t_all:6.1f} s] {name} ...")
        try:
            res = fn()
        except Exception as exc:  # noqa: BLE001 - every failure is reported, the bench goes on
            why = outputs.reason_of(exc)
            if why is not None:  # but not past a full disk: nothing more could be written
                raise outputs.as_output_error(exc) if outputs.is_output_failure(exc) else outputs.OutputError(
                    self.out, f"{why} (in the {name} stage)") from None
            self.errors[name] = f"{type(exc).__name__}: {exc}"
            self.log(f"  {name} FAILED: {self.errors[name]}")
            outputs.write_text(os.path.join(self.out, f"{name}.error.txt"), traceback.format_exc())
            return None
        self.log(f"  {name}: {time.monotonic() - t0:.1f} s")
        return res

    def quiet(self, m):
        self.log("  " + m)


def run_bench(seconds: float = 60.0, out: str = "out/bench", json_path: str | None = None, steps: int = 20000,
              echo_seconds: float = 10.0, log=print, what: str | None = None,
              fci_seconds: float = measures.FCI_PEER_SECONDS, profile_seconds: float = 4.0) -> dict:
    """Run the measurements ``what`` names (:func:`parse_what`; default: all but the profile), write the
    JSON record, print the table; return the record. A failing measurement is recorded under
    ``errors`` and leaves its keys None (the others still run); a stage that cannot run here says why
    under ``skipped``. The stages in their order: :func:`_steps`, :func:`_offline`, :func:`_floors`,
    :func:`_lockstep`, :func:`_realtime`, :func:`_fci_and_make_run`, :func:`_profile`; then :func:`_finish`."""
    wanted = parse_what(what)
    out = os.path.abspath(out)
    outputs.makedirs(out)
    stage = _Stages(wanted, out, log)
    record: dict = {
        "created": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "host": {"platform": platform.platform(), "python": platform.python_version(), "cpus": os.cpu_count(),
                 "loadavg_start": _loadavg()},
        "settings": {"seconds": seconds, "steps": steps, "echo_seconds": echo_seconds, "fci_seconds": fci_seconds,
                     "what": list(wanted)},
    }
    floor = _steps(stage, record, steps)
    _offline(stage, record)
    _floors(stage, record, floor, echo_seconds)
    acc = _lockstep(stage, record)
    _realtime(stage, record, floor, seconds)
    _fci_and_make_run(stage, record, fci_seconds)
    _profile(stage, record, profile_seconds, acc)
    return _finish(stage, record, json_path)


def _steps(stage: _Stages, record: dict, steps: int) -> dict:
    """controller_steps (and the dynamics floor), node_cycle; returns the floor's dict, begun."""
    log = stage.log
    steps_s = stage("controller_steps", lambda: measures.time_controller_steps(
        steps, progress=lambda m: log("  " + m) if m.endswith(("5/20", "10/20", "15/20", "20/20")) else None))
    floor = {"dynamics_us": None, "echo_rtt_us": None, "echo_on_time": None}
    record["controller_step_us"] = {name: {"p50": None, "p99": None, "max": None} for name in measures.CONTROLLER_NAMES}
    if steps_s is not None:
        floor["dynamics_us"] = measures.percentiles_us(steps_s.pop("floor"))
        record["controller_step_us"] = {name: measures.percentiles_us(v) for name, v in steps_s.items()}

    # the states as array.array fields (an rclpy message) and as the node reads them (views on raw CDR bytes)
    cyc = stage("node_cycle", lambda: {src: measures.time_node_cycle(min(steps, 10000), source=src)
                                       for src in ("array", "cdr")})
    record["node_cycle_us"] = {key: None if cyc is None else measures.percentiles_us(cyc[src][100:])
                               for key, src in (("adbsmc", "array"), ("adbsmc_cdr", "cdr"))}
    return floor


def _offline(stage: _Stages, record: dict) -> None:
    """offline_panda, offline_twolink: the offline runners' real-time factor and setup time."""
    record["offline_rtf"], record["offline_setup_s"] = {}, {}
    for which in ("panda", "twolink"):
        r = stage(f"offline_{which}", lambda which=which: measures.offline_rtf(which))
        record["offline_rtf"][which] = None if r is None else r["rtf"]
        record["offline_setup_s"][which] = None if r is None else r["setup_s"]


def _floors(stage: _Stages, record: dict, floor: dict, echo_seconds: float) -> None:
    """echo_floor, echo_single_threaded: the middleware's floor; the floor's dict into the record."""
    out, log = stage.out, stage.log
    echo = stage("echo_floor", lambda: measures.echo_floor(echo_seconds, os.path.join(out, "echo"),
                                                       log=lambda m: log("  " + m)))
    floor["echo_cpu_us_per_round_trip"] = None
    if echo is not None:
        floor["echo_rtt_us"], floor["echo_on_time"] = echo["rtt_us"], echo["on_time"]
        floor["echo_lost"] = echo["lost"]
        cpu = echo.get("cpu_us_per_round_trip") or {}
        floor["echo_cpu_us_per_round_trip"] = cpu.get("total")
        floor["echo_cpu_us"] = {k: cpu.get(k) for k in ("ping", "pong")}
    else:
        floor["echo_rtt_us"] = {"p50": None, "p99": None, "max": None}
    single = stage("echo_single_threaded", lambda: measures.echo_floor(
        min(echo_seconds, 5.0), os.path.join(out, "echo"), executor="single"))
    floor["echo_single_threaded"] = None if single is None else {"rtt_us": single["rtt_us"],
                                                                  "on_time": single["on_time"]}
    if floor["dynamics_us"] is None:
        floor["dynamics_us"] = {"p50": None, "p99": None, "max": None}
    record["floor"] = floor


def _lockstep(stage: _Stages, record: dict) -> dict:
    """bridge_lockstep, graph_lockstep; returns the graph's per-step accounting ({} when not run)."""
    out, log = stage.out, stage.log
    b = stage("bridge_lockstep", lambda: measures.bridge_lockstep(5.0, os.path.join(out, "bridge_lockstep")))
    g = stage("graph_lockstep", lambda: measures.graph_lockstep(8.0, os.path.join(out, "graph_lockstep"),
                                                             log=lambda m: log("  " + m)))
    acc = (g or {}).get("accounting") or {}
    record["lockstep"] = {
        "bridge_cycles_per_s": None if b is None else b.get("steps_per_second"),
        "graph_cycles_per_s": None if g is None else (g.get("bridge") or {}).get("steps_per_second"),
        "graph_wall_s": None if g is None else g.get("wall_s"),
        "cpu_us_per_step": acc.get("cpu_us_per_step") or {**{n: None for n in measures.GRAPH_NODES}, "total": None},
        "wakeups_per_step": acc.get("wakeups_per_step"),
        "cpu_s_after_last_step": acc.get("cpu_s_after_last_step"),
        "threads": acc.get("threads"),
        "accounting_window_s": acc.get("window_s"),
    }
    return acc


def _realtime(stage: _Stages, record: dict, floor: dict, seconds: float) -> None:
    """graph_realtime (the wake-up probe into the floor), realtime_default (skipped when the first had
    default scheduling already)."""
    out, quiet, skipped = stage.out, stage.quiet, stage.skipped
    rt = stage("graph_realtime", lambda: measures.graph_realtime(seconds, os.path.join(out, "graph_realtime"),
                                                              log=quiet))
    record["realtime"] = _realtime_block(rt, seconds)
    wake = (record["realtime"].get("wakeup") or {}) if rt is not None else {}
    floor["wakeup_latency_us"] = {k: wake.get(k) for k in ("p50", "p99", "max")}
    floor["stalls_over_20ms"] = wake.get("stalls_over_20ms")
    floor["wakeup_probe"] = {k: wake.get(k) for k in ("tool", "policy", "priority", "count", "window_s", "note")}
    if rt is not None and record["realtime"].get("under_fifo") is False and "realtime_default" in stage.wanted:
        skipped["realtime_default"] = "the realtime run had default scheduling already (SCHED_FIFO not permitted)"
        stage.wanted = tuple(st for st in stage.wanted if st != "realtime_default")
    rd = stage("realtime_default", lambda: measures.graph_realtime(
        seconds, os.path.join(out, "realtime_default"), log=quiet, rt_priorities=None))
    record["realtime_default"] = ({"skipped": skipped["realtime_default"]} if "realtime_default" in skipped
                                  else _realtime_block(rd, seconds))


def _fci_and_make_run(stage: _Stages, record: dict, fci_seconds: float) -> None:
    """fci_peer (skipped where franka-sim cannot run), make_run."""
    out, quiet = stage.out, stage.quiet
    fp = stage("fci_peer", lambda: measures.fci_peer(fci_seconds, os.path.join(out, "fci_peer"), log=quiet))
    if fp is not None and fp.get("skipped"):
        stage.skipped["fci_peer"] = fp["skipped"]
        stage.log(f"  fci_peer skipped: {fp['skipped']}")
    if fp is None:
        fp = {"skipped": "failed (errors.fci_peer)" if "fci_peer" in stage.errors else "not asked (--what)"}
    record["fci_peer"] = measures.fci_peer_record(fp)

    mr = stage("make_run", lambda: measures.make_run(os.path.join(out, "make_run"), log=quiet))
    record["make_run"] = mr or {"wall_s": None, "after_last_step_s": None}


def _profile(stage: _Stages, record: dict, profile_seconds: float, acc: dict) -> None:
    """profile (py-spy over the lockstep graph), only when asked."""
    prof = stage("profile", lambda: measures.profile_graph(profile_seconds, os.path.join(stage.out, "profile"),
                                                           log=stage.quiet, reference=acc or None))
    if prof is not None:
        if prof.get("skipped"):
            stage.skipped["profile"] = prof["skipped"]
        record["profile"] = prof


def _finish(stage: _Stages, record: dict, json_path: str | None) -> dict:
    """The targets and the missing keys into the record; write it, print the table; return it."""
    out, log, errors = stage.out, stage.log, stage.errors
    record["host"]["loadavg_end"] = _loadavg()
    record["wall_s"] = time.monotonic() - stage.t_all
    record["errors"] = errors
    record["skipped"] = stage.skipped
    record["targets"] = measures.evaluate_targets(record)
    missing = measures.missing_keys(record)
    if missing:
        record["missing_keys"] = missing
    path = json_path or os.path.join(out, "bench.json")
    outputs.write_json(path, record, indent=1, default=str)
    log("")
    log(measures.format_table(record))
    la0, la1 = record["host"]["loadavg_start"], record["host"]["loadavg_end"]
    if la0 and la1:
        log(f"\nload average (1 min) at start {la0[0]:.2f}, at end {la1[0]:.2f} on {os.cpu_count()} CPUs")
    if errors:
        log(f"failed measurements: {', '.join(errors)} (tracebacks in {out})")
    if record.get("profile") and not record["profile"].get("skipped"):
        log(f"profile of every node's cycle: {os.path.join(out, 'profile', 'profile.md')}")
    log(f"written {path}")
    return record


def _realtime_block(rt, seconds: float) -> dict:
    """The ``realtime`` (or ``realtime_default``) block: :func:`measures.realtime_record`, or every key
    None when the run failed or was not asked for."""
    if rt is not None:
        return measures.realtime_record(rt, seconds)
    block = {k: None for k in ("duration_s", "success_rate", "missed", "max_consecutive_missed", "violations",
                               "bridge_overruns", "scheduling", "under_fifo", "wakeup", "wakeups_per_step")}
    block["rtt_us"] = {"p50": None, "p99": None, "max": None}
    block["rss_mb"] = {n: {"start": None, "end": None} for n in measures.GRAPH_NODES}
    block["cpu_us_per_step"] = {**{n: None for n in measures.GRAPH_NODES}, "total": None}
    return block


def command(args: argparse.Namespace) -> int:
    try:
        parse_what(args.what)
    except ValueError as exc:
        print(f"adbsmc bench: {exc}", file=sys.stderr)
        return 2
    record = run_bench(args.seconds, args.out, args.json, args.steps, args.echo_seconds, what=args.what,
                       fci_seconds=args.fci_seconds, profile_seconds=args.profile_seconds)
    return 1 if record["errors"] else 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(run_bench())
