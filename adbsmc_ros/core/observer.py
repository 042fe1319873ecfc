"""Nonlinear disturbance observer (paper Sec. 3; Chen, Ballance, Gawthrop, O'Reilly, IEEE TIE 47(4), 2000).

For the plant ``M(q) q̈ + C(q, q̇) q̇ + G(q) = τ + ξ`` the observer

.. math::
    \\hat\\xi = z + p(\\dot q),\\qquad p(\\dot q) = X^{-1} \\dot q,\\qquad L(q) = X^{-1} M(q)^{-1}

    \\dot z = -L z + L\\,(C \\dot q + G - \\tau - p)

gives :math:`\\dot{\\hat\\xi} = L(q)(\\xi - \\hat\\xi)` without measuring q̈ (Eqs. 4–11). The paper's
ρ̃ plays the role of X (Table 1: ρ̄ = diag{0.008, 0.0047}); the parameter here is ``X_inv`` = X⁻¹
[kg·m²/s per joint], so that L ≈ X⁻¹ M⁻¹ has units of 1/s (a bandwidth).

Discretisation: implicit Euler in z, ``z⁺ = (I + dt L)⁻¹ (z + dt L (C q̇ + G − τ − p))``, stable for any
gain (CONTROL_LAWS.md). ``τ`` is the torque actually applied to the plant over the last period: with
FCI that is the command plus the robot's gravity, which the controller passes in.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .models import RobotModel

__all__ = ["ObserverState", "DisturbanceObserver"]


@dataclass
class ObserverState:
    """Observer internals: ``z`` (N·m), the estimate ``xi_hat`` (N·m) and whether it was started."""

    z: np.ndarray = field(default_factory=lambda: np.zeros(0))
    xi_hat: np.ndarray = field(default_factory=lambda: np.zeros(0))
    started: bool = False

    def copy(self) -> "ObserverState":
        return ObserverState(self.z.copy(), self.xi_hat.copy(), self.started)


class DisturbanceObserver:
    """Chen's nonlinear disturbance observer with gain ``X_inv`` (vector, one per joint)."""

    def __init__(self, model: RobotModel, X_inv):
        X_inv = np.asarray(X_inv, dtype=float)
        if X_inv.shape != (model.n,) or not np.all(np.isfinite(X_inv)) or np.any(X_inv <= 0):
            raise ValueError(f"observer X_inv must be {model.n} finite values > 0, got {X_inv!r}")
        self.model = model
        self.X_inv = X_inv
        self.state = ObserverState(np.zeros(model.n), np.zeros(model.n), False)

    def reset(self, dq0=None) -> None:
        """Start with ξ̂(0) = 0: z(0) = −p(q̇(0)). Without ``dq0`` the observer starts at the first
        :meth:`update` instead (with that update's q̇), so ξ̂ starts at 0 either way."""
        n = self.model.n
        if dq0 is None:
            self.state = ObserverState(np.zeros(n), np.zeros(n), False)
            return
        dq0 = np.asarray(dq0, dtype=float)
        self.state = ObserverState(-self.X_inv * dq0, np.zeros(n), True)

    def update(self, dt: float, M, Cdq, G, dq, tau_applied) -> np.ndarray:
        """Advance by ``dt`` [s] with the model terms at the new state and the torque applied over
        the last period; return ξ̂ [N·m]."""
        st = self.state
        if not st.started:
            self.reset(dq)
            return self.state.xi_hat
        p = self.X_inv * dq
        if dt > 0.0:
            r = Cdq + G - tau_applied - p
            L = self.X_inv[:, None] * np.linalg.inv(M)  # L = X^-1 M^-1
            st.z = np.linalg.solve(np.eye(len(p)) + dt * L, st.z + dt * (L @ r))
        st.xi_hat = st.z + p
        return st.xi_hat

    def bandwidth(self, M) -> np.ndarray:
        """Eigenvalues of L = X⁻¹ M⁻¹ [1/s] at a mass matrix (how fast ξ̂ follows ξ)."""
        return np.sort(np.real(np.linalg.eigvals(np.diag(self.X_inv) @ np.linalg.inv(M))))
