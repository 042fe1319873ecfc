"""The report page: one self-contained HTML file per run (or several runs overlaid) that opens offline.

``adbsmc report BAG [BAG…] --html OUT.html`` and ``adbsmc run`` (``out/run/report.html``) write it;
:func:`write_campaign_html` writes ``campaign.html``. It holds the metrics table, linked zoomable Plotly
plots (tracking, error, τ and dτ/dt with their bounds, ĥ, K̂, ξ̂ against the truth, the disturbance, the
FCI timeline) with the scenario's events marked, the provenance and the video when there is one;
Plotly's JavaScript is inlined gzip-compressed (no network). :func:`decimate` keeps the min and max per
bucket (no peak hidden) and every sample within :data:`EVENT_WINDOW` of an event. docs/report.md.

This module draws the run page (tables, provenance, video, the page's sections) and names the report pages'
API in one place (``__all__``); the parts are their own modules: :mod:`~adbsmc_ros.report.run_view` (reading
a run), :mod:`~adbsmc_ros.report.figures` (decimation, the figures), :mod:`~adbsmc_ros.report.page` (the
frame, CSS/JS from ``report/assets/``), :mod:`~adbsmc_ros.report.campaign_page`.
"""
from __future__ import annotations

import base64
import datetime as _dt
import html
import json
import os

import numpy as np

from adbsmc_ros.core.controllers import LABELS
from adbsmc_ros.report.campaign_page import write_campaign_html
from adbsmc_ros.report.outputs import makedirs, write_text
from adbsmc_ros.report.figures import (BUCKETS, EVENT_WINDOW, adaptive_fig, decimate, disturbance_fig, joint_fig,
                                       keep_windows, minmax_indices, observer_fig, timeline_fig, torque_rate)
from adbsmc_ros.report.page import COLORS, clean, fmt, page_html, plotly_js_gz_b64
from adbsmc_ros.report.run_view import RunView, git_revision, load_run_view, plain, run_provenance, scenario_of


__all__ = ["decimate", "minmax_indices", "load_run_view", "RunView", "write_html", "write_campaign_html",
           "git_revision", "run_provenance", "BUCKETS", "EVENT_WINDOW", "plotly_js_gz_b64"]

# -- tables -------------------------------------------------------------------------------------------

def _metrics_table(views, metrics) -> str:
    head = "".join(f"<th style='color:{COLORS[r % len(COLORS)]}'>{html.escape(v.label)}</th>"
                   for r, v in enumerate(views))
    rows = [("RMSE, whole run", "whole", "rmse_pooled"), ("RMSE, settled", "settled", "rmse_pooled"),
            ("mean |e|, whole run", "whole", "mean_abs_pooled"), ("mean |e|, settled", "settled", "mean_abs_pooled"),
            ("max |e|, whole run", "whole", "max_abs_pooled"), ("max |e|, settled", "settled", "max_abs_pooled")]
    settled_from = "".join("<td>%g</td>" % m["settled"]["from_s"] for m in metrics)
    duration = "".join("<td>%.3f</td>" % m["duration_s"] for m in metrics)
    body = [f"<tr><td>settled from [s]</td>{settled_from}</tr>", f"<tr><td>duration [s]</td>{duration}</tr>"]
    for text, part, key in rows:
        vals = [m[part][key] for m in metrics]
        best = int(np.argmin(vals)) if len(vals) > 1 else -1
        body.append(f"<tr><td>{text} [rad]</td>" + "".join(
            f"<td{' class=best' if i == best else ''}>{fmt(x)}</td>" for i, x in enumerate(vals)) + "</tr>")
    out = [f"<table class='metrics' id='metrics-pooled'><tr><th>joints pooled</th>{head}</tr>{''.join(body)}</table>"]
    joints = metrics[0]["joints"]
    sub = "".join(f"<th colspan=3 style='color:{COLORS[r % len(COLORS)]}'>{html.escape(v.label)}</th>"
                  for r, v in enumerate(views))
    sub2 = "<th>RMSE settled</th><th>max |e| settled</th><th>RMSE whole</th>" * len(views)
    jrows = []
    for j, name in enumerate(joints):
        cells = "".join(f"<td>{fmt(m['settled']['rmse'][j], '.2e')}</td><td>{fmt(m['settled']['max_abs'][j], '.2e')}</td>"
                        f"<td>{fmt(m['whole']['rmse'][j], '.2e')}</td>" if j < len(m["joints"]) else "<td></td>" * 3
                        for m in metrics)
        jrows.append(f"<tr><td>{html.escape(name)}</td>{cells}</tr>")
    out.append(f"<table class='metrics' id='metrics-joints'><tr><th rowspan=2>joint [rad]</th>{sub}</tr>"
               f"<tr>{sub2}</tr>{''.join(jrows)}</table>")
    return "\n".join(out)


def _kv_table(rows) -> str:
    return "<table class='kv'>" + "".join(f"<tr><th>{html.escape(k)}</th><td>{v}</td></tr>" for k, v in rows) + "</table>"


def _code(v) -> str:
    if isinstance(v, (dict, list)):
        text = json.dumps(plain(v), default=str)
        return f"<code>{html.escape(text if len(text) < 4000 else text[:4000] + ' …')}</code>"
    return html.escape(str(v))


def _provenance(v: RunView) -> str:
    r, meta = v.result, v.meta
    rows = [("bag", _code(r.info.get("bag"))), ("controller", _code(f"{LABELS.get(r.controller, r.controller)} "
                                                                      f"({r.controller})")),
            ("scenario", _code(r.scenario)), ("joints", _code(", ".join(r.joint_names))),
            ("samples", _code(f"{r.t.size} over {r.t[-1]:.3f} s, control_dt {r.info.get('control_dt')} s, aligned by "
                              f"{r.info.get('aligned')}")),
            ("topics read (messages)", _code(r.info.get("topics", {})))]
    if meta:
        rows.append(("config", _code(meta.get("config") or "config/panda.yaml (default)")))
        for key, text in (("timing", "timing"), ("duration", "duration [s]"), ("wall_s", "wall time of the run [s]"),
                          ("complete", "complete"), ("problems", "problems")):
            if key in meta:
                rows.append((text, _code(meta[key])))
    rev = meta.get("git_revision") or v.golden.get("commit")
    rows.append(("git revision of the run", _code(rev or "not recorded (run.json before issue 17)")))
    seed = meta.get("seed")
    if seed is None and v.result.scenario:
        scen = scenario_of(v.result.scenario, {})
        seed = f"{scen.params.seed} (today's config/scenarios.yaml; not recorded)" if scen is not None else "–"
    rows.append(("seed of the random disturbance", _code(seed)))
    if meta.get("gains"):
        rows.append(("controller parameters (as the node loaded them)", _code(meta["gains"])))
        if meta.get("observer_rule"):
            rows.append(("observer gain", _code(meta["observer_rule"])))
    else:
        try:
            from adbsmc_ros.core.config import load_panda_setup

            setup = load_panda_setup(meta.get("config") or None)
            if r.controller in setup.gains:
                rows.append(("controller parameters (today's config, not recorded in the run)",
                             _code(plain(setup.gains[r.controller]))))
        except Exception as exc:  # noqa: BLE001 - provenance is informative; never fail the page on it
            rows.append(("controller parameters", _code(f"not available: {exc}")))
    if meta.get("scenario_params"):
        rows.append(("scenario parameters", _code(meta["scenario_params"])))
    if v.bridge:
        b = v.bridge
        rows.append(("bridge", _code({k: b.get(k) for k in ("steps", "steps_per_second", "robot_mode", "current_errors",
                                                             "misses_timeout", "control_command_success_rate",
                                                             "latency") if k in b})))
    if v.golden:
        rows.append(("provenance.json beside the bag", _code({k: v.golden.get(k) for k in ("command", "commit", "recorded_utc",
                                                                               "versions") if k in v.golden})))
    if v.disturbance.get("source"):
        rows.append(("disturbance shown", _code(v.disturbance["source"])))
    rows.append(("τ bound / rate bound", _code(f"|τ| ≤ {list(v.tau_max)} N·m, |τ̇| ≤ {v.tau_rate_max:g} N·m/s "
                                                 f"(FCI, robot of joints {r.joint_names[0]}…)")))
    return f"<h3 style='color:inherit'>{html.escape(v.label)}</h3>" + _kv_table(rows)


def _video_section(video: str | None, embed_limit: int, out_dir: str) -> str:
    if not video or not os.path.isfile(video):
        return ""
    size = os.path.getsize(video)
    if size <= embed_limit:
        with open(video, "rb") as fh:
            src = "data:video/mp4;base64," + base64.b64encode(fh.read()).decode("ascii")
        where = f"embedded ({size / 1e6:.2f} MB)"
    else:
        src = html.escape(os.path.relpath(video, out_dir))
        where = f"linked, {size / 1e6:.1f} MB is over the {embed_limit / 1e6:g} MB embedding limit"
    return (f"<h3 id='video'>Video</h3><p class='note' style='max-width:640px'>MuJoCo render of the bag's joint states; the red arrow is the "
            f"impact force while it acts; the trace below is the tracking error ({where}).</p>"
            f"<video id='run-video' controls muted playsinline src='{src}'></video>")


def write_html(views: list[RunView], out_html: str, joints=None, title: str | None = None, buckets: int = BUCKETS,
               embed_video_limit: int = 20_000_000, log=None) -> str:
    """Write the report page of ``views`` (one run, or several overlaid) to ``out_html``; return the path."""
    if not views:
        raise ValueError("write_html needs at least one run")
    n = len(views[0].result.joint_names)
    for v in views[1:]:
        if len(v.result.joint_names) != n:
            raise ValueError(f"runs with different joint counts cannot be overlaid ({v.label})")
    joints = list(range(n)) if joints is None else list(joints)
    out_dir = os.path.dirname(os.path.abspath(out_html))
    makedirs(out_dir)
    keep = keep_windows(views)
    metrics = [v.result.metrics(v.settle_from, joints) for v in views]
    figs, sections = [], []
    specs = [
        ("tracking", "Tracking: q (solid) and q_d (dashed) [rad]",
         joint_fig(views, joints, lambda v: v.result.q, "rad", keep, reference=lambda v: v.result.q_d, buckets=buckets,
                    unit="rad")),
        ("error", "Tracking error e = q − q_d [rad]",
         joint_fig(views, joints, lambda v: v.result.e, "e [rad]", keep, buckets=buckets, unit="rad")),
        ("torque", "Commanded torque τ [N·m] (without gravity) and the robot's τ bound",
         joint_fig(views, joints, lambda v: v.result.tau if np.isfinite(v.result.tau).any() else None, "τ [N·m]", keep,
                    bounds=views[0].tau_max, bound_label="|τ| ≤", buckets=buckets, unit="N·m")),
        ("torque-rate", "Torque rate dτ/dt [N·m/s] and FCI's rate bound",
         joint_fig(views, joints, torque_rate, "τ̇", keep, bounds=[views[0].tau_rate_max] * n,
                    bound_label="FCI |τ̇| ≤", buckets=buckets, unit="N·m/s")),
        ("adaptive", "ADBSMC's adaptive gains ĥ(t), K̂_i(t)", adaptive_fig(views, keep, buckets)),
        ("observer", "Observer ξ̂ against the applied external torque ξ (truth) [N·m]; ξ̂ also sees the model error",
         observer_fig(views, joints, keep, buckets)),
        ("disturbance", "The injected disturbance: joint torque [N·m] and the force on the wrench body [N]",
         disturbance_fig(views, joints, keep, buckets)),
        ("fci", "FCI timeline from /diagnostics: robot mode (errors marked ×), success rate, miss counters",
         timeline_fig(views)),
    ]
    nav = []
    plot_sections = []
    for key, heading, fig in specs:
        if fig is None:
            plot_sections.append(f"<h2 id='{key}'>{html.escape(heading)}</h2><p class='note'>not in "
                                 f"{'this bag' if len(views) == 1 else 'these bags'}.</p>")
            continue
        div = f"fig-{key}"
        figs.append({"id": div, "data": clean(fig["data"]), "layout": fig["layout"]})
        nav.append(f"<a href='#{key}'>{key}</a>")
        plot_sections.append(f"<h2 id='{key}'>{html.escape(heading)}</h2>"
                             f"<div id='{div}' class='plot' data-time='1' data-kind='{key}'></div>")
    events = [{"t": e["t"], "label": e["label"]} for e in views[0].events]
    title = title or ("Run report: " + views[0].label if len(views) == 1 else
                      f"Run report: {len(views)} runs overlaid")
    note = (f"{len(views)} run(s); plots decimated to the min and max of {buckets} buckets per run (no peak "
            f"hidden) and full-rate within {EVENT_WINDOW[0]:+g} … {EVENT_WINDOW[1]:+g} s of each event. Drag to "
            f"zoom (all plots follow), double-click to reset. Written {_dt.datetime.now(_dt.timezone.utc):%Y-%m-%d %H:%M} UTC "
            f"by adbsmc at {git_revision()[:12]}.")
    sections.append("<nav>" + " ".join(["<a href='#metrics'>metrics</a>", *nav, "<a href='#provenance'>provenance</a>"])
                    + "</nav>")
    videos = "".join(f"<div>{_video_section(v.video, embed_video_limit, out_dir)}</div>" for v in views if v.video)
    sections.append("<h2 id='metrics'>Metrics</h2><div class='row'><div>" + _metrics_table(views, metrics) + "</div>"
                    + videos + "</div>")
    sections.append("<div id='zoom' class='zoom'></div>")
    sections += plot_sections
    sections.append("<h2 id='provenance'>Provenance</h2>" + "".join(_provenance(v) for v in views))
    page = page_html(title, sections, figs, events, note)
    write_text(out_html, page)
    if log:
        log(f"wrote {out_html} ({os.path.getsize(out_html) / 1e6:.2f} MB, {len(figs)} plots)")
    return out_html
