"""Writes ``docs/parameters.md``: every node's parameter table, from the rows the node itself declares.

Each node module has ``parameter_rows()`` (its ``--help`` prints the same table through
:func:`adbsmc_ros.ros.params.parameter_table`); this tool only collects them, and nothing in the package
imports it. ``test/unit/commands/test_parameter_docs.py`` compares the page with :func:`render`. Regenerate with::

    .venv/bin/python tools/parameter_docs.py > docs/parameters.md
"""
from __future__ import annotations

import importlib
import sys

from adbsmc_ros.ros.params import parameter_table

__all__ = ["node_table", "render", "NODES"]

#: node name → module with its ``parameter_rows()``
NODES = {
    "mujoco_bridge": "sim_bridge.mujoco_bridge",
    "adbsmc_controller": "adbsmc_ros.nodes.controller_node",
    "disturbance_injector": "adbsmc_ros.nodes.injector_node",
    "bag_recorder": "adbsmc_ros.nodes.recorder_node",
    "fci_bridge": "adbsmc_ros.hardware.fci_bridge",
}


def node_table(node: str) -> str:
    """The Markdown table of every parameter ``node`` declares (as ``ros2 param list`` shows them)."""
    return parameter_table(importlib.import_module(NODES[node]).parameter_rows())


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
           "Generated from the schemas by `tools/parameter_docs.py` "
           "(`.venv/bin/python tools/parameter_docs.py > docs/parameters.md`); each node's "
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
