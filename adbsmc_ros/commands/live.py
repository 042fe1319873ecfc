"""``adbsmc live``'s arguments; the work is :func:`adbsmc_ros.report.live.command`."""
from __future__ import annotations

import argparse

from adbsmc_ros.ros.foxglove_io import PORT
from adbsmc_ros.report import live as job


def register(subparsers) -> None:
    p = subparsers.add_parser("live", help="serve a bag over the Foxglove WebSocket protocol (127.0.0.1)",
                              description=job.__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("bag", metavar="BAG", help="rosbag2 directory")
    p.add_argument("--port", type=int, default=PORT, help=f"TCP port on 127.0.0.1 (default {PORT}; 0 = any free port)")
    p.add_argument("--rate", type=float, default=1.0, help="playback speed (1 = recorded pace, 0 = as fast as possible)")
    p.add_argument("--loop", action="store_true", help="start over at the end")
    p.add_argument("--wait-client", action="store_true", help="start playing once a client subscribes")
    p.add_argument("--topics", default="", help="comma-separated topics (default: all in the bag)")
    p.set_defaults(func=job.command)
