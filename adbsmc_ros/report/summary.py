"""``adbsmc report BAG [BAG…]``: metrics.json (the :mod:`adbsmc_ros.core.metrics` contract), plots and a table
from a bag; ``--html OUT.html`` the report page (:mod:`adbsmc_ros.report.html`).

The bag needs ``/joint_states`` (q, q̇) and ``/adbsmc_controller/reference`` (q_d, q̇_d, stamped with the
state it answers) — a plain ``ros2 bag record`` of those two on the robot is enough; internals, commands
and the truth add the torque, ĥ and observer plots (:mod:`adbsmc_ros.report.bags`). ``--state-topic``
/ ``--reference-topic`` point the reader elsewhere; ``--joints 1,2`` selects joints (1-based). Several bags:
overlaid, one colour per run, metrics side by side. docs/report.md.
"""
from __future__ import annotations

import json
import os
import sys

import numpy as np

from adbsmc_ros.core.controllers import LABELS
from adbsmc_ros.core.results import RunResult

from . import outputs

__all__ = ["command", "write_outputs", "format_table", "parse_joints"]


def parse_joints(text: str | None, n: int) -> list[int] | None:
    """'1,2' → [0, 1] (0-based indices); None → None (all)."""
    if text is None or text == "" or text == "all":
        return None
    try:
        idx = [int(x) - 1 for x in text.split(",") if x.strip()]
    except ValueError:
        raise ValueError(f"--joints must be comma-separated joint numbers 1..{n}, got {text!r}") from None
    bad = [i + 1 for i in idx if not 0 <= i < n]
    if bad or not idx:
        raise ValueError(f"--joints {text!r}: joint numbers must be in 1..{n}")
    return idx


def format_table(metrics: list[dict]) -> str:
    """A Markdown table: pooled and per-joint RMSE, mean |e| and max |e|, whole run and settled [rad]."""
    lines = ["| controller | scenario | samples from | RMSE | RMSE settled | mean abs settled | max abs | max abs settled |",
             "|---|---|---:|---:|---:|---:|---:|---:|"]
    for m in metrics:
        w, s = m["whole"], m["settled"]
        lines.append(f"| {LABELS.get(m['controller'], m['controller'])} | {m['scenario']} | {s['from_s']:g} s | "
                     f"{w['rmse_pooled']:.3e} | {s['rmse_pooled']:.3e} | {s['mean_abs_pooled']:.3e} | "
                     f"{w['max_abs_pooled']:.3e} | {s['max_abs_pooled']:.3e} |")
    lines.append("")
    for m in metrics:
        lines.append(f"per joint, settled ({m['controller']}, {m['scenario']}):")
        lines.append("| joint | " + " | ".join(m["joints"]) + " |")
        lines.append("|---|" + "---:|" * len(m["joints"]))
        for key in ("rmse", "max_abs"):
            lines.append(f"| {key} | " + " | ".join(f"{v:.2e}" for v in m["settled"][key]) + " |")
    return "\n".join(lines) + "\n"


def write_outputs(result: RunResult, out: str, settle_from: float, joints=None, plots_on: bool = True,
                  log=print) -> dict:
    """metrics.json, table.md and the figures of one run into ``out``; returns the metrics entry."""
    from adbsmc_ros.report import plots

    outputs.makedirs(out)
    m = result.metrics(settle_from, joints)
    outputs.write_json(os.path.join(out, "metrics.json"), [m], indent=2, newline=True)  # core.results.load_metrics
    table = format_table([m])
    outputs.write_text(os.path.join(out, "table.md"), table)
    figs = []
    if plots_on:
        tag = f"{LABELS.get(result.controller, result.controller)}, {result.scenario}"
        figs.append(plots.plot_tracking([result], os.path.join(out, "tracking.png"), f"{tag}: tracking", joints=joints))
        if np.isfinite(result.tau).any():
            figs.append(plots.plot_torques([result], os.path.join(out, "torques.png"), f"{tag}: commanded torque",
                                           joints=joints))
        if "h_hat" in result.internals:
            figs.append(plots.plot_h_hat(result, os.path.join(out, "h_hat.png"), f"{tag}: ĥ(t), K̂_i(t)"))
        if "xi_hat" in result.internals:
            figs.append(plots.plot_observer(result, os.path.join(out, "observer.png"), f"{tag}: observer ξ̂",
                                            truth_label="applied external torque (truth)"))
    log(table.rstrip())
    log(f"wrote {out}/metrics.json, table.md" + (", " + ", ".join(os.path.basename(f) for f in figs) if figs else ""))
    return m


def _html_cmd(args) -> int:
    """``--html``: the report page of one bag, or of several overlaid (issue 17)."""
    from adbsmc_ros.report.bags import BagError
    from adbsmc_ros.report.html import load_run_view, write_html

    topics = {"state_topic": args.state_topic, "reference_topic": args.reference_topic,
              "internals_topic": args.internals_topic or None, "command_topic": args.command_topic or None,
              "truth_topic": args.truth_topic or None}
    try:
        views = [load_run_view(b, settle_from=args.settle_from, controller=args.controller, scenario=args.scenario,
                               **topics) for b in args.bag]
        labels = [v.label for v in views]
        for v in views:  # the same controller and scenario twice: tell them apart by their folders
            if labels.count(v.label) > 1:
                folder = os.path.dirname(os.path.abspath(v.result.info["bag"]).rstrip("/"))
                v.label += f" ({os.path.basename(os.path.dirname(folder))}/{os.path.basename(folder)})"
        joints = parse_joints(args.joints, len(views[0].result.joint_names))
        if len(views) == 1 and not args.no_plots:
            out = args.out or (os.path.abspath(args.bag[0]).rstrip("/") + "_report")
            write_outputs(views[0].result, out, views[0].settle_from, joints)
        elif len(views) > 1:
            print(format_table([v.result.metrics(v.settle_from, joints) for v in views]).rstrip())
        write_html(views, args.html, joints, log=print)
    except (BagError, FileNotFoundError, ValueError) as exc:
        print(f"adbsmc report: {exc}", file=sys.stderr)
        return 2
    return 0


def command(args) -> int:
    from adbsmc_ros.report.bags import BagError, read_run

    if args.html:
        return _html_cmd(args)
    if len(args.bag) > 1:
        print("adbsmc report: several bags are shown together on one page: add --html OUT.html", file=sys.stderr)
        return 2
    args.bag = args.bag[0]
    try:
        result = read_run(args.bag, args.controller, args.scenario, state_topic=args.state_topic,
                          reference_topic=args.reference_topic, internals_topic=args.internals_topic or None,
                          command_topic=args.command_topic or None, truth_topic=args.truth_topic or None)
    except (BagError, FileNotFoundError) as exc:
        print(f"adbsmc report: {exc}", file=sys.stderr)
        return 2
    settle = args.settle_from
    if settle is None:
        meta = os.path.join(os.path.dirname(os.path.abspath(args.bag)), "run.json")
        settle = 0.0
        if os.path.isfile(meta):
            with open(meta, encoding="utf-8") as fh:
                settle = float(json.load(fh).get("settle_from", 0.0))
    try:
        joints = parse_joints(args.joints, len(result.joint_names))
        out = args.out or (os.path.abspath(args.bag).rstrip("/") + "_report")
        print(f"adbsmc report: {args.bag}: {result.t.size} samples over {result.t[-1]:.3f} s, joints "
              f"{', '.join(result.joint_names)} (aligned by {result.info['aligned']})")
        write_outputs(result, out, settle, joints, plots_on=not args.no_plots)
    except ValueError as exc:
        print(f"adbsmc report: {exc}", file=sys.stderr)
        return 2
    return 0
