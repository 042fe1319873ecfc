"""The controller's cycle without ROS: :class:`ControlLoop` maps a state by joint name, checks it,
times it, runs the law, the smooth start and the virtual disturbance, and lays out the internals.
The controller node, the offline runner and the bench drive this one object (docs/architecture.md).
"""
from __future__ import annotations

import array
from typing import Any, Callable, Mapping
import numpy as np
from adbsmc_ros.core import compiled as _compiled
from adbsmc_ros.core.smooth_start import PANDA_TAU_MAX
from adbsmc_ros.core.timebase import time_of_stamp


class StateRejected(Exception):
    """A state that gets no command; ``kind`` is ``invalid``, ``stale`` or ``duplicate``."""

    def __init__(self, kind: str, why: str):
        super().__init__(why)
        self.kind = kind


def internals_labels(n: int, diag: Mapping[str, Any]) -> tuple[list[str], list[tuple[str, int | None]]]:
    """Labels of the internals message and the (key, size or None for a scalar) segments, in order."""
    segments: list[tuple[str, int | None]] = [("tau", n), ("tau_law", n), ("tau_virtual", n)]
    for key, v in diag.items():
        a = np.asarray(v, dtype=float)
        segments.append((key, None if a.ndim == 0 else int(a.size)))
    labels = []
    for key, size in segments:
        labels += [key] if size is None else [f"{key}[{i}]" for i in range(size)]
    return labels, segments


class ControlLoop:
    """Everything the node does per state, without ROS: name mapping, checks, time, law, smooth start.

    ``answer(names, t_ns, position, velocity, now_ns=None) -> (tau, ref, internals)`` or raises
    :class:`StateRejected`. ``tau`` [N·m] is what goes out; ``internals`` a flat float array laid out
    as :attr:`labels`; :attr:`diag` the law's diagnostics dict of that answer (the controller's own
    buffers, ``{}`` when the law failed). Counters: ``answered``, ``law_failures``, ``rejected``,
    ``smooth.state``.
    """

    def __init__(self, controller, reference: Callable[[float], Any], joint_names, control_dt: float,
                 smooth_start_rate: float = 900.0, max_state_age: float = 0.0, tau_max=PANDA_TAU_MAX):
        from adbsmc_ros.core.smooth_start import SmoothStart

        self.controller = controller
        self.reference = reference
        self.joint_names = tuple(joint_names)
        self.n = len(self.joint_names)
        self.control_dt = float(control_dt)
        self.max_age_ns = int(round(max_state_age * 1e9))
        self.smooth = SmoothStart(self.n, self.control_dt, smooth_start_rate, tau_max=tau_max)
        self.start_error = 0.0  # max |q − q_d(0)| of the first state [rad]
        self.tau_virtual = np.zeros(self.n)
        self.t0_ns: int | None = None
        self.last_ns: int | None = None
        self._names: list[str] | None = None
        self._idx: np.ndarray | None = None
        self.labels: list[str] | None = None
        self.segments: list[tuple[str, int | None]] | None = None
        self.internals: np.ndarray | None = None
        self.diag: Mapping[str, Any] = {}
        self.answered = 0
        self.law_failures = 0
        self.rejected = {"invalid": 0, "stale": 0, "duplicate": 0}
        self._qdq = np.zeros((2, self.n))  # q, dq of the current state (the controller copies them)
        self._q, self._dq = self._qdq
        self._finite = np.zeros((2, self.n), dtype=bool)
        self._plan: list | None = None
        self._pack: tuple | None = None  # (diag keys, segment widths) for the kernel's layout
        # the compiled path (docs/speed.md): the state gathered and the internals laid out by kernels
        self._kern = _compiled.load("adbsmc_ros.core._kernels")
        self.compiled = self._kern is not None

    def set_virtual_disturbance(self, values) -> None:
        """Joint torques [N·m] (joint_names order) added to the law's output; empty clears."""
        a = np.asarray(values, dtype=float).reshape(-1)
        if a.size == 0:
            self.tau_virtual[:] = 0.0
            return
        if a.size != self.n:  # the size only: an absurd message must not become an absurd log line
            raise ValueError(f"virtual disturbance needs {self.n} values, got {a.size}")
        if not np.all(np.isfinite(a)):
            raise ValueError(f"virtual disturbance needs finite values, got {a.tolist()}")
        self.tau_virtual[:] = a

    def _index(self, names) -> np.ndarray:
        if names == self._names and self._idx is not None:
            return self._idx
        pos = {nm: i for i, nm in enumerate(names)}
        missing = [nm for nm in self.joint_names if nm not in pos]
        if missing:
            raise StateRejected("invalid", f"state without joint(s) {missing} (has {list(names)}); "
                                           f"check the joint_names parameter")
        if len(pos) != len(names):
            raise StateRejected("invalid", f"state repeats joint names {list(names)}")
        self._names = names if isinstance(names, tuple) else list(names)  # (a tuple compares to a tuple)
        self._idx = np.array([pos[nm] for nm in self.joint_names], dtype=np.intp)
        return self._idx

    def check(self, names, t_ns: int, position, velocity, now_ns: int | None = None):
        """(q, dq) of a valid, fresh state, else :class:`StateRejected`."""
        m = len(names)
        if len(position) != m or len(velocity) != m:
            raise StateRejected("invalid", f"state with {m} names, {len(position)} positions and "
                                           f"{len(velocity)} velocities")
        idx = self._idx if names == self._names and self._idx is not None else self._index(names)
        q, dq = self._q, self._dq
        # a message's arrays are array.array('d') (rclpy) or float64 views on received CDR bytes (cdr.py, at
        # offset 4 mod 8): read in place by the kernel; anything else by numpy (np.frombuffer for array.array)
        finite = -1 if self._kern is None else self._kern.gather(position, velocity, idx, self._qdq)
        if finite < 0:  # (an array.array of another type than 'd' is converted, not reinterpreted)
            np.take(np.frombuffer(position, dtype=float) if isinstance(position, array.array)
                    and position.typecode == "d" else np.asarray(position, dtype=float), idx, out=q)
            np.take(np.frombuffer(velocity, dtype=float) if isinstance(velocity, array.array)
                    and velocity.typecode == "d" else np.asarray(velocity, dtype=float), idx, out=dq)
            finite = np.isfinite(self._qdq, out=self._finite).all()
        if not finite:
            raise StateRejected("invalid", f"non-finite state q={q.tolist()} dq={dq.tolist()}")
        if self.last_ns is not None:
            if t_ns == self.last_ns:
                raise StateRejected("duplicate", "state already answered")
            if t_ns < self.last_ns:
                raise StateRejected("stale", f"state stamped {t_ns * 1e-9:.6f} s is older than the last one "
                                             f"answered ({self.last_ns * 1e-9:.6f} s)")
        if self.max_age_ns > 0 and now_ns is not None and now_ns - t_ns > self.max_age_ns:
            raise StateRejected("stale", f"state is {(now_ns - t_ns) * 1e-9:.3f} s old (max_state_age "
                                         f"{self.max_age_ns * 1e-9:g} s; use_sim_time set right?)")
        return q, dq

    def answer(self, names, t_ns: int, position, velocity, now_ns: int | None = None):
        try:
            q, dq = self.check(names, t_ns, position, velocity, now_ns)
        except StateRejected as exc:
            self.rejected[exc.kind] += 1
            raise
        first = self.t0_ns is None
        t = 0.0 if first else time_of_stamp(t_ns, self.t0_ns)
        if first:
            self.controller.reset(0.0, q, dq)
        ref = self.reference(t)
        if first:
            self.start_error = float(np.abs(q - ref.q_d).max())
        try:
            tau_law, diag = self.controller.step(t, q, dq, ref)
        except (FloatingPointError, ValueError, np.linalg.LinAlgError):  # a failing law: ramp towards 0
            tau_law, diag = None, {}
            self.law_failures += 1
        tau = self.smooth.ramp_down() if tau_law is None else self.smooth.filter(tau_law + self.tau_virtual)[0]
        if self.controller.state.G_last is not None:
            # the observer integrates with the controller's share of what was sent (the virtual
            # disturbance stays unknown to it, like a real one)
            self.controller.set_applied_torque(tau - self.tau_virtual)
        if first:
            self.t0_ns = t_ns
            self.labels, self.segments = internals_labels(self.n, diag)
            self.internals = np.zeros(len(self.labels))
        self.last_ns = t_ns
        self.diag = diag
        self._fill_internals(tau, tau_law, diag)
        self.answered += 1
        return tau, ref, self.internals

    def _fill_internals(self, tau, tau_law, diag) -> None:
        """``internals`` laid out as ``segments``: a missing value or one of the wrong size is NaN."""
        out = self.internals
        if self._plan is None:  # views into ``internals``, one per segment, built once
            plan, i = [], 0
            for key, size in self.segments:
                width = 1 if size is None else size
                plan.append((key, width, out[i:i + width]))
                i += width
            self._plan = plan
            keys = tuple(key for key, _, _ in plan[3:])
            # (a diagnostics key named like a head segment is laid out by name below: the numpy path's)
            if self._kern is not None and not {"tau", "tau_law", "tau_virtual"} & set(keys):
                self._pack = keys, tuple(width for _, width, _ in plan)
        if self._pack is not None and self._kern.pack(out, (tau, tau_law, self.tau_virtual), diag, *self._pack):
            return
        for key, width, view in self._plan:
            if key == "tau":
                v = tau
            elif key == "tau_law":
                v = tau_law
            elif key == "tau_virtual":
                v = self.tau_virtual
            else:
                v = diag.get(key)
            if v is None:
                view[:] = np.nan
            elif width == 1 and isinstance(v, float):
                view[0] = v
            else:
                a = np.asarray(v, dtype=float).reshape(-1)
                view[:] = a if a.size == width else np.nan
