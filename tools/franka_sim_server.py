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

``serve`` builds ``FrankaSimServer(host="127.0.0.1", port=1337, enable_gripper=False)``, steps the
physics once per state sent (robot time = physics time, see :func:`lockstep_physics`) and can set
the start pose (``--start-q home``). The stock
``run-franka-sim-server`` listens on 0.0.0.0; besides, franka-sim's per-session UDP state socket is
never bound, so the kernel would bind it to 0.0.0.0 on its first send: this wrapper binds that
socket to the same loopback host as soon as the server creates it. SIGTERM and SIGINT stop it
cleanly (a background job ignores SIGINT, so tests send SIGTERM by PID). It prints ``READY host:port``
once it accepts connections. ``FRANKA_SIM_ENFORCE_COMM_CONSTRAINTS=1`` in the environment makes 20
lost cycles abort the motion with ``communication_constraints_violation`` (franka-sim's own switch);
SIGUSR1 / SIGUSR2 switch that on / off for the current session only. ``--stats PATH`` writes, when
the server stops, what the robot's side saw (:class:`PeerStats`: cycles, lost cycles, violations, the
round trip state → its answer, the achieved pace), for ``adbsmc bench``'s ``fci_peer`` stage.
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


#: rad, the FR3/Panda home pose (franka_ros2's), the start pose ``serve --start-q home`` gives
HOME = (0.0, -0.785398163397, 0.0, -2.356194490192, 0.0, 1.570796326795, 0.785398163397)


def check_start_clearance(model, start_q=None) -> float:
    """Smallest distance (m) between monitored capsule pairs at the start pose (default: franka-sim's
    and home, both checked by build-mjcf); raise if inside the self-collision margin."""
    import mujoco
    import numpy as np
    from franka_sim.mujoco_franka_sim import ARM_INITIAL_Q

    if start_q is None:
        return min(check_start_clearance(model, ARM_INITIAL_Q), check_start_clearance(model, HOME))
    data = mujoco.MjData(model)
    data.qpos[:7] = start_q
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


class PeerStats:
    """The robot's side of every control session, counted in franka-sim's own cycle accounting.

    Hooks (installed by :meth:`install`): ``CommConstraintTracker.tick`` (once per state, just before it
    is packed and sent: closes the previous cycle — active once the client answers, lost when no answer
    echoed it in time, a violation when the 20-lost rule fired — and stamps the new state's
    ``message_id``), the server's post-``sendto`` hook (how long packing and sending took) and
    ``CommConstraintTracker.command_received`` (each command's receipt, after decoding, in the UDP
    thread). The stamp is taken before the send because the client's answer may be received (in the
    other thread) before the sending thread runs again. Written by :meth:`write` as JSON:

    * ``active_cycles``, ``lost_cycles``, ``violations``, ``commands_received``, ``commands_fresh``;
    * ``pace`` — robot seconds (1 ms per cycle) per wall second between consecutive states of active
      cycles, and the ``real_time_factor`` asked for: the server held its pace when they agree;
    * ``rtt_us`` {p50, p99, max, count} — state about to be packed and sent → the command echoing its
      ``message_id`` received; ``send_us`` {p50, p99, max} — packing and sending, which ``rtt_us`` includes;
    * ``state_gap_us`` {p50, p99, max} — wall time between consecutive states of active cycles.
    """

    def __init__(self):
        import array

        self.active = self.lost = self.violations = 0
        self.received = self.fresh = 0
        self.t_prev = None
        self.gaps = array.array("q")
        self.rtt = array.array("q")
        self.send = array.array("q")
        self.sent: dict[int, int] = {}

    def install(self) -> PeerStats:
        from franka_sim.comm_constraints import CommConstraintTracker

        stats, now = self, time.perf_counter_ns
        tick, received = CommConstraintTracker.tick, CommConstraintTracker.command_received

        def tick_counted(tracker, published_id):
            t = now()
            stats.sent[published_id] = t
            stats.sent.pop(published_id - 64, None)  # a command older than 64 cycles answers nothing here
            out = tick(tracker, published_id)
            if out.active:
                stats.active += 1
                stats.lost += bool(out.lost)
                stats.violations += bool(out.violation_triggered)
                if stats.t_prev is not None:
                    stats.gaps.append(t - stats.t_prev)
                stats.t_prev = t
            else:
                stats.t_prev = None  # no motion: the next active cycle starts a new run of gaps
            return out

        def received_counted(tracker, message_id):
            t = now()
            fresh = received(tracker, message_id)
            stats.received += 1
            stats.fresh += bool(fresh)
            t_sent = stats.sent.get(message_id)
            if t_sent is not None:
                stats.rtt.append(t - t_sent)
            return fresh

        CommConstraintTracker.tick = tick_counted
        CommConstraintTracker.command_received = received_counted
        return self

    def state_sent(self, message_id: int) -> None:
        t_tick = self.sent.get(message_id)
        if t_tick is not None:
            self.send.append(time.perf_counter_ns() - t_tick)

    def write(self, path: str, real_time_factor: float) -> None:
        import json

        import numpy as np

        def pct(a):
            if not len(a):
                return {"p50": None, "p99": None, "max": None, "count": 0}
            x = np.frombuffer(a, dtype=np.int64) * 1e-3
            p50, p99 = np.percentile(x, [50.0, 99.0])
            return {"p50": float(p50), "p99": float(p99), "max": float(x.max()), "count": int(x.size)}

        span = sum(self.gaps) * 1e-9  # wall time between consecutive states of active cycles
        out = {"active_cycles": self.active, "lost_cycles": self.lost, "violations": self.violations,
               "commands_received": self.received, "commands_fresh": self.fresh,
               "pace": (len(self.gaps) * 1e-3 / span) if span > 0 else None, "real_time_factor": real_time_factor,
               "wall_s": span, "rtt_us": pct(self.rtt), "send_us": pct(self.send), "state_gap_us": pct(self.gaps)}
        tmp = f"{path}.tmp"
        with open(tmp, "w", encoding="utf-8") as fh:
            json.dump(out, fh, indent=1)
        os.replace(tmp, path)


def _loopback_server_class(host: str, stats: PeerStats | None = None):
    from franka_sim.franka_sim_server import FrankaSimServer

    class LoopbackFrankaSimServer(FrankaSimServer):
        """FrankaSimServer whose per-session UDP state socket is bound to ``host`` on creation."""

        def _flush_pending_move_response(self, *args, **kwargs):
            # called by the publish loop straight after each sendto (and with force=True at teardown)
            if stats is not None and not kwargs.get("force"):
                stats.state_sent(self._last_published_message_id)
            return super()._flush_pending_move_response(*args, **kwargs)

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


def reset_arm(sim) -> None:
    """Put the arm back to the start pose, at rest, with the idle hold aimed there (a new session)."""
    import mujoco
    import numpy as np
    import franka_sim.mujoco_franka_sim as mfs
    from franka_sim.sim_common import PositionFeedforward

    q0 = np.asarray(mfs.ARM_INITIAL_Q, dtype=float)
    sim.data.qpos[sim.arm_qpos_adr] = q0
    sim.data.qvel[:] = 0.0
    sim.data.qacc[:] = 0.0
    sim.data.qfrc_applied[:] = 0.0
    sim.latest_torques = np.zeros(7)
    sim.latest_joint_positions = q0.copy()
    sim._position_feedforward = PositionFeedforward(q0)
    sim.prev_dq = np.zeros(7)
    sim.ddq_filtered = np.zeros(7)
    mujoco.mj_forward(sim.model, sim.data)
    sim._read_and_publish_state()


def lockstep_physics(reset_each_session: bool = False) -> None:
    """Step franka-sim's physics once per state cycle, in its state-stream thread.

    franka-sim paces its physics thread to the wall clock and its state stream separately; libfranka's
    robot time is the count of states received (``message_id`` × 1 ms). On this shared 2-core machine
    the state stream falls behind (0.45–0.9 of real time) while physics keeps to the wall clock, so
    physics ran ~1.5 ms per millisecond of robot time (measured: a constant torque accelerated the
    arm 2.2× faster against robot time than MuJoCo itself does) — a robot whose clock is wrong. On a
    real robot the state's time *is* the robot's time. So here the physics thread does not step; the
    state thread steps once (latest command → ``mj_step`` → snapshot) just before each state it
    sends: robot time = physics time, whatever the load; only the wall-clock rate varies.
    """
    import mujoco
    import franka_sim.mujoco_franka_sim as mfs
    from franka_sim.server.state_stream import StateStreamMixin

    local = threading.local()
    cls = mfs.MujocoFrankaSim
    original_get = cls.get_robot_state
    original_stream = StateStreamMixin.start_robot_state_transmission

    def run_simulation(self):
        while self.running:
            time.sleep(0.02)

    def get_robot_state(self):
        if getattr(local, "stepper", False) and self.model is not None:
            self._apply_control()
            mujoco.mj_step(self.model, self.data)
            self._read_and_publish_state()
        return original_get(self)

    def start_robot_state_transmission(self, *args, **kwargs):
        if reset_each_session and getattr(self.physics_sim, "model", None) is not None:
            reset_arm(self.physics_sim)
        local.stepper = True
        try:
            return original_stream(self, *args, **kwargs)
        finally:
            local.stepper = False

    cls.run_simulation = run_simulation
    cls.get_robot_state = get_robot_state
    StateStreamMixin.start_robot_state_transmission = start_robot_state_transmission


class _ScaledTime:
    """The ``time`` module as franka-sim's state stream sees it, running at ``factor`` of real time."""

    def __init__(self, factor: float):
        self._f = float(factor)

    def perf_counter(self):
        return time.perf_counter() * self._f

    def monotonic(self):
        return time.monotonic() * self._f

    def time(self):
        return time.time() * self._f

    def sleep(self, seconds):
        time.sleep(max(0.0, seconds) / self._f)

    def __getattr__(self, name):
        return getattr(time, name)


def slow_down(factor: float) -> None:
    """Pace franka-sim's 1 kHz state stream at ``factor`` × real time (1 ms of robot time every
    1/factor ms of wall time). With :func:`lockstep_physics` the physics follows the stream, so the
    robot's dynamics and every FCI rule counted in cycles (success rate, 20 lost cycles) are
    unchanged; only the wall-clock budget of the client per cycle grows."""
    import franka_sim.server.state_stream as ss

    if not 0.0 < factor <= 1.0:
        raise SystemExit(f"serve: --real-time-factor must be in (0, 1], got {factor}")
    if factor < 1.0:
        ss.time = _ScaledTime(factor)


def serve(host: str, port: int, mjcf: str | None, start_q=None, lockstep: bool = True,
          real_time_factor: float = 1.0, reset_each_session: bool = False, stats_path: str | None = None) -> int:
    if lockstep:
        lockstep_physics(reset_each_session)
        slow_down(real_time_factor)
    elif real_time_factor != 1.0:
        raise SystemExit("serve: --real-time-factor needs the lockstep physics")
    if start_q is not None:
        # franka-sim starts every session at mujoco_franka_sim.ARM_INITIAL_Q ([0, 0, 0, -1.57, 0, 1.57,
        # 0.785]: joints 1 and 3 coaxial, a strongly coupled M(q)); a robot is moved to its start pose
        # before an experiment, so this sets that pose instead (looked up at run time by franka-sim)
        import numpy as np
        import franka_sim.mujoco_franka_sim as mfs

        mfs.ARM_INITIAL_Q = np.asarray(start_q, dtype=float)
    if mjcf:
        os.environ["FR3_MJCF"] = os.fspath(mjcf)
    if not os.environ.get("FR3_MJCF"):
        raise SystemExit("serve: no model: give --mjcf or set $FR3_MJCF (franka-sim would try a download)")
    stats = PeerStats().install() if stats_path else None
    server = _loopback_server_class(host, stats)(host=host, port=port, enable_gripper=False)

    def _stop(signum, frame):
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, _stop)
    signal.signal(signal.SIGINT, _stop)

    def _enforce(on: bool):
        def handler(signum, frame):
            comm = getattr(server, "comm", None)
            if comm is not None:
                comm.enforce = on  # this session only: a new connection rebuilds it from the setting
            print(f"communication constraints {'enforced' if on else 'not enforced'} (this session)", flush=True)
        return handler

    # SIGUSR1 / SIGUSR2: enforce / stop enforcing the 20-lost-cycle abort for the current session
    signal.signal(signal.SIGUSR1, _enforce(True))
    signal.signal(signal.SIGUSR2, _enforce(False))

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
        if stats is not None:
            stats.write(stats_path, real_time_factor)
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
    s.add_argument("--wall-clock-physics", action="store_true",
                   help="franka-sim's own physics thread paced to the wall clock (default: one physics step "
                        "per state sent, see lockstep_physics)")
    s.add_argument("--reset-each-session", action="store_true",
                   help="every new libfranka connection finds the arm at the start pose, at rest")
    s.add_argument("--real-time-factor", type=float, default=1.0,
                   help="pace the 1 kHz state stream (and with it the physics) at this fraction of real time")
    s.add_argument("--start-q", default=None, help="start pose: 'home' or 7 comma-separated angles [rad] "
                   "(default: franka-sim's own)")
    s.add_argument("--stats", default=None, help="write the robot side's cycle statistics (PeerStats) here as "
                   "JSON when the server stops")
    args = ap.parse_args(argv)
    if args.cmd == "build-mjcf":
        out = build_mjcf(args.out, args.urdf)
        print(f"wrote {out}")
        return 0
    if args.host not in ("127.0.0.1", "localhost", "::1"):
        raise SystemExit(f"serve: host {args.host!r} is not loopback; this wrapper is for tests only")
    start_q = None
    if args.start_q:
        start_q = HOME if args.start_q == "home" else tuple(float(x) for x in args.start_q.split(","))
        if len(start_q) != 7:
            raise SystemExit(f"serve: --start-q needs 7 angles, got {args.start_q!r}")
    return serve(args.host, args.port, args.mjcf, start_q, lockstep=not args.wall_clock_physics,
                 real_time_factor=args.real_time_factor, reset_each_session=args.reset_each_session,
                 stats_path=args.stats)


if __name__ == "__main__":
    sys.exit(main())
