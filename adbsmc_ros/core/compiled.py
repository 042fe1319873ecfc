"""The compiled path's switch: C kernels (built by ``pip install``) beside the numpy reference.

:func:`enabled` says whether objects built now take the compiled path: on when the extension modules
were built (``adbsmc_ros.core._kernels``, ``adbsmc_ros.fci._fci_kernels``, ``sim_bridge._plant_kernels``,
``adbsmc_ros.experiments._loop_kernels``; setup.py) and the environment variable ``ADBSMC_COMPILED`` is
not ``0``. :func:`set_enabled` changes it for objects built afterwards (tests build both paths). Every
object chooses its path once, at construction, and keeps its numpy code as the reference the compiled
one is tested against (test/unit/core/test_compiled.py). :func:`load` imports one extension module, or returns
None when it is off or missing. docs/speed.md, "The compiled path".
"""
from __future__ import annotations

import importlib
import os

__all__ = ["ENV", "enabled", "set_enabled", "load", "why_not"]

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
