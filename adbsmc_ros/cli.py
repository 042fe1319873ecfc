"""The ``adbsmc`` command line."""
from __future__ import annotations

import argparse
import sys


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="adbsmc", description=__doc__)
    sub = parser.add_subparsers(dest="cmd", required=True)
    sub.add_parser("paper", help="the paper's 2-DOF study (Table 2, Figs. 3-8)")
    args = parser.parse_args(argv)
    return 0


if __name__ == "__main__":
    sys.exit(main())
