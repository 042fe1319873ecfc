#!/usr/bin/env python3
"""Record the golden regression bag in test/data/golden/ (see test/data/golden/README.md).

    .venv/bin/python tools/make_golden_bag.py [--controller adbsmc] [--scenario random] [--duration 2]

Runs the lockstep ROS 2 graph (`adbsmc run`), keeps the topics a regression needs (states, reference,
commands, ground truth) and writes them, zstd-compressed (MCAP chunk compression), next to the run's
metrics.json and a provenance file naming the command, the commit and the package versions.
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
from importlib.metadata import version

from rosbags.rosbag2 import CompressionFormat, CompressionMode, Reader, StoragePlugin, Writer

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
KEEP = ("/joint_states", "/adbsmc_controller/reference", "/effort_controller/commands",
        "/mujoco_bridge/external_torque_truth")


def filter_bag(src: str, dst: str, topics=KEEP) -> dict:
    counts = {}
    writer = Writer(dst, version=9, storage_plugin=StoragePlugin.MCAP)
    writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
    with Reader(src) as reader, writer:
        conns = {}
        for c in reader.connections:
            if c.topic in topics:
                conns[c.id] = writer.add_connection(c.topic, c.msgtype, typestore=None, msgdef=c.msgdef.data,
                                                    rihs01=c.digest, serialization_format="cdr",
                                                    offered_qos_profiles=c.ext.offered_qos_profiles)
        for c, stamp, raw in reader.messages(connections=[c for c in reader.connections if c.id in conns]):
            writer.write(conns[c.id], stamp, raw)
            counts[c.topic] = counts.get(c.topic, 0) + 1
    return counts


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--controller", default="adbsmc")
    ap.add_argument("--scenario", default="random")
    ap.add_argument("--duration", type=float, default=2.0)
    args = ap.parse_args(argv)
    name = f"{args.controller}_{args.scenario}_{args.duration:g}s"
    out = os.path.join(REPO, "test", "data", "golden", name)
    with tempfile.TemporaryDirectory() as tmp:
        cmd = [os.path.join(os.path.dirname(sys.executable), "adbsmc"), "run", "--controller", args.controller,
               "--scenario", args.scenario, "--duration", str(args.duration), "--out", tmp, "--no-plots"]
        subprocess.run(cmd, check=True)
        if os.path.exists(out):
            shutil.rmtree(out)
        os.makedirs(out)
        counts = filter_bag(os.path.join(tmp, "bag"), os.path.join(out, "bag"))
        shutil.copy(os.path.join(tmp, "metrics.json"), os.path.join(out, "metrics.json"))
        shutil.copy(os.path.join(tmp, "run.json"), os.path.join(out, "run.json"))
    commit = subprocess.run(["git", "-C", REPO, "rev-parse", "HEAD"], capture_output=True, text=True).stdout.strip()
    dirty = bool(subprocess.run(["git", "-C", REPO, "status", "--porcelain", "--", ".", ":!test/data/golden"],
                                capture_output=True, text=True).stdout.strip())
    prov = {"command": f"tools/make_golden_bag.py --controller {args.controller} --scenario {args.scenario} "
                       f"--duration {args.duration:g}",
            "commit": commit + (" (with uncommitted changes)" if dirty else ""),
            "controller": args.controller, "scenario": args.scenario, "duration_s": args.duration,
            "messages": counts,
            "versions": {p: version(p) for p in ("mujoco", "pin", "numpy", "rosbags", "ros-jazzy-rclpy")}}
    with open(os.path.join(out, "provenance.json"), "w", encoding="utf-8") as fh:
        json.dump(prov, fh, indent=2)
        fh.write("\n")
    print(f"wrote {out}: {counts}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
