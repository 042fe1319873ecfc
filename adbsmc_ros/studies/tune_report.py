"""``adbsmc tune``'s judgement and figures: the held-out document (the campaign's summaries and paired
comparisons), its Markdown table, the search history plot. docs/tuning.md.
"""
from __future__ import annotations

import math


from adbsmc_ros.core.controllers import LABELS

from adbsmc_ros.report import outputs
from adbsmc_ros.studies import campaign



def judge_doc(rows, names, scenarios, reference, meta):
    summary = campaign.summarize(rows, names, scenarios)
    pairs = []
    for metric in ("settled_rmse", "whole_rmse", "max_abs", "settled_max_abs", "torque_variation", "recovery_s"):
        pr = campaign.paired(rows, reference, names, scenarios, metric)
        if metric == "recovery_s":
            pr = [p for p in pr if p["scenario"] in campaign.EVENTS]
        pairs += pr
    return {"meta": meta, "summary": summary, "paired": pairs}


def _label(name):
    if name.endswith("@tuned"):
        return LABELS.get(name[:-6], name[:-6]) + ", tuned"
    if name.endswith("@initial"):
        return LABELS.get(name[:-8], name[:-8]) + ", initial"
    return LABELS.get(name, name)


def judge_table(doc, title) -> str:
    lines = [f"## {title}", "", "| controller | scenario | n | failed | RMSE settled | RMSE whole | max abs | torque variation |",
             "|---|---|---:|---:|---|---|---|---|"]
    for e in doc["summary"]:
        lines.append(f"| {_label(e['controller'])} | {e['scenario']} | {e['n']} | {e['failed']} | "
                     f"{campaign.fmt_ci(e['settled_rmse'])} | {campaign.fmt_ci(e['whole_rmse'])} | "
                     f"{campaign.fmt_ci(e['max_abs'])} | {campaign.fmt_ci(e['torque_variation'])} |")
    lines += ["", "Paired by seed (reference: " + _label(doc["meta"]["reference"]) + "; verdict on other − reference):", "",
              "| scenario | metric | other | n | reference wins | mean(other − reference) [95 % CI] | other / reference | verdict |",
              "|---|---|---|---:|---:|---|---:|---|"]
    for p in doc["paired"]:
        lines.append(f"| {p['scenario']} | {p['metric']} | {_label(p['other'])} | {p['n']} | {p['win_fraction']:.2f} | "
                     f"{campaign.fmt_ci(p['diff_other_minus_reference'])} | {p['ratio_of_means']:.2f} | {p['verdict']} |")
    return "\n".join(lines) + "\n"


# -- plots -----------------------------------------------------------------------------------------

def plot_history(study, knobs, path, title):
    """Objective per trial (feasible dots, infeasible crosses, running best) and parameter importances
    (PED-ANOVA over the feasible trials)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import optuna
    from optuna.trial import TrialState

    done = [t for t in study.get_trials(deepcopy=False) if t.state == TrialState.COMPLETE]
    feas = [t for t in done if t.user_attrs.get("feasible") and t.value is not None and math.isfinite(t.value)]
    infeas = [t for t in done if t not in feas]
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(11, 3.8), gridspec_kw={"width_ratios": [1.6, 1]})
    if feas:
        a1.semilogy([t.number for t in feas], [t.value for t in feas], "o", ms=4, label="feasible")
        best, xs, ys = math.inf, [], []
        for t in sorted(feas, key=lambda t: t.number):
            best = min(best, t.value)
            xs.append(t.number)
            ys.append(best)
        a1.step(xs, ys, where="post", color="k", lw=1.2, label="best so far")
        t0 = next((t for t in feas if t.number == 0), None)
        if t0 is not None:
            a1.axhline(t0.value, color="tab:red", ls="--", lw=1, label="initial gains (trial 0)")
    if infeas:
        y = max([t.value for t in feas], default=1.0)
        a1.plot([t.number for t in infeas], [y] * len(infeas), "x", color="tab:gray", label="infeasible (at top)")
    a1.set_xlabel("trial")
    a1.set_ylabel("objective (training seeds)")
    a1.grid(True, which="both", alpha=0.3)
    a1.legend(fontsize=7)
    a1.set_title(title, fontsize=9)
    imp = {}
    if len(feas) >= 3:
        sub = optuna.create_study(direction="minimize")
        sub.add_trials(feas)
        try:
            imp = optuna.importance.get_param_importances(
                sub, evaluator=optuna.importance.PedAnovaImportanceEvaluator())
        except (RuntimeError, ValueError):
            imp = {}
    if imp:
        names = list(imp)[::-1]
        a2.barh(names, [imp[n] for n in names])
        a2.set_xlabel("importance (PED-ANOVA, feasible trials)")
        a2.tick_params(axis="y", labelsize=8)
    else:
        a2.text(0.5, 0.5, "fewer than 3 feasible trials:\nno importances", ha="center", va="center")
        a2.set_axis_off()
    fig.tight_layout()
    try:
        outputs.save_figure(fig, path, dpi=90)
    finally:
        plt.close(fig)
    return imp
