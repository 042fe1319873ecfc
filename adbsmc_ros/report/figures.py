"""The report page's figures as Plotly dicts: decimated traces (:func:`decimate` keeps the min and max per
bucket, no peak hidden, and every sample within :data:`EVENT_WINDOW` of an event), the joint stacks, the
adaptive gains, the observer, the disturbance, the FCI timeline. docs/report.md.
"""
from __future__ import annotations

import base64

import numpy as np

from adbsmc_ros.report.page import COLORS
from adbsmc_ros.report.run_view import DIAG_COUNTERS

#: buckets per plot width (about one per pixel of a 1000-px-wide plot)
BUCKETS = 1000
#: [s] before / after an event's start kept at full rate
EVENT_WINDOW = (-0.1, 0.5)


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


# -- figures ------------------------------------------------------------------------------------------

def _arr(a, x_axis=False) -> dict:
    """A numpy array as Plotly's typed-array spec (base64 float32; float64 for long time axes)."""
    a = np.asarray(a, dtype=float)
    dtype = "f8" if x_axis and a.size and np.nanmax(np.abs(a)) > 1000.0 else "f4"
    return {"dtype": dtype, "bdata": base64.b64encode(a.astype("<" + dtype).tobytes()).decode("ascii")}


def keep_windows(views) -> list:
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


def joint_fig(views, joints, series, ylabel, keep, bounds=None, bound_label=None, reference=None, buckets=BUCKETS,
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


def torque_rate(v):
    tau, t = v.result.tau, v.result.t
    if not np.isfinite(tau).any() or t.size < 2:
        return None
    r = np.full_like(tau, np.nan)
    r[1:] = np.diff(tau, axis=0) / np.diff(t)[:, None]
    return r


def adaptive_fig(views, keep, buckets):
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


def observer_fig(views, joints, keep, buckets):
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


def disturbance_fig(views, joints, keep, buckets):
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


def timeline_fig(views):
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
