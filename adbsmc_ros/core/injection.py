"""The disturbance injector's cycle without ROS: a named scenario evaluated per state
(:class:`Injection`); the node publishes what it returns. docs/ros_graph.md.
"""
from __future__ import annotations

import numpy as np
from adbsmc_ros.core import compiled as _compiled
from adbsmc_ros.core.timebase import time_of_stamp


class Injection:
    """The scenario evaluated per state, without ROS: ``answer(names, t_ns, q_all, dq_all)``.

    Returns ``(tau_ext (7,), wrench or None, q)`` (q: the state's positions in ``joint_names`` order);
    the node publishes the first two. Raises ``ValueError`` for an
    invalid state. ``joint_space(tau_ext, wrench, q)`` is ``tau_ext + Jᵀ w`` (target controller).
    """

    def __init__(self, scenario, joint_names, model=None):
        self.scenario = scenario
        self.joint_names = tuple(joint_names)
        self.model = model
        self.t0_ns = None
        self._names = None
        self._idx = None
        self._kern = _compiled.load("adbsmc_ros.core._kernels")  # the state gathered by a kernel (docs/speed.md)
        self.compiled = self._kern is not None
        scenario.reset()

    def _index(self, names):
        if names == self._names:
            return self._idx
        pos = {nm: i for i, nm in enumerate(names)}
        missing = [nm for nm in self.joint_names if nm not in pos]
        if missing:
            raise ValueError(f"state without joint(s) {missing} (has {list(names)}); check the joint_names parameter")
        if len(pos) != len(names):  # which of the repeated joint's values is meant is unknown
            raise ValueError(f"state repeats joint names {list(names)}")
        # (kept as given when a tuple: a tuple compares equal to a tuple only)
        self._names = names if isinstance(names, tuple) else list(names)
        self._idx = np.array([pos[nm] for nm in self.joint_names], dtype=np.intp)
        return self._idx

    def check(self, names, position, velocity):
        """(q, dq) in ``joint_names`` order of a valid state, else ``ValueError`` (sizes, names, non-finite)."""
        if len(position) != len(names) or len(velocity) != len(names):
            raise ValueError(f"state with {len(names)} names, {len(position)} positions, {len(velocity)} velocities")
        idx = self._index(names)
        if self._kern is not None:  # into a new (2, n) block: q and dq are the caller's to keep
            qdq = np.empty((2, len(idx)))
            finite = self._kern.gather(position, velocity, idx, qdq)
            if finite >= 0:
                if not finite:
                    raise ValueError("non-finite state")
                return qdq[0], qdq[1]
        q = np.asarray(position, float)[idx]
        dq = np.asarray(velocity, float)[idx]
        if not (np.all(np.isfinite(q)) and np.all(np.isfinite(dq))):
            raise ValueError("non-finite state")
        return q, dq

    def answer(self, names, t_ns: int, position, velocity):
        q, dq = self.check(names, position, velocity)
        if self.t0_ns is None:
            self.t0_ns = t_ns
        t = time_of_stamp(t_ns, self.t0_ns)
        tau = np.asarray(self.scenario.joint_torque(t, q, dq), dtype=float)
        return tau, self.scenario.wrench(t), q

    def joint_space(self, tau, wrench, q):
        if wrench is None:
            return tau
        body, force, torque = wrench
        J = self.model.frame_jacobian(body, q)
        return tau + J.T @ np.concatenate([np.asarray(force, float), np.asarray(torque, float)])
