"""Tracking metrics: RMSE, mean |e| and max |e| per joint and pooled, whole run and after settling.

``metrics.json`` contract (a list of runs)::

    {"controller", "scenario", "joints": [names], "duration_s",
     "whole":   {"rmse": [per joint], "mean_abs": [...], "max_abs": [...],
                 "rmse_pooled", "mean_abs_pooled", "max_abs_pooled"},
     "settled": {same keys, "from_s"}}

Units: radians and seconds. "Pooled" treats all selected joints' samples as one set
(RMSE_pooled = sqrt(mean over joints of RMSE²)). The paper's "MAE" is ambiguous (PAPER_NOTES.md), so
both the mean and the maximum absolute error are reported and named.
"""
from __future__ import annotations

import numpy as np

__all__ = ["error_metrics", "run_metrics", "METRIC_KEYS"]

METRIC_KEYS = ("rmse", "mean_abs", "max_abs", "rmse_pooled", "mean_abs_pooled", "max_abs_pooled")


def error_metrics(e: np.ndarray) -> dict:
    """Metrics of an error array e (samples × joints) [rad]."""
    e = np.asarray(e, dtype=float)
    if e.ndim != 2 or e.shape[0] == 0:
        raise ValueError(f"error array must be (samples, joints) with samples > 0, got {e.shape}")
    if not np.all(np.isfinite(e)):
        raise ValueError("error array holds non-finite values")
    ae = np.abs(e)
    return {
        "rmse": np.sqrt(np.mean(e**2, axis=0)).tolist(),
        "mean_abs": np.mean(ae, axis=0).tolist(),
        "max_abs": np.max(ae, axis=0).tolist(),
        "rmse_pooled": float(np.sqrt(np.mean(e**2))),
        "mean_abs_pooled": float(np.mean(ae)),
        "max_abs_pooled": float(np.max(ae)),
    }


def run_metrics(t, q, q_d, joint_names, controller: str, scenario: str, settle_from: float, joints=None) -> dict:
    """One entry of metrics.json. ``joints`` selects columns (indices) to report (default all)."""
    t = np.asarray(t, dtype=float)
    e = np.asarray(q, dtype=float) - np.asarray(q_d, dtype=float)
    names = list(joint_names)
    if joints is not None:
        e = e[:, list(joints)]
        names = [names[j] for j in joints]
    if not (t.ndim == 1 and e.shape[0] == t.size):
        raise ValueError("t and q must have the same number of samples")
    settled_mask = t >= settle_from - 1e-12
    if not settled_mask.any():
        raise ValueError(f"no samples after settle_from = {settle_from} s (run ends at {t[-1]:.3f} s)")
    settled = error_metrics(e[settled_mask])
    settled["from_s"] = float(settle_from)
    dt = float(np.median(np.diff(t))) if t.size > 1 else 0.0
    return {
        "controller": controller,
        "scenario": scenario,
        "joints": names,
        "duration_s": float(t[-1] - t[0] + dt),
        "whole": error_metrics(e),
        "settled": settled,
    }
