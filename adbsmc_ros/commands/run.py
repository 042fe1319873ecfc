"""``adbsmc run``'s arguments; the work is :func:`adbsmc_ros.graph.run.command`."""
from __future__ import annotations

import argparse

from adbsmc_ros.graph import run as job


def register(subparsers) -> None:
    p = subparsers.add_parser("run", help="one closed-loop run over ROS 2 (bridge, controller, injector, recorder)",
                              description=job.__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--controller", default="adbsmc", help="adbsmc, smc, aismc, t2f_sfosmc, impedance, impedance_ed, ctpd")
    p.add_argument("--scenario", default="impact", help="random, joint_step, impact, w_q (config/scenarios.yaml)")
    p.add_argument("--timing", default="lockstep", choices=("lockstep", "realtime"))
    p.add_argument("--duration", type=float, default=None, help="sim seconds (default: the scenario's, 8 s)")
    p.add_argument("--config", default=None, help="panda setup file (default: config/panda.yaml)")
    p.add_argument("--out", default="out/run", help="output folder (default: out/run)")
    p.add_argument("--no-plots", action="store_true", help="no PNG plots and no report.html")
    p.add_argument("--video", action="store_true", help="render DIR/video.mp4 (MuJoCo offscreen; shown in report.html)")
    p.add_argument("--foxglove", action="store_true",
                   help="serve the graph's topics live over the Foxglove WebSocket protocol on 127.0.0.1")
    p.add_argument("--foxglove-port", type=int, default=8765, help="port of --foxglove (default 8765)")
    p.add_argument("--params-file", default=None, help="a ROS 2 parameter file for every node (node-named sections "
                   "and /**, e.g. config/graph.yaml); the run's own options win; a /** key no node declares stops the run")
    p.set_defaults(func=job.command)
