"""The ``adbsmc`` command line: the paper's 2-DOF study, Panda runs over ROS 2, reports, benchmarks.

Each subcommand lives in its own module exposing ``register(subparsers)``, which adds an argparse
sub-parser whose ``func(args) -> int`` does the work.
"""
from __future__ import annotations

import argparse
import importlib
import sys

# Modules that register subcommands, in the order shown by --help.
COMMAND_MODULES = (
    "adbsmc_ros.studies.paper",
    "adbsmc_ros.graph.run",
    "adbsmc_ros.studies.compare",
    "adbsmc_ros.report.summary",
    "adbsmc_ros.report.render",
    "adbsmc_ros.report.live",
    "adbsmc_ros.regression.golden",
    "adbsmc_ros.regression.replay",
    "adbsmc_ros.bench.record",
    "adbsmc_ros.bench.soak",
    "adbsmc_ros.studies.observer_gain",
    "adbsmc_ros.studies.campaign",
    "adbsmc_ros.studies.tune",
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="adbsmc",
        description="ADBSMC for the Franka Panda over ROS 2 Jazzy: paper study, runs, reports, benchmarks.",
    )
    sub = parser.add_subparsers(dest="cmd", required=True, metavar="COMMAND")
    for mod_name in COMMAND_MODULES:
        try:
            mod = importlib.import_module(mod_name)
        except ModuleNotFoundError as exc:
            if exc.name != mod_name:
                raise
            continue  # a subcommand not built yet
        mod.register(sub)
    return parser


def main(argv=None) -> int:
    from adbsmc_ros.core.params import ParameterError

    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except ParameterError as exc:  # bad input: one clear line, exit 2, for every subcommand
        print(f"adbsmc {args.cmd}: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("adbsmc: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
