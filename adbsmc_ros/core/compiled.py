"""The compiled path's switch: C kernels (built by ``pip install``) beside the numpy reference.

:func:`enabled` says whether objects built now take the compiled path: on when the extension modules
were built (``adbsmc_ros.core._kernels``, ``adbsmc_ros.fci._fci_kernels``, ``sim_bridge._plant_kernels``,
``adbsmc_ros.offline._loop_kernels``; setup.py) and the environment variable ``ADBSMC_COMPILED`` is
not ``0``. :func:`set_enabled` changes it for objects built afterwards (tests build both paths). Every
object chooses its path once, at construction, and keeps its numpy code as the reference the compiled
one is tested against (test/unit/core/test_compiled.py). :func:`load` imports one extension module, or returns
None when it is off or missing. docs/speed.md, "The compiled path".

A kernel's constants travel as one float64 vector that its C reads as a struct (``adbsmc_ros/core/csrc/
kconsts.h``): the Python side names them in a (name, length) table per kernel — a length is an int, or
``"n"`` / ``"2n"`` (per joint) — and :func:`pack` lays the values out by it; :func:`layout` is the
table's (name, offset, size) for n joints, which test/unit/core/test_kernel_layout.py holds to the C struct's own
(the extension's ``_layout``).
"""
from __future__ import annotations

import importlib
import os

import numpy as np

__all__ = ["ENV", "enabled", "set_enabled", "load", "why_not", "pack", "layout"]

ENV = "ADBSMC_COMPILED"

_env_on = os.environ.get(ENV, "1").strip() != "0"
_forced: bool | None = None  # set_enabled()
_modules: dict[str, object] = {}
_missing: dict[str, str] = {}


def _import(name: str):
    if name in _modules:
        return _modules[name]
    if name in _missing:
        return None
    try:
        mod = importlib.import_module(name)
    except ImportError as exc:  # not built (no compiler when installed): the numpy path
        _missing[name] = str(exc)
        return None
    _modules[name] = mod
    return mod


def enabled(module: str = "adbsmc_ros.core._kernels") -> bool:
    """Objects built now take the compiled path (``module``: the extension they need is importable)."""
    on = _env_on if _forced is None else _forced
    return on and _import(module) is not None


def load(module: str):
    """The extension module when the compiled path is on and it is built, else None."""
    return _import(module) if enabled(module) else None


def why_not(module: str = "adbsmc_ros.core._kernels") -> str:
    """Why the compiled path is off ('' when it is on)."""
    if enabled(module):
        return ""
    if not (_env_on if _forced is None else _forced):
        return f"{ENV}=0" if _forced is None else "set_enabled(False)"
    return f"{module} is not built ({_missing.get(module, '?')})"


def set_enabled(flag: bool | None) -> bool:
    """Compiled path on or off for objects built from now on (None: back to ``ADBSMC_COMPILED``);
    returns the previous setting."""
    global _forced
    before = _env_on if _forced is None else _forced
    _forced = None if flag is None else bool(flag)
    return before


def _length(spec, n: int) -> int:
    """A table's length: an int, or "n" / "kn" values per joint."""
    if isinstance(spec, str):
        if not spec.endswith("n"):
            raise ValueError(f"a constants length is an int or 'n', '2n', ..., got {spec!r}")
        return int(spec[:-1] or 1) * n
    return int(spec)


def layout(table, n: int) -> tuple[tuple[str, int, int], ...]:
    """``table``'s (name, offset, size) rows for ``n`` joints (the C struct's, test/unit/core/test_kernel_layout.py)."""
    rows, off = [], 0
    for name, spec in table:
        size = _length(spec, n)
        rows.append((name, off, size))
        off += size
    return tuple(rows)


def pack(table, n: int, **values) -> np.ndarray:
    """The constants vector of a kernel: ``values[name]`` for each (name, length) of ``table`` in order, each
    exactly its length (a number for a length of 1), as float64 (the values as given, bit for bit)."""
    missing, extra = [nm for nm, _ in table if nm not in values], set(values) - {nm for nm, _ in table}
    if missing or extra:
        raise ValueError(f"constants: missing {missing}, unknown {sorted(extra)}")
    parts = []
    for name, _off, size in layout(table, n):
        v = np.asarray(values[name], dtype=float).reshape(-1)
        if v.size != size:
            raise ValueError(f"constants: {name!r} has {v.size} values, its table says {size}")
        parts.append(v)
    return np.concatenate(parts)
