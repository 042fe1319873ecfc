"""The franka-sim peer itself: loopback only, libfranka's torque loop runs against it, stops by PID.

These check the harness the other ``test_fci_bridge_*`` tests stand on: that the server and every
socket of a session are on 127.0.0.1 (franka-sim's own UDP state socket included, which it leaves
unbound), that pylibfranka's torque control runs against the offline FR3 model with robot time
advancing by one control period per command, and that SIGTERM stops it.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from adbsmc_ros.graph.franka_sim_peer import FrankaSimPeer, fr3_mjcf_path


#: 0.5 s of zero torque with the start pose held: the arm must not move more than this (rad).
#: The model is gravity-compensated (body gravcomp), friction only resists, so drift is numerical.
HOLD_TOL = 1e-3

CLIENT = textwrap.dedent("""
    import json, subprocess, sys, time
    import numpy as np
    import pylibfranka as pf
    robot = pf.Robot("127.0.0.1", pf.RealtimeConfig.kIgnore)
    s0 = robot.read_once()
    ctl = robot.start_torque_control()
    n, t_first = 0, None
    while n < 500:
        state, period = ctl.readOnce()
        if t_first is None:
            t_first = state.time.to_sec()
        ctl.writeOnce(pf.Torques([0.0] * 7))
        n += 1
        if n == 250:  # mid-run: every UDP/TCP socket in this namespace
            sockets = subprocess.run(["ss", "-tuanH"], capture_output=True, text=True).stdout
    print(json.dumps({"q0": list(s0.q), "q": list(state.q), "t_first": t_first, "t_last": state.time.to_sec(),
                      "mode": str(state.robot_mode), "n": n, "sockets": sockets}))
""")


def test_fci_bridge_peer_loopback_torque_loop(franka_sim):
    out = subprocess.run([*franka_sim.netns_prefix, sys.executable, "-c", CLIENT],
                         capture_output=True, text=True, timeout=240)  # bounds a hang only
    assert out.returncode == 0, out.stderr[-3000:]
    res = json.loads(out.stdout.strip().splitlines()[-1])
    assert res["mode"] == "RobotMode.Move"
    # robot time: at least one 1 ms period per command (a lost cycle makes a step of 2 ms or more)
    assert res["t_last"] - res["t_first"] >= (res["n"] - 1) * 0.001 - 1e-9
    np.testing.assert_allclose(res["q"], res["q0"], atol=HOLD_TOL, err_msg="zero torque did not hold the pose")
    if not franka_sim.use_netns:
        return  # on the host's loopback `ss` sees every socket of the machine: nothing to attribute
    # the namespace has only lo: columns netid, state, recv-q, send-q, local, peer
    rows = [ln.split() for ln in res["sockets"].splitlines() if ln.strip()]
    bound = [(r[0], r[4]) for r in rows if r[1] in ("LISTEN", "UNCONN")]
    assert ("tcp", "127.0.0.1:1337") in bound, res["sockets"]  # the FCI listener, loopback only
    # two UDP sockets: franka-sim's state socket (bound to 127.0.0.1 by the wrapper; unbound it would
    # be 0.0.0.0) and libfranka's client socket, which libfranka always binds to 0.0.0.0
    udp = sorted(addr.rsplit(":", 1)[0] for proto, addr in bound if proto == "udp")
    assert udp == ["0.0.0.0", "127.0.0.1"], res["sockets"]
    assert all(addr.startswith("127.0.0.1:") for proto, addr in bound if proto == "tcp"), res["sockets"]

def test_fci_bridge_peer_model_and_sigterm(tmp_path):
    """The offline model is the one built from franka-sim's URDF; a second server (its own namespace,
    the first keeps running) gets ready and SIGTERM stops it with exit code 0."""
    text = fr3_mjcf_path().read_text()
    for i in range(1, 8):
        assert f'name="fr3_joint{i}"' in text
    for n in range(8):
        assert f'name="fr3_link{n}_collision"' in text
    assert "mesh" not in text  # offline: no mesh files referenced
    peer = FrankaSimPeer(tmp_path / "server.log")
    if not peer.use_netns:
        pytest.skip("without network namespaces a second server would wait for the first one's lock")
    peer.start()
    assert peer.stop() == 0, peer.output()[-2000:]
    assert "stopped" in peer.output()
    assert not os.path.exists(f"/proc/{peer.popen.pid}")


def test_fci_bridge_peer_counts_the_robot_side_of_a_session(tmp_path):
    """``serve --stats``: after a 500-cycle torque loop the server's own accounting is consistent —
    every command it received is counted, cycles answered in time never exceed the fresh commands,
    each round trip is matched to its state, the pace is a positive rate (not judged: load)."""
    peer = FrankaSimPeer(tmp_path / "server.log", stats_path=tmp_path / "stats.json")
    if not peer.use_netns:
        pytest.skip("without network namespaces a second server would wait for the session fixture's lock")
    peer.start()
    try:
        out = subprocess.run([*peer.netns_prefix, sys.executable, "-c", CLIENT], capture_output=True, text=True,
                             timeout=240)  # bounds a hang only
        assert out.returncode == 0, out.stderr[-3000:]
    finally:
        assert peer.stop() == 0, peer.output()[-2000:]
    st = json.loads((tmp_path / "stats.json").read_text())
    assert st["commands_received"] >= 500  # the loop's 500 writes (and the finishing command)
    assert 0 <= st["active_cycles"] - st["lost_cycles"] <= st["commands_fresh"] <= st["commands_received"]
    assert 0 < st["rtt_us"]["count"] <= st["commands_received"] and st["rtt_us"]["p50"] > 0
    assert st["pace"] > 0 and st["real_time_factor"] == 1.0 and st["violations"] == 0
