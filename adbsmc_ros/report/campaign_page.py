"""``campaign.html``: the campaign's box plots per controller and scenario, every seed a point, a click
shows its run; its tables. docs/report.md.
"""
from __future__ import annotations

import html
import json
import os

import numpy as np

from adbsmc_ros.core.controllers import LABELS
from adbsmc_ros.report.outputs import write_text
from adbsmc_ros.report.page import CAMPAIGN_JS, COLORS, JS, clean, fmt, page_html, script_safe
from adbsmc_ros.report.run_view import git_revision, plain


# -- the campaign page ----------------------------------------------------------------------------------

def write_campaign_html(doc: dict, rows: list[dict], out_html: str, tables_md: str = "", log=None) -> str:
    """``campaign.html``: box plots per controller and scenario (every seed a point: hover for its plant,
    click for its row and its error trace), ``tables_md`` (the campaign's Markdown tables), every run's row."""
    meta = doc["meta"]
    controllers, scenarios = meta["controllers"], meta["scenarios"]
    figs = []
    sections = []
    metrics = (("settled_rmse", "RMSE settled [rad]", True), ("max_abs", "max |e| [rad]", True),
               ("torque_variation", "torque variation [N·m/step]", True), ("recovery_s", "recovery [s]", False))
    run_ids = {}
    for i, r in enumerate(rows):
        run_ids[(r["controller"], r["scenario"], r["seed"])] = i
    for key, label, log_axis in metrics:
        if key == "recovery_s" and not any(np.isfinite(r.get(key, np.nan)) for r in rows):
            continue
        data = []
        n = len(scenarios)
        lay = {"height": 420, "margin": {"l": 70, "r": 20, "t": 40, "b": 110}, "showlegend": False,
               "boxmode": "group", "annotations": [], "hovermode": "closest"}
        for si, sc in enumerate(scenarios):
            ax = "" if si == 0 else str(si + 1)
            w = 1.0 / n
            lay["xaxis" + ax] = {"domain": [si * w + 0.02, (si + 1) * w - 0.02], "anchor": "y" + ax, "tickangle": -40}
            lay["yaxis" + ax] = {"anchor": "x" + ax, "type": "log" if log_axis else "linear",
                                 "title": {"text": label if si == 0 else ""}, "exponentformat": "power"}
            lay["annotations"].append({"text": f"<b>{html.escape(sc)}</b>", "xref": "x" + ax + " domain", "x": 0.5,
                                       "yref": "paper", "y": 1.06, "showarrow": False})
            for ci, c in enumerate(controllers):
                rs = [r for r in rows if r["controller"] == c and r["scenario"] == sc and np.isfinite(r.get(key, np.nan))
                      and (not log_axis or r[key] > 0)]
                if not rs:
                    continue
                data.append({"type": "box", "y": [r[key] for r in rs], "name": LABELS.get(c, c), "boxpoints": "all",
                             "jitter": 0.4, "pointpos": 0, "boxmean": True,
                             "marker": {"color": COLORS[ci % len(COLORS)], "size": 5},
                             "customdata": [run_ids[(r["controller"], r["scenario"], r["seed"])] for r in rs],
                             "text": [f"seed {r['seed']}: payload {r['uncertainty'].get('payload', 0):.2f} kg, friction × "
                                      f"{r['uncertainty'].get('friction_scale', 1):.2f}, delay "
                                      f"{r['uncertainty'].get('command_delay', 0)}" for r in rs],
                             "hovertemplate": "%{text}<br>" + key + " = %{y:.3e}<extra>" + html.escape(c) + "</extra>",
                             "xaxis": "x" + ax, "yaxis": "y" + ax})
        figs.append({"id": f"fig-{key}", "data": clean(data), "layout": lay})
        sections.append(f"<h2 id='{key}'>{html.escape(label)} per controller and scenario, over "
                        f"{meta['seeds']} seeds</h2><div id='fig-{key}' class='plot box' data-time='0'></div>")
    # the run detail: a click on a point shows that run
    traces = {i: r.get("trace") for i, r in enumerate(rows) if r.get("trace")}
    sections.append("<h2 id='run'>One run</h2><p class='note'>Click a point in a box plot (or a row below) to see that "
                    "seed's run: its plant, its metrics, its error trace (joints 1–2, max |e| per bucket) and the command "
                    "that re-runs it with a full report page.</p><div id='run-detail' class='note'>no run selected</div>"
                    "<div id='fig-run' class='plot' data-time='0' style='height:320px'></div>")
    if tables_md:
        sections.append("<h2 id='tables'>Summary and paired comparisons</h2>" + _markdown_tables(tables_md))
    sections.append(_runs_table(rows))
    sections.insert(0, "<nav><a href='#tables'>tables</a> <a href='#run'>one run</a> <a href='#runs'>every run</a></nav>")
    rows_js = [{"controller": r["controller"], "scenario": r["scenario"], "seed": r["seed"],
                "uncertainty": r.get("uncertainty", {}), "settled_rmse": r.get("settled_rmse"), "max_abs": r.get("max_abs"),
                "failed": r.get("failed", False)} for r in rows]
    extra = {"rows": clean(plain(rows_js)), "traces": clean(plain(traces)),
             "rerun": f"adbsmc campaign --plant {meta['plant']} --duration {meta['duration']:g} --rerun "
                      "{controller},{scenario},{seed} --out out/campaign_run"}
    title = (f"Campaign: {meta['plant']}, {meta['seeds']} seeds × {len(scenarios)} scenarios × {len(controllers)} "
             "controllers")
    note = (f"{meta['duration']:g} s per run, joints 1–2 pooled, settled from {meta['settle_from']:g} s; model uncertainty "
            f"per seed: {html.escape(meta['uncertainty_text'])}. Written by adbsmc at {git_revision()[:12]}.")
    page = page_html(title, sections, figs, [], note)
    page = page.replace("<script>" + JS, "<script id='campaign' type='application/json'>"
                        + script_safe(json.dumps(extra, allow_nan=False)) + "</script><script>" + JS + CAMPAIGN_JS)
    write_text(out_html, page)
    if log:
        log(f"wrote {out_html} ({os.path.getsize(out_html) / 1e6:.2f} MB)")
    return out_html


def _runs_table(rows: list[dict]) -> str:
    """The "Every run" section: one row per run (its plant, its metrics), each a link to its detail."""
    hdr = "".join(f"<th>{h}</th>" for h in ("#", "controller", "scenario", "seed", "payload [kg]", "friction ×",
                                              "delay", "RMSE settled", "max |e|", "torque var.", "recovery [s]", "failed"))
    body = []
    for i, r in enumerate(rows):
        u = r.get("uncertainty", {})
        body.append(f"<tr id='run-{i}' class='runrow' data-run='{i}'><td>{i}</td><td>{html.escape(r['controller'])}</td>"
                    f"<td>{html.escape(r['scenario'])}</td><td>{r['seed']}</td><td>{u.get('payload', 0):.2f}</td>"
                    f"<td>{u.get('friction_scale', 1):.2f}</td><td>{u.get('command_delay', 0)}</td>"
                    f"<td>{fmt(r.get('settled_rmse'))}</td><td>{fmt(r.get('max_abs'))}</td>"
                    f"<td>{fmt(r.get('torque_variation'))}</td><td>{fmt(r.get('recovery_s'), '.3f')}</td>"
                    f"<td>{'yes' if r.get('failed') else ''}</td></tr>")
    return f"<h2 id='runs'>Every run</h2><table class='metrics' id='runs-table'><tr>{hdr}</tr>{''.join(body)}</table>"


def _markdown_tables(md: str) -> str:
    """The campaign's Markdown (headings, paragraphs, pipe tables) as HTML."""
    out, rows = [], []

    def flush():
        if rows:
            head, body = rows[0], rows[1:]
            out.append("<table class='metrics'><tr>" + "".join(f"<th>{html.escape(c)}</th>" for c in head) + "</tr>"
                       + "".join("<tr>" + "".join(f"<td>{html.escape(c)}</td>" for c in r) + "</tr>" for r in body)
                       + "</table>")
            rows.clear()

    for line in md.splitlines():
        line = line.strip()
        if line.startswith("|"):
            cells = [c.strip() for c in line.strip("|").split("|")]
            if not all(set(c) <= set("-: ") for c in cells):
                rows.append(cells)
            continue
        flush()
        if line.startswith("#"):
            level = min(len(line) - len(line.lstrip("#")) + 2, 4)
            out.append(f"<h{level}>{html.escape(line.lstrip('#').strip())}</h{level}>")
        elif line:
            out.append(f"<p class='note'>{html.escape(line)}</p>")
    flush()
    return "\n".join(out)
