"""``docs/parameters.md`` and the nodes' ``--help`` parameter tables, generated from the schemas.

The same :class:`~adbsmc_ros.core.params.Schema` objects the nodes declare their parameters from
(descriptor: description, unit, range, read_only) produce these tables, so the docs cannot drift
(``test/test_parameter_docs.py`` compares the page with :func:`render`). Regenerate with::

    .venv/bin/python -m adbsmc_ros.nodes.parameter_docs > docs/parameters.md
"""
from __future__ import annotations

import sys

from adbsmc_ros.core.params import Param
from adbsmc_ros.nodes.ros_common import ros_default

__all__ = ["node_table", "render", "NODES"]

NODES = ("mujoco_bridge", "adbsmc_controller", "disturbance_injector", "bag_recorder")


def _type(p: Param) -> str:
    return p.kind.__name__ + ("[]" if p.size is not None else "")


def _row(name: str, p: Param, runtime: bool, default=None) -> str:
    d = ros_default(p.default if default is None else default)
    return (f"| `{name}` | {_type(p)} | `{d!r}` | {p.range_text()} | {'**set at runtime**' if runtime else 'read-only'} "
            f"| {p.description} |")


_HEAD = ("| parameter | type | default | allowed | runtime | description |", "|---|---|---|---|---|---|")


def _rows(node: str) -> list[tuple[str, Param, bool]]:
    """(declared name, Param, settable at runtime) of every parameter ``node`` declares."""
    if node == "adbsmc_controller":
        from adbsmc_ros.core.controllers import CONTROLLERS
        from adbsmc_ros.core.references import JOINT_SINUSOID_SCHEMA
        from adbsmc_ros.core.robot_setup import PANDA_SCHEMA
        from adbsmc_ros.nodes.controller_node import CONTROLLER_NODE_SCHEMA, DYNAMIC

        own = CONTROLLER_NODE_SCHEMA
        rows = [(p.name, p, p.name in DYNAMIC) for p in own.params]
        rows += [(p.name, p, False) for p in PANDA_SCHEMA.params if p.name not in own.names]
        rows.append(("controllers", Param("controllers", str, list(CONTROLLERS), "",
                                          "controllers the setup lists (all are validated at start)", size="n"), False))
        rows += [(f"reference.{p.name}", p, False) for p in JOINT_SINUSOID_SCHEMA.params]
        for name, cls in CONTROLLERS.items():
            rows += [(f"{name}.{p.name}", p, False) for p in cls.schema.params]
        return rows
    if node == "disturbance_injector":
        from adbsmc_ros.core.robot_setup import SCENARIO_SCHEMAS
        from adbsmc_ros.nodes.injector_node import DYNAMIC, INJECTOR_SCHEMA

        rows = [(p.name, p, p.name in DYNAMIC) for p in INJECTOR_SCHEMA.params]
        seen = set(INJECTOR_SCHEMA.names)
        for schema in SCENARIO_SCHEMAS.values():
            for p in schema.params:
                if p.name not in seen:
                    seen.add(p.name)
                    rows.append((p.name, p, False))
        return rows
    if node == "bag_recorder":
        from adbsmc_ros.nodes.recorder_node import RECORDER_SCHEMA

        return [(p.name, p, False) for p in RECORDER_SCHEMA.params]
    if node == "mujoco_bridge":
        from sim_bridge.bridge_node import bridge_schema

        dynamic = set(getattr(sys.modules.get("sim_bridge.bridge_node"), "DYNAMIC", ()))
        return [(p.name, p, p.name in dynamic) for p in bridge_schema().params]
    raise KeyError(node)


def node_table(node: str) -> str:
    """The Markdown table of every parameter ``node`` declares (as ``ros2 param list`` shows them)."""
    return "\n".join(list(_HEAD) + [_row(n, p, rt) for n, p, rt in _rows(node)])


_NOTES = {
    "adbsmc_controller": "Defaults of the setup parameters (`observer_bandwidth`, `controllers`, `reference.*`, "
                         "`<controller>.*`) are the schemas'; the values in effect come from `config/panda.yaml` "
                         "(or `config:=FILE`) and the node's overrides, and are what the node declares. "
                         "`adbsmc.X_inv` is declared as the observer rule computed it when `observer_bandwidth` > 0.",
    "disturbance_injector": "Scenario parameters (after `cpu_affinity`) are those of `config/scenarios.yaml`; the node "
                            "declares the ones of its `scenario`, with the values in effect.",
}


def render() -> str:
    out = ["# Node parameters", "",
           "Generated from the schemas by `adbsmc_ros/nodes/parameter_docs.py` "
           "(`.venv/bin/python -m adbsmc_ros.nodes.parameter_docs > docs/parameters.md`); each node's "
           "`--help` prints the same table. Every parameter a node reads is declared, with a "
           "descriptor: `description` (with the unit), `additional_constraints` (the allowed range as "
           "below), `floating_point_range` / `integer_range` for bounded scalars, and `read_only` unless the "
           "node applies a change at runtime (**set at runtime**: validated by the node's set-callback, "
           "rejected with the reason otherwise). Types are strict, as in rclcpp: `ros2 param set … 500` on "
           "a float parameter is rejected (`Wrong parameter type`); write `500.0`.", "",
           "One parameter file serves the whole graph (`config/graph.yaml`, `--params-file` to every node, "
           "also from a launch file): rcl gives each node its own section and `/**`; a node ignores `/**` "
           "keys it does not use (and logs them) and stops with exit 2, naming the key, on an unknown key "
           "in its own section or `-p`, a wrong type, an out-of-range or inconsistent value.", ""]
    for node in NODES:
        out += [f"## `{node}`", ""]
        if node in _NOTES:
            out += [_NOTES[node], ""]
        out += [node_table(node), ""]
    return "\n".join(out)


if __name__ == "__main__":  # pragma: no cover
    sys.stdout.write(render())
