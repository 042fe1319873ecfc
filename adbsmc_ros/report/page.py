"""The frame every report page shares: Plotly inlined gzip-compressed (no network), the page's CSS and
JavaScript (package data files in ``report/assets/``), JSON made safe for a script tag, number formats.
docs/report.md.
"""
from __future__ import annotations

import base64
import functools
import gzip
import html
import json
import math
import os

import numpy as np


#: Plotly's default colour cycle: one colour per run
COLORS = ("#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2", "#7f7f7f", "#bcbd22",
          "#17becf")


#: the CSS and JavaScript files of the pages (package data)
ASSETS = os.path.join(os.path.dirname(os.path.abspath(__file__)), "assets")


def _asset(name: str) -> str:
    """A file of ``report/assets/`` (package data): the page's CSS and JavaScript."""
    with open(os.path.join(ASSETS, name), encoding="utf-8", newline="") as fh:
        return fh.read()


# -- the page ------------------------------------------------------------------------------------------

@functools.lru_cache(maxsize=1)
def plotly_js_gz_b64() -> tuple[str, str]:
    """(Plotly.js gzip-compressed and base64-encoded, its version) from the plotly package."""
    import plotly
    from plotly.offline import get_plotlyjs

    js = get_plotlyjs().encode("utf-8")
    return base64.b64encode(gzip.compress(js, 9, mtime=0)).decode("ascii"), plotly.__version__


#: the style of every page
CSS = _asset("report.css")
#: the run page's script: Plotly unpacked, the figures drawn, their time axes linked, the zoom buttons
JS = _asset("report.js")
#: the campaign page's script (after JS): a click on a seed shows its run
CAMPAIGN_JS = _asset("campaign.js")


def page_html(title: str, sections: list[str], figs: list[dict], events: list, note: str = "") -> str:
    js_b64, version = plotly_js_gz_b64()
    fig_json = json.dumps(figs, separators=(",", ":"), allow_nan=False, default=_nan_safe)
    return "\n".join([
        "<!DOCTYPE html>", "<html lang='en'><head><meta charset='utf-8'>",
        f"<title>{html.escape(title)}</title>", f"<style>{CSS}</style></head><body>",
        f"<h1>{html.escape(title)}</h1>", f"<p class='note'>{note}</p>" if note else "",
        "<p id='status'>Loading the plots (Plotly is inlined in this file and unpacked by the browser)…</p>",
        *sections,
        f"<script id='plotly-gz' type='application/octet-stream' data-plotly-version='{version}'>{js_b64}</script>",
        f"<script id='figs' type='application/json'>{script_safe(fig_json)}</script>",
        f"<script id='events' type='application/json'>{script_safe(json.dumps(events))}</script>",
        f"<script>{JS}</script>", "</body></html>"])


def _nan_safe(o):
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(f"not JSON serialisable: {type(o)}")


def script_safe(text: str) -> str:
    return text.replace("</", "<\\/")


def clean(o):
    """NaN/inf → None (JSON null: a gap in Plotly) in lists built from diagnostics."""
    if isinstance(o, float):
        return o if math.isfinite(o) else None
    if isinstance(o, dict):
        return {k: clean(v) for k, v in o.items()}
    if isinstance(o, list):
        return [clean(v) for v in o]
    return o


def fmt(x, spec=".3e"):
    try:
        return format(float(x), spec) if np.isfinite(float(x)) else str(x)
    except (TypeError, ValueError):
        return html.escape(str(x))
