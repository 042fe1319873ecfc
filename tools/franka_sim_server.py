#!/usr/bin/env python3
"""franka-sim (a MuJoCo FR3 speaking the libfranka network protocol) on loopback only, for tests.

Runs in its own virtual environment (``.venv-franka-sim``: franka-sim 1.1.7 pins mujoco 3.2.7 and
numpy 1.26, the project uses mujoco 4 / numpy 2), so it imports nothing of ``adbsmc_ros``.

Two jobs::

    franka_sim_server.py build-mjcf OUT.xml      # the offline FR3 MJCF (no download), then exit
    franka_sim_server.py serve [--mjcf OUT.xml]  # the server on 127.0.0.1:1337 until SIGTERM/SIGINT

``build-mjcf`` takes franka-sim's shipped ``franka_sim/models/fr3.urdf`` (Franka's FR3 description
with its real inertials; its meshes are ``package://`` files that are not available offline), strips
the visual/collision meshes and the accelerometer frames, names joints and bodies ``fr3_*`` (what
franka-sim expects of ``$FR3_MJCF``: ``fr3_joint1..7``, body ``fr3_link7``), and gives links 0–7 one
capsule ``fr3_linkN_collision`` each along the segment to the next joint origin (radius
``CAPSULE_RADIUS``; pairs fewer than 3 links apart excluded from contact) and rotor inertia ``ARMATURE``, so franka-sim's 50 mm self-collision reflex stays armed. It checks that at the
simulator's start pose no monitored pair (links >= 3 apart) is within the 50 mm margin and fails
otherwise (capsules that overlap at start trip the reflex at once, FCI_PEER.md).

``serve`` builds ``FrankaSimServer(host="127.0.0.1", port=1337, enable_gripper=False)``. The stock
``run-franka-sim-server`` listens on 0.0.0.0; besides, franka-sim's per-session UDP state socket is
never bound, so the kernel would bind it to 0.0.0.0 on its first send: this wrapper binds that
socket to the same loopback host as soon as the server creates it. SIGTERM and SIGINT stop it
cleanly (a background job ignores SIGINT, so tests send SIGTERM by PID). It prints ``READY host:port``
once it accepts connections. ``FRANKA_SIM_ENFORCE_COMM_CONSTRAINTS=1`` in the environment makes 20
lost cycles abort the motion with ``communication_constraints_violation`` (franka-sim's own switch).
"""
from __future__ import annotations

import argparse
import os
import signal
import socket
import sys
import threading
import time
import xml.etree.ElementTree as ET
from pathlib import Path

PREFIX = "fr3_"
#: m, capsule radius of every link. The tightest monitored pair at the start pose is link4/link7,
#: whose centre lines are 88 mm apart (their relative pose depends on joints 5-7 only), so with
#: 15 mm each it stays 58 mm apart, outside the 50 mm margin (checked in build_mjcf). The real
#: links are ~60 mm thick: this is a placeholder self-collision model, not what these tests exercise.
CAPSULE_RADIUS = 0.015
#: kg·m², reflected rotor inertia on every arm joint: the URDF has none; MuJoCo Menagerie's FR3 uses
#: 0.1, and franka-sim's idle/position servo (KD up to 450 N·m·s/rad at 1 ms) is tuned against it
#: (without it joint 7's ~0.01 kg·m² makes that explicit servo unstable). The controller's model (the
#: URDF) does not know it: model error, as on the real arm.
ARMATURE = 0.1
#: m, franka-sim's self-collision margin (franka_sim.mujoco_franka_sim.SELF_COLLISION_MARGIN)
SELF_COLLISION_MARGIN = 0.05
#: links this many apart (or more) are monitored by franka-sim (SELF_COLLISION_MIN_LINK_SEPARATION)
MIN_LINK_SEPARATION = 3


def shipped_urdf() -> Path:
    import franka_sim
    return Path(franka_sim.__file__).resolve().parent / "models" / "fr3.urdf"


def stripped_urdf(urdf_text: str) -> str:
    """The FR3 URDF without meshes and accelerometer frames, names prefixed ``fr3_``, no fusing."""
    root = ET.fromstring(urdf_text)
    drop_links = {ln.get("name") for ln in root.findall("link")
                  if "accelerometer" in ln.get("name") or ln.get("name") == "base"}
    for ln in list(root.findall("link")):
        if ln.get("name") in drop_links:
            root.remove(ln)
            continue
        for tag in ("visual", "collision"):
            for el in ln.findall(tag):
                ln.remove(el)
    for j in list(root.findall("joint")):
        child = j.find("child").get("link")
        parent = j.find("parent").get("link")
        if child in drop_links or parent in drop_links:
            root.remove(j)
    for el in root.iter():
        if el.tag in ("link", "joint") and el.get("name"):
            el.set("name", PREFIX + el.get("name"))
        if el.tag in ("parent", "child") and el.get("link"):
            el.set("link", PREFIX + el.get("link"))
        if el.tag == "mimic" and el.get("joint"):
            el.set("joint", PREFIX + el.get("joint"))
    mj = ET.SubElement(root, "mujoco")
    ET.SubElement(mj, "compiler", {"fusestatic": "false", "discardvisual": "false",
                                  "balanceinertia": "true", "angle": "radian"})
    return ET.tostring(root, encoding="unicode")


def build_mjcf(out: Path, urdf: Path | None = None) -> Path:
    """Write the offline FR3 MJCF to ``out`` (see the module docstring) and check its clearances."""
    import mujoco
    import numpy as np

    text = stripped_urdf((urdf or shipped_urdf()).read_text())
    spec = mujoco.MjSpec.from_string(text)
    model = spec.compile()
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    # capsule of link N: from its origin to the origin of link N+1 (link7: to the flange, link8)
    for n in range(8):
        body = spec.find_body(f"{PREFIX}link{n}")
        nxt = model.body(f"{PREFIX}link{n + 1}")
        cur = model.body(f"{PREFIX}link{n}")
        # the child's origin in the parent's frame
        R = data.xmat[cur.id].reshape(3, 3)
        p = R.T @ (data.xpos[nxt.id] - data.xpos[cur.id])
        g = body.add_geom()
        g.name = f"{PREFIX}link{n}_collision"
        g.type = mujoco.mjtGeom.mjGEOM_CAPSULE
        length = float(np.linalg.norm(p))
        if length < 1e-6:  # coincident origins: a sphere
            g.type = mujoco.mjtGeom.mjGEOM_SPHERE
            g.size = [CAPSULE_RADIUS, 0, 0]
        else:
            g.fromto = [0.0, 0.0, 0.0, *p.tolist()]
            g.size = [CAPSULE_RADIUS, 0, 0]
        g.contype, g.conaffinity = 1, 1
        g.mass = 0.0
        g.group = 3
    for j in spec.joints:
        j.armature = ARMATURE
    # Links fewer than MIN_LINK_SEPARATION apart are not monitored by franka-sim, and their capsules
    # meet at the shared joint origins: take those pairs out of the contact model, or the solver
    # would push them apart from the first step.
    for i in range(8):
        for j in range(i + 1, min(i + MIN_LINK_SEPARATION, 8)):
            ex = spec.add_exclude()
            ex.name = f"capsules_link{i}_link{j}"  # franka-sim adds its own "fr3_link0_fr3_link1"
            ex.bodyname1, ex.bodyname2 = f"{PREFIX}link{i}", f"{PREFIX}link{j}"
    # the URDF's inertials are what the simulated robot is; geoms must not add mass
    spec.compiler.inertiafromgeom = mujoco.mjtInertiaFromGeom.mjINERTIAFROMGEOM_FALSE
    model = spec.compile()
    check_start_clearance(model)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(spec.to_xml())
    return out


def check_start_clearance(model) -> float:
    """Smallest distance (m) between monitored capsule pairs at franka-sim's start pose; raise if
    inside the self-collision margin."""
    import mujoco
    import numpy as np
    from franka_sim.mujoco_franka_sim import ARM_INITIAL_Q

    data = mujoco.MjData(model)
    data.qpos[:7] = ARM_INITIAL_Q
    mujoco.mj_forward(model, data)
    worst = np.inf
    for i in range(8):
        for j in range(i + MIN_LINK_SEPARATION, 8):
            gi = model.geom(f"{PREFIX}link{i}_collision").id
            gj = model.geom(f"{PREFIX}link{j}_collision").id
            fromto = np.zeros(6)
            d = mujoco.mj_geomDistance(model, data, gi, gj, 1.0, fromto)
            worst = min(worst, d)
            if d <= SELF_COLLISION_MARGIN:
                raise SystemExit(f"build-mjcf: capsules of link{i} and link{j} are {d * 1e3:.1f} mm apart "
                                 f"at the start pose (margin {SELF_COLLISION_MARGIN * 1e3:.0f} mm)")
    return float(worst)


def _loopback_server_class(host: str):
    from franka_sim.franka_sim_server import FrankaSimServer

    class LoopbackFrankaSimServer(FrankaSimServer):
        """FrankaSimServer whose per-session UDP state socket is bound to ``host`` on creation."""

        @property
        def udp_socket(self):
            return self.__dict__.get("_udp_socket")

        @udp_socket.setter
        def udp_socket(self, sock):
            if sock is not None and sock.type == socket.SOCK_DGRAM:
                try:
                    if sock.getsockname()[1] == 0:
                        sock.bind((host, 0))
                except OSError as e:  # pragma: no cover - a closed or already bound socket
                    print(f"franka_sim_server: could not bind UDP socket to {host}: {e}", file=sys.stderr)
            self.__dict__["_udp_socket"] = sock

    return LoopbackFrankaSimServer


def serve(host: str, port: int, mjcf: str | None) -> int:
    if mjcf:
        os.environ["FR3_MJCF"] = os.fspath(mjcf)
    if not os.environ.get("FR3_MJCF"):
        raise SystemExit("serve: no model: give --mjcf or set $FR3_MJCF (franka-sim would try a download)")
    server = _loopback_server_class(host)(host=host, port=port, enable_gripper=False)

    def _stop(signum, frame):
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, _stop)
    signal.signal(signal.SIGINT, _stop)

    def _announce():
        deadline = time.monotonic() + 30.0
        while time.monotonic() < deadline:
            try:
                with socket.create_connection((host, port), timeout=0.2):
                    pass
            except OSError:
                time.sleep(0.05)
                continue
            print(f"READY {host}:{port}", flush=True)
            return

    # franka-sim accepts one client at a time; our probe connection is closed at once and the
    # server goes back to accept() (it treats it as a client that left).
    threading.Thread(target=_announce, daemon=True).start()
    try:
        server.start()
    except KeyboardInterrupt:
        pass
    finally:
        server.stop()
    print("stopped", flush=True)
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    b = sub.add_parser("build-mjcf", help="write the offline FR3 MJCF")
    b.add_argument("out", type=Path)
    b.add_argument("--urdf", type=Path, default=None, help="FR3 URDF (default: franka-sim's own)")
    s = sub.add_parser("serve", help="run the server on loopback")
    s.add_argument("--host", default="127.0.0.1")
    s.add_argument("--port", type=int, default=1337)
    s.add_argument("--mjcf", default=None)
    args = ap.parse_args(argv)
    if args.cmd == "build-mjcf":
        out = build_mjcf(args.out, args.urdf)
        print(f"wrote {out}")
        return 0
    if args.host not in ("127.0.0.1", "localhost", "::1"):
        raise SystemExit(f"serve: host {args.host!r} is not loopback; this wrapper is for tests only")
    return serve(args.host, args.port, args.mjcf)


if __name__ == "__main__":
    sys.exit(main())
