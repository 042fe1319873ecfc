"""Verdicts on the paper's claims from campaign results (``adbsmc campaign --out DIR`` → DIR/campaign.json).

    .venv/bin/python tools/paper_claims.py out/campaigns/twolink/campaign.json out/campaigns/panda/campaign.json \
        [--tuned out/tune/twolink_race/race_campaign.json out/tune/panda_race/race_campaign.json]

Prints one Markdown row per claim: the paired comparisons of ADBSMC (the campaign's reference) against
the named controllers on one scenario and metric, and the verdict — ``holds`` when ADBSMC is better
than every one of them (the 95 % interval of the paired difference above 0), ``does not hold`` when
any is better than ADBSMC (interval below 0), else ``not distinguishable``.
"""
from __future__ import annotations

import json
import sys

PAPER_FOUR = ("smc", "t2f_sfosmc", "aismc")
CLAIMS = [
    # (id, plant, scenario, metric, others, claim text)
    ("5.1a", "twolink", "case_one", "whole_rmse", PAPER_FOUR, "Case One: ADBSMC has the smallest RMSE (Table 2)"),
    ("5.1b", "twolink", "case_one", "settled_rmse", PAPER_FOUR, "Case One: … also after convergence (settled RMSE)"),
    ("5.1c", "twolink", "case_one", "settled_max_abs", PAPER_FOUR, "Case One: smallest MAE (max |e|, settled)"),
    ("5.1d", "twolink", "case_one", "torque_variation", PAPER_FOUR,
     "Case One: the smoothest torque, 'marginally outperforming AISMC' (Fig. 4)"),
    ("5.2a", "twolink", "case_two", "whole_rmse", PAPER_FOUR, "Case Two: 'the same conclusion' — smallest RMSE"),
    ("5.2b", "twolink", "case_two", "settled_rmse", PAPER_FOUR, "Case Two: smallest settled RMSE"),
    ("5.2c", "twolink", "case_two", "settled_max_abs", PAPER_FOUR, "Case Two: smallest MAE (max |e|, settled)"),
    ("6.1a", "panda", "random", "whole_rmse", PAPER_FOUR, "Panda, random: smallest RMSE (Table 3)"),
    ("6.1b", "panda", "random", "max_abs", PAPER_FOUR, "Panda, random: smallest MAE (max |e|)"),
    ("6.1d", "panda", "random", "settled_rmse", PAPER_FOUR, "Panda, random: smallest RMSE after the start (t ≥ 1 s)"),
    ("6.1c", "panda", "random", "torque_variation", PAPER_FOUR, "Panda, random: 'a more damped torque output' (Fig. 11)"),
    ("6.2a", "panda", "impact", "whole_rmse", PAPER_FOUR, "Panda, impact: smallest RMSE (Table 3)"),
    ("6.2b", "panda", "impact", "max_abs", PAPER_FOUR, "Panda, impact: 'error within the narrowest bounds' (max |e|)"),
    ("6.2c", "panda", "impact", "recovery_s", PAPER_FOUR, "Panda, impact: 'quicker stabilization' after the impact"),
    ("6.2d", "panda", "impact", "torque_variation", PAPER_FOUR, "Panda, impact: 'smoother return to the baseline torque'"),
    ("6.3a", "panda", "joint_step", "whole_rmse", PAPER_FOUR, "Panda, 2 N·m step at 3.1 s: ADBSMC best (text, Sec. 6)"),
    ("6.3b", "panda", "joint_step", "recovery_s", PAPER_FOUR, "Panda, 2 N·m step: fastest recovery"),
    ("6.3c", "panda", "joint_step", "settled_rmse", PAPER_FOUR, "Panda, 2 N·m step: smallest RMSE after the start (t ≥ 1 s)"),
    ("x.1", "panda", "random", "whole_rmse", ("impedance", "impedance_ed", "ctpd"),
     "beyond the paper: ADBSMC beats joint impedance (both forms) and computed-torque PD, random"),
    ("x.2", "panda", "joint_step", "whole_rmse", ("impedance", "impedance_ed", "ctpd"),
     "beyond the paper: … on the joint step"),
]


def verdicts(docs: dict) -> list[dict]:
    out = []
    for cid, plant, scen, metric, others, text in CLAIMS:
        doc = docs.get(plant)
        if doc is None:
            continue
        rows = {p["other"]: p for p in doc["paired"] if p["scenario"] == scen and p["metric"] == metric}
        ps = [rows[o] for o in others if o in rows]
        if not ps:
            continue
        vs = [p["verdict"] for p in ps]
        verdict = ("holds" if all(v == "reference better" for v in vs)
                   else "does not hold" if any(v == "other better" for v in vs) else "not distinguishable")
        out.append({"id": cid, "plant": plant, "scenario": scen, "metric": metric, "claim": text, "verdict": verdict,
                    "pairs": ps, "meta": doc["meta"]})
    return out


def _pair_text(p):
    d = p["diff_other_minus_reference"]
    lo, hi = d.get("ci95", [float("nan")] * 2)
    if p.get("test", "").startswith("sign test"):
        return f"{p['other']}: {p['test'].removeprefix('sign test: ')} → {p['verdict']}"
    return (f"{p['other']}: ×{p['ratio_of_means']:.2f}, wins {p['win_fraction']:.2f}, "
            f"Δ [{lo:.2e}, {hi:.2e}] → {p['verdict']}")


def _load(paths) -> dict:
    docs = {}
    for path in paths:
        with open(path, encoding="utf-8") as fh:
            doc = json.load(fh)
        docs[doc["meta"]["plant"]] = doc
    return docs


def main(argv) -> int:
    """``paper_claims.py CAMPAIGN.json … [--tuned RACE.json …]``: with ``--tuned`` (``adbsmc tune``'s
    race_campaign.json, every controller tuned) a second verdict column, the same claims on tuned gains."""
    argv = list(argv)
    tuned_paths = argv[argv.index("--tuned") + 1:] if "--tuned" in argv else []
    docs = _load(argv[:argv.index("--tuned")] if "--tuned" in argv else argv)
    tuned = {v["id"]: v for v in verdicts(_load(tuned_paths))}
    extra = " tuned: ADBSMC vs each, every controller tuned (`adbsmc tune`) | tuned |" if tuned_paths else ""
    print("| # | claim | campaign | metric | ADBSMC vs each (other/ADBSMC mean, ADBSMC win fraction, 95 % CI of other − ADBSMC) | verdict |"
          + extra)
    print("|---|---|---|---|---|---|" + ("---|---|" if tuned_paths else ""))
    for v in verdicts(docs):
        m = v["meta"]
        camp = f"{v['plant']} {v['scenario']}, {m['seeds']} seeds × {m['duration']:g} s"
        row = (f"| {v['id']} | {v['claim']} | {camp} | {v['metric']} | " + "<br>".join(_pair_text(p) for p in v["pairs"])
               + f" | **{v['verdict']}** |")
        if tuned_paths:
            t = tuned.get(v["id"])
            row += (" " + "<br>".join(_pair_text(p) for p in t["pairs"]) + f" | **{t['verdict']}** |" if t
                    else " not run | – |")
        print(row)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
