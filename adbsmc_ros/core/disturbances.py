"""Disturbance torques ξ(t, q, q̇) [N·m] on the joints, all deterministic functions of their seed.

* :class:`PaperW` — the paper's state-dependent w(q) (Sec. 5.1):
  w1 = 2g cos q1 + 2g cos(q1+q2), w2 = 2g cos(q1+q2).
* :class:`RandomTorque` — seeded band-limited Gaussian torque: white noise through a first-order
  low-pass (cut-off ``bandwidth`` Hz), sampled every ``sample_dt`` and held; its standard deviation
  is ``std`` per joint. Sample k depends only on (seed, k), so any query order gives the same values;
  memory is bounded (the newest ``WINDOW`` samples kept, an older one replayed from the seed).
* :class:`Step` — ``magnitude`` from ``t_on`` (until ``t_off``, if given).
* :class:`Pulse` — a half-sine pulse of peak ``magnitude`` lasting ``duration`` from ``t_on``.
* :class:`Sum` — the sum of several.

``table(t)`` evaluates a time-only disturbance at every instant of ``t`` at once ((len(t), n), row i
bit for bit ``d(t[i])``: vectorised for RandomTorque, Step, Sum and Zero, a loop otherwise);
``PaperW.rows(q)`` evaluates w at every row of q the same way (the offline 2-DOF runner, docs/speed.md).
"""
from __future__ import annotations

import math

import numpy as np

from adbsmc_ros.core import compiled as _compiled

__all__ = ["Disturbance", "PaperW", "RandomTorque", "Step", "Pulse", "Sum", "Zero"]


class Disturbance:
    n: int

    def __call__(self, t: float, q=None, dq=None) -> np.ndarray:  # pragma: no cover - interface
        raise NotImplementedError

    def table(self, t) -> np.ndarray:
        """(len(t), n): row i is ``self(t[i])`` (a time-only disturbance; the general case calls it)."""
        t = np.asarray(t, dtype=float).reshape(-1)
        out = np.empty((t.size, self.n))
        for i, ti in enumerate(t):
            out[i] = self(ti)
        return out


class Zero(Disturbance):
    def __init__(self, n: int):
        self.n = n

    def __call__(self, t, q=None, dq=None):
        return np.zeros(self.n)

    def table(self, t) -> np.ndarray:
        return np.zeros((np.asarray(t).size, self.n))


class PaperW(Disturbance):
    """w(q) of the paper's Case One; ``scale`` multiplies it (1 = as printed)."""

    n = 2

    def __init__(self, g: float = 9.8, scale: float = 1.0):
        self.g, self.scale = float(g), float(scale)
        self._kern = _compiled.load("adbsmc_ros.core._kernels")  # rows(): the compiled path, docs/speed.md

    def __call__(self, t, q=None, dq=None):
        c1, c12 = math.cos(q[0]), math.cos(q[0] + q[1])
        k = 2.0 * self.g * self.scale
        return np.array([k * c1 + k * c12, k * c12])

    def rows(self, q) -> np.ndarray:
        """(N, 2): row i is ``self(·, q[i])``, bit for bit (the kernel computes it with the same libm cos)."""
        q = np.ascontiguousarray(q, dtype=float)
        if q.ndim != 2 or q.shape[1] != 2:
            raise ValueError(f"PaperW.rows needs q of shape (N, 2), got {q.shape}")
        out = np.empty(q.shape)
        if self._kern is not None:
            self._kern.paper_w(q, 2.0 * self.g * self.scale, out)
        else:
            for i, qi in enumerate(q):
                out[i] = self(None, qi)
        return out


class RandomTorque(Disturbance):
    """Band-limited Gaussian torque, std ``std`` [N·m] per joint, cut-off ``bandwidth`` [Hz].

    Memory is bounded: the newest :attr:`WINDOW` samples are kept (drawn :attr:`CHUNK` at a time); a
    query older than them replays the stream from the seed (the same values, in time O(k)), so a
    1 kHz loop holds a fixed buffer however long it runs (issue 15: it grew 56 B per step before).
    """

    #: samples kept behind the newest one drawn (queried in any order without a replay)
    WINDOW = 8192
    #: samples drawn at a time (at most WINDOW, so that a chunk just drawn is kept whole)
    CHUNK = 4096

    def __init__(self, std, bandwidth: float = 5.0, seed: int = 0, sample_dt: float = 0.001, t0: float = 0.0):
        std = np.atleast_1d(np.asarray(std, dtype=float))
        if np.any(std < 0) or not np.all(np.isfinite(std)):
            raise ValueError(f"RandomTorque std must be finite and >= 0, got {std}")
        if not (bandwidth > 0 and sample_dt > 0):
            raise ValueError("RandomTorque bandwidth and sample_dt must be > 0")
        self.n = std.size
        self.std = std
        self.bandwidth, self.seed, self.sample_dt, self.t0 = float(bandwidth), int(seed), float(sample_dt), float(t0)
        self._a = math.exp(-2.0 * math.pi * self.bandwidth * self.sample_dt)
        # stationary std of x+ = a x + sqrt(1 - a^2) w is that of w: scale w by std
        self._b = math.sqrt(1.0 - self._a**2)
        self._kern = _compiled.load("adbsmc_ros.core._kernels")  # the recursion in C (docs/speed.md)
        # rows [0, _count - _base) hold samples [_base, _count); written now, so that the pages are resident from the
        # start (a loop's RSS does not creep up while the window fills)
        self._values = np.zeros((self.WINDOW, self.n))
        self._restart()

    def _restart(self) -> None:
        """The stream at sample 0 (the seed's generator, nothing drawn, nothing kept)."""
        self._rng = np.random.default_rng(self.seed)
        self._x = self._rng.standard_normal(self.n)  # sample _count (not yet kept); start in the stationary distribution
        self._count = 0  # samples drawn
        self._base = 0  # the oldest sample kept

    def _draw(self, m: int) -> None:
        """Draw the next ``m`` ≤ WINDOW samples and keep them (with the newest of the older ones that still fit)."""
        w = self._rng.standard_normal((m, self.n))
        kept = self._count - self._base
        keep = min(kept, self.WINDOW - m)
        vals = self._values
        if keep < kept:  # drop the oldest: move the newest ``keep`` to the front
            vals[:keep] = vals[kept - keep:kept]
            self._base = self._count - keep
        out = vals[keep:keep + m]
        if self._kern is not None:  # x+ = a x + b w, row after row: the loop below in C, the same operations
            self._x = self._kern.ar1(self._x, w, self._a, self._b, out)
        else:
            x = self._x
            for i in range(m):
                out[i] = x
                x = self._a * x + self._b * w[i]
            self._x = x
        self._count += m

    def _step_to(self, k: int) -> None:
        """Draw until sample ``k`` is kept (from the seed again if it is older than the window)."""
        if k < self._base:
            self._restart()
        while k >= self._count:
            self._draw(min(self.WINDOW, max(self.CHUNK, k + 1 - self._count)))

    def __call__(self, t, q=None, dq=None):
        if t < self.t0:
            return np.zeros(self.n)
        k = int(math.floor((t - self.t0) / self.sample_dt + 1e-9))
        if k >= self._count or k < self._base:
            self._step_to(k)
        return self.std * self._values[k - self._base]

    def _samples(self, k: np.ndarray) -> np.ndarray:
        """(len(k), n): samples ``k`` (≥ 0, any order, any span): from the window, then streamed past as drawn."""
        lo, hi = int(k.min()), int(k.max())
        if lo < self._base:
            self._restart()
        if hi < self._count:
            return self._values[k - self._base]
        out = np.empty((k.size, self.n))
        have = k < self._count
        out[have] = self._values[k[have] - self._base]
        while hi >= self._count:
            first = self._count
            self._draw(min(self.WINDOW, max(self.CHUNK, hi + 1 - first)))
            sel = (k >= first) & (k < self._count)
            out[sel] = self._values[k[sel] - self._base]
        return out

    def table(self, t) -> np.ndarray:
        t = np.asarray(t, dtype=float).reshape(-1)
        if not np.isfinite(t).all():
            return super().table(t)  # (the general path's errors)
        out = np.zeros((t.size, self.n))
        on = ~(t < self.t0)
        if on.any():
            k = np.floor((t[on] - self.t0) / self.sample_dt + 1e-9).astype(np.int64)
            out[on] = self.std * self._samples(k)
        return out


class Step(Disturbance):
    """``magnitude`` [N·m] (vector) for t_on ≤ t < t_off."""

    def __init__(self, magnitude, t_on: float, t_off: float | None = None):
        self.magnitude = np.asarray(magnitude, dtype=float)
        self.n = self.magnitude.size
        self.t_on = float(t_on)
        self.t_off = math.inf if t_off is None else float(t_off)

    def __call__(self, t, q=None, dq=None):
        return self.magnitude.copy() if self.t_on <= t < self.t_off else np.zeros(self.n)

    def table(self, t) -> np.ndarray:
        t = np.asarray(t, dtype=float).reshape(-1)
        out = np.zeros((t.size, self.n))
        out[(self.t_on <= t) & (t < self.t_off)] = self.magnitude
        return out


class Pulse(Disturbance):
    """Half-sine pulse: magnitude · sin(π (t − t_on)/duration) for t_on ≤ t < t_on + duration."""

    def __init__(self, magnitude, t_on: float, duration: float):
        if not duration > 0:
            raise ValueError("Pulse duration must be > 0")
        self.magnitude = np.asarray(magnitude, dtype=float)
        self.n = self.magnitude.size
        self.t_on, self.duration = float(t_on), float(duration)

    def __call__(self, t, q=None, dq=None):
        x = (t - self.t_on) / self.duration
        if 0.0 <= x < 1.0:
            return self.magnitude * math.sin(math.pi * x)
        return np.zeros(self.n)


class Sum(Disturbance):
    def __init__(self, parts):
        self.parts = list(parts)
        if not self.parts:
            raise ValueError("Sum needs at least one disturbance")
        self.n = self.parts[0].n

    def __call__(self, t, q=None, dq=None):
        out = np.zeros(self.n)
        for p in self.parts:
            out = out + p(t, q, dq)
        return out

    def table(self, t) -> np.ndarray:
        t = np.asarray(t, dtype=float).reshape(-1)
        out = np.zeros((t.size, self.n))
        for p in self.parts:
            out = out + p.table(t)
        return out
