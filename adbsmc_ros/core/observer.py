r"""Nonlinear disturbance observer (paper Sec. 3, Eqs. 4–13; Chen et al., IEEE TIE 47(4), 2000).

For the plant ``M(q) q̈ + C(q, q̇) q̇ + G(q) = τ + ξ``:

.. math::
    \hat\xi = z + X^{-1} \dot q,\qquad L(q) = X^{-1} M(q)^{-1},\qquad
    \dot z = -L z + L\,(C \dot q + G - \tau - X^{-1}\dot q)

so that :math:`\dot{\hat\xi} = L(q)(\xi - \hat\xi)` without q̈. ``X_inv`` = X⁻¹ [kg·m²/s per joint]
(the paper's ρ̃⁻¹; L is a bandwidth [1/s]). Implicit Euler in z, stable for any gain, computed as
:math:`z^+ = r + M (M + dt\,X^{-1})^{-1} (z - r)`, r = C q̇ + G − τ − X⁻¹q̇ (no M⁻¹, no solve; tested
against the solve). ``τ`` is the torque actually applied (with FCI: the command plus the robot's
gravity). The derivation: docs/speed.md (the observer's implicit Euler step), CONTROL_LAWS.md, docs/paper_gaps.md.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from adbsmc_ros.core.models import RobotModel

__all__ = ["ObserverState", "DisturbanceObserver"]

_multiply, _subtract, _add = np.multiply, np.subtract, np.add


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
        self._W = model.regularized_inverse(X_inv)  # (q, dt) -> (M(q) + dt X⁻¹)⁻¹
        n = model.n
        self._p, self._r, self._d, self._w = np.empty(n), np.empty(n), np.empty(n), np.empty(n)

    def reset(self, dq0=None) -> None:
        """Start with ξ̂(0) = 0: z(0) = −p(q̇(0)). Without ``dq0`` the observer starts at the first
        :meth:`update` instead (with that update's q̇), so ξ̂ starts at 0 either way."""
        n = self.model.n
        if dq0 is None:
            self.state = ObserverState(np.zeros(n), np.zeros(n), False)
            return
        dq0 = np.asarray(dq0, dtype=float)
        self.state = ObserverState(-self.X_inv * dq0, np.zeros(n), True)

    def update(self, dt: float, M, Cdq, G, dq, tau_applied, q=None) -> np.ndarray:
        """Advance by ``dt`` [s] with the model terms at the new state and the torque applied over
        the last period; return ξ̂ [N·m] (the state's own array, overwritten by the next update).
        With ``q`` (the state's positions) (M + dt X⁻¹)⁻¹ comes from the model's fast routine."""
        return self.update_nle(dt, M, np.add(Cdq, G), dq, tau_applied, q)

    def update_nle(self, dt: float, M, nle, dq, tau_applied, q=None) -> np.ndarray:
        """:meth:`update` with ``nle`` = C q̇ + G in one array (what a control step has at hand)."""
        st = self.state
        if not st.started:
            self.reset(dq)
            return self.state.xi_hat
        p = _multiply(self.X_inv, dq, out=self._p)
        z = st.z
        if dt > 0.0:
            r = _subtract(nle, tau_applied, out=self._r)
            r -= p
            W = np.linalg.inv(M + np.diag(dt * self.X_inv)) if q is None else self._W(q, dt)
            d, w = self._d, self._w
            _subtract(z, r, out=d)
            W.dot(d, out=w)
            M.dot(w, out=d)
            _add(r, d, out=z)  # z+ = r + M (M + dt D)^-1 (z - r)
        return _add(z, p, out=st.xi_hat)

    def bandwidth(self, M) -> np.ndarray:
        """Eigenvalues of L = X⁻¹ M⁻¹ [1/s] at a mass matrix (how fast ξ̂ follows ξ)."""
        return np.sort(np.real(np.linalg.eigvals(np.diag(self.X_inv) @ np.linalg.inv(M))))
