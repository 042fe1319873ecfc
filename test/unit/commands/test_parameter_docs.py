"""docs/parameters.md and --help come from the same schemas the nodes declare."""
from __future__ import annotations

import os

import pytest

from helpers.paths import REPO
from helpers.tools import load_tool

parameter_docs = load_tool("parameter_docs")
NODES, node_table, render = parameter_docs.NODES, parameter_docs.node_table, parameter_docs.render

ROOT = REPO


def test_docs_parameters_page_is_up_to_date():
    page = open(os.path.join(ROOT, "docs", "parameters.md"), encoding="utf-8").read()
    assert page == render(), ("docs/parameters.md is stale; regenerate with "
                              ".venv/bin/python tools/parameter_docs.py > docs/parameters.md")


@pytest.mark.parametrize("node, module", [("adbsmc_controller", "adbsmc_ros.nodes.controller_node"),
                                          ("disturbance_injector", "adbsmc_ros.nodes.injector_node"),
                                          ("bag_recorder", "adbsmc_ros.nodes.recorder_node")])
def test_help_prints_the_same_table(node, module, capsys):
    import importlib

    assert node in NODES
    mod = importlib.import_module(module)
    assert mod.main([node, "--help"]) == 0
    assert node_table(node) in capsys.readouterr().out


def test_the_controller_table_lists_every_gain():
    from adbsmc_ros.core.controllers import CONTROLLERS

    table = node_table("adbsmc_controller")
    for name, cls in CONTROLLERS.items():
        for p in cls.schema.params:
            assert f"| `{name}.{p.name}` |" in table
