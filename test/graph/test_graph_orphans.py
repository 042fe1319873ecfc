"""No orphans (issue 16, item 4): every process a :class:`Graph` starts dies with the Python process that
holds the Graph, whatever kills it — also a node that ignores SIGTERM (what a node stuck in a system
call, or spinning at SCHED_FIFO, does in effect), and also when the Graph was started from a thread
that has ended (the kernel's PR_SET_PDEATHSIG follows the forking thread; the graph's reaper does not).

The parent is a real ``python -c`` process holding a Graph (not the CLI); it is killed with SIGKILL
(no cleanup at all) or SIGTERM (Python's default action: no ``finally``, no ``with`` exit either).
"""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import pytest

NODE_WAIT = 120.0  # s: a real node starting on a loaded 2-core machine (bounds a wait)
GONE_WAIT = 30.0  # s: SIGTERM, the reaper's grace (2 s here), SIGKILL and init's reaping (bounds a wait)

PARENT = r'''
import os, sys, threading, time
from adbsmc_ros.graph.supervisor import Graph
log_dir, mode = sys.argv[1], sys.argv[2]
holder = {}
def build():
    holder["tid"] = threading.get_native_id()
    g = holder["g"] = Graph(log_dir=log_dir, reap_grace=2.0)
    # a process that ignores SIGTERM: only SIGKILL ends it
    g.start("stubborn", [sys.executable, "-c",
            "import signal, time; signal.signal(signal.SIGTERM, signal.SIG_IGN); print('ready', flush=True); time.sleep(600)"],
            expect_exit=False)
    # a real rclpy node
    g.start_node("controller", "adbsmc_ros.nodes.controller_node", params={"use_sim_time": True}, expect_exit=False)
    g.wait_for_output("stubborn", "ready", timeout=60)
    g.wait_for_output("controller", "ready: controller=", timeout=%r)
if mode == "thread":  # started from a thread that then ends
    t = threading.Thread(target=build)
    t.start()
    t.join()
else:
    build()
g = holder["g"]
print("TID", holder["tid"], flush=True)  # the OS thread that started them (the main thread's id in "main")
print("PIDS", *[n.pid for n in g.nodes.values()], flush=True)
time.sleep(600)
''' % NODE_WAIT


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    try:
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().rsplit(")", 1)[-1].split()[0] != "Z"  # a zombie is dead (its parent reaps it)
    except FileNotFoundError:
        return False


def _start_parent(tmp_path, mode):
    parent = subprocess.Popen([sys.executable, "-c", PARENT, str(tmp_path / "logs"), mode], stdout=subprocess.PIPE,
                              text=True)
    deadline = time.monotonic() + NODE_WAIT + 30
    line, tid = "", None
    while not line.startswith("PIDS"):
        line = parent.stdout.readline()
        assert line or parent.poll() is None, "the parent exited before its nodes were up"
        assert time.monotonic() < deadline, "the parent's nodes did not come up"
        if line.startswith("TID"):
            tid = int(line.split()[1])
    return parent, [int(p) for p in line.split()[1:]], tid


def _sigkill_pending(pid: int) -> bool:
    """SIGKILL sent to ``pid`` but not yet acted on (its pending masks in /proc)."""
    try:
        with open(f"/proc/{pid}/status") as fh:
            masks = [int(ln.split()[1], 16) for ln in fh if ln.startswith(("SigPnd:", "ShdPnd:"))]
    except FileNotFoundError:
        return True  # gone: as good as killed
    return any(m & (1 << (signal.SIGKILL - 1)) for m in masks)


def _assert_all_gone(pids):
    deadline = time.monotonic() + GONE_WAIT
    while any(_alive(p) for p in pids) and time.monotonic() < deadline:
        time.sleep(0.05)
    left = [p for p in pids if _alive(p)]
    for p in left:  # never leave them behind, even when the test fails
        try:
            os.killpg(p, signal.SIGKILL)
        except ProcessLookupError:
            pass
    assert not left, f"node processes {left} outlived their killed parent"


@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGTERM], ids=["SIGKILL", "SIGTERM"])
@pytest.mark.parametrize("mode", ["main", "thread"])
def test_every_node_dies_with_its_killed_parent(tmp_path, sig, mode):
    parent, pids, tid = _start_parent(tmp_path, mode)
    try:
        assert len(pids) == 2 and all(_alive(p) for p in pids)
        if mode == "thread":
            # the thread that started them has ended — as the kernel sees it: its task is gone, so a death signal
            # tied to it has been sent by now — and they must live on while their parent does
            deadline = time.monotonic() + GONE_WAIT
            while os.path.exists(f"/proc/{parent.pid}/task/{tid}"):
                assert time.monotonic() < deadline, f"the starting thread {tid} never ended"
                time.sleep(0.05)
            assert all(_alive(p) and not _sigkill_pending(p) for p in pids), \
                "a node was killed when the thread that started it ended"
        parent.send_signal(sig)
        parent.wait(timeout=30)
        _assert_all_gone(pids)
    finally:
        if parent.poll() is None:
            parent.kill()
        _assert_all_gone(pids)
