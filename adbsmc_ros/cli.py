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
    "adbsmc_ros.commands.paper",
    "adbsmc_ros.commands.run",
    "adbsmc_ros.commands.compare",
    "adbsmc_ros.commands.report",
    "adbsmc_ros.commands.render",
    "adbsmc_ros.commands.live",
    "adbsmc_ros.commands.golden",
    "adbsmc_ros.commands.replay",
    "adbsmc_ros.commands.bench",
    "adbsmc_ros.commands.soak",
    "adbsmc_ros.commands.observer_gain",
    "adbsmc_ros.commands.campaign",
    "adbsmc_ros.commands.tune",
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
    from adbsmc_ros.report import outputs

    parser = build_parser()
    args = parser.parse_args(argv)
    outputs.reset()
    try:
        return int(args.func(args) or 0)
    except ParameterError as exc:  # bad input: one clear line, exit 2, for every subcommand
        print(f"adbsmc {args.cmd}: {exc}", file=sys.stderr)
        return 2
    except (outputs.OutputError, OSError) as exc:  # an output not written (disk full, ...): one line, exit 4
        if not outputs.is_output_failure(exc):  # any other OSError is no output failure: as before
            raise
        print(f"adbsmc {args.cmd}: {outputs.as_output_error(exc)}", file=sys.stderr)
        return outputs.EXIT_CODE
    except KeyboardInterrupt:
        print("adbsmc: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
