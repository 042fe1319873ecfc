"""``adbsmc report``'s arguments; the work is :func:`adbsmc_ros.report.summary.command`."""
from __future__ import annotations

import argparse

from adbsmc_ros.report import summary as job


def register(subparsers) -> None:
    from adbsmc_ros.report.bags import DEFAULTS

    p = subparsers.add_parser("report", help="metrics, plots and a table from a bag (adbsmc run's or ros2 bag record's)",
                              description=job.__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("bag", metavar="BAG", nargs="+", help="rosbag2 directory (MCAP or sqlite3); several with --html")
    p.add_argument("--html", default=None, metavar="OUT.html",
                   help="also write the report page (one self-contained HTML file; several bags overlaid)")
    p.add_argument("--out", default=None, help="output folder (default: BAG_report)")
    p.add_argument("--settle-from", type=float, default=None,
                   help="start of the settled window [s] (default: run.json's, else 0)")
    p.add_argument("--joints", default=None, help="1-based joint numbers, e.g. 1,2 (default: all)")
    p.add_argument("--controller", default=None, help="controller name for the table (default: run.json's)")
    p.add_argument("--scenario", default=None, help="scenario name for the table (default: run.json's)")
    p.add_argument("--state-topic", default=DEFAULTS["state_topic"], help="JointState topic of q, dq")
    p.add_argument("--reference-topic", default=DEFAULTS["reference_topic"], help="JointState topic of q_d, dq_d")
    p.add_argument("--internals-topic", default=DEFAULTS["internals_topic"], help="'' to ignore")
    p.add_argument("--command-topic", default=DEFAULTS["command_topic"], help="'' to ignore")
    p.add_argument("--truth-topic", default=DEFAULTS["truth_topic"], help="'' to ignore")
    p.add_argument("--no-plots", action="store_true", help="metrics and table only")
    p.set_defaults(func=job.command)
