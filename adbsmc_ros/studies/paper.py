"""``adbsmc paper``: the paper's 2-DOF study (Sec. 5): SMC, T2F-SFOSMC, AISMC and ADBSMC on
Cases One and Two, Table 2 beside the paper's numbers, figures in the manner of Figs. 3–8."""
from __future__ import annotations

import os
import time
from dataclasses import dataclass

import numpy as np

from adbsmc_ros.core.controllers import LABELS
from adbsmc_ros.core.params import ParameterError
from adbsmc_ros.core.results import save_metrics

from adbsmc_ros.report import plots
from adbsmc_ros.studies.executor import Executor, TimedRun, timed
from adbsmc_ros.offline.two_dof import CASES, load_paper_config, run_case

__all__ = ["command", "run_paper", "PaperJob", "PaperResult", "PAPER_TABLE2", "format_table2"]

# The paper's Table 2 (pooled over the two joints, as printed; "MAE" there is ambiguous).
PAPER_TABLE2 = {
    "smc": {"case_one": (0.0357, 0.0299), "case_two": (0.1774, 0.0759)},
    "t2f_sfosmc": {"case_one": (0.0344, 0.0320), "case_two": (0.0473, 0.0380)},
    "aismc": {"case_one": (0.0165, 0.0146), "case_two": (0.0192, 0.0160)},
    "adbsmc": {"case_one": (0.0084, 0.0033), "case_two": (0.0121, 0.0080)},
}
CASE_TITLES = {"case_one": "Case One (w(q) + random)", "case_two": "Case Two (+ 15 N·m at 1.3 s)"}


@dataclass(frozen=True)
class PaperJob:
    """One run of the study: a controller on a case of the paper's 2-DOF arm."""

    controller: str
    case: str
    config: str | None
    overrides: dict | None
    duration: float


@dataclass(frozen=True)
class PaperResult:
    """What :func:`run_paper` wrote: the metrics (metrics.json's entries), Table 2 (table.md) and the runs
    by (controller, case)."""

    metrics: list
    table: str
    results: dict


def _job(job: PaperJob) -> TimedRun:
    exp, gains = load_paper_config(job.config, job.overrides)
    return timed(run_case, job.controller, job.case, exp, gains, job.duration)


def run_paper(cases=CASES, duration=None, config=None, out="out/paper", workers=None, overrides=None,
              log=print, plots_on=True):
    """Run the study; write table.md, metrics.json and figures into ``out``; return a :class:`PaperResult`."""
    exp, _ = load_paper_config(config, overrides)  # validate before starting anything
    T = exp.duration if duration is None else float(duration)
    if not T > exp.settle_from:
        raise ParameterError(f"--duration {T} s must be longer than settle_from = {exp.settle_from} s")
    os.makedirs(out, exist_ok=True)
    jobs = [PaperJob(controller=c, case=case, config=config, overrides=overrides, duration=T)
            for case in cases for c in exp.controllers]
    workers = workers or min(len(jobs), max(1, os.cpu_count() or 1))
    log(f"adbsmc paper: {len(jobs)} runs ({', '.join(exp.controllers)} × {', '.join(cases)}), "
        f"{T:g} s each at {1.0 / exp.control_dt:g} Hz, {workers} worker(s)")
    t_start = time.perf_counter()
    results = {}

    def arrived(i, run: TimedRun):
        res, wall = run.result, run.wall_s
        job = jobs[i]
        results[(job.controller, job.case)] = res
        m = res.metrics(exp.settle_from)
        log(f"  [{len(results)}/{len(jobs)}] {job.case:8s} {LABELS[job.controller]:28s} done in {wall:4.1f} s: "
            f"RMSE {m['whole']['rmse_pooled']:.4f} rad (settled {m['settled']['rmse_pooled']:.5f})")

    with Executor(_job, workers) as ex:
        ex.map(jobs, on_result=arrived)
    metrics = [results[(c, case)].metrics(exp.settle_from) for case in cases for c in exp.controllers]
    save_metrics(os.path.join(out, "metrics.json"), metrics)
    tv = {key: (torque_variation(res, exp.settle_from), max_torque_step(res)) for key, res in results.items()}
    table = format_table2(metrics, exp.controllers, cases, exp.settle_from, T, tv)
    with open(os.path.join(out, "table.md"), "w", encoding="utf-8") as fh:
        fh.write(table)
    if plots_on:
        figs = _figures(results, exp, cases, out)
        log(f"  figures: {', '.join(os.path.basename(f) for f in figs)}")
    log(f"adbsmc paper: {len(jobs)} runs in {time.perf_counter() - t_start:.1f} s wall; wrote {out}/table.md, metrics.json")
    return PaperResult(metrics=metrics, table=table, results=results)


def _figures(results, exp, cases, out):
    figs = []
    for case in cases:
        runs = [results[(c, case)] for c in exp.controllers]
        tag = CASE_TITLES[case]
        figs.append(plots.plot_tracking(runs, os.path.join(out, f"{case}_tracking.png"), f"{tag}: tracking and error (cf. Figs. 3/6)"))
        figs.append(plots.plot_tracking(runs, os.path.join(out, f"{case}_tracking_zoom.png"),
                                        f"{tag}: error, zoomed", zoom_error=0.02))
        figs.append(plots.plot_torques(runs, os.path.join(out, f"{case}_torques.png"), f"{tag}: control inputs (cf. Figs. 4/7)",
                                       clip=[max(150.0, 1.2 * abs(runs[-1].tau[:, j]).max()) for j in range(2)]))
        if ("adbsmc", case) in results:
            r = results[("adbsmc", case)]
            figs.append(plots.plot_h_hat(r, os.path.join(out, f"{case}_h_hat.png"), f"{tag}: ADBSMC ĥ(t) (cf. Figs. 5/8)"))
            figs.append(plots.plot_observer(r, os.path.join(out, f"{case}_observer.png"), f"{tag}: observer ξ̂ vs the disturbance"))
    return figs


def torque_variation(result, settle_from) -> float:
    """Mean |τ_k+1 − τ_k| per step over the settled window, averaged over joints [N·m/step]: chattering shows here."""
    tau = result.tau[result.t >= settle_from]
    return float(np.abs(np.diff(tau, axis=0)).mean())


def max_torque_step(result) -> float:
    """Largest |τ_k+1 − τ_k| of any joint over the whole run [N·m/step] (chattering while reaching shows here)."""
    return float(np.abs(np.diff(result.tau, axis=0)).max())


def format_table2(metrics, controllers, cases, settle_from, duration, tv=None) -> str:
    """Table 2's layout: per case RMSE and 'MAE', the paper's beside ours (pooled over both joints).
    ``tv`` maps (controller, case) to (torque variation settled, max torque step whole run): chattering measures."""
    tv = tv or {}
    by = {(m["controller"], m["scenario"]): m for m in metrics}
    lines = [
        f"# Table 2 reproduction (2-DOF, {duration:g} s, pooled over joints 1–2, rad)",
        "",
        f"Ours: whole run, and settled = t ≥ {settle_from:g} s. The paper's \"MAE\" is ambiguous; we give mean |e| and max |e|.",
        "",
    ]
    for case in cases:
        lines += [f"## {CASE_TITLES[case]}", "",
                  "| controller | RMSE paper | RMSE ours | RMSE ours settled | MAE paper | mean abs ours | max abs ours | max abs ours settled | torque variation settled [N·m/step] | max torque step whole run [N·m] |",
                  "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
        for ctrl in controllers:
            m = by[(ctrl, case)]
            p = PAPER_TABLE2.get(ctrl, {}).get(case)
            prmse, pmae = (f"{p[0]:.4f}", f"{p[1]:.4f}") if p else ("–", "–")
            variation, max_step = tv.get((ctrl, case), (float("nan"), float("nan")))
            lines.append(f"| {LABELS[ctrl]} | {prmse} | {m['whole']['rmse_pooled']:.4f} | {m['settled']['rmse_pooled']:.5f} | {pmae} | "
                         f"{m['whole']['mean_abs_pooled']:.4f} | {m['whole']['max_abs_pooled']:.4f} | {m['settled']['max_abs_pooled']:.5f} | "
                         f"{variation:.3f} | {max_step:.1f} |")
        lines.append("")
    lines.append("")
    return "\n".join(lines)


def command(args) -> int:
    cases = CASES if args.case == "both" else ("case_" + args.case,)
    done = run_paper(cases, args.duration, args.config, args.out, workers=args.workers)
    print()
    print(done.table)
    return 0
