"""``adbsmc campaign``: Monte Carlo over seeds × model uncertainty × scenarios × controllers on the
offline runners, with confidence intervals and paired comparisons.

Each seed draws one plant (payload, friction scale, link-mass error, command delay, the random
disturbance's seed), the same for every controller and scenario, so comparisons are paired; every
controller keeps its nominal model. Per run: whole-run and settled RMSE and max |e|, torque variation,
the recovery time after an event; per controller × scenario: mean, std and the 95 % Student-t
interval; paired against ``--reference``: win fraction, mean difference with its interval, a verdict
(a sign test where intervals cannot speak). Local processes or a Dask cluster (``--scheduler``) run
the same pure function per job: the same seed gives the same numbers with either.
The knobs, metrics and verdict rules: docs/paper_claims.md ("How a campaign works").
"""
from __future__ import annotations

import json
import math
import os
import time
from dataclasses import dataclass

import numpy as np

from adbsmc_ros.core.controllers import CONTROLLERS, LABELS
from adbsmc_ros.core.params import ParameterError
from adbsmc_ros.studies.executor import Executor, progress_bar

from adbsmc_ros.report import outputs

__all__ = ["command", "run_campaign", "sample_uncertainty", "CampaignJob", "run_job", "run_metrics", "execute", "summarize",
           "paired", "mean_ci", "format_tables", "fmt_ci", "PLANTS", "CAMPAIGN_TAG", "EVENTS"]

PLANTS = ("twolink", "panda")
CAMPAIGN_TAG = 20261215  # mixed into every seed so campaign draws do not coincide with other seeded streams
METRICS = ("whole_rmse", "settled_rmse", "max_abs", "settled_max_abs", "torque_variation", "recovery_s")
# s: onset of the event in each scenario. Not case_two: its step (1.3 s) falls inside the 2-DOF's ~2 s
# reaching phase from the 1 rad initial error, so "recovery" has no pre-event level to return to there.
EVENTS = {"impact": 3.1, "joint_step": 3.1}
RECOVERY_FACTOR = 1.5  # recovered: |e| stays within 1.5× its largest value over the second before the event
DEFAULTS = {
    "twolink": {"controllers": ("adbsmc", "smc", "t2f_sfosmc", "aismc"), "scenarios": ("case_one", "case_two"),
                "duration": 8.0, "settle_from": 5.0},
    "panda": {"controllers": ("adbsmc", "smc", "t2f_sfosmc", "aismc", "impedance", "impedance_ed", "ctpd"),
              "scenarios": ("random", "joint_step", "impact"), "duration": 4.0, "settle_from": 1.0},
}
#: the model uncertainty of a seed, in words (campaign.json's meta, the tables)
UNCERTAINTY_TEXT = {
    "panda": "payload U(0, 3) kg, friction × U(0.5, 1.5), link masses × (1 + U(−0.2, 0.2)), command delay 0/1 cycle",
    "twolink": ("payload U(0, 0.3) kg on link 2, friction × U(0.5, 1.5) of (0.1 q̇ + 0.2 tanh(q̇/0.01)) N·m, "
                "m1, m2 × (1 + U(−0.2, 0.2)), command delay 0/1 cycle, on top of the 1.2× plant"),
}


@dataclass(frozen=True)
class CampaignJob:
    """One campaign run: a controller on a scenario of ``plant`` with seed ``seed``'s model uncertainty."""

    plant: str
    controller: str
    scenario: str
    seed: int
    duration: float
    settle_from: float


def sample_uncertainty(plant: str, seed: int) -> dict:
    """The model uncertainty of seed ``seed`` (see the module docstring); deterministic."""
    rng = np.random.default_rng([CAMPAIGN_TAG, int(seed)])
    if plant == "panda":
        return {"payload": float(rng.uniform(0.0, 3.0)), "friction_scale": float(rng.uniform(0.5, 1.5)),
                "link_mass_error": rng.uniform(-0.2, 0.2, 7).tolist(), "command_delay": int(rng.integers(0, 2))}
    if plant == "twolink":
        return {"payload": float(rng.uniform(0.0, 0.3)), "friction_scale": float(rng.uniform(0.5, 1.5)),
                "mass_error": rng.uniform(-0.2, 0.2, 2).tolist(), "command_delay": int(rng.integers(0, 2))}
    raise ParameterError(f"unknown plant {plant!r}; allowed: {', '.join(PLANTS)}")


def _recovery(t, e, t_on):
    """Seconds from ``t_on`` until max_j |e_j| stays ≤ RECOVERY_FACTOR × its max over [t_on − 1, t_on)."""
    a = np.abs(e).max(axis=1)
    pre = a[(t >= t_on - 1.0) & (t < t_on)]
    if pre.size == 0 or t[-1] <= t_on:
        return float("nan")
    level = RECOVERY_FACTOR * pre.max()
    after = (t >= t_on)
    above = np.nonzero(after & (a > level))[0]
    if above.size == 0:
        return 0.0
    last = above[-1]
    if last == len(t) - 1:
        return float("inf")  # not recovered by the end of the run
    return float(t[last + 1] - t_on)


def run_metrics(t, e, tau, settle_from, scenario, failed) -> dict:
    if failed or not np.all(np.isfinite(e)):
        return {k: float("inf") for k in METRICS} | {"failed": True}
    s = t >= settle_from - 1e-12
    out = {"whole_rmse": float(np.sqrt(np.mean(e**2))), "settled_rmse": float(np.sqrt(np.mean(e[s] ** 2))),
           "max_abs": float(np.abs(e).max()), "settled_max_abs": float(np.abs(e[s]).max()),
           "torque_variation": float(np.abs(np.diff(tau[s], axis=0)).mean()),
           "recovery_s": _recovery(t, e, EVENTS[scenario]) if scenario in EVENTS else float("nan"),
           "failed": False}
    return out


def run_job(job: CampaignJob, keep_result: bool = False) -> dict:
    """One run: a :class:`CampaignJob` → a dict of metrics (pure) and the run's error trace (campaign.html);
    ``keep_result`` adds the RunResult (``--rerun``)."""
    plant, controller, scenario, seed = job.plant, job.controller, job.scenario, job.seed
    duration, settle_from = job.duration, job.settle_from
    unc = sample_uncertainty(plant, seed)
    t0 = time.perf_counter()
    failed, info = False, {}
    if plant == "panda":
        from adbsmc_ros.offline.panda import run_offline, worker_plants
        from adbsmc_ros.core.scenarios import load_scenario

        scen = load_scenario(scenario, overrides={"seed": int(seed), "duration": float(duration)})
        try:
            # the worker's plant is reset, not rebuilt, while the seed's model (payload, link masses) is the same
            r = run_offline(controller, scen, duration=duration, uncertainty=unc, plants=worker_plants())
            failed = bool(r.info.get("errors"))
            info = {"errors": list(r.info.get("errors", [])), "law_failures": int(r.info.get("law_failures", 0))}
        except (RuntimeError, FloatingPointError, ValueError) as exc:
            if isinstance(exc, ParameterError):
                raise
            r, failed, info = None, True, {"exception": repr(exc)}
    else:
        from adbsmc_ros.offline.two_dof import run_case

        exp, gains = _paper_config()
        exp = exp.replace(random_seed=int(seed), payload=unc["payload"], friction_scale=unc["friction_scale"],
                          mass_error=np.asarray(unc["mass_error"]), command_delay=unc["command_delay"])
        try:
            r = run_case(controller, scenario, exp, gains, duration)
        except (ArithmeticError, ValueError, np.linalg.LinAlgError) as exc:
            r, failed, info = None, True, {"exception": repr(exc)}
    if r is None:
        m = run_metrics(None, np.array([[np.inf]]), None, settle_from, scenario, True)
    else:
        e = r.e[:, :2]
        m = run_metrics(r.t, e, r.tau[:, :2], settle_from, scenario, failed)
    out = {"plant": plant, "controller": controller, "scenario": scenario, "seed": int(seed), "uncertainty": unc,
           **m, "info": info, "wall_s": time.perf_counter() - t0}
    if r is not None:
        out["trace"] = _trace(r.t, r.e[:, :2])
    if keep_result:
        out["result"] = r
    return out


def _trace(t, e, buckets: int = 200) -> dict:
    """max_j |e_j| of joints 1–2 reduced to its maximum per bucket (campaign.html's per-run view; no peak hidden)."""
    a = np.abs(e).max(axis=1)
    edges = np.linspace(0, a.size, min(buckets, a.size) + 1).astype(int)
    peak = np.maximum.reduceat(np.nan_to_num(a, nan=np.inf), edges[:-1])
    return {"t": [round(float(x), 4) for x in t[edges[:-1]]], "e": [float(f"{x:.4g}") for x in peak]}


_PAPER = {}


def _paper_config():
    if "cfg" not in _PAPER:
        from adbsmc_ros.offline.two_dof import load_paper_config

        _PAPER["cfg"] = load_paper_config()
    return _PAPER["cfg"]


# -- statistics ------------------------------------------------------------------------------------

def mean_ci(x, level: float = 0.95) -> dict:
    """{mean, std (ddof 1), ci95: [lo, hi], n, n_failed} of the finite values of ``x`` (Student t)."""
    from scipy import stats

    x = np.asarray(x, dtype=float)
    fin = x[np.isfinite(x)]
    n = int(fin.size)
    out = {"n": n, "n_failed": int(np.sum(np.isinf(x)))}
    if n == 0:
        return out | {"mean": float("nan"), "std": float("nan"), "ci95": [float("nan"), float("nan")]}
    mean = float(fin.mean())
    if n == 1:
        return out | {"mean": mean, "std": float("nan"), "ci95": [float("nan"), float("nan")]}
    std = float(fin.std(ddof=1))
    h = float(stats.t.ppf(0.5 + level / 2.0, n - 1)) * std / math.sqrt(n)
    return out | {"mean": mean, "std": std, "ci95": [mean - h, mean + h]}


def summarize(rows, controllers, scenarios) -> list[dict]:
    """One entry per controller × scenario: {controller, label, scenario, n, whole_rmse: {mean, std, ci95}, …}."""
    out = []
    for sc in scenarios:
        for c in controllers:
            rs = [r for r in rows if r["controller"] == c and r["scenario"] == sc]
            if not rs:
                continue
            entry = {"controller": c, "label": LABELS.get(c, c), "scenario": sc, "n": len(rs),
                     "failed": int(sum(r["failed"] for r in rs))}
            for k in METRICS:
                vals = [r[k] for r in rs]
                if k == "recovery_s" and all(np.isnan(v) for v in vals):
                    continue
                entry[k] = mean_ci([v for v in vals if not np.isnan(v)])
            out.append(entry)
    return out


def paired(rows, reference, controllers, scenarios, metric="settled_rmse") -> list[dict]:
    """Paired by seed: ``reference`` against every other controller on ``metric``."""
    out = []
    for sc in scenarios:
        ref = {r["seed"]: r[metric] for r in rows if r["controller"] == reference and r["scenario"] == sc}
        for c in controllers:
            if c == reference:
                continue
            oth = {r["seed"]: r[metric] for r in rows if r["controller"] == c and r["scenario"] == sc}
            seeds = sorted(set(ref) & set(oth))
            a = np.array([ref[s] for s in seeds], float)
            b = np.array([oth[s] for s in seeds], float)
            ok = np.isfinite(a) & np.isfinite(b) if metric != "recovery_s" else ~np.isnan(a) & ~np.isnan(b)
            wins = float(np.mean(a[ok] < b[ok])) if ok.any() else float("nan")
            fin = ok & np.isfinite(a) & np.isfinite(b)
            d = b[fin] - a[fin]
            ci = mean_ci(d)
            lo, hi = ci["ci95"]
            test = "t interval of the paired difference"
            if metric == "recovery_s" or not np.all(fin == ok):
                # infinite values (never recovered, diverged) have no difference: an exact two-sided sign test
                # over the untied pairs instead (p < 0.05)
                from scipy.stats import binomtest

                k, m = int(np.sum(a[ok] < b[ok])), int(np.sum(a[ok] != b[ok]))
                p = float(binomtest(k, m, 0.5).pvalue) if m else 1.0
                test = f"sign test: reference lower in {k} of {m} untied pairs, p = {p:.3g}"
                verdict = ("reference better" if p < 0.05 and 2 * k > m else
                           "other better" if p < 0.05 and 2 * k < m else "not distinguishable")
            elif not (np.isfinite(lo) and np.isfinite(hi)):
                verdict = "not distinguishable"
            elif lo > 0:
                verdict = "reference better"
            elif hi < 0:
                verdict = "other better"
            else:
                verdict = "not distinguishable"
            out.append({"scenario": sc, "metric": metric, "reference": reference, "other": c, "n": int(ok.sum()),
                        "win_fraction": wins, "diff_other_minus_reference": ci, "verdict": verdict, "test": test,
                        "ratio_of_means": float(np.mean(b[fin]) / np.mean(a[fin])) if fin.any() and np.mean(a[fin]) > 0
                        else float("nan")})
    return out


# -- tables and plots ------------------------------------------------------------------------------

def fmt_ci(s, digits=2):
    """mean [lo, hi]; runs whose value is inf (diverged, or never recovered) are counted as "k × ∞"."""
    if not s:
        return "–"
    inf = f" (+{s['n_failed']} × ∞)" if s.get("n_failed") else ""
    if s.get("n", 0) == 0 or not np.isfinite(s.get("mean", np.nan)):
        return f"all ∞ ({s['n_failed']})" if s.get("n_failed") else "–"
    lo, hi = s["ci95"]
    if not np.isfinite(lo):
        return f"{s['mean']:.{digits}e}{inf}"
    return f"{s['mean']:.{digits}e} [{lo:.{digits}e}, {hi:.{digits}e}]{inf}"


def format_tables(summary, pairs, meta) -> str:
    """Markdown: per scenario a table of mean [95 % CI], then the paired comparisons."""
    lines = [f"# Campaign: {meta['plant']}, {meta['seeds']} seeds × {len(meta['scenarios'])} scenarios × "
             f"{len(meta['controllers'])} controllers, {meta['duration']:g} s per run", "",
             "Model uncertainty per seed (plant only): " + meta["uncertainty_text"] + ". Joints 1–2 pooled, rad; "
             f"settled = t ≥ {meta['settle_from']:g} s; mean [95 % t-interval of the mean]; torque variation = "
             "mean |Δτ| per step (settled, N·m); recovery = s from the event until |e| stays within "
             f"{RECOVERY_FACTOR}× its pre-event level. Gains: config/{'panda' if meta['plant'] == 'panda' else 'paper_2dof'}.yaml "
             "(joint impedance: libfranka's example gains K = 600,600,600,600,250,150,50, D = 50,50,50,50,30,25,15, "
             "in the two damping forms labelled).", ""]
    for sc in meta["scenarios"]:
        lines += [f"## {sc}", "", "| controller | n | failed | RMSE whole | RMSE settled | max abs | max abs settled | torque variation | recovery [s] |",
                  "|---|---:|---:|---|---|---|---|---|---|"]
        for e in (e for e in summary if e["scenario"] == sc):
            lines.append(f"| {e['label']} | {e['n']} | {e['failed']} | {fmt_ci(e['whole_rmse'])} | {fmt_ci(e['settled_rmse'])} | "
                         f"{fmt_ci(e['max_abs'])} | {fmt_ci(e['settled_max_abs'])} | {fmt_ci(e['torque_variation'])} | {fmt_ci(e.get('recovery_s'))} |")
        lines.append("")
    lines += ["## Paired comparisons (by seed)", "",
              "| scenario | metric | reference | other | n | reference wins | mean(other − reference) [95 % CI] | other / reference | verdict |",
              "|---|---|---|---|---:|---:|---|---:|---|"]
    for p in pairs:
        lines.append(f"| {p['scenario']} | {p['metric']} | {LABELS.get(p['reference'], p['reference'])} | "
                     f"{LABELS.get(p['other'], p['other'])} | {p['n']} | {p['win_fraction']:.2f} | "
                     f"{fmt_ci(p['diff_other_minus_reference'])} | {p['ratio_of_means']:.2f} | {p['verdict']} |")
    lines.append("")
    return "\n".join(lines)


def plot_campaign(rows, controllers, scenarios, path, metric="settled_rmse", title=None):
    """Box plots (log scale) of ``metric`` per controller, one panel per scenario."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(scenarios), figsize=(4.2 * len(scenarios), 3.8), squeeze=False)
    for ax, sc in zip(axes[0], scenarios):
        data, names = [], []
        for c in controllers:
            v = np.array([r[metric] for r in rows if r["controller"] == c and r["scenario"] == sc], float)
            v = v[np.isfinite(v)]
            if v.size:
                data.append(v)
                names.append(c)
        if data:
            ax.boxplot(data, tick_labels=names, showmeans=True)
            if all(np.all(d > 0) for d in data):
                ax.set_yscale("log")
        ax.set_title(sc, fontsize=10)
        ax.tick_params(axis="x", rotation=45, labelsize=8)
        ax.grid(True, which="both", alpha=0.3)
    axes[0][0].set_ylabel(metric.replace("_", " ") + (" [rad]" if "rmse" in metric or "abs" in metric else ""))
    fig.suptitle(title or f"{metric} over seeds", fontsize=10)
    fig.tight_layout()
    try:
        outputs.save_figure(fig, path, dpi=90)
    finally:
        plt.close(fig)
    return path


# -- executors ---------------------------------------------------------------------------------------

def execute(jobs, workers=2, scheduler=None, progress=True) -> list[dict]:
    """Run every job (:class:`CampaignJob`) on the studies' :class:`~adbsmc_ros.studies.executor.Executor`:
    local processes, in-process (``workers == 1``), or a Dask scheduler address / ``distributed.Client``.
    Jobs are started seed by seed (a worker keeps its plant while the seed's model stays:
    :class:`~adbsmc_ros.offline.panda.PlantCache`); results come back in the order of ``jobs``."""
    jobs = list(jobs)
    for j in jobs:
        if not isinstance(j, CampaignJob):
            raise TypeError(f"a campaign job is a CampaignJob, got {type(j).__name__}: {j!r}")
    order = sorted(range(len(jobs)), key=lambda i: (jobs[i].plant, jobs[i].seed))  # (plant, seed), stable
    bar = progress_bar(len(jobs), progress)
    try:
        with Executor(run_job, workers, scheduler) as ex:
            return ex.map(jobs, bar, order)
    finally:
        bar.close()


def check_scenarios(plant: str, scenarios) -> None:
    """ParameterError for a scenario the plant has not (the 2-DOF's two cases, the arm's four): campaign and tune."""
    allowed = ("case_one", "case_two") if plant == "twolink" else ("random", "joint_step", "impact", "w_q")
    for s in scenarios:
        if s not in allowed:
            raise ParameterError(f"unknown scenario {s!r} for plant {plant}; allowed: {', '.join(allowed)}")


def _check_names(plant: str, controllers, scenarios) -> None:
    for c in controllers:
        if c not in CONTROLLERS:
            raise ParameterError(f"unknown controller {c!r}; allowed: {', '.join(CONTROLLERS)}")
    check_scenarios(plant, scenarios)
    if plant == "twolink" and any(c in ("impedance", "impedance_ed") for c in controllers):
        raise ParameterError("the impedance baselines have Panda gains only (7 joints); not on the 2-DOF plant")


def run_campaign(plant="panda", controllers=None, scenarios=None, seeds=10, duration=None, workers=2,
                 scheduler=None, out=None, json_path=None, reference=None, seed0=0, progress=True, plots_on=True,
                 log=print, from_runs=None) -> dict:
    """Run a campaign; write table.md, runs.json, campaign.json and box plots into ``out``; return the document."""
    if plant not in PLANTS:
        raise ParameterError(f"unknown plant {plant!r}; allowed: {', '.join(PLANTS)}")
    d = DEFAULTS[plant]
    controllers = tuple(controllers or d["controllers"])
    scenarios = tuple(scenarios or d["scenarios"])
    _check_names(plant, controllers, scenarios)
    if int(seeds) < 2:
        raise ParameterError(f"--seeds must be >= 2 (a confidence interval needs two samples), got {seeds}")
    T = float(duration if duration is not None else d["duration"])
    settle = d["settle_from"]
    if not T > settle:
        raise ParameterError(f"--duration {T} s must be longer than the settled window's start {settle} s")
    reference = reference or controllers[0]
    if reference not in controllers:
        raise ParameterError(f"--reference {reference!r} is not among the controllers")
    seed_list = list(range(int(seed0), int(seed0) + int(seeds)))
    jobs = [CampaignJob(plant=plant, controller=c, scenario=sc, seed=s, duration=T, settle_from=settle)
            for sc in scenarios for c in controllers for s in seed_list]
    where = f"Dask scheduler {scheduler}" if scheduler is not None else f"{workers} local process(es)"
    log(f"adbsmc campaign: {plant}, {len(controllers)} controllers × {len(scenarios)} scenarios × {len(seed_list)} "
        f"seeds = {len(jobs)} runs of {T:g} s on {where}")
    t0 = time.perf_counter()
    if from_runs:
        with open(from_runs, encoding="utf-8") as fh:
            rows = [r for r in json.load(fh) if (r["controller"], r["scenario"], r["seed"]) in
                    {(j.controller, j.scenario, j.seed) for j in jobs}]
        if len(rows) != len(jobs):
            raise ParameterError(f"{from_runs} has {len(rows)} of the {len(jobs)} runs asked for")
        log(f"  (statistics recomputed from {from_runs}; nothing run)")
    else:
        rows = execute(jobs, workers=workers, scheduler=scheduler, progress=progress)
    wall = time.perf_counter() - t0
    summary = summarize(rows, controllers, scenarios)
    pairs = []
    for metric in ("settled_rmse", "whole_rmse", "max_abs", "settled_max_abs", "torque_variation", "recovery_s"):
        pr = paired(rows, reference, controllers, scenarios, metric)
        if metric == "recovery_s":
            pr = [p for p in pr if p["scenario"] in EVENTS]
        pairs += pr
    meta = {"plant": plant, "controllers": list(controllers), "scenarios": list(scenarios), "seeds": len(seed_list),
            "seed0": int(seed0), "duration": T, "settle_from": settle, "reference": reference,
            "uncertainty_text": UNCERTAINTY_TEXT[plant], "executor": "dask" if scheduler is not None else "local",
            "wall_s": wall, "labels": {c: LABELS[c] for c in controllers}}
    doc = {"meta": meta, "summary": summary, "paired": pairs}
    table = format_tables(summary, pairs, meta)
    if out:  # the runs first: from a complete runs.json the rest is rebuilt (--from-runs) without running
        outputs.makedirs(out)
        runs_json = os.path.join(out, "runs.json")
        outputs.write_json(runs_json, rows, f"{os.path.basename(runs_json)} (every run: the rest is rebuilt "
                           f"by adding --from-runs {runs_json})", indent=0, default=float)
        outputs.write_json(os.path.join(out, "campaign.json"), doc, indent=1, default=float)
        outputs.write_text(os.path.join(out, "table.md"), table)
        if plots_on:
            from adbsmc_ros.report.html import write_campaign_html

            write_campaign_html(doc, rows, os.path.join(out, "campaign.html"), tables_md=table, log=log)
            for metric in ("settled_rmse", "max_abs", "torque_variation"):
                plot_campaign(rows, controllers, scenarios, os.path.join(out, f"{plant}_{metric}.png"), metric,
                              f"{plant}: {metric.replace('_', ' ')} over {len(seed_list)} seeds × model uncertainty")
    if json_path:
        outputs.write_json(json_path, summary + [{"paired": pairs, "meta": meta}], indent=1, default=float)
    log(table)
    log(f"adbsmc campaign: {len(jobs)} runs in {wall:.1f} s wall" + (f"; wrote {out}/" if out else ""))
    doc["rows"] = rows
    return doc


def rerun(plant: str, controller: str, scenario: str, seed: int, duration: float | None = None, out: str = "out/campaign_run",
          log=print) -> dict:
    """Run one campaign job again (same plant error, same numbers) and write its report page ``out/report.html``."""
    from adbsmc_ros.report.html import RunView, write_html

    d = DEFAULTS[plant]
    T = float(duration if duration is not None else d["duration"])
    row = run_job(CampaignJob(plant=plant, controller=controller, scenario=scenario, seed=int(seed), duration=T,
                             settle_from=d["settle_from"]), keep_result=True)
    r = row.pop("result")
    if r is None:
        raise ParameterError(f"the run failed: {row['info']}")
    outputs.makedirs(out)
    r.info.setdefault("bag", f"(none: offline {plant} run of the campaign, seed {seed})")
    meta = {"seed": int(seed), "uncertainty": row["uncertainty"], "duration": T, "campaign": True}
    view = RunView(result=r, label=f"{LABELS.get(controller, controller)}, {scenario}, seed {seed}",
                   settle_from=d["settle_from"], meta=meta)
    if plant == "panda":
        from adbsmc_ros.report.run_view import disturbance_of, events_of, robot_limits, scenario_of

        view.tau_max, view.tau_rate_max, _ = robot_limits(r.joint_names)
        scen = scenario_of(scenario, {"seed": seed})
        view.disturbance = disturbance_of({}, r, scen, {"disturbance_torque": "", "disturbance_wrench": ""})
        view.events = events_of(scen, None, r.t)
    else:
        view.tau_max = (float("inf"),) * r.q.shape[1]
    path = write_html([view], os.path.join(out, "report.html"), log=log)
    outputs.write_json(os.path.join(out, "run.json"), {k: v for k, v in row.items() if k != "trace"}, indent=1,
                       default=float)
    log(f"adbsmc campaign --rerun: {controller} on {scenario}, seed {seed}: settled RMSE {row['settled_rmse']:.3e}; {path}")
    return row


def command(args) -> int:
    split = lambda s: [x.strip() for x in s.split(",") if x.strip()] if s else None  # noqa: E731
    if args.rerun:
        parts = split(args.rerun)
        if len(parts) != 3 or not parts[2].isdigit():
            raise ParameterError(f"--rerun needs CONTROLLER,SCENARIO,SEED, got {args.rerun!r}")
        rerun(args.plant, parts[0], parts[1], int(parts[2]), args.duration, args.out or "out/campaign_run")
        return 0
    run_campaign(args.plant, split(args.controllers), split(args.scenarios), args.seeds, args.duration, args.workers,
                 args.scheduler, args.out, args.json, args.reference, args.seed0, progress=not args.no_progress,
                 from_runs=args.from_runs)
    return 0
