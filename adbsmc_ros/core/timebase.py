"""Time as the graph sees it: control step k ↔ ROS stamp (sec, nanosec) ↔ controller time [s].

The offline runner and the nodes convert through these same functions, so a lockstep graph run and
an offline run feed the controller bit-identical times (docs/architecture.md).
"""
from __future__ import annotations

_NS = 1_000_000_000


def time_to_stamp(k: int, control_dt: float) -> tuple[int, int]:
    """(sec, nanosec) of control step k, as the bridge stamps it: t_ns = k · round(control_dt · 1e9)."""
    t_ns = int(k) * int(round(control_dt * 1e9))
    return t_ns // _NS, t_ns % _NS


def stamp_to_time(sec: int, nanosec: int) -> float:
    """The float time [s] of a ROS stamp: ``sec + nanosec * 1e-9`` (the controller node uses this)."""
    return float(sec) + float(nanosec) * 1e-9


def sim_time(k: int, control_dt: float) -> float:
    """t_k [s] through the (sec, nanosec) split of a ROS stamp, so graph and offline runs agree bit for bit."""
    return stamp_to_time(*time_to_stamp(k, control_dt))


def sim_times(n: int, control_dt: float):
    """t_0 … t_(n−1) [s] as an array: :func:`sim_time` of every k, bit for bit (the same integer split and
    float operations, element-wise)."""
    import numpy as np

    t_ns = np.arange(int(n), dtype=np.int64) * np.int64(int(round(control_dt * 1e9)))
    return (t_ns // _NS).astype(float) + (t_ns % _NS).astype(float) * 1e-9


def time_of_stamp(t_ns: int, t0_ns: int) -> float:
    """Controller time [s] of a state stamped ``t_ns`` when the first state was stamped ``t0_ns``.

    The integer difference is split into (sec, nanosec) and converted as ``sec + nanosec·1e-9``,
    exactly as :func:`adbsmc_ros.offline.panda.sim_time` converts k·control_dt: in sim
    (first stamp 0) both runners feed the controller bit-identical times.
    """
    d = int(t_ns) - int(t0_ns)
    return float(d // 1_000_000_000) + float(d % 1_000_000_000) * 1e-9
