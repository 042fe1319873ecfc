"""``adbsmc compare``: every controller on one Panda scenario; Table 3 beside the paper's numbers,
figures in the manner of Figs. 10-13.

The runner is swappable (``--runner``): ``offline`` (default; :func:`~adbsmc_ros.offline.panda.
run_offline`, one process, no ROS) or ``graph`` (``adbsmc_ros.graph.run.run_graph``,
the lockstep ROS 2 graph, when that module exists). Runs go to a process pool (``--workers``, default 2);
each finished run prints a progress line. Writes ``DIR/metrics.json`` (the contract of
:mod:`adbsmc_ros.core.metrics`, all 7 joints, plus an ``info`` entry with the FCI and SmoothStart
counters), ``DIR/table.md`` (joints 1-2, as Table 3) and the figures.
"""
from __future__ import annotations

import importlib
import os
import time
from dataclasses import dataclass

import numpy as np

from adbsmc_ros.core.controllers import CONTROLLERS, LABELS
from adbsmc_ros.core.metrics import error_metrics
from adbsmc_ros.core.params import ParameterError
from adbsmc_ros.report import outputs

from adbsmc_ros.report import plots
from adbsmc_ros.studies.executor import Executor, TimedRun, timed
from adbsmc_ros.core.scenarios import SCENARIOS, load_scenario
from adbsmc_ros.core.config import load_panda_setup

__all__ = ["command", "run_compare", "CompareJob", "CompareResult", "get_runner", "PAPER_TABLE3", "format_table3", "RUNNERS"]

RUNNERS = ("offline", "graph")
TABLE_JOINTS = (0, 1)  # the paper analyses joints 1 and 2

# The paper's Table 3 (RMSE, "MAE" [rad]; "MAE" is far above the RMSE there, so a maximum |e|).
PAPER_TABLE3 = {
    "smc": {"random": (0.0274, 0.0283), "impact": (0.0257, 0.7652)},
    "t2f_sfosmc": {"random": (0.0071, 0.0274), "impact": (0.0064, 0.8169)},
    "aismc": {"random": (0.0081, 0.0136), "impact": (0.0102, 0.7852)},
    "adbsmc": {"random": (0.0029, 0.0059), "impact": (0.0007, 0.3926)},
}
TITLES = {
    "random": "random disturbance",
    "joint_step": "2 N·m joint step at 3.1 s + random",
    "impact": "10 N impact at 3.1 s + random",
    "w_q": "state-dependent w(q) + random",
}


def get_runner(name: str):
    """The run function for ``--runner``: ``run(controller, scenario, duration, config) -> RunResult``."""
    if name == "offline":
        from adbsmc_ros.offline.panda import run_offline

        return run_offline
    if name == "graph":
        try:
            mod = importlib.import_module("adbsmc_ros.graph.run")
        except ModuleNotFoundError as exc:
            if exc.name != "adbsmc_ros.graph.run":
                raise
            mod = None
        if getattr(mod, "run_graph", None) is None:
            raise ParameterError("runner 'graph' is not available: adbsmc_ros.graph.run.run_graph does not "
                                 "exist; use --runner offline")
        return _run_graph_lockstep
    raise ParameterError(f"unknown runner {name!r}; allowed: {', '.join(RUNNERS)}")


def _run_graph_lockstep(controller, scenario, duration=None, config=None, out=None):
    """The graph runner behind ``--runner graph``: one lockstep ROS 2 graph run per controller, its bag,
    logs and plots under ``out/graph_runs/<controller>``."""
    from adbsmc_ros.graph.run import run_graph

    run_dir = os.path.join(out or os.path.join("out", "compare", scenario), "graph_runs", controller)
    return run_graph(controller, scenario, duration, "lockstep", run_dir, config=config, log=None, plots_on=False)


@dataclass(frozen=True)
class CompareJob:
    """One run of the comparison: a controller on the scenario, through ``runner`` (offline or graph)."""

    runner: str
    controller: str
    scenario: str
    duration: float
    config: str | None
    out: str


@dataclass(frozen=True)
class CompareResult:
    """What :func:`run_compare` wrote: the metrics (metrics.json's entries, in the controllers' order),
    Table 3 (table.md) and the runs by controller."""

    metrics: list
    table: str
    results: dict


def _job(job: CompareJob) -> TimedRun:
    run = get_runner(job.runner)
    kwargs = {"out": job.out} if job.runner == "graph" else {}
    return timed(run, job.controller, job.scenario, duration=job.duration, config=job.config, **kwargs)


def _entry(res, settle_from: float) -> dict:
    m = res.metrics(settle_from)  # all 7 joints
    keys = ("mode", "errors", "first_error", "clamped", "rate_limited", "lost", "rejected", "smooth_clipped",
            "smooth_held", "law_failures")
    m["info"] = {k: res.info[k] for k in keys if k in res.info}
    return m


def _table_metrics(res, settle_from: float) -> dict:
    """Joints 1-2 metrics of one run (whole and settled) for the table."""
    e = res.e[:, list(TABLE_JOINTS)]
    settled = res.t >= settle_from - 1e-12
    return {"whole": error_metrics(e), "settled": error_metrics(e[settled])}


def run_compare(scenario: str, duration=None, out=None, controllers=None, runner="offline", workers=2,
                config=None, log=print, plots_on=True):
    """Run the comparison; write metrics.json, table.md and figures into ``out``; return a :class:`CompareResult`."""
    if scenario not in SCENARIOS:
        raise ParameterError(f"unknown scenario {scenario!r}; allowed: {', '.join(SCENARIOS)}")
    setup = load_panda_setup(config)  # validates every gain before anything runs
    scen = load_scenario(scenario)
    controllers = tuple(controllers or setup.controllers)
    for c in controllers:
        if c not in CONTROLLERS:
            raise ParameterError(f"unknown controller {c!r}; allowed: {', '.join(CONTROLLERS)}")
    get_runner(runner)  # fail early when the runner is not available
    T = scen.duration if duration is None else float(duration)
    if not T > scen.settle_from:
        raise ParameterError(f"--duration {T} s must be longer than settle_from = {scen.settle_from} s")
    out = out or os.path.join("out", "compare", scenario)
    outputs.makedirs(out)
    jobs = [CompareJob(runner=runner, controller=c, scenario=scenario, duration=T, config=config, out=out)
            for c in controllers]
    # a graph run already uses both cores (four node processes): run those one at a time
    workers = 1 if runner == "graph" else max(1, min(int(workers), len(jobs)))
    log(f"adbsmc compare: scenario {scenario} ({TITLES[scenario]}), {len(jobs)} controllers, {T:g} s each at "
        f"{1.0 / setup.control_dt:g} Hz, runner {runner}, {workers} worker(s)")
    t_start = time.perf_counter()
    results = {}
    done = 0

    def arrived(i, run: TimedRun):
        nonlocal done
        job, res, wall = jobs[i], run.result, run.wall_s
        results[job.controller] = res
        done += 1
        tm = _table_metrics(res, scen.settle_from)
        errs = ",".join(res.info.get("errors", [])) or "none"
        log(f"  [{done}/{len(jobs)}] {LABELS[job.controller]:28s} {wall:5.1f} s: RMSE j1-2 {tm['whole']['rmse_pooled']:.2e} rad, "
            f"max|e| {tm['whole']['max_abs_pooled']:.2e} rad, FCI errors {errs}, "
            f"rate-clipped {res.info.get('smooth_clipped', 0)}")

    with Executor(_job, workers) as ex:
        ex.map(jobs, on_result=arrived)
    metrics = [_entry(results[c], scen.settle_from) for c in controllers]
    outputs.write_json(os.path.join(out, "metrics.json"), metrics, indent=2, newline=True)  # core.results.load_metrics
    table = format_table3(results, controllers, scenario, scen.settle_from, T)
    outputs.write_text(os.path.join(out, "table.md"), table)
    if plots_on:
        figs = _figures(results, controllers, scenario, out)
        log(f"  figures: {', '.join(os.path.basename(f) for f in figs)}")
    wall = time.perf_counter() - t_start
    log(f"adbsmc compare: {len(jobs)} runs in {wall:.1f} s wall; wrote {out}/table.md, metrics.json")
    return CompareResult(metrics=metrics, table=table, results=results)


def _figures(results, controllers, scenario, out):
    runs = [results[c] for c in controllers]
    tag = TITLES[scenario]
    figs = [
        plots.plot_errors(runs, os.path.join(out, f"{scenario}_errors.png"),
                          f"Panda, {tag}: tracking error, joints 1-2 (cf. Figs. 10/12)", joints=list(TABLE_JOINTS)),
        plots.plot_torques(runs, os.path.join(out, f"{scenario}_torques.png"),
                           f"Panda, {tag}: commanded torque without gravity, joints 1-2 (cf. Figs. 11/13)",
                           joints=list(TABLE_JOINTS)),
    ]
    paper_four = [results[c] for c in ("smc", "t2f_sfosmc", "aismc", "adbsmc") if c in results]
    if paper_four:
        # the paper's four controllers only, zoomed to their largest error on joints 1-2 (after 0.5 s)
        zoom = 1.2 * max(float(np.abs(r.e[r.t >= 0.5][:, list(TABLE_JOINTS)]).max()) for r in paper_four)
        figs.append(plots.plot_errors(paper_four, os.path.join(out, f"{scenario}_errors_sliding.png"),
                                      f"Panda, {tag}: tracking error of the paper's four controllers, joints 1-2",
                                      joints=list(TABLE_JOINTS), zoom=zoom))
    if "adbsmc" in results:
        r = results["adbsmc"]
        figs.append(plots.plot_observer(r, os.path.join(out, f"{scenario}_observer.png"),
                                        f"Panda, {tag}: ADBSMC observer ξ̂ vs the ground-truth external torque",
                                        truth_label="ground truth ξ (plant)"))
        figs.append(plots.plot_h_hat(r, os.path.join(out, f"{scenario}_h_hat.png"), f"Panda, {tag}: ADBSMC ĥ(t)"))
    return figs


def format_table3(results, controllers, scenario, settle_from, duration) -> str:
    """Table 3's layout: per controller RMSE and "MAE" (paper) beside ours, joints 1-2 pooled [rad]."""
    lines = [
        f"# Table 3 reproduction: Panda (MuJoCo + FCI semantics), {TITLES[scenario]}, {duration:g} s",
        "",
        "Joints 1-2 pooled, rad. Ours: whole run, and settled = t ≥ "
        f"{settle_from:g} s. The paper's \"MAE\" is a maximum |e| in Table 3 (it exceeds the RMSE), so it sits "
        "beside our max |e|. Paper numbers exist only for 'random' and 'impact' (impact + random); SMC, "
        "T2F-SFOSMC and AISMC are reconstructed forms. Joint impedance runs with libfranka's example gains "
        "(config/panda.yaml) in two forms: 'damps q̇' (libfranka's example) and 'damps ė' (q̇ − q̇_d).",
        "",
        "| controller | RMSE paper | RMSE ours | RMSE j1 | RMSE j2 | RMSE settled | \"MAE\" paper | max abs ours "
        "| mean abs ours | FCI errors | rate-clipped cycles |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---|---:|",
    ]
    for c in controllers:
        res = results[c]
        tm = _table_metrics(res, settle_from)
        p = PAPER_TABLE3.get(c, {}).get(scenario)
        prmse, pmae = (f"{p[0]:.4f}", f"{p[1]:.4f}") if p else ("–", "–")
        w = tm["whole"]
        errs = ", ".join(res.info.get("errors", [])) or "none"
        lines.append(
            f"| {LABELS[c]} | {prmse} | {w['rmse_pooled']:.2e} | {w['rmse'][0]:.2e} | {w['rmse'][1]:.2e} | "
            f"{tm['settled']['rmse_pooled']:.2e} | {pmae} | {w['max_abs_pooled']:.2e} | {w['mean_abs_pooled']:.2e} | "
            f"{errs} | {res.info.get('smooth_clipped', 0)} |")
    lines += ["", ""]
    return "\n".join(lines)


def command(args) -> int:
    runner = "offline" if args.offline else args.runner
    controllers = [c.strip() for c in args.controllers.split(",") if c.strip()] if args.controllers else None
    done = run_compare(args.scenario, args.duration, args.out, controllers, runner, args.workers, args.config)
    print()
    print(done.table)
    return 0
