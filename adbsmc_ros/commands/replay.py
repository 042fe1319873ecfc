"""``adbsmc replay``'s arguments; the work is :func:`adbsmc_ros.regression.replay.command`."""
from __future__ import annotations

import argparse

from adbsmc_ros.regression import replay as job
from adbsmc_ros.regression.replay import TAU_TOL


def _kv(text: str):
    """``-p NAME:=VALUE``: the value as YAML, as ``ros2 run … -p`` reads it."""
    name, sep, value = text.partition(":=")
    if not sep or not name:
        raise argparse.ArgumentTypeError(f"expected name:=value, got {text!r}")
    import yaml

    return name, yaml.safe_load(value)


def register(subparsers) -> None:
    p = subparsers.add_parser("replay", help="open-loop replay of a bag through a fresh controller node",
                              description=job.__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("bag", metavar="BAG")
    p.add_argument("--controller", default=None, help="adbsmc, smc, aismc, t2f_sfosmc, impedance, impedance_ed, ctpd "
                   "(default: the bag's run.json, else adbsmc)")
    p.add_argument("--config", default=None, help="panda setup file (default: the bag's run.json, else config/panda.yaml)")
    p.add_argument("--state-topic", default="/joint_states", help="the states in the bag (e.g. /franka/joint_states)")
    p.add_argument("--command-topic", default="/effort_controller/commands")
    p.add_argument("--joint-names", default=None, help="comma-separated, the controller's joint_names "
                   "(default: the bag's reference names, else the config's)")
    p.add_argument("--tolerance", type=float, default=TAU_TOL, help=f"N·m per joint (default {TAU_TOL:g})")
    p.add_argument("--max-states", type=int, default=None, help="replay only the first N states (a prefix)")
    p.add_argument("-p", "--param", type=_kv, action="append", metavar="NAME:=VALUE",
                   help="extra controller node parameter, as on the robot (e.g. robot_adds_gravity:=true)")
    p.set_defaults(func=job.command)
