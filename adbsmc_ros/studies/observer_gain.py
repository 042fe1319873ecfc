"""``adbsmc observer-gain``: the observer gain from the LMI of Eq. 18 (:mod:`adbsmc_ros.core.observer_gain`),
beside Table 1's X⁻¹ (2-DOF) or the bandwidth rule (Panda), optionally in closed loop.

Prints feasibility, the chosen X⁻¹, ψ (how it is bounded), the eigen-bandwidths of L = X⁻¹M⁻¹ at home
and over the pose grid, and for the reference gain the same numbers plus whether it meets Eq. 18.
For the Panda it also solves the paper's own form (scalar ψ over the whole joint box), which is
infeasible, and says which constraint binds. ``--closed-loop`` runs ADBSMC with both gains on the
offline runners (2-DOF: Cases One and Two; Panda: random, joint_step, impact) and prints the RMSE.
"""
from __future__ import annotations

import json
import os

import numpy as np

from adbsmc_ros.core.observer_gain import (
    LMI_DEFAULTS,
    ROBOT_LIMITS,
    design_for_robot,
    observer_bandwidths,
    observer_gain_from_bandwidth,
    pose_grid,
    robot_model,
)
from adbsmc_ros.core.params import ParameterError

__all__ = ["command", "observer_gain_report", "reference_gain"]

TABLE1_X_INV = (125.0, 212.77)  # 1 / ρ̄, Table 1: ρ̄ = diag{0.008, 0.0047}


def reference_gain(robot: str, model) -> tuple[str, np.ndarray]:
    """The gain used today: Table 1's X⁻¹ (2-DOF) or the bandwidth rule at home, 50 rad/s (Panda, FR3)."""
    if robot == "twolink":
        return "table1", np.array(TABLE1_X_INV)
    from adbsmc_ros.core.observer_gain import PANDA_HOME

    return "bandwidth", observer_gain_from_bandwidth(model, PANDA_HOME, 50.0)


def _gain_facts(model, res, X_inv, q_home) -> dict:
    """Bandwidths of a given gain at home and over the same pose grid, and Eq. 18 with the design's ψ."""
    lower, upper = np.asarray(res_box(res, model, q_home)[0]), np.asarray(res_box(res, model, q_home)[1])
    poses = pose_grid(model, lower, upper, res.n_poses - 1, 0, include=[q_home])
    Ms = [model.mass_matrix(q) for q in poses]
    lam = np.concatenate([np.linalg.eigvals(np.diag(X_inv) @ np.linalg.inv(M)).real for M in Ms])
    Y = np.diag(X_inv)
    Psis = [res.psi * np.eye(model.n)] if res.psi_mode == "scalar" else [res.psi * M for M in Ms]
    # Eq. 18 holds for some W = ω⁻¹ ≻ 0 iff Y + Yᵀ − Ψ ≻ 0 (Schur, W large): its smallest eigenvalue
    margin = min(float(np.linalg.eigvalsh(2 * Y - P).min()) for P in Psis)
    return {"X_inv": list(map(float, X_inv)), "bandwidth_home": observer_bandwidths(model, q_home, X_inv).tolist(),
            "bandwidth_grid": {"min": float(lam.min()), "max": float(lam.max())},
            "within_cap": bool(lam.max() <= res.bandwidth_max * (1 + 1e-9)),
            "eq18_min_eig_2Y_minus_Psi": margin, "eq18_holds": bool(margin > 0)}


def res_box(res, model, q_home):
    lim = ROBOT_LIMITS[res.robot]
    lower = np.asarray(lim.get("lower", getattr(model, "lower", None)), float)
    upper = np.asarray(lim.get("upper", getattr(model, "upper", None)), float)
    if res.region is not None:
        lower, upper = np.maximum(lower, q_home - res.region), np.minimum(upper, q_home + res.region)
    return lower, upper


def observer_gain_report(robot: str, overrides: dict | None = None, closed_loop: bool = False, duration=None,
                         log=print) -> dict:
    """Solve, compare and (optionally) run in closed loop; returns the JSON document."""
    from adbsmc_ros.core.observer_gain import PANDA_HOME, TWOLINK_HOME

    try:
        model = robot_model(robot)
    except ValueError as exc:
        raise ParameterError(str(exc)) from None
    q_home = np.array(TWOLINK_HOME if robot == "twolink" else PANDA_HOME)
    res = design_for_robot(robot, model, q_home, **(overrides or {}))
    doc = res.to_json()
    ref_name, ref_X = reference_gain(robot, model)
    doc["reference_gain"] = {"name": ref_name, **_gain_facts(model, res, ref_X, q_home)}
    if robot != "twolink":  # the paper's own form: scalar ψ over the whole box
        paper = design_for_robot(robot, model, q_home, psi_mode="scalar", region=None,
                                 bandwidth_dt=LMI_DEFAULTS[robot]["bandwidth_dt"])
        doc["paper_form"] = {k: paper.to_json()[k] for k in ("feasible", "status", "psi", "binding", "per_joint",
                                                              "bandwidth_max")}
    _print(doc, log)
    if closed_loop and res.feasible:
        doc["closed_loop"] = _closed_loop(robot, np.asarray(res.X_inv), ref_name, ref_X, duration, log)
    return doc


def _print(doc, log):
    log(f"adbsmc observer-gain --robot {doc['robot']}: Eq. 18 with psi_mode={doc['psi_mode']}, "
        f"region={'joint box' if doc['region'] is None else f'home ± {doc['region']:g} rad'}, "
        f"{doc['n_poses']} poses, cap {doc['bandwidth_max']:g} rad/s, solver {doc['solver']}")
    unit = "kg·m²/s" if doc["psi_mode"] == "scalar" else "1/s"
    log(f"  psi = {doc['psi']:.4g} {unit} = (1 + {doc['margin']:g}) × max over poses of Σ_i ‖∂M/∂q_i‖ |q̇_i|max "
        f"(grid max {doc['psi_grid_max']:.4g}; an independent sample reaches {doc['psi_check_ratio']:.3f}× that)")
    if doc["feasible"]:
        log(f"  FEASIBLE ({doc['status']}): X_inv = {np.round(doc['X_inv'], 4).tolist()} kg·m²/s")
        log(f"  eig(X_inv M⁻¹) at home: {np.round(doc['bandwidth_home'], 1).tolist()} 1/s; over the grid "
            f"{doc['bandwidth_grid']['min']:.1f} .. {doc['bandwidth_grid']['max']:.1f} 1/s")
        log(f"  guaranteed dissipation λ_min(ω) = {doc['omega_min_eig']:.4g}; min eig of Eq. 18's matrix (numpy) "
            f"{doc['eq18_min_eig']:.2e}")
    else:
        log(f"  INFEASIBLE ({doc['status']}): " + "; ".join(doc["binding"]))
    r = doc["reference_gain"]
    log(f"  reference gain '{r['name']}': X_inv = {np.round(r['X_inv'], 4).tolist()}; eig at home "
        f"{np.round(r['bandwidth_home'], 1).tolist()}; grid {r['bandwidth_grid']['min']:.1f} .. "
        f"{r['bandwidth_grid']['max']:.1f} 1/s; within the cap: {r['within_cap']}; Eq. 18 holds: {r['eq18_holds']}")
    if "paper_form" in doc:
        p = doc["paper_form"]
        log(f"  the paper's form (scalar psi = {p['psi']:.4g} kg·m²/s over the whole joint box): "
            + ("feasible" if p["feasible"] else "INFEASIBLE: " + "; ".join(p["binding"])))


def _closed_loop(robot, X_lmi, ref_name, X_ref, duration, log) -> list:
    rows = []
    if robot == "twolink":
        from adbsmc_ros.offline.two_dof import CASES, load_paper_config, run_case

        for name, X in ((ref_name, X_ref), ("lmi", X_lmi)):
            exp, gains = load_paper_config(overrides={"adbsmc.X_inv": list(map(float, X))})
            for case in CASES:
                r = run_case("adbsmc", case, exp, gains, duration)
                m = r.metrics(exp.settle_from)
                rows.append({"gain": name, "scenario": case, "whole_rmse": m["whole"]["rmse_pooled"],
                             "settled_rmse": m["settled"]["rmse_pooled"], "max_abs": m["whole"]["max_abs_pooled"]})
    else:
        from adbsmc_ros.offline.panda import run_offline
        from adbsmc_ros.core.config import load_panda_setup

        for name, X in ((ref_name, X_ref), ("lmi", X_lmi)):
            setup = load_panda_setup("fr3" if robot == "fr3" else None,
                                     overrides={"observer_bandwidth": 0.0, "adbsmc.X_inv": list(map(float, X))})
            for scen in ("random", "joint_step", "impact"):
                r = run_offline("adbsmc", scen, duration=duration, setup=setup)
                e = r.e[:, :2]
                s = r.t >= 1.0
                rows.append({"gain": name, "scenario": scen, "whole_rmse": float(np.sqrt(np.mean(e**2))),
                             "settled_rmse": float(np.sqrt(np.mean(e[s] ** 2))), "max_abs": float(np.abs(e).max()),
                             "fci_errors": list(r.info.get("errors", []))})
    log("  closed loop, ADBSMC (joints pooled; Panda, FR3: joints 1-2):")
    log("  | gain | scenario | RMSE whole [rad] | RMSE settled [rad] | max abs [rad] |")
    log("  |---|---|---:|---:|---:|")
    for row in rows:
        log(f"  | {row['gain']} | {row['scenario']} | {row['whole_rmse']:.3e} | {row['settled_rmse']:.3e} | "
            f"{row['max_abs']:.3e} |")
    return rows


def command(args) -> int:
    overrides = {}
    for key in ("psi_mode", "region", "bandwidth_dt", "margin", "psi_override"):
        v = getattr(args, key)
        if v is not None:
            overrides[key] = v
    if args.poses is not None:
        overrides["n_poses"] = args.poses
    if args.box:
        overrides["region"] = None
    try:
        doc = observer_gain_report(args.robot, overrides, args.closed_loop, args.duration)
    except ValueError as exc:
        raise ParameterError(str(exc)) from None
    if args.json:
        os.makedirs(os.path.dirname(os.path.abspath(args.json)), exist_ok=True)
        with open(args.json, "w", encoding="utf-8") as fh:
            json.dump(doc, fh, indent=1)
        print(f"  wrote {args.json}")
    return 0
