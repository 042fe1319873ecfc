"""The Panda's observer gain by a stated rule (Table 1's X⁻¹ does not transfer; PAPER_NOTES.md).

Rule ("diagonal-mass bandwidth"): X⁻¹ = ω_o · diag(M(q_ref)), so that L = X⁻¹ M⁻¹ ≈ ω_o I near
q_ref (exact for a diagonal M). ω_o [rad/s] is the observer bandwidth; it must stay well below the
control rate (the discrete observer is implicit Euler, stable for any gain, but the closed loop with
a 1 ms zero-order hold is not). At the Panda's home pose and ω_o = 50 rad/s the eigenvalues of L
are 25.6 … 195 rad/s (coupling in M spreads them): max(λ(L)) · control_dt ≈ 0.2.
"""
from __future__ import annotations

import numpy as np

from .models import RobotModel

__all__ = ["observer_gain_from_bandwidth", "observer_bandwidths"]


def observer_gain_from_bandwidth(model: RobotModel, q_ref, bandwidth: float) -> np.ndarray:
    """X⁻¹ = ω_o · diag(M(q_ref)) [kg·m²/s] for the observer bandwidth ω_o [rad/s]."""
    if not (np.isfinite(bandwidth) and bandwidth > 0.0):
        raise ValueError(f"observer bandwidth must be finite and > 0, got {bandwidth!r}")
    q_ref = np.asarray(q_ref, dtype=float)
    if q_ref.shape != (model.n,):
        raise ValueError(f"q_ref must have shape ({model.n},), got {q_ref.shape}")
    return float(bandwidth) * np.diag(model.mass_matrix(q_ref)).copy()


def observer_bandwidths(model: RobotModel, q, X_inv) -> np.ndarray:
    """Eigenvalues of L = X⁻¹ M(q)⁻¹ [1/s], sorted (how fast ξ̂ follows ξ at q)."""
    M = model.mass_matrix(np.asarray(q, dtype=float))
    return np.sort(np.real(np.linalg.eigvals(np.diag(np.asarray(X_inv, float)) @ np.linalg.inv(M))))
