"""The named disturbance scenarios of ``config/scenarios.yaml``: ``random``, ``joint_step``, ``impact``, ``w_q``.

:func:`load_scenario` validates a section (unknown names, sizes, values raise
:class:`~adbsmc_ros.core.params.ParameterError` naming them) and returns a :class:`Scenario`:
``joint_torque(t, q, dq)`` [N·m] and ``wrench(t)`` → ``(body, force [N], torque [N·m])`` or None,
sampled at the control instants and held over the period; ``reset()`` restarts the seeded generator,
so two runs see identical disturbances. The injector node and the offline runner both use it
(through :class:`~adbsmc_ros.core.injection.Injection`). The scenarios: docs/panda_experiments.md.
"""
from __future__ import annotations

import math

import numpy as np

from adbsmc_ros.core.disturbances import PaperW, RandomTorque
from adbsmc_ros.core.params import (
    Param,
    ParameterError,
    Params,
    Schema,
    config_path,
    load_param_file,
    split_prefix,
)
from adbsmc_ros.core.franka_limits import FRANKA_N_JOINTS

__all__ = ["SCENARIOS", "SCENARIO_SCHEMAS", "Scenario", "load_scenario"]

N = FRANKA_N_JOINTS
SCENARIOS = ("random", "joint_step", "impact", "w_q")

_COMMON = (
    Param("duration", float, 8.0, "s", "default run length", lo=0.0, hi=3600.0, lo_open=True),
    Param("settle_from", float, 1.0, "s", "start of the settled-metrics window", lo=0.0),
    Param("seed", int, 1, "", "seed of the random torque", lo=0, hi=2**31 - 1),
    Param("random_std", float, [0.5, 0.5, 0.5, 0.5, 0.1, 0.1, 0.1], "N·m", "std of the band-limited random torque",
          lo=0.0, hi=100.0, size=N),
    Param("random_bandwidth", float, 5.0, "Hz", "cut-off of the random torque", lo=0.0, hi=500.0, lo_open=True),
    Param("sample_dt", float, 0.001, "s", "sampling period of the disturbance (= control_dt)", lo=1e-5, hi=0.1),
)
SCENARIO_SCHEMAS: dict[str, Schema] = {
    "random": Schema("scenario.random", _COMMON),
    "joint_step": Schema("scenario.joint_step", _COMMON + (
        Param("step_torque", float, [2.0, 2.0, 0.0, 0.0, 0.0, 0.0, 0.0], "N·m", "joint torque step", lo=-87.0, hi=87.0,
              size=N),
        Param("step_t_on", float, 3.1, "s", "when the step starts", lo=0.0),
    )),
    "impact": Schema("scenario.impact", _COMMON + (
        Param("impact_body", str, "panda_hand", "", "body the force acts on (at its frame origin)"),
        Param("impact_force", float, 10.0, "N", "peak force of the half-sine pulse", lo=0.0, hi=1000.0),
        Param("impact_direction", float, [1.0, 1.0, 0.0], "", "force direction, world frame (normalised)", size=3),
        Param("impact_t_on", float, 3.1, "s", "start of the pulse", lo=0.0),
        Param("impact_duration", float, 0.05, "s", "length of the half-sine pulse", lo=0.0, hi=10.0, lo_open=True),
    )),
    "w_q": Schema("scenario.w_q", _COMMON + (
        Param("w_scale", float, 0.1, "", "scale of the paper's w(q) (1 = as printed: 2g per term)", lo=0.0, hi=10.0),
        Param("w_g", float, 9.81, "m/s²", "g in w(q)", lo=0.0),
    )),
}


def _check_name(name: str) -> None:
    if name not in SCENARIOS:
        raise ParameterError(f"unknown scenario {name!r}; allowed: {', '.join(SCENARIOS)}")


class Scenario:
    """A named disturbance scenario (see the module docstring); build with :func:`load_scenario`."""

    def __init__(self, name: str, params: Params):
        _check_name(name)
        self.name = name
        self.params = params
        self.duration = float(params.duration)
        self.settle_from = float(params.settle_from)
        self.sample_dt = float(params.sample_dt)
        if name == "impact":
            d = np.asarray(params.impact_direction, dtype=float)
            norm = float(np.linalg.norm(d))
            if not norm > 0.0:
                raise ParameterError("parameter 'impact.impact_direction' must not be the zero vector")
            self._force_peak = params.impact_force * d / norm
            self._k_on = int(round(params.impact_t_on / self.sample_dt))
            self._pulse_len = params.impact_duration
        if name == "joint_step":
            self._step = np.asarray(params.step_torque, dtype=float)
            self._k_step = int(round(params.step_t_on / self.sample_dt))
        if name == "w_q":
            self._w = PaperW(g=params.w_g, scale=params.w_scale)
        self._zero3 = np.zeros(3)
        self.reset()

    def reset(self) -> None:
        """A fresh random generator: the disturbance sequence starts over, identical for every run."""
        p = self.params
        self._random = RandomTorque(p.random_std, p.random_bandwidth, p.seed, self.sample_dt)

    def _k(self, t: float) -> int:
        return int(round(float(t) / self.sample_dt))

    def joint_torque(self, t: float, q=None, dq=None) -> np.ndarray:
        """Joint-space disturbance [N·m] (7) at the control instant t [s] (held over the period)."""
        tau = self._random(t)
        if self.name == "joint_step" and self._k(t) >= self._k_step:
            tau = tau + self._step
        elif self.name == "w_q":
            if q is None:
                raise ValueError("scenario 'w_q' needs the joint positions q")
            tau = tau.copy()
            tau[:2] += self._w(t, q)
        return tau

    def wrench(self, t: float):
        """``(body, force[3] N, torque[3] N·m)`` in the world frame at t [s], or ``None`` (no wrench)."""
        if self.name != "impact":
            return None
        x = (self._k(t) - self._k_on) * self.sample_dt / self._pulse_len
        if not 0.0 <= x < 1.0:
            return None
        return (self.params.impact_body, self._force_peak * math.sin(math.pi * x), self._zero3.copy())

    def describe(self) -> str:
        return f"{self.name}: " + ", ".join(f"{k}={v}" for k, v in self.params.to_plain().items())

    def __repr__(self) -> str:
        return f"Scenario({self.describe()})"


def load_scenario(name: str, path: str | None = None, overrides: dict | None = None) -> Scenario:
    """Scenario ``name`` from ``path`` (default ``config/scenarios.yaml``), with flat ``overrides``
    (names without the scenario prefix, e.g. ``{"duration": 3.0}``)."""
    _check_name(name)
    flat = load_param_file(config_path(path or "scenarios"))
    unknown = sorted({k.split(".", 1)[0] for k in flat} - set(SCENARIOS))
    if unknown:
        raise ParameterError(f"unknown scenario section(s) {unknown} in {path or 'scenarios.yaml'}; "
                             f"allowed: {', '.join(SCENARIOS)}")
    values = split_prefix(flat, name)
    values.update(dict(overrides or {}))
    params = SCENARIO_SCHEMAS[name].resolve(values, n_joints=N, prefix=name + ".")
    return Scenario(name, params)


# -- the controller setup ------------------------------------------------------------------------


