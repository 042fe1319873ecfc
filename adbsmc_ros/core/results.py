"""One typed object for a run's time series: what metrics, plots, bags and reports share.

Arrays are (samples, joints) unless stated; units SI (s, rad, rad/s, N·m).
``internals`` holds controller internals by name (e.g. ``s`` (N, n), ``h_hat`` (N,), ``K_hat`` (N, 3),
``xi_hat`` (N, n)); ``xi`` is the true disturbance torque on the joints when it is known (sim).
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field

import numpy as np

from adbsmc_ros.core import compiled as _compiled
from adbsmc_ros.core.metrics import run_metrics

__all__ = ["RunResult", "InternalsRecorder", "save_metrics", "load_metrics"]


class InternalsRecorder:
    """A controller's diagnostics dict, step by step, into preallocated (N, …) arrays.

    ``add(k, diag)`` copies the values of step k (the dict's arrays are the controller's own buffers,
    rewritten by its next step); :meth:`arrays` returns the names recorded at all N steps (a step whose
    law failed has no diagnostics, and drops the names it lacks, as a list that came out short would).

    While every dict has the first one's keys, each a float or a float64 vector of the first one's size,
    a kernel lays a step out as one row of an (N, L) block (the compiled path, docs/speed.md); the first
    dict that does not splits the block into the per-name arrays, which take it from there."""

    def __init__(self, N: int):
        self.N = int(N)
        self._arrays: dict[str, np.ndarray] = {}
        self._counts: dict[str, int] = {}
        self._kern = _compiled.load("adbsmc_ros.core._kernels")
        self._block: np.ndarray | None = None  # the kernel's (N, L) rows, and their layout
        self._layout: tuple | None = None      # (keys, widths: 0 for a float)
        self._block_count = 0

    def add(self, k: int, diag) -> None:
        if self._block is not None:
            if self._kern.put_diag(self._block, k, diag, *self._layout):
                self._block_count += 1
                return
            self._split()
        elif self._kern is not None and not self._arrays and self._start_block(diag):
            if self._kern.put_diag(self._block, k, diag, *self._layout):
                self._block_count += 1
                return
            self._split()  # (a k outside [0, N): numpy's indexing decides)
        arrays, counts = self._arrays, self._counts
        for name, v in diag.items():
            a = arrays.get(name)
            if a is None:
                a = arrays[name] = np.empty((self.N, *np.shape(v)))
                counts[name] = 0
            a[k] = v
            counts[name] += 1

    def _start_block(self, diag) -> bool:
        """The block for this dict's layout when every value is a float or a float64 vector."""
        if not isinstance(diag, dict) or not diag:
            return False
        widths = []
        for v in diag.values():
            if isinstance(v, float):
                widths.append(0)
            elif (isinstance(v, np.ndarray) and v.dtype == np.float64 and v.ndim == 1 and v.size
                  and v.flags.c_contiguous):
                widths.append(int(v.size))
            else:
                return False
        self._layout = (tuple(diag), tuple(widths))
        self._block = np.empty((self.N, sum(max(w, 1) for w in widths)))
        return True

    def _names_in_block(self):
        off = 0
        for name, w in zip(*self._layout):
            yield name, off, w
            off += max(w, 1)

    def _split(self) -> None:
        """From the block to per-name arrays (the steps recorded so far carry every name of the layout)."""
        for name, off, w in self._names_in_block():
            a = self._block[:, off] if w == 0 else self._block[:, off:off + w]
            self._arrays[name] = np.array(a)  # (N,) or (N, w), contiguous
            self._counts[name] = self._block_count
        self._block = self._layout = None

    def arrays(self) -> dict[str, np.ndarray]:
        if self._block is not None:
            if self._block_count != self.N:
                return {}
            return {name: np.array(self._block[:, off] if w == 0 else self._block[:, off:off + w])
                    for name, off, w in self._names_in_block()}
        return {name: a for name, a in self._arrays.items() if self._counts[name] == self.N}


@dataclass
class RunResult:
    controller: str
    scenario: str
    joint_names: tuple[str, ...]
    t: np.ndarray
    q: np.ndarray
    dq: np.ndarray
    q_d: np.ndarray
    dq_d: np.ndarray
    tau: np.ndarray
    xi: np.ndarray | None = None
    internals: dict[str, np.ndarray] = field(default_factory=dict)
    info: dict = field(default_factory=dict)

    @property
    def e(self) -> np.ndarray:
        return self.q - self.q_d

    def metrics(self, settle_from: float, joints=None) -> dict:
        return run_metrics(self.t, self.q, self.q_d, self.joint_names, self.controller, self.scenario, settle_from, joints)

    def save_npz(self, path: str) -> None:
        arrays = {k: getattr(self, k) for k in ("t", "q", "dq", "q_d", "dq_d", "tau")}
        if self.xi is not None:
            arrays["xi"] = self.xi
        for k, v in self.internals.items():
            arrays["internal__" + k] = v
        meta = {"controller": self.controller, "scenario": self.scenario, "joint_names": list(self.joint_names), "info": self.info}
        np.savez_compressed(path, __meta__=np.array(json.dumps(meta)), **arrays)

    @classmethod
    def load_npz(cls, path: str) -> "RunResult":
        with np.load(path, allow_pickle=False) as z:
            meta = json.loads(str(z["__meta__"]))
            internals = {k[len("internal__"):]: z[k] for k in z.files if k.startswith("internal__")}
            return cls(meta["controller"], meta["scenario"], tuple(meta["joint_names"]), z["t"], z["q"], z["dq"],
                       z["q_d"], z["dq_d"], z["tau"], z["xi"] if "xi" in z.files else None, internals, meta.get("info", {}))


def save_metrics(path: str, runs: list[dict]) -> None:
    with open(path, "w", encoding="utf-8") as fh:
        json.dump(runs, fh, indent=2)
        fh.write("\n")


def load_metrics(path: str) -> list[dict]:
    with open(path, encoding="utf-8") as fh:
        return json.load(fh)
