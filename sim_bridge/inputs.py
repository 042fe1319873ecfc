"""Checks of the bridge's disturbance inputs, as plain functions (no ROS): what is accepted, what is
rejected, and a bounded memory of the warnings already given.

* joint disturbance (``~/disturbance_torque``): 7 finite values, each |τ| ≤ ``torque_max`` [N·m]
  (default 1000: far above any physical joint disturbance of a Panda, below what makes MuJoCo
  diverge in one step); an empty array clears it;
* wrench (``~/disturbance_wrench``): finite force and moment, |F| ≤ ``force_max`` [N] and
  |M| ≤ ``moment_max`` [N·m] (Euclidean norms), on a body of the model;
* :class:`WarnOnce` remembers at most ``capacity`` keys it warned about (unknown body names come
  from the network: the set must not grow without bound); past that, every further new key is
  reported through the throttled path instead.
"""
from __future__ import annotations

import numpy as np

from adbsmc_ros.core import compiled as _compiled

__all__ = ["InputRejected", "check_disturbance_torque", "check_wrench", "WarnOnce"]


class InputRejected(ValueError):
    """A disturbance message the bridge ignores; the message says why (short: sizes, not contents)."""


def check_disturbance_torque(values, n: int = 7, torque_max: float = 1000.0) -> np.ndarray | None:
    """The joint disturbance [N·m] to apply, ``None`` for an empty array (clear), else :class:`InputRejected`."""
    a = np.asarray(values, dtype=float).reshape(-1)
    if a.size == 0:
        return None
    if a.size != n:
        raise InputRejected(f"disturbance torque needs {n} values, got {a.size}")
    kern = _compiled.load("sim_bridge._plant_kernels")
    # the kernel reads C-contiguous float64 at any alignment (a view on received CDR bytes: offset 4 mod 8);
    # a strided view takes the numpy path (the same value)
    big = kern.absmax(a) if kern is not None and a.flags.c_contiguous else float(np.abs(a).max())  # NaN if a NaN
    if not big <= torque_max:  # non-finite (said first) or too large
        if not np.all(np.isfinite(a)):
            raise InputRejected(f"disturbance torque with non-finite values {a.tolist()}")
        raise InputRejected(f"disturbance torque of {big:g} N·m exceeds disturbance_torque_max = {torque_max:g} N·m")
    return a.copy()


def check_wrench(body: str, force, torque, bodies, force_max: float = 1e4, moment_max: float = 1e3):
    """``(body, force[3], moment[3])`` to apply, ``None`` for an all-zero wrench (clear), else
    :class:`InputRejected`. ``bodies``: the model's body names."""
    f = np.asarray(force, dtype=float).reshape(-1)
    m = np.asarray(torque, dtype=float).reshape(-1)
    if f.size != 3 or m.size != 3:
        raise InputRejected(f"wrench needs 3 force and 3 moment values, got {f.size} and {m.size}")
    if not (np.all(np.isfinite(f)) and np.all(np.isfinite(m))):
        raise InputRejected("disturbance wrench with non-finite values")
    if body not in bodies:
        raise InputRejected(f"disturbance wrench on unknown body {body[:64]!r}")
    fn, mn = float(np.linalg.norm(f)), float(np.linalg.norm(m))
    if fn > force_max:
        raise InputRejected(f"disturbance force of {fn:g} N exceeds disturbance_force_max = {force_max:g} N")
    if mn > moment_max:
        raise InputRejected(f"disturbance moment of {mn:g} N·m exceeds disturbance_moment_max = {moment_max:g} N·m")
    if fn == 0.0 and mn == 0.0:
        return None
    return body, f.copy(), m.copy()


class WarnOnce:
    """Remember up to ``capacity`` keys already warned about. ``first(key)`` is True the first time a
    key is seen while there is room; once full, it is False (use the throttled warning)."""

    def __init__(self, capacity: int = 16):
        if not (isinstance(capacity, int) and capacity >= 0):
            raise ValueError(f"capacity must be an int >= 0, got {capacity!r}")
        self.capacity = capacity
        self.seen: set[str] = set()
        self.overflow = 0  # new keys not remembered because the set was full

    def first(self, key: str) -> bool:
        if key in self.seen:
            return False
        if len(self.seen) >= self.capacity:
            self.overflow += 1
            return False
        self.seen.add(key)
        return True

    def __len__(self) -> int:
        return len(self.seen)
