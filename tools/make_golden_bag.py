#!/usr/bin/env python3
"""Record the golden bag set in test/data/golden/ — a thin alias of ``adbsmc golden record``.

    .venv/bin/python tools/make_golden_bag.py [--update] [--only NAME ...]

See adbsmc_ros/regression/golden.py and docs/testing.md.
"""
import sys

from adbsmc_ros.cli import main

if __name__ == "__main__":
    sys.exit(main(["golden", "record", *sys.argv[1:]]))
