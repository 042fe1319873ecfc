"""Figures from RunResults (they only read them): tracking and error per joint, torques, ĥ(t),
observer estimate against the true disturbance. PNG via matplotlib's Agg backend (no display)."""
from __future__ import annotations


import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from adbsmc_ros.core.controllers import LABELS  # noqa: E402

__all__ = ["plot_tracking", "plot_torques", "plot_h_hat", "plot_observer", "plot_errors"]

COLORS = {"smc": "tab:orange", "t2f_sfosmc": "tab:green", "aismc": "tab:purple", "adbsmc": "tab:blue",
          "impedance": "tab:brown", "ctpd": "tab:gray"}


def _label(name):
    return LABELS.get(name, name)


def _save(fig, path):
    from .outputs import save_figure

    fig.tight_layout()
    try:
        save_figure(fig, path, dpi=110)
    finally:
        plt.close(fig)
    return path


def plot_tracking(runs, path, title="", joints=None, zoom_error=None):
    """Like the paper's Figs. 3/6: per joint, q and q_d (left) and e = q − q_d (right)."""
    joints = list(range(runs[0].q.shape[1])) if joints is None else list(joints)
    fig, axes = plt.subplots(len(joints), 2, figsize=(11, 2.8 * len(joints)), squeeze=False)
    for row, j in enumerate(joints):
        ax_q, ax_e = axes[row]
        ax_q.plot(runs[0].t, runs[0].q_d[:, j], "k--", lw=1.2, label="reference")
        for r in runs:
            ax_q.plot(r.t, r.q[:, j], color=COLORS.get(r.controller), lw=1.0, label=_label(r.controller))
            ax_e.plot(r.t, r.e[:, j], color=COLORS.get(r.controller), lw=1.0, label=_label(r.controller))
        name = runs[0].joint_names[j]
        ax_q.set_ylabel(f"{name} [rad]")
        ax_e.set_ylabel(f"e ({name}) [rad]")
        if zoom_error is not None:
            ax_e.set_ylim(-zoom_error, zoom_error)
        ax_e.axhline(0.0, color="k", lw=0.5)
        for ax in (ax_q, ax_e):
            ax.grid(alpha=0.3)
    axes[-1][0].set_xlabel("t [s]")
    axes[-1][1].set_xlabel("t [s]")
    axes[0][0].legend(fontsize=7, loc="best")
    if title:
        fig.suptitle(title)
    return _save(fig, path)


def _per_joint(runs, path, title, joints, series, ylabel, limits=None, zero_line=False, lw=1.0):
    """One axis per joint, one line per run: ``series(run)`` gives the (samples, joints) array, ``limits[j]``
    a symmetric y-limit (or None)."""
    joints = list(range(series(runs[0]).shape[1])) if joints is None else list(joints)
    fig, axes = plt.subplots(len(joints), 1, figsize=(9, 2.6 * len(joints)), squeeze=False)
    for row, j in enumerate(joints):
        ax = axes[row][0]
        for r in runs:
            ax.plot(r.t, series(r)[:, j], color=COLORS.get(r.controller), lw=lw, label=_label(r.controller))
        ax.set_ylabel(ylabel.format(runs[0].joint_names[j]))
        if zero_line:
            ax.axhline(0.0, color="k", lw=0.5)
        if limits is not None and limits[j] is not None:
            ax.set_ylim(-limits[j], limits[j])
        ax.grid(alpha=0.3)
    axes[-1][0].set_xlabel("t [s]")
    axes[0][0].legend(fontsize=7)
    if title:
        fig.suptitle(title)
    return _save(fig, path)


def plot_errors(runs, path, title="", joints=None, zoom=None):
    """Tracking error only (like the paper's Figs. 10/12)."""
    limits = None if zoom is None else [zoom] * runs[0].q.shape[1]
    return _per_joint(runs, path, title, joints, lambda r: r.e, "e ({}) [rad]", limits, zero_line=True)


def plot_torques(runs, path, title="", joints=None, clip=None):
    """Like Figs. 4/7 and 11/13: commanded torque per joint for each controller."""
    return _per_joint(runs, path, title, joints, lambda r: r.tau, "τ ({}) [N·m]", clip, lw=0.8)


def plot_h_hat(run, path, title=""):
    """Like Figs. 5/8: the adaptive gain ĥ(t) and K̂_i(t) of ADBSMC."""
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(9, 5), sharex=True)
    a1.plot(run.t, run.internals["h_hat"], color=COLORS["adbsmc"])
    a1.set_ylabel("ĥ(t)")
    K = run.internals.get("K_hat")
    if K is not None:
        for i in range(K.shape[1]):
            a2.plot(run.t, K[:, i], label=f"K̂{i}")
        a2.legend(fontsize=8)
    a2.set_ylabel("K̂_i(t)")
    a2.set_xlabel("t [s]")
    for ax in (a1, a2):
        ax.grid(alpha=0.3)
    if title:
        fig.suptitle(title)
    return _save(fig, path)


def plot_observer(run, path, title="", truth_label="true disturbance ξ", lumped_key="xi_lumped"):
    """ξ̂(t) against the true disturbance ξ(t) (and, when recorded, the lumped disturbance the
    observer really sees: ξ plus the model error), per joint."""
    xi_hat = run.internals["xi_hat"]
    lumped = run.internals.get(lumped_key)
    n = xi_hat.shape[1]
    fig, axes = plt.subplots(n, 1, figsize=(9, 2.4 * n), squeeze=False, sharex=True)
    for j in range(n):
        ax = axes[j][0]
        if run.xi is not None:
            ax.plot(run.t, run.xi[:, j], "k", lw=1.0, label=truth_label)
        if lumped is not None:
            ax.plot(run.t, lumped[:, j], color="tab:red", lw=0.8, alpha=0.8, label="ξ + model error (what ξ̂ estimates)")
        ax.plot(run.t, xi_hat[:, j], color=COLORS["adbsmc"], lw=1.0, ls="--", label="observer ξ̂")
        ax.set_ylabel(f"{run.joint_names[j]} [N·m]")
        ax.grid(alpha=0.3)
    axes[0][0].legend(fontsize=8)
    axes[-1][0].set_xlabel("t [s]")
    if title:
        fig.suptitle(title)
    return _save(fig, path)
