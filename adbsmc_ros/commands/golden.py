"""``adbsmc golden``'s arguments; the work is :func:`adbsmc_ros.regression.golden.command`."""
from __future__ import annotations

import argparse

from adbsmc_ros.regression import golden as job


def register(subparsers) -> None:
    p = subparsers.add_parser("golden", help="record or check the golden bag set (test/data/golden)",
                              description=job.__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="action", required=True, metavar="ACTION")
    r = sub.add_parser("record", help="record the golden set from lockstep graph runs")
    r.add_argument("--update", action="store_true", help="re-record bags that exist")
    r.add_argument("--only", nargs="+", default=None, metavar="NAME", help="only these (e.g. adbsmc_impact)")
    c = sub.add_parser("check", help="check today's code against golden bags (closed loop)")
    c.add_argument("bags", nargs="*", metavar="BAG", help="bag folders (default: the whole set)")
    c.add_argument("--config", default=None, help="panda setup file (default: config/panda.yaml)")
    c.add_argument("--replay", action="store_true", help="also replay each bag open loop through a controller node")
    c.add_argument("--workers", type=int, default=2, help="processes for the closed-loop re-runs (default 2)")
    p.set_defaults(func=job.command)
