"""The report page (adbsmc_ros/report/html.py) as a user sees it: headless Chromium loads it.

Inputs: test/data/report/adbsmc_impact (a full-topic 3.3 s lockstep graph run: internals, truth,
injector topics, /diagnostics) and two golden bags (test/data/golden: states and commands only).
Expected values come from the bags read with the independent ``mcap`` reader, not from the page's
own code. The browser is Debian's ``chromium`` (``make viz-deps`` installs it; .ci/run does).
"""
from __future__ import annotations

import io
import json
import os
import subprocess
import sys

import numpy as np
import pytest

from helpers import headless_browser  # noqa: E402

from adbsmc_ros.report import html as html_report  # noqa: E402
from helpers.paths import DATA

FULL = os.path.join(DATA, "report", "adbsmc_impact", "bag")
GOLDEN_A = os.path.join(DATA, "golden", "adbsmc_impact", "bag")
GOLDEN_B = os.path.join(DATA, "golden", "smc_impact", "bag")
EXPECTED_PLOTS = {"tracking", "error", "torque", "torque-rate", "adaptive", "observer", "disturbance", "fci"}
#: the page's arrays are float32: a value read back differs from the float64 original by ≤ 2^-24 relative
F32_REL = 2.0 ** -23
#: a screenshot of a page with tables and plots: grey-level variance far above a blank page's 0
MIN_PIXEL_VARIANCE = 200.0
#: the issue's size budget for an 8 s run's page; decimation makes the size nearly independent of the duration
MAX_PAGE_BYTES = 5_000_000

#: skipped only outside CI: CI installs the browser (`make viz-deps` in .ci/run), so there a missing one fails
SKIP_NO_BROWSER = not headless_browser.available() and os.environ.get("CI") != "true"
needs_browser = pytest.mark.skipif(SKIP_NO_BROWSER,
                                   reason="headless Chromium missing: run `make viz-deps` (apt-get install chromium)")


def _mcap_states(bag):
    """{stamp_ns: (q, dq)} of /joint_states, read with the mcap library (not rosbags)."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    out = {}
    path = os.path.join(bag, next(f for f in os.listdir(bag) if f.endswith(".mcap")))
    with open(path, "rb") as fh:
        for _s, _ch, _m, m in make_reader(fh, decoder_factories=[DecoderFactory()]).iter_decoded_messages(
                topics=["/joint_states"]):
            out.setdefault(m.header.stamp.sec * 10**9 + m.header.stamp.nanosec, (np.array(m.position), np.array(m.velocity)))
    return out


# -- decimation -----------------------------------------------------------------------------------------

def _slow_minmax(y, buckets):
    """The bucket extremes by a plain loop over the same index buckets (the independent path)."""
    n = y.size
    k = -(-n // buckets)
    return [(y[i:i + k].min(), y[i:i + k].max()) for i in range(0, n, k)]


@pytest.mark.parametrize("n", [8000, 8001, 3301, 999_999])
def test_decimation_keeps_every_bucket_extreme_and_one_sample_peaks(n):
    rng = np.random.default_rng(n)
    t = np.arange(n) * 1e-3
    y = np.cumsum(rng.normal(size=n)) * 1e-3
    y[n // 3] = 5.0            # a one-sample spike up …
    y[(2 * n) // 3 + 1] = -4.0  # … and down
    td, yd = html_report.decimate(t, y, buckets=500)
    assert td.size <= 2 * 500 + 2, "at most two samples per bucket (plus the ends)"
    assert np.all(np.diff(td) > 0), "a subset in time order"
    assert yd.max() == 5.0 and td[np.argmax(yd)] == t[n // 3], "the up spike survives, at its time"
    assert yd.min() == -4.0 and td[np.argmin(yd)] == t[(2 * n) // 3 + 1], "the down spike survives, at its time"
    idx = np.searchsorted(t, td)
    np.testing.assert_array_equal(y[idx], yd, err_msg="every kept point is a real sample")
    k = -(-n // 500)
    for b, (lo, hi) in enumerate(_slow_minmax(y, 500)):
        sel = yd[(idx >= b * k) & (idx < (b + 1) * k)]
        assert sel.min() == lo and sel.max() == hi, f"bucket {b}: extremes {lo}, {hi} not kept"


def test_decimation_keeps_event_windows_at_full_rate_and_skips_nan():
    t = np.arange(8000) * 1e-3
    y = np.sin(t)
    y[100:200] = np.nan
    td, yd = html_report.decimate(t, y, buckets=100, keep=[(3.0, 3.6)])
    inside = (t >= 3.0) & (t <= 3.6)
    assert np.isin(t[inside], td).all(), "every sample of the event window is kept"
    assert np.isfinite(yd).all(), "a bucket with finite samples never picks a NaN"


def test_decimation_rejects_bad_input():
    with pytest.raises(ValueError, match="same length"):
        html_report.decimate(np.arange(5.0), np.arange(4.0))
    with pytest.raises(ValueError, match="buckets"):
        html_report.minmax_indices(np.arange(5.0), 0)


# -- the page, in the browser -----------------------------------------------------------------------------

@pytest.fixture(scope="module")
def browser():
    if SKIP_NO_BROWSER:
        pytest.skip("headless Chromium missing: run `make viz-deps` (apt-get install chromium)")
    with headless_browser.Browser(1400, 900, timeout=120.0) as b:
        yield b


def _load(browser, page):
    browser.load(page)
    state = browser.wait_for("window.__report && (window.__report.ready || window.__report.error) && window.__report")
    assert state.get("ready"), f"the page did not draw its plots: {state}"
    browser._pump(0.3)
    return browser.evaluate(headless_browser.PLOTS_JS)


def _variance(png: bytes) -> float:
    from PIL import Image

    g = np.asarray(Image.open(io.BytesIO(png)).convert("L"), dtype=float)
    return float(g.var())


@pytest.fixture(scope="module")
def full_page(tmp_path_factory):
    out = str(tmp_path_factory.mktemp("page") / "report.html")
    view = html_report.load_run_view(FULL)
    html_report.write_html([view], out)
    return out, view


def test_full_page_is_self_contained_and_small(full_page):
    page, _view = full_page
    text = open(page, encoding="utf-8").read()
    assert os.path.getsize(page) <= MAX_PAGE_BYTES, f"{os.path.getsize(page)} bytes"
    for remote in ("http://", "https://", "//cdn"):
        hits = [line for line in text.split("<script id='plotly-gz'")[0].splitlines() if remote in line]
        assert not hits, f"the page references {remote}: {hits[:2]}"
    assert "<script src" not in text, "no external script"


@needs_browser
def test_full_page_in_chromium(browser, full_page, tmp_path):
    page, view = full_page
    plots = _load(browser, page)
    assert browser.errors == [], f"console errors: {browser.errors}"
    kinds = {p["kind"]: p for p in plots}
    assert set(kinds) == EXPECTED_PLOTS, f"plots on the page: {sorted(kinds)}"
    for p in plots:
        assert p["traces"] > 0 and min(p["points"]) > 0, f"{p['kind']}: a trace without data ({p['points']})"
        assert p["svg"] > 0, f"{p['kind']}: nothing drawn"
    # the error plot's extreme is the bag's (mcap reader, reference recomputed independently: q_d from run.json's
    # config is the same function of t that the controller published, so use the bag's reference topic instead)
    states = _mcap_states(FULL)
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    refs = {}
    path = os.path.join(FULL, "bag.mcap")
    with open(path, "rb") as fh:
        for _s, _ch, _m, m in make_reader(fh, decoder_factories=[DecoderFactory()]).iter_decoded_messages(
                topics=["/adbsmc_controller/reference"]):
            refs.setdefault(m.header.stamp.sec * 10**9 + m.header.stamp.nanosec, np.array(m.position))
    common = sorted(set(states) & set(refs))
    e = np.array([states[s][0] - refs[s] for s in common])
    err = kinds["error"]
    for j in range(7):
        assert err["ymax"][j] == pytest.approx(e[:, j].max(), rel=F32_REL, abs=1e-12), f"joint {j + 1}: max e"
        assert err["ymin"][j] == pytest.approx(e[:, j].min(), rel=F32_REL, abs=1e-12), f"joint {j + 1}: min e"
    # the 3.1 s impact is marked in every plot
    shapes = browser.evaluate("Array.from(document.querySelectorAll('.js-plotly-plot')).map(d => "
                              "(d.layout.shapes || []).filter(s => s.type === 'line' && Math.abs(s.x0 - 3.1) < 1e-9).length)")
    assert all(n >= 1 for n in shapes), f"event lines per plot: {shapes}"
    modes = browser.evaluate("document.getElementById('fig-fci')._fullData[0].y.slice()")
    assert "Move" in modes, "the FCI timeline shows the robot mode from /diagnostics"
    png = browser.screenshot(str(tmp_path / "page.png"), full_page=False)
    assert _variance(png) > MIN_PIXEL_VARIANCE, "the screenshot is blank"
    # zoom into the 50 ms after the impact: the linked x axes follow, and the data there is full rate
    browser.evaluate("(async () => { await Plotly.relayout(document.getElementById('fig-error'), "
                     "{'xaxis.range': [3.1, 3.15]}); await new Promise(r => setTimeout(r, 300)); })()")
    ranges = browser.evaluate("Array.from(document.querySelectorAll('.js-plotly-plot')).map(d => d.layout.xaxis.range)")
    assert all(abs(r[0] - 3.1) < 1e-9 and abs(r[1] - 3.15) < 1e-9 for r in ranges), ranges
    n_in = browser.evaluate("(() => { const x = document.getElementById('fig-error')._fullData[0].x; let n = 0; "
                            "for (const v of x) if (v >= 3.0995 && v <= 3.1505) n++; return n; })()")
    assert n_in == 51, f"{n_in} samples in [3.100, 3.150] s (1 kHz: 51; float32 times, hence the ±0.5 ms margin)"
    # the provenance names the run's git revision and seed
    prov = browser.evaluate("document.getElementById('provenance').nextElementSibling.parentElement.innerText")
    meta = json.load(open(os.path.join(os.path.dirname(FULL), "run.json"), encoding="utf-8"))
    assert meta["git_revision"] in prov and "seed of the random disturbance" in prov


@needs_browser
def test_overlay_of_two_runs_in_chromium(browser, tmp_path):
    page = str(tmp_path / "two.html")
    proc = subprocess.run([sys.executable, "-m", "adbsmc_ros.cli", "report", GOLDEN_A, GOLDEN_B, "--html", page],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    plots = _load(browser, page)
    assert browser.errors == [], f"console errors: {browser.errors}"
    err = next(p for p in plots if p["kind"] == "error")
    names = set(err["names"])
    assert names == {"ADBSMC, impact", "SMC (reconstructed), impact"}, names
    assert err["traces"] == 14, "7 joints × 2 runs"
    colors = browser.evaluate("Array.from(new Set(document.getElementById('fig-error')._fullData.map(t => t.line.color)))")
    assert len(colors) == 2, f"one colour per run: {colors}"
    heads = browser.evaluate("Array.from(document.querySelectorAll('#metrics-pooled th')).map(th => th.innerText)")
    assert heads[1:] == ["ADBSMC, impact", "SMC (reconstructed), impact"], heads
    # the golden bags have no injector topics: the disturbance is recomputed from the scenario and says so
    text = open(page, encoding="utf-8").read()
    assert "recomputed from today" in text
    png = browser.screenshot(str(tmp_path / "two.png"), full_page=False)
    assert _variance(png) > MIN_PIXEL_VARIANCE


def test_report_cli_several_bags_without_html_is_an_error():
    proc = subprocess.run([sys.executable, "-m", "adbsmc_ros.cli", "report", GOLDEN_A, GOLDEN_B],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2 and "--html" in proc.stderr


def _campaign_rows():
    """Two controllers × one scenario × three seeds of synthetic metrics (the page only displays them)."""
    from adbsmc_ros.studies.campaign import sample_uncertainty

    rows = []
    t = np.linspace(0.0, 2.0, 400)
    for c, scale in (("adbsmc", 1.0), ("smc", 2.0)):
        for seed in range(3):
            e = scale * 1e-4 * (1.0 + seed) * (1.0 + np.sin(5 * t) ** 2)
            rows.append({"plant": "panda", "controller": c, "scenario": "impact", "seed": seed,
                         "uncertainty": sample_uncertainty("panda", seed), "whole_rmse": float(np.sqrt(np.mean(e ** 2))),
                         "settled_rmse": float(np.sqrt(np.mean(e[t >= 1] ** 2))), "max_abs": float(e.max()),
                         "settled_max_abs": float(e[t >= 1].max()), "torque_variation": 0.01 * scale,
                         "recovery_s": 0.1 * scale, "failed": False, "info": {},
                         "trace": {"t": t[::4].tolist(), "e": e[::4].tolist()}})
    return rows


@needs_browser
def test_campaign_page_in_chromium(browser, tmp_path):
    from adbsmc_ros.studies.campaign import format_tables, paired, summarize

    rows = _campaign_rows()
    ctrl, scen = ("adbsmc", "smc"), ("impact",)
    meta = {"plant": "panda", "controllers": list(ctrl), "scenarios": list(scen), "seeds": 3, "seed0": 0, "duration": 2.0,
            "settle_from": 1.0, "reference": "adbsmc", "uncertainty_text": "synthetic", "labels": {}}
    doc = {"meta": meta, "summary": summarize(rows, ctrl, scen), "paired": paired(rows, "adbsmc", ctrl, scen)}
    page = html_report.write_campaign_html(doc, rows, str(tmp_path / "campaign.html"),
                                           tables_md=format_tables(doc["summary"], doc["paired"], meta))
    plots = _load(browser, page)
    assert browser.errors == [], f"console errors: {browser.errors}"
    boxes = [p for p in plots if p["id"] == "fig-settled_rmse"]
    assert boxes and boxes[0]["traces"] == 2 and boxes[0]["points"] == [3, 3], boxes
    # each seed's run is reachable: selecting point 4 (smc, seed 1) shows that run and its trace
    browser.evaluate("showRun(4)")
    detail = browser.evaluate("document.getElementById('run-detail').innerText")
    assert "smc on impact, seed 1" in detail and "--rerun smc,impact,1" in detail, detail
    n = browser.evaluate("document.getElementById('fig-run')._fullData[0].y.length")
    assert n == len(rows[4]["trace"]["e"])
    png = browser.screenshot(str(tmp_path / "campaign.png"), full_page=False)
    assert _variance(png) > MIN_PIXEL_VARIANCE


def test_campaign_rerun_reproduces_its_row_and_writes_a_page(tmp_path):
    """Each seed's run is reachable: --rerun C,S,SEED gives that row's numbers again (same plant error,
    same seed) and its report page."""
    from adbsmc_ros.studies.campaign import rerun, run_campaign

    doc = run_campaign("panda", ["smc"], ["joint_step"], seeds=2, duration=1.2, workers=1, out=str(tmp_path / "c"),
                       progress=False, log=lambda *a: None)
    page = (tmp_path / "c" / "campaign.html").read_text(encoding="utf-8")
    assert "--rerun {controller},{scenario},{seed}" in page and "fig-settled_rmse" in page
    row = next(r for r in doc["rows"] if r["seed"] == 1)
    again = rerun("panda", "smc", "joint_step", 1, 1.2, str(tmp_path / "r"), log=lambda *a: None)
    assert again["settled_rmse"] == row["settled_rmse"] and again["uncertainty"] == row["uncertainty"]
    assert again["trace"] == row["trace"]
    assert (tmp_path / "r" / "report.html").stat().st_size > 1_000_000  # Plotly inlined
