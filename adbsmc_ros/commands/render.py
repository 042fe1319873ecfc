"""``adbsmc render``'s arguments; the work is :func:`adbsmc_ros.report.render.command`."""
from __future__ import annotations

import argparse

from adbsmc_ros.report import render as job
from adbsmc_ros.report.render import FPS, SIZE


def register(subparsers) -> None:
    p = subparsers.add_parser("render", help="a video of a run from its bag (MuJoCo offscreen, MP4)",
                              description=job.__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("bag", metavar="BAG", help="rosbag2 directory")
    p.add_argument("--mp4", default=None, help="output file (default: video.mp4 beside the bag, where the report finds it)")
    p.add_argument("--fps", type=float, default=FPS, help=f"frames per second of sim time (default {FPS})")
    p.add_argument("--width", type=int, default=SIZE[0], help="frame width, a multiple of 16")
    p.add_argument("--height", type=int, default=SIZE[1], help="frame height, a multiple of 16")
    p.add_argument("--state-topic", default="/joint_states", help="JointState topic of q")
    p.set_defaults(func=job.command)
