"""Typed, validated parameters in the ROS 2 parameter-file layout.

Every component declares its parameters once, as a :class:`Schema` of :class:`Param` (type, default,
unit, valid range, size). Values come from ``config/*.yaml`` files written in the ROS 2 layout::

    /**:                      # or a node name
      ros__parameters:
        controller: adbsmc
        adbsmc:               # nested keys are ROS 2 dotted names: adbsmc.alpha
          alpha: [18.0, 20.0]

and are validated on load: an unknown name, a wrong type, a wrong vector length or a value outside
its range raises :class:`ParameterError` naming the parameter and what is allowed. The same schema
serves the rclpy nodes (``declare_parameter`` with a descriptor) and the offline runners.
"""
from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any, Iterable, Mapping

import numpy as np
import yaml

__all__ = [
    "ParameterError",
    "Param",
    "Schema",
    "Params",
    "load_param_file",
    "flatten",
    "config_dir",
    "config_path",
]

PER_JOINT = "n"  # size marker: one value per joint


class ParameterError(ValueError):
    """A parameter is unknown, of the wrong type or size, or outside its allowed range."""


@dataclass(frozen=True)
class Param:
    """One parameter: name, type, default, unit, range and size.

    ``kind`` is ``float``, ``int``, ``bool`` or ``str``. ``size`` is ``None`` for a scalar, an int
    for a fixed-length vector, or ``"n"`` for one value per joint (checked against the joint count
    given to :meth:`Schema.resolve`). ``lo``/``hi`` bound every element; ``lo_open``/``hi_open``
    make the bound strict. ``choices`` restricts a string.
    """

    name: str
    kind: type
    default: Any
    unit: str = ""
    description: str = ""
    lo: float | None = None
    hi: float | None = None
    lo_open: bool = False
    hi_open: bool = False
    size: int | str | None = None
    choices: tuple[str, ...] | None = None

    def range_text(self) -> str:
        if self.choices is not None:
            return "one of " + ", ".join(repr(c) for c in self.choices)
        if self.kind is bool:
            return "true / false"
        if self.kind is str:
            return "any string" if self.size is None else ("strings, one per joint" if self.size == PER_JOINT else f"{self.size} strings")
        lo = "-inf" if self.lo is None else repr(self.lo)
        hi = "inf" if self.hi is None else repr(self.hi)
        left = "(" if (self.lo_open or self.lo is None) else "["
        right = ")" if (self.hi_open or self.hi is None) else "]"
        text = f"{left}{lo}, {hi}{right}"
        if self.size is not None:
            count = "one per joint" if self.size == PER_JOINT else f"{self.size} values"
            text = f"{count}, each in {text}"
        return text + (f" {self.unit}" if self.unit else "")

    # -- validation -------------------------------------------------------------------------
    def _element(self, value: Any, full: str) -> Any:
        kind = self.kind
        if kind is bool:
            if not isinstance(value, (bool, np.bool_)):
                raise ParameterError(f"parameter '{full}' must be a bool, got {value!r}")
            return bool(value)
        if kind is str:
            if not isinstance(value, str):
                raise ParameterError(f"parameter '{full}' must be a string, got {value!r}")
            if self.choices is not None and value not in self.choices:
                raise ParameterError(
                    f"parameter '{full}' = {value!r} is not allowed; allowed: {self.range_text()}"
                )
            return value
        if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, float, np.number)):
            raise ParameterError(f"parameter '{full}' must be a number, got {value!r}")
        if kind is int:
            if float(value) != int(value):
                raise ParameterError(f"parameter '{full}' must be an integer, got {value!r}")
            value = int(value)
        else:
            value = float(value)
        if not math.isfinite(value):
            raise ParameterError(f"parameter '{full}' must be finite, got {value!r}")
        bad_lo = self.lo is not None and (value <= self.lo if self.lo_open else value < self.lo)
        bad_hi = self.hi is not None and (value >= self.hi if self.hi_open else value > self.hi)
        if bad_lo or bad_hi:
            raise ParameterError(
                f"parameter '{full}' = {value!r} is out of range; allowed: {self.range_text()}"
            )
        return value

    def validate(self, value: Any, n_joints: int | None, prefix: str = "") -> Any:
        """Return the validated value (numpy array for vectors) or raise ParameterError."""
        full = prefix + self.name
        if self.size is None:
            if isinstance(value, (list, tuple, np.ndarray)):
                raise ParameterError(f"parameter '{full}' must be a scalar, got {value!r}")
            return self._element(value, full)
        if not isinstance(value, (list, tuple, np.ndarray)):
            raise ParameterError(
                f"parameter '{full}' must be a list ({self.range_text()}), got {value!r}"
            )
        want = n_joints if self.size == PER_JOINT else self.size
        if want is not None and len(value) != want:
            raise ParameterError(
                f"parameter '{full}' must have {want} values ({self.range_text()}), got {len(value)}"
            )
        items = [self._element(v, f"{full}[{i}]") for i, v in enumerate(value)]
        if self.kind in (float, int):
            arr = np.array(items, dtype=float if self.kind is float else int)
            arr.setflags(write=False)
            return arr
        return tuple(items)


class Params(Mapping):
    """Validated parameter values, read-only, with attribute access (``p.alpha``)."""

    def __init__(self, values: Mapping[str, Any], schema_name: str = ""):
        self._values = MappingProxyType(dict(values))
        self._schema_name = schema_name

    def __getattr__(self, name: str) -> Any:
        try:
            return self._values[name]
        except KeyError:
            raise AttributeError(f"{self._schema_name or 'Params'} has no parameter '{name}'") from None

    def __getitem__(self, key: str) -> Any:
        return self._values[key]

    def __iter__(self):
        return iter(self._values)

    def __len__(self) -> int:
        return len(self._values)

    def replace(self, **changes: Any) -> "Params":
        values = dict(self._values)
        values.update(changes)
        return Params(values, self._schema_name)

    def to_plain(self) -> dict[str, Any]:
        """JSON/YAML-friendly copy (vectors as lists)."""
        out = {}
        for k, v in self._values.items():
            out[k] = v.tolist() if isinstance(v, np.ndarray) else (list(v) if isinstance(v, tuple) else v)
        return out

    def __repr__(self) -> str:
        return f"Params({self._schema_name}: {self.to_plain()})"


@dataclass(frozen=True)
class Schema:
    """A named set of parameters, declared once."""

    name: str
    params: tuple[Param, ...] = field(default_factory=tuple)

    def __post_init__(self):
        names = [p.name for p in self.params]
        dup = {n for n in names if names.count(n) > 1}
        if dup:
            raise ValueError(f"schema {self.name}: duplicate parameters {sorted(dup)}")

    def __getitem__(self, name: str) -> Param:
        for p in self.params:
            if p.name == name:
                return p
        raise KeyError(name)

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(p.name for p in self.params)

    def defaults(self, n_joints: int | None = None) -> Params:
        return self.resolve({}, n_joints=n_joints)

    def resolve(
        self,
        values: Mapping[str, Any] | None = None,
        n_joints: int | None = None,
        prefix: str = "",
        strict: bool = True,
    ) -> Params:
        """Validate ``values`` (flat names without ``prefix``) over the defaults.

        ``strict`` rejects names the schema does not declare. Per-joint defaults given as a scalar
        are broadcast to ``n_joints``.
        """
        values = dict(values or {})
        if strict:
            unknown = sorted(set(values) - set(self.names))
            if unknown:
                raise ParameterError(
                    f"unknown parameter(s) {', '.join(repr(prefix + u) for u in unknown)} for "
                    f"{self.name}; known: {', '.join(self.names)}"
                )
        out = {}
        for p in self.params:
            if p.name in values:
                raw = values[p.name]
            else:
                raw = p.default
                if p.size == PER_JOINT and not isinstance(raw, (list, tuple, np.ndarray)):
                    if n_joints is None:
                        raise ParameterError(f"parameter '{prefix}{p.name}' needs the joint count")
                    raw = [raw] * n_joints
                elif p.size == PER_JOINT and n_joints is not None and len(raw) != n_joints:
                    raise ParameterError(
                        f"parameter '{prefix}{p.name}' has a default for {len(raw)} joints and no "
                        f"value was given for {n_joints} joints; set it in the config"
                    )
            out[p.name] = p.validate(raw, n_joints, prefix)
        return Params(out, self.name)

    def describe(self) -> str:
        """A Markdown table of the parameters (for docs and --help)."""
        rows = ["| parameter | type | default | allowed | description |", "|---|---|---|---|---|"]
        for p in self.params:
            rows.append(
                f"| `{p.name}` | {p.kind.__name__}{'[]' if p.size is not None else ''} | "
                f"`{p.default!r}` | {p.range_text()} | {p.description} |"
            )
        return "\n".join(rows)


# -- ROS 2 parameter files ---------------------------------------------------------------------

def flatten(tree: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """Nested mapping -> ROS 2 dotted names (``{'a': {'b': 1}}`` -> ``{'a.b': 1}``)."""
    out: dict[str, Any] = {}
    for key, value in tree.items():
        if not isinstance(key, str):
            raise ParameterError(f"parameter name {key!r} under '{prefix}' is not a string")
        name = f"{prefix}{key}"
        if isinstance(value, Mapping):
            out.update(flatten(value, name + "."))
        else:
            out[name] = value
    return out


def load_param_file(path: str | os.PathLike, node: str | None = None) -> dict[str, Any]:
    """Read a ROS 2 parameter file; return the flat parameters that apply to ``node``.

    Sections ``/**`` (all nodes) and ``node`` (exact node name, with or without a leading slash)
    are merged, the node's own section last. Each section must hold ``ros__parameters``.
    """
    path = os.fspath(path)
    try:
        with open(path, encoding="utf-8") as fh:
            doc = yaml.safe_load(fh)
    except FileNotFoundError:
        raise ParameterError(f"parameter file not found: {path}") from None
    except yaml.YAMLError as exc:
        raise ParameterError(f"parameter file {path} is not valid YAML: {exc}") from None
    if doc is None:
        return {}
    if not isinstance(doc, Mapping):
        raise ParameterError(f"parameter file {path}: top level must be a mapping of node names")
    merged: dict[str, Any] = {}
    wanted = ["/**"] + ([node, "/" + node.lstrip("/")] if node else [])
    for section_name, section in doc.items():
        if not isinstance(section, Mapping) or "ros__parameters" not in section:
            raise ParameterError(
                f"parameter file {path}: section '{section_name}' has no 'ros__parameters' "
                "(ROS 2 layout: <node or /**>: ros__parameters: ...)"
            )
        extra = set(section) - {"ros__parameters"}
        if extra:
            raise ParameterError(f"parameter file {path}: section '{section_name}' has unknown keys {sorted(extra)}")
        if section_name in wanted:
            params = section["ros__parameters"] or {}
            if not isinstance(params, Mapping):
                raise ParameterError(f"parameter file {path}: '{section_name}.ros__parameters' must be a mapping")
            flat = flatten(params)
            if section_name == "/**":
                merged = {**flat, **merged}
            else:
                merged.update(flat)
    return merged


def split_prefix(flat: Mapping[str, Any], prefix: str) -> dict[str, Any]:
    """The entries of ``flat`` under ``prefix.``, with the prefix removed."""
    dot = prefix + "."
    return {k[len(dot):]: v for k, v in flat.items() if k.startswith(dot)}


def config_dir() -> str:
    """The package's config folder: the source tree's, else the installed share/adbsmc_ros/config."""
    here = os.path.join(os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))), "config")
    if os.path.isdir(here):
        return here
    try:
        from ament_index_python.packages import get_package_share_directory

        share = os.path.join(get_package_share_directory("adbsmc_ros"), "config")
        if os.path.isdir(share):
            return share
    except Exception:  # pragma: no cover - only without an ament index
        pass
    raise ParameterError("cannot find the adbsmc_ros config folder (source tree or ament index)")


def config_path(name: str) -> str:
    """Path of ``config/<name>`` (``.yaml`` added when missing); a path that exists is returned as is."""
    if os.path.exists(name):
        return name
    fname = name if name.endswith((".yaml", ".yml")) else name + ".yaml"
    path = os.path.join(config_dir(), fname)
    if not os.path.exists(path):
        raise ParameterError(f"config file '{name}' not found (looked in {config_dir()})")
    return path


def require_keys_known(flat: Mapping[str, Any], allowed_prefixes: Iterable[str], allowed: Iterable[str], where: str):
    """Raise if a flat name is neither in ``allowed`` nor under one of ``allowed_prefixes``."""
    allowed = set(allowed)
    prefixes = tuple(p + "." for p in allowed_prefixes)
    unknown = sorted(k for k in flat if k not in allowed and not k.startswith(prefixes))
    if unknown:
        raise ParameterError(f"unknown parameter(s) {', '.join(map(repr, unknown))} in {where}")
