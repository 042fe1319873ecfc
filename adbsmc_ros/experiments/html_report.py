"""The report page: one self-contained HTML file per run (or several runs overlaid) that opens offline.

``adbsmc report BAG [BAG…] --html OUT.html`` and ``adbsmc run`` (``out/run/report.html``) write it;
:func:`write_campaign_html` writes ``campaign.html``. It holds the metrics table, linked zoomable Plotly
plots (tracking, error, τ and dτ/dt with their bounds, ĥ, K̂, ξ̂ against the truth, the disturbance, the
FCI timeline) with the scenario's events marked, the provenance and the video when there is one;
Plotly's JavaScript is inlined gzip-compressed (no network). :func:`decimate` keeps the min and max per
bucket (no peak hidden) and every sample within :data:`EVENT_WINDOW` of an event. docs/report.md.
"""
from __future__ import annotations

import base64
import datetime as _dt
import functools
import gzip
import html
import json
import math
import os
import subprocess
from dataclasses import dataclass, field

import numpy as np

from adbsmc_ros.core.controllers import LABELS
from adbsmc_ros.core.results import RunResult

__all__ = ["decimate", "minmax_indices", "load_run_view", "RunView", "write_html", "write_campaign_html",
           "git_revision", "run_provenance", "BUCKETS", "EVENT_WINDOW", "plotly_js_gz_b64"]

#: buckets per plot width (about one per pixel of a 1000-px-wide plot)
BUCKETS = 1000
#: [s] before / after an event's start kept at full rate
EVENT_WINDOW = (-0.1, 0.5)
#: Plotly's default colour cycle: one colour per run
COLORS = ("#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2", "#7f7f7f", "#bcbd22",
          "#17becf")
REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
DIAG_COUNTERS = ("misses_timeout", "fci.lost", "fci.consecutive_misses", "commands_stale", "bridge_overruns",
                 "disturbance_timeouts")


# -- decimation --------------------------------------------------------------------------------------

def minmax_indices(y: np.ndarray, buckets: int) -> np.ndarray:
    """Indices (sorted, unique) of the minimum and the maximum sample of each of ``buckets`` equal
    index buckets of the 1-D ``y``; non-finite samples are never chosen unless a bucket has nothing else."""
    y = np.asarray(y, dtype=float)
    n = y.size
    if buckets < 1:
        raise ValueError(f"buckets must be >= 1, got {buckets}")
    if n <= 2 * buckets:
        return np.arange(n)
    k = -(-n // buckets)  # samples per bucket (the last one may be short)
    nb = -(-n // k)
    pad = nb * k - n
    lo = np.concatenate([np.where(np.isfinite(y), y, np.inf), np.full(pad, np.inf)]).reshape(nb, k)
    hi = np.concatenate([np.where(np.isfinite(y), y, -np.inf), np.full(pad, -np.inf)]).reshape(nb, k)
    base = np.arange(nb) * k
    i_min = base + np.argmin(lo, axis=1)
    i_max = base + np.argmax(hi, axis=1)
    idx = np.unique(np.concatenate([i_min, i_max, [0, n - 1]]))
    return idx[idx < n]


def decimate(t, y, buckets: int = BUCKETS, keep=()) -> tuple[np.ndarray, np.ndarray]:
    """(t, y) reduced for plotting: the min and max sample per bucket, every sample inside the
    ``keep`` windows ``[(t_a, t_b), …]`` and the first and last sample; a subset of the samples, in
    time order, so every peak of ``y`` is in it."""
    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float)
    if t.shape != y.shape or t.ndim != 1:
        raise ValueError(f"t and y must be 1-D of the same length, got {t.shape} and {y.shape}")
    idx = minmax_indices(y, buckets)
    if len(keep) and idx.size < t.size:
        mask = np.zeros(t.size, bool)
        for a, b in keep:
            mask |= (t >= a) & (t <= b)
        idx = np.union1d(idx, np.nonzero(mask)[0])
    return t[idx], y[idx]


# -- reading a run ----------------------------------------------------------------------------------

@functools.lru_cache(maxsize=1)
def git_revision(path: str = REPO) -> str:
    """``<commit>`` (``+dirty`` when the work tree has changes) of the checkout at ``path``, or 'unknown'."""
    try:
        rev = subprocess.run(["git", "-C", path, "rev-parse", "HEAD"], capture_output=True, text=True, timeout=10)
        if rev.returncode != 0:
            return "unknown"
        dirty = subprocess.run(["git", "-C", path, "status", "--porcelain", "--untracked-files=no"],
                               capture_output=True, text=True, timeout=10)
        return rev.stdout.strip() + ("+dirty" if dirty.stdout.strip() else "")
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def _plain(v):
    if isinstance(v, np.ndarray):
        return v.tolist()
    if isinstance(v, (np.floating, np.integer)):
        return v.item()
    if isinstance(v, dict):
        return {k: _plain(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_plain(x) for x in v]
    return v


def run_provenance(setup, scenario, controller: str) -> dict:
    """What ``adbsmc run`` adds to run.json for the report's provenance: git revision, the scenario's
    seed and parameters, the controller's gains as the node loads them."""
    return {"git_revision": git_revision(), "seed": int(scenario.params.seed),
            "scenario_params": _plain(scenario.params.to_plain()),
            "gains": _plain(setup.gains.get(controller, {})), "observer_rule": setup.observer_rule
            if controller == "adbsmc" else None}


@dataclass
class RunView:
    """One run as the page shows it: the RunResult and what else the bag and its folder tell."""

    result: RunResult
    label: str
    settle_from: float
    meta: dict = field(default_factory=dict)          # run.json
    bridge: dict = field(default_factory=dict)        # bridge.json
    golden: dict = field(default_factory=dict)        # provenance.json (golden set)
    diagnostics: dict = field(default_factory=dict)   # {"fci": [...], "controller": [...]}
    disturbance: dict = field(default_factory=dict)   # {"tau": (N, n), "force": (N, 3), "source": str}
    events: list = field(default_factory=list)        # [{"t", "t_end", "label"}]
    tau_max: tuple = ()
    tau_rate_max: float = float("nan")
    video: str | None = None


def _stamp_ns(st) -> int:
    return int(st.sec) * 1_000_000_000 + int(st.nanosec)


def _read_json(path: str) -> dict:
    if os.path.isfile(path):
        with open(path, encoding="utf-8") as fh:
            return json.load(fh)
    return {}


def _diagnostics(msgs, first_ns: int) -> dict:
    """/diagnostics → per status kind a list of {t, level, message, values}."""
    out = {"fci": [], "controller": [], "other": []}
    for m in msgs:
        t = (_stamp_ns(m.header.stamp) - first_ns) * 1e-9
        for s in m.status:
            level = int(s.level[0] if isinstance(s.level, (bytes, bytearray)) else s.level)
            entry = {"t": t, "level": level, "name": s.name, "message": s.message,
                     "values": {kv.key: kv.value for kv in s.values}}
            kind = "fci" if "FCI" in s.name or "robot_mode" in entry["values"] else (
                "controller" if "controller" in s.name else "other")
            out[kind].append(entry)
    return out


def _robot_limits(joint_names):
    from adbsmc_ros.core.robots import robot_spec

    name = "fr3" if str(joint_names[0]).startswith("fr3") else "panda"
    spec = robot_spec(name)
    return tuple(spec.tau_max), float(spec.tau_rate_max), name


def _scenario(name: str, meta: dict):
    from adbsmc_ros.core.scenarios import SCENARIOS, load_scenario

    if name not in SCENARIOS:
        return None
    overrides = {}
    if meta.get("seed") is not None:
        overrides["seed"] = int(meta["seed"])
    try:
        scen = load_scenario(name, overrides=overrides)
    except Exception:  # noqa: BLE001 - a changed scenario file: no recomputation, no events
        return None
    return scen


def _events(scen, force, t) -> list:
    """The scenario's events (its parameters give the start); an impact's band is the span over which
    the bag's wrench is non-zero when the bag has it, else the scenario's pulse."""
    ev = []
    span = None
    if force is not None and np.any(force != 0.0):
        on = np.nonzero(np.any(force != 0.0, axis=1))[0]
        dt = float(t[1] - t[0]) if t.size > 1 else 0.0
        span = (float(t[on[0]]), float(t[on[-1]] + dt), float(np.linalg.norm(force, axis=1).max()))
    p = scen.params if scen is not None else None
    if scen is not None and scen.name == "joint_step":
        ev.append({"t": float(p.step_t_on), "t_end": None,
                   "label": f"joint step {', '.join(f'{v:g}' for v in p.step_torque if v)} N·m"})
    elif scen is not None and scen.name == "impact":
        t_end = span[1] if span else float(p.impact_t_on + p.impact_duration)
        peak = span[2] if span else p.impact_force
        ev.append({"t": float(p.impact_t_on), "t_end": t_end, "label": f"impact {peak:.3g} N"})
    elif span:
        ev.append({"t": span[0], "t_end": span[1], "label": f"force {span[2]:.3g} N"})
    return [e for e in ev if t.size and t[0] <= e["t"] <= t[-1]]


def _disturbance(data: dict, result: RunResult, scen, topics: dict) -> dict:
    """The injected disturbance per sample: joint torque [N·m] and force on the wrench body [N], from
    the bag when it has the injector's topics, else recomputed from the scenario (labelled)."""
    t, names = result.t, result.joint_names
    n_s, n = t.size, len(names)
    dt = float(result.info.get("control_dt") or 0.001)
    first = int(result.info.get("first_stamp_ns", 0))
    dt_ns = int(round(dt * 1e9))
    index = {int(round((first + int(round(x * 1e9))) / dt_ns)) & 0xFFFFFFFF: i for i, x in enumerate(t)}
    out = {}
    tmsgs = data.get(topics["disturbance_torque"]) or []
    if tmsgs:
        tau = np.full((n_s, n), np.nan)
        for m in tmsgs:
            dims = m.layout.dim
            if len(dims) and dims[0].label == "step":
                i = index.get(int(m.layout.data_offset))
                v = np.asarray(m.data, dtype=float)
                if i is not None and v.size == n:
                    tau[i] = v
        out["tau"] = tau
    wmsgs = data.get(topics["disturbance_wrench"]) or []
    if tmsgs or wmsgs:
        force = np.zeros((n_s, 3))
        body = ""
        stamps = np.array([_stamp_ns(m.header.stamp) for m in wmsgs], dtype=np.int64)
        order = np.argsort(stamps, kind="stable")
        ts = first + np.round(t * 1e9).astype(np.int64)
        for j in order:  # held until replaced
            m = wmsgs[j]
            f = np.array([m.wrench.force.x, m.wrench.force.y, m.wrench.force.z], float)
            force[ts >= stamps[j]] = f
            body = body or m.header.frame_id
        out["force"] = force
        out["body"] = body
        out["source"] = "the bag (" + ", ".join(x for x, ok in ((topics["disturbance_torque"], tmsgs),
                                                                (topics["disturbance_wrench"], wmsgs)) if ok) + ")"
        return out
    if scen is None:
        return {}
    scen.reset()
    tau = np.array([scen.joint_torque(float(x), result.q[i], result.dq[i]) for i, x in enumerate(t)])
    force = np.zeros((n_s, 3))
    body = ""
    for i, x in enumerate(t):
        w = scen.wrench(float(x))
        if w is not None:
            body, force[i] = w[0], w[1]
    return {"tau": tau, "force": force, "body": body,
            "source": f"recomputed from today's config/scenarios.yaml '{scen.name}' (not in the bag)"}


def load_run_view(bag: str, label: str | None = None, settle_from: float | None = None, controller=None,
                  scenario=None, result: RunResult | None = None, **topics) -> RunView:
    """Read ``bag`` (:func:`~adbsmc_ros.experiments.bags.read_run`, topic options as there) and the
    rest the page shows: /diagnostics, the injector's topics, run.json, bridge.json, provenance.json,
    a ``video.mp4`` beside the bag. ``result``: the bag's RunResult when already read (not read again)."""
    from .bags import DEFAULTS, read_run, read_topics

    kw = {k: topics.get(k, DEFAULTS[k]) for k in DEFAULTS}
    result = result if result is not None else read_run(bag, controller, scenario, **kw)
    folder = os.path.dirname(os.path.abspath(bag).rstrip("/"))
    meta = _read_json(os.path.join(folder, "run.json"))
    extra_topics = {"diagnostics": topics.get("diagnostics_topic", "/diagnostics"),
                    "disturbance_torque": topics.get("disturbance_torque_topic", "/mujoco_bridge/disturbance_torque"),
                    "disturbance_wrench": topics.get("disturbance_wrench_topic", "/mujoco_bridge/disturbance_wrench")}
    data = read_topics(bag, [v for v in extra_topics.values() if v])
    first = int(result.info.get("first_stamp_ns", 0))
    scen = _scenario(result.scenario, meta)
    dist = _disturbance(data, result, scen, extra_topics)
    settle = settle_from if settle_from is not None else float(meta.get("settle_from", 0.0))
    if not result.t.size or not result.t[-1] > settle:
        settle = 0.0
    tau_max, rate, _robot = _robot_limits(result.joint_names)
    video = os.path.join(folder, "video.mp4")
    return RunView(result=result, label=label or _default_label(result, bag), settle_from=settle, meta=meta,
                   bridge=_read_json(os.path.join(folder, "bridge.json")),
                   golden=_read_json(os.path.join(folder, "provenance.json")),
                   diagnostics=_diagnostics(data.get(extra_topics["diagnostics"]) or [], first),
                   disturbance=dist, events=_events(scen, dist.get("force") if dist.get("source", "").startswith("the bag")
                                                     else None, result.t),
                   tau_max=tau_max, tau_rate_max=rate, video=video if os.path.isfile(video) else None)


def _default_label(result: RunResult, bag: str) -> str:
    return f"{LABELS.get(result.controller, result.controller)}, {result.scenario}"


# -- figures ------------------------------------------------------------------------------------------

def _arr(a, x_axis=False) -> dict:
    """A numpy array as Plotly's typed-array spec (base64 float32; float64 for long time axes)."""
    a = np.asarray(a, dtype=float)
    dtype = "f8" if x_axis and a.size and np.nanmax(np.abs(a)) > 1000.0 else "f4"
    return {"dtype": dtype, "bdata": base64.b64encode(a.astype("<" + dtype).tobytes()).decode("ascii")}


def _keep_windows(views) -> list:
    return [(e["t"] + EVENT_WINDOW[0], (e["t_end"] or e["t"]) + EVENT_WINDOW[1]) for v in views for e in v.events]


def _line(t, y, name, color, group, axis_i, dash=None, width=1.2, show_legend=False, keep=(), buckets=BUCKETS,
          hover=None):
    td, yd = decimate(t, y, buckets, keep)
    ax = "" if axis_i == 1 else str(axis_i)
    tr = {"type": "scatter", "mode": "lines", "x": _arr(td, True), "y": _arr(yd),
          "name": name, "legendgroup": group, "showlegend": show_legend, "xaxis": "x" + ax, "yaxis": "y" + ax,
          "line": {"color": color, "width": width}}
    if dash:
        tr["line"]["dash"] = dash
    if hover:
        tr["hovertemplate"] = hover
    return tr


def _stack_layout(rows: int, ylabels, height_per_row=130, t_range=None, title_x="t [s]") -> dict:
    gap = 0.025 if rows > 1 else 0.0
    h = (1.0 - gap * (rows - 1)) / rows
    lay = {"height": int(60 + height_per_row * rows), "margin": {"l": 80, "r": 20, "t": 30, "b": 40},
           "legend": {"orientation": "h", "x": 0.0, "y": 1.0, "yanchor": "bottom", "font": {"size": 11}},
           "hovermode": "x unified", "showlegend": True, "shapes": [], "annotations": []}
    for i in range(rows):
        ax = "" if i == 0 else str(i + 1)
        top = 1.0 - i * (h + gap)
        lay["yaxis" + ax] = {"domain": [max(top - h, 0.0), top], "title": {"text": ylabels[i], "font": {"size": 11}},
                             "zeroline": True, "exponentformat": "power"}
        lay["xaxis" + ax] = {"anchor": "y" + ax, "showticklabels": i == rows - 1}
        if i:
            lay["xaxis" + ax]["matches"] = "x"
    lay["xaxis" + ("" if rows == 1 else str(rows))]["title"] = {"text": title_x}
    if t_range is not None:
        lay["xaxis"]["range"] = list(t_range)
    return lay


def _mark_events(layout, views, rows):
    """A line (and for an impact a band) at each event, in every row; labelled in the top row."""
    seen = set()
    for v in views:
        for e in v.events:
            key = (round(e["t"], 6), e["label"])
            if key in seen:
                continue
            seen.add(key)
            for i in range(rows):
                ax = "" if i == 0 else str(i + 1)
                yref = "y" + ax + " domain"
                layout["shapes"].append({"type": "line", "x0": e["t"], "x1": e["t"], "xref": "x" + ax, "y0": 0, "y1": 1,
                                         "yref": yref, "line": {"color": "#c00", "width": 1, "dash": "dot"}})
                if e.get("t_end"):
                    layout["shapes"].append({"type": "rect", "x0": e["t"], "x1": e["t_end"], "xref": "x" + ax,
                                             "y0": 0, "y1": 1, "yref": yref, "fillcolor": "rgba(200,0,0,0.12)",
                                             "line": {"width": 0}, "layer": "below"})
            layout["annotations"].append({"x": e["t"], "xref": "x", "y": 1.0, "yref": "y domain", "text": e["label"],
                                          "showarrow": False, "xanchor": "left", "yanchor": "top",
                                          "font": {"size": 10, "color": "#c00"}, "bgcolor": "rgba(255,255,255,0.7)"})


def _bounds(layout, rows, values, peaks, label="bound", unit=""):
    """±bound lines in the rows whose data reach 30 % of the bound; elsewhere the bound and the peak
    are written in the row (so the lines do not squash a small signal)."""
    for i in range(rows):
        b = values[i]
        if b is None or not np.isfinite(b):
            continue
        ax = "" if i == 0 else str(i + 1)
        if peaks[i] >= 0.3 * b:
            for s in (-1.0, 1.0):
                layout["shapes"].append({"type": "line", "xref": "x" + ax + " domain", "x0": 0, "x1": 1, "yref": "y" + ax,
                                         "y0": s * b, "y1": s * b, "line": {"color": "#d62728", "width": 1, "dash": "dash"}})
        layout["annotations"].append({"x": 1.0, "xref": "x" + ax + " domain", "y": 1.0, "yref": "y" + ax + " domain",
                                      "text": f"{label} {b:g} {unit}, peak {peaks[i]:.3g}", "showarrow": False,
                                      "xanchor": "right", "yanchor": "top", "font": {"size": 10, "color": "#d62728"},
                                      "bgcolor": "rgba(255,255,255,0.7)"})


def _joint_fig(views, joints, series, ylabel, keep, bounds=None, bound_label=None, reference=None, buckets=BUCKETS,
               unit=""):
    """One row per joint, one colour per run; ``series(view)`` → (N, n) array or None."""
    data = []
    names = views[0].result.joint_names
    for r, v in enumerate(views):
        y = series(v)
        if y is None:
            continue
        color = COLORS[r % len(COLORS)]
        for row, j in enumerate(joints):
            if reference is not None:
                yr = reference(v)
                if yr is not None:
                    data.append(_line(v.result.t, yr[:, j], f"{v.label}: reference", color, f"ref{r}", row + 1,
                                      dash="dash", width=1.0, show_legend=row == 0, keep=keep, buckets=buckets))
            if not np.any(np.isfinite(y[:, j])):
                continue
            data.append(_line(v.result.t, y[:, j], v.label, color, f"run{r}", row + 1, show_legend=row == 0,
                              keep=keep, buckets=buckets,
                              hover=f"{v.label}<br>{names[j]}: %{{y:.4g}} {unit}<extra></extra>"))
    if not data:
        return None
    lay = _stack_layout(len(joints), [f"{ylabel} {names[j]}" for j in joints])
    if bounds is not None:
        peaks = []
        for j in joints:
            ys = [np.abs(series(v)[:, j]) for v in views if series(v) is not None]
            peaks.append(max((float(np.nanmax(a)) for a in ys if np.isfinite(a).any()), default=0.0))
        _bounds(lay, len(joints), [bounds[j] for j in joints], peaks, label=bound_label, unit=unit)
    _mark_events(lay, views, len(joints))
    return {"data": data, "layout": lay}


def _rate(v):
    tau, t = v.result.tau, v.result.t
    if not np.isfinite(tau).any() or t.size < 2:
        return None
    r = np.full_like(tau, np.nan)
    r[1:] = np.diff(tau, axis=0) / np.diff(t)[:, None]
    return r


def _adaptive_fig(views, keep, buckets):
    data, rows = [], []
    have_h = [v for v in views if "h_hat" in v.result.internals]
    have_k = [v for v in views if "K_hat" in v.result.internals]
    if not have_h and not have_k:
        return None
    rows = (["ĥ"] if have_h else []) + (["K̂_i"] if have_k else [])
    dashes = (None, "dash", "dot", "dashdot")
    for r, v in enumerate(views):
        color = COLORS[r % len(COLORS)]
        row = 1
        if have_h:
            if "h_hat" in v.result.internals:
                data.append(_line(v.result.t, v.result.internals["h_hat"], f"{v.label}: ĥ", color, f"run{r}", row,
                                  show_legend=True, keep=keep, buckets=buckets))
            row += 1
        if have_k and "K_hat" in v.result.internals:
            K = v.result.internals["K_hat"]
            K = K[:, None] if K.ndim == 1 else K
            for i in range(K.shape[1]):
                data.append(_line(v.result.t, K[:, i], f"{v.label}: K̂{i}", color, f"K{r}_{i}", row,
                                  dash=dashes[i % len(dashes)], show_legend=True, keep=keep, buckets=buckets))
    lay = _stack_layout(len(rows), rows, height_per_row=170)
    _mark_events(lay, views, len(rows))
    return {"data": data, "layout": lay}


def _observer_fig(views, joints, keep, buckets):
    if not any("xi_hat" in v.result.internals for v in views):
        return None
    data = []
    names = views[0].result.joint_names
    for r, v in enumerate(views):
        color = COLORS[r % len(COLORS)]
        xh = v.result.internals.get("xi_hat")
        for row, j in enumerate(joints):
            if v.result.xi is not None and np.isfinite(v.result.xi[:, j]).any():
                data.append(_line(v.result.t, v.result.xi[:, j], f"{v.label}: ξ (applied, truth)", "#000000" if len(views) == 1
                                  else color, f"xi{r}", row + 1, dash="dot", show_legend=row == 0, keep=keep,
                                  buckets=buckets, width=1.0))
            if xh is not None:
                data.append(_line(v.result.t, xh[:, j], f"{v.label}: ξ̂ (observer)", color, f"xh{r}", row + 1,
                                  show_legend=row == 0, keep=keep, buckets=buckets))
    lay = _stack_layout(len(joints), [f"N·m {names[j]}" for j in joints])
    _mark_events(lay, views, len(joints))
    return {"data": data, "layout": lay}


def _disturbance_fig(views, joints, keep, buckets):
    if not any(v.disturbance for v in views):
        return None
    data = []
    names = views[0].result.joint_names
    rows = len(joints) + 1
    for r, v in enumerate(views):
        d = v.disturbance
        if not d:
            continue
        color = COLORS[r % len(COLORS)]
        tau = d.get("tau")
        if tau is not None:
            for row, j in enumerate(joints):
                data.append(_line(v.result.t, tau[:, j], f"{v.label}: joint torque", color, f"d{r}", row + 1,
                                  show_legend=row == 0, keep=keep, buckets=buckets))
        f = d.get("force")
        if f is not None:
            data.append(_line(v.result.t, np.linalg.norm(f, axis=1), f"{v.label}: |F| on {d.get('body') or 'body'}",
                              color, f"f{r}", rows, dash="dash", show_legend=True, keep=keep, buckets=buckets))
    lay = _stack_layout(rows, [f"N·m {names[j]}" for j in joints] + ["|F| [N]"], height_per_row=110)
    _mark_events(lay, views, rows)
    return {"data": data, "layout": lay}


MODES = ("Other", "Idle", "Move", "Guiding", "Reflex", "UserStopped", "AutomaticErrorRecovery")


def _timeline_fig(views):
    if not any(v.diagnostics.get("fci") for v in views):
        return None
    data = []
    for r, v in enumerate(views):
        color = COLORS[r % len(COLORS)]
        st = v.diagnostics.get("fci") or []
        if not st:
            continue
        t = [s["t"] for s in st]
        modes = [s["values"].get("robot_mode", "?") for s in st]
        errs = [s["values"].get("current_errors", "") for s in st]
        text = [f"{m}{(' — ' + e) if e else ''} (level {s['level']}): {s['message']}" for m, e, s in zip(modes, errs, st)]
        data.append({"type": "scatter", "mode": "lines+markers", "x": t, "y": modes, "name": f"{v.label}: robot mode",
                     "legendgroup": f"m{r}", "line": {"shape": "hv", "color": color, "width": 1.5},
                     "marker": {"size": 5, "color": ["#d62728" if s["level"] >= 2 else "#ff9900" if s["level"] == 1
                                                     else color for s in st]},
                     "text": text, "hovertemplate": "%{text}<extra></extra>", "xaxis": "x", "yaxis": "y"})
        et = [(s["t"], e) for s, e in zip(st, errs) if e]
        if et:
            data.append({"type": "scatter", "mode": "markers", "x": [a for a, _ in et], "y": ["error"] * len(et),
                         "name": f"{v.label}: FCI error", "legendgroup": f"m{r}",
                         "marker": {"symbol": "x", "size": 9, "color": "#d62728"}, "text": [e for _, e in et],
                         "hovertemplate": "%{text}<extra></extra>", "xaxis": "x", "yaxis": "y"})
        sr = [float(s["values"].get("control_command_success_rate", "nan")) for s in st]
        data.append({"type": "scatter", "mode": "lines+markers", "x": t, "y": sr, "name": f"{v.label}: success rate",
                     "legendgroup": f"s{r}", "line": {"color": color, "width": 1.2}, "marker": {"size": 4},
                     "xaxis": "x2", "yaxis": "y2"})
        dashes = (None, "dash", "dot", "dashdot", "longdash", "longdashdot")
        for i, key in enumerate(DIAG_COUNTERS):
            vals = [float(s["values"][key]) for s in st if key in s["values"]]
            if not vals:
                continue
            data.append({"type": "scatter", "mode": "lines", "x": [s["t"] for s in st if key in s["values"]], "y": vals,
                         "name": f"{v.label}: {key}", "legendgroup": f"c{r}_{i}",
                         "line": {"color": color, "width": 1.2, "dash": dashes[i % len(dashes)], "shape": "hv"},
                         "xaxis": "x3", "yaxis": "y3"})
    lay = _stack_layout(3, ["robot mode", "success rate", "count"], height_per_row=150)
    lay["yaxis"]["type"] = "category"
    lay["yaxis"]["categoryorder"] = "array"
    lay["yaxis"]["categoryarray"] = ["error", *MODES]
    lay["yaxis2"]["range"] = [0.0, 1.05]
    lay["hovermode"] = "closest"
    _mark_events(lay, views, 3)
    return {"data": data, "layout": lay}


# -- tables -------------------------------------------------------------------------------------------

def _fmt(x, spec=".3e"):
    try:
        return format(float(x), spec) if np.isfinite(float(x)) else str(x)
    except (TypeError, ValueError):
        return html.escape(str(x))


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
            f"<td{' class=best' if i == best else ''}>{_fmt(x)}</td>" for i, x in enumerate(vals)) + "</tr>")
    out = [f"<table class='metrics' id='metrics-pooled'><tr><th>joints pooled</th>{head}</tr>{''.join(body)}</table>"]
    joints = metrics[0]["joints"]
    sub = "".join(f"<th colspan=3 style='color:{COLORS[r % len(COLORS)]}'>{html.escape(v.label)}</th>"
                  for r, v in enumerate(views))
    sub2 = "<th>RMSE settled</th><th>max |e| settled</th><th>RMSE whole</th>" * len(views)
    jrows = []
    for j, name in enumerate(joints):
        cells = "".join(f"<td>{_fmt(m['settled']['rmse'][j], '.2e')}</td><td>{_fmt(m['settled']['max_abs'][j], '.2e')}</td>"
                        f"<td>{_fmt(m['whole']['rmse'][j], '.2e')}</td>" if j < len(m["joints"]) else "<td></td>" * 3
                        for m in metrics)
        jrows.append(f"<tr><td>{html.escape(name)}</td>{cells}</tr>")
    out.append(f"<table class='metrics' id='metrics-joints'><tr><th rowspan=2>joint [rad]</th>{sub}</tr>"
               f"<tr>{sub2}</tr>{''.join(jrows)}</table>")
    return "\n".join(out)


def _kv_table(rows) -> str:
    return "<table class='kv'>" + "".join(f"<tr><th>{html.escape(k)}</th><td>{v}</td></tr>" for k, v in rows) + "</table>"


def _code(v) -> str:
    if isinstance(v, (dict, list)):
        text = json.dumps(_plain(v), default=str)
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
        scen = _scenario(v.result.scenario, {})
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
                             _code(_plain(setup.gains[r.controller]))))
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


# -- the page ------------------------------------------------------------------------------------------

@functools.lru_cache(maxsize=1)
def plotly_js_gz_b64() -> tuple[str, str]:
    """(Plotly.js gzip-compressed and base64-encoded, its version) from the plotly package."""
    import plotly
    from plotly.offline import get_plotlyjs

    js = get_plotlyjs().encode("utf-8")
    return base64.b64encode(gzip.compress(js, 9, mtime=0)).decode("ascii"), plotly.__version__


CSS = """
body{font-family:system-ui,-apple-system,Segoe UI,Roboto,sans-serif;margin:0 auto;max-width:1400px;padding:0 16px;color:#222}
h1{font-size:1.5em;margin:.6em 0 .2em} h2{font-size:1.2em;margin:1.2em 0 .3em;border-bottom:1px solid #ddd}
table{border-collapse:collapse;font-size:13px;margin:.4em 0} td,th{border:1px solid #ddd;padding:3px 8px;text-align:right}
th{background:#f4f4f4} table.kv th{text-align:left;vertical-align:top;width:22em} table.kv td{text-align:left}
td:first-child{text-align:left} td.best{font-weight:bold;background:#eef8ee} code{font-size:12px;word-break:break-all}
.note{color:#555;font-size:13px} .plot{width:100%} nav a{margin-right:1em} .zoom button{margin:2px 4px 2px 0}
#status{color:#a00;font-weight:bold} video{max-width:100%;border:1px solid #ccc}
.row{display:flex;flex-wrap:wrap;gap:24px;align-items:flex-start} .row h2{margin-top:0}
"""

JS = r"""
const FIGS = JSON.parse(document.getElementById('figs').textContent);
const EVENTS = JSON.parse(document.getElementById('events').textContent);
function b64bytes(b64){const s=atob(b64);const a=new Uint8Array(s.length);for(let i=0;i<s.length;i++)a[i]=s.charCodeAt(i);return a;}
async function loadPlotly(){
  if (!('DecompressionStream' in window)) throw new Error('this browser has no DecompressionStream (needs Chrome/Edge 80+, Firefox 113+, Safari 16.4+)');
  const gz = b64bytes(document.getElementById('plotly-gz').textContent.trim());
  const stream = new Blob([gz]).stream().pipeThrough(new DecompressionStream('gzip'));
  const src = await new Response(stream).text();
  const s = document.createElement('script'); s.text = src; document.head.appendChild(s);
}
let syncing = false;
function linkAxes(divs){
  for (const d of divs){
    d.on('plotly_relayout', ev => {
      if (syncing) return;
      let r = null;
      if ('xaxis.range[0]' in ev) r = [ev['xaxis.range[0]'], ev['xaxis.range[1]']];
      else if ('xaxis.range' in ev) r = ev['xaxis.range'];
      else if ('xaxis.autorange' in ev) r = 'auto';
      if (r === null) return;
      syncing = true;
      const ps = divs.filter(o => o !== d).map(o => Plotly.relayout(o, r === 'auto' ? {'xaxis.autorange': true} : {'xaxis.range': r}));
      Promise.all(ps).finally(() => { syncing = false; });
    });
  }
}
function zoomAll(divs, range){
  syncing = true;
  const upd = range ? {'xaxis.range': range} : {'xaxis.autorange': true};
  Promise.all(divs.map(d => Plotly.relayout(d, upd))).finally(() => { syncing = false; });
}
async function main(){
  await loadPlotly();
  const divs = [];
  for (const f of FIGS){
    const d = document.getElementById(f.id);
    await Plotly.newPlot(d, f.data, f.layout, {responsive: true, displaylogo: false, scrollZoom: false});
    divs.push(d);
  }
  linkAxes(divs.filter(d => d.dataset.time === '1'));
  const z = document.getElementById('zoom');
  if (z){
    const td = divs.filter(d => d.dataset.time === '1');
    const add = (text, range) => { const b = document.createElement('button'); b.textContent = text; b.onclick = () => zoomAll(td, range); z.appendChild(b); };
    add('whole run', null);
    for (const e of EVENTS){ add(e.label + ': −20…+80 ms', [e.t - 0.02, e.t + 0.08]); add(e.label + ': −0.2…+1 s', [e.t - 0.2, e.t + 1.0]); }
  }
  window.__report = {ready: true, figures: divs.length};
  document.getElementById('status').textContent = '';
}
main().catch(err => { window.__report = {ready: false, error: String(err)}; document.getElementById('status').textContent = 'The plots could not be drawn: ' + err; console.error(err); });
"""


def _page(title: str, sections: list[str], figs: list[dict], events: list, note: str = "") -> str:
    js_b64, version = plotly_js_gz_b64()
    fig_json = json.dumps(figs, separators=(",", ":"), allow_nan=False, default=_nan_safe)
    return "\n".join([
        "<!DOCTYPE html>", "<html lang='en'><head><meta charset='utf-8'>",
        f"<title>{html.escape(title)}</title>", f"<style>{CSS}</style></head><body>",
        f"<h1>{html.escape(title)}</h1>", f"<p class='note'>{note}</p>" if note else "",
        "<p id='status'>Loading the plots (Plotly is inlined in this file and unpacked by the browser)…</p>",
        *sections,
        f"<script id='plotly-gz' type='application/octet-stream' data-plotly-version='{version}'>{js_b64}</script>",
        f"<script id='figs' type='application/json'>{_script_safe(fig_json)}</script>",
        f"<script id='events' type='application/json'>{_script_safe(json.dumps(events))}</script>",
        f"<script>{JS}</script>", "</body></html>"])


def _nan_safe(o):
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(f"not JSON serialisable: {type(o)}")


def _script_safe(text: str) -> str:
    return text.replace("</", "<\\/")


def _clean(o):
    """NaN/inf → None (JSON null: a gap in Plotly) in lists built from diagnostics."""
    if isinstance(o, float):
        return o if math.isfinite(o) else None
    if isinstance(o, dict):
        return {k: _clean(v) for k, v in o.items()}
    if isinstance(o, list):
        return [_clean(v) for v in o]
    return o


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
    from .outputs import makedirs

    makedirs(out_dir)
    keep = _keep_windows(views)
    metrics = [v.result.metrics(v.settle_from, joints) for v in views]
    figs, sections = [], []
    specs = [
        ("tracking", "Tracking: q (solid) and q_d (dashed) [rad]",
         _joint_fig(views, joints, lambda v: v.result.q, "rad", keep, reference=lambda v: v.result.q_d, buckets=buckets,
                    unit="rad")),
        ("error", "Tracking error e = q − q_d [rad]",
         _joint_fig(views, joints, lambda v: v.result.e, "e [rad]", keep, buckets=buckets, unit="rad")),
        ("torque", "Commanded torque τ [N·m] (without gravity) and the robot's τ bound",
         _joint_fig(views, joints, lambda v: v.result.tau if np.isfinite(v.result.tau).any() else None, "τ [N·m]", keep,
                    bounds=views[0].tau_max, bound_label="|τ| ≤", buckets=buckets, unit="N·m")),
        ("torque-rate", "Torque rate dτ/dt [N·m/s] and FCI's rate bound",
         _joint_fig(views, joints, _rate, "τ̇", keep, bounds=[views[0].tau_rate_max] * n,
                    bound_label="FCI |τ̇| ≤", buckets=buckets, unit="N·m/s")),
        ("adaptive", "ADBSMC's adaptive gains ĥ(t), K̂_i(t)", _adaptive_fig(views, keep, buckets)),
        ("observer", "Observer ξ̂ against the applied external torque ξ (truth) [N·m]; ξ̂ also sees the model error",
         _observer_fig(views, joints, keep, buckets)),
        ("disturbance", "The injected disturbance: joint torque [N·m] and the force on the wrench body [N]",
         _disturbance_fig(views, joints, keep, buckets)),
        ("fci", "FCI timeline from /diagnostics: robot mode (errors marked ×), success rate, miss counters",
         _timeline_fig(views)),
    ]
    nav = []
    plot_sections = []
    for key, heading, fig in specs:
        if fig is None:
            plot_sections.append(f"<h2 id='{key}'>{html.escape(heading)}</h2><p class='note'>not in "
                                 f"{'this bag' if len(views) == 1 else 'these bags'}.</p>")
            continue
        div = f"fig-{key}"
        figs.append({"id": div, "data": _clean(fig["data"]), "layout": fig["layout"]})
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
    page = _page(title, sections, figs, events, note)
    from .outputs import write_text

    write_text(out_html, page)
    if log:
        log(f"wrote {out_html} ({os.path.getsize(out_html) / 1e6:.2f} MB, {len(figs)} plots)")
    return out_html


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
        figs.append({"id": f"fig-{key}", "data": _clean(data), "layout": lay})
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
    hdr = "".join(f"<th>{h}</th>" for h in ("#", "controller", "scenario", "seed", "payload [kg]", "friction ×",
                                              "delay", "RMSE settled", "max |e|", "torque var.", "recovery [s]", "failed"))
    body = []
    for i, r in enumerate(rows):
        u = r.get("uncertainty", {})
        body.append(f"<tr id='run-{i}' class='runrow' data-run='{i}'><td>{i}</td><td>{html.escape(r['controller'])}</td>"
                    f"<td>{html.escape(r['scenario'])}</td><td>{r['seed']}</td><td>{u.get('payload', 0):.2f}</td>"
                    f"<td>{u.get('friction_scale', 1):.2f}</td><td>{u.get('command_delay', 0)}</td>"
                    f"<td>{_fmt(r.get('settled_rmse'))}</td><td>{_fmt(r.get('max_abs'))}</td>"
                    f"<td>{_fmt(r.get('torque_variation'))}</td><td>{_fmt(r.get('recovery_s'), '.3f')}</td>"
                    f"<td>{'yes' if r.get('failed') else ''}</td></tr>")
    sections.append(f"<h2 id='runs'>Every run</h2><table class='metrics' id='runs-table'><tr>{hdr}</tr>{''.join(body)}</table>")
    sections.insert(0, "<nav><a href='#tables'>tables</a> <a href='#run'>one run</a> <a href='#runs'>every run</a></nav>")
    rows_js = [{"controller": r["controller"], "scenario": r["scenario"], "seed": r["seed"],
                "uncertainty": r.get("uncertainty", {}), "settled_rmse": r.get("settled_rmse"), "max_abs": r.get("max_abs"),
                "failed": r.get("failed", False)} for r in rows]
    extra = {"rows": _clean(_plain(rows_js)), "traces": _clean(_plain(traces)),
             "rerun": f"adbsmc campaign --plant {meta['plant']} --duration {meta['duration']:g} --rerun "
                      "{controller},{scenario},{seed} --out out/campaign_run"}
    title = (f"Campaign: {meta['plant']}, {meta['seeds']} seeds × {len(scenarios)} scenarios × {len(controllers)} "
             "controllers")
    note = (f"{meta['duration']:g} s per run, joints 1–2 pooled, settled from {meta['settle_from']:g} s; model uncertainty "
            f"per seed: {html.escape(meta['uncertainty_text'])}. Written by adbsmc at {git_revision()[:12]}.")
    page = _page(title, sections, figs, [], note)
    page = page.replace("<script>" + JS, "<script id='campaign' type='application/json'>"
                        + _script_safe(json.dumps(extra, allow_nan=False)) + "</script><script>" + JS + CAMPAIGN_JS)
    from .outputs import write_text

    write_text(out_html, page)
    if log:
        log(f"wrote {out_html} ({os.path.getsize(out_html) / 1e6:.2f} MB)")
    return out_html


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


CAMPAIGN_JS = r"""
const CAMP = JSON.parse(document.getElementById('campaign').textContent);
function showRun(i){
  const r = CAMP.rows[i]; if (!r) return;
  const cmd = CAMP.rerun.replace('{controller}', r.controller).replace('{scenario}', r.scenario).replace('{seed}', r.seed);
  document.getElementById('run-detail').innerHTML = '<b>run ' + i + '</b>: ' + r.controller + ' on ' + r.scenario + ', seed ' + r.seed
    + ' — plant ' + JSON.stringify(r.uncertainty) + '; RMSE settled ' + (r.settled_rmse === null ? '∞' : r.settled_rmse.toExponential(3))
    + (r.failed ? ' (failed)' : '') + '<br>re-run with its report page: <code>' + cmd + '</code> · <a href="#run-' + i + '">its row</a>';
  document.querySelectorAll('tr.runrow').forEach(e => e.style.background = '');
  const row = document.getElementById('run-' + i); if (row) row.style.background = '#ffd';
  const tr = CAMP.traces[String(i)];
  const d = document.getElementById('fig-run');
  if (tr) Plotly.react(d, [{type: 'scatter', mode: 'lines', x: tr.t, y: tr.e, name: 'max |e|, joints 1–2'}],
    {height: 320, margin: {l: 70, r: 20, t: 20, b: 40}, xaxis: {title: {text: 't [s]'}}, yaxis: {title: {text: '|e| [rad]'}, type: 'log', exponentformat: 'power'}});
  else Plotly.purge(d);
  window.__selected_run = i;
}
(async () => {
  while (!(window.__report && window.__report.ready)) { if (window.__report && window.__report.error) return; await new Promise(r => setTimeout(r, 50)); }
  document.querySelectorAll('div.box').forEach(d => d.on('plotly_click', ev => { const p = ev.points[0]; if (p && p.customdata !== undefined) showRun(p.customdata); }));
  document.querySelectorAll('tr.runrow').forEach(e => e.addEventListener('click', () => showRun(Number(e.dataset.run))));
  const h = location.hash.match(/^#run-(\d+)$/); if (h) showRun(Number(h[1]));
})();
"""
