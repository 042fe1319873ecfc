"""Every node stops cleanly on SIGINT, whenever it comes (issue 23; docs/nodes.md "Stopping a node").

Real graphs as ``adbsmc run`` starts them (recorder, bridge, injector, controller: subprocesses on a private
domain). One node per test is signalled — once while the graph steps, twice 1–50 ms apart while it steps,
or once during its start-up (``Graph.signal`` right after the start: the supervisor holds its SIGINT until
the node's stop handler is in, which its /proc status shows as SIGTERM caught) — and must exit 0 with no traceback, no
KeyboardInterrupt and no abort in its output, its log saying the stop was requested. The graph's own stop
(one SIGINT to every node at once: ``Graph.stop_all``) is then judged the same way for all the others, and
the supervisor must not have needed to escalate (no SIGTERM/SIGKILL: its bound is minutes). Before the fix:
KeyboardInterrupt raised inside rclpy (an abort when it hit the executor's C++ teardown), "publisher's context
is invalid" after rclpy's handler shut the context down under the loop (exit 1), and stop_all's second SIGINT.
Judged by exit codes and output; every wait ends on an event (a log line, a /proc state) and is bounded.
"""
from __future__ import annotations

import os
import random
import re
import signal
import time

import pytest

from adbsmc_ros.graph.description import sim_graph
from adbsmc_ros.graph.supervisor import Graph

from helpers.constants import START_TIMEOUT

#: bound of the waits for a node's stop [s] (and the supervisor's escalation bound): minutes, never a verdict
STOP_TIMEOUT = 180.0
PANDA = [f"panda_joint{i}" for i in range(1, 8)]
HOME = [0.0, -0.785398163397, 0.0, -2.356194490192, 0.0, 1.570796326795, 0.785398163397]
BAD = re.compile(r"Traceback|KeyboardInterrupt|Fatal Python error|terminate called|Aborted|core dumped")
READY = {"bridge": r"ready: timing=", "controller": r"ready: controller=", "injector": r"ready: scenario",
         "recorder": r"ready: recording"}
SIGTERM_BIT = 1 << (signal.SIGTERM - 1)


def _handler_installed(pid: int) -> bool:
    """The node's stop handler is in place: SIGTERM is caught (SigCgt), which Python alone never does."""
    try:
        with open(f"/proc/{pid}/status") as fh:
            caught = next(int(line.split()[1], 16) for line in fh if line.startswith("SigCgt:"))
    except (OSError, StopIteration):
        return True  # (gone: it exited — judged by its exit code)
    return bool(caught & SIGTERM_BIT)


def _until(g: Graph, cond, what: str, timeout: float = START_TIMEOUT) -> None:
    deadline = time.monotonic() + timeout
    while not cond():
        assert time.monotonic() < deadline, f"waited {timeout:.0f} s for {what}\n{g.summary()}"
        g.check()
        time.sleep(0.005)


def _running(g: Graph) -> None:
    """Every node ready, the controller answering and the recorder recording the steps after that."""
    for key, pattern in READY.items():
        g.wait_for_output(key, pattern, timeout=START_TIMEOUT)
    g.wait_for_output("controller", r"first state answered", timeout=START_TIMEOUT)
    n = len(re.findall(r"progress: sim time", g.nodes["recorder"].output()))
    _until(g, lambda: len(re.findall(r"progress: sim time", g.nodes["recorder"].output())) > n,
           "a recorder progress line after the controller's first answer")


def _judge(name: str, node, rc: int | None) -> None:
    out = node.output()
    assert rc == 0, f"{name} exit code {rc}\n--- {name} log ---\n{node.tail()}"
    bad = sorted(set(BAD.findall(out)))
    assert not bad, f"{name} printed {bad}\n--- {name} log ---\n{node.tail(60)}"
    assert re.search(r"stop requested by SIG(INT|TERM)", out), f"{name} log lacks its stop line\n{node.tail()}"
    assert not node.escalations, f"the supervisor had to send {node.escalations} to {name}"


CASES = [("realtime", "bridge", m) for m in ("single", "double", "startup")] + \
        [("lockstep", "bridge", m) for m in ("single", "double", "startup")] + \
        [("lockstep", k, m) for k in ("controller", "injector", "recorder") for m in ("double", "startup")]


@pytest.mark.parametrize("timing,target,mode", CASES, ids=[f"{t}-{k}-{m}" for t, k, m in CASES])
def test_a_node_stopped_by_sigint_exits_0_without_a_traceback(tmp_path, timing, target, mode):
    rng = random.Random(f"{timing}-{target}-{mode}")
    specs = sim_graph("adbsmc", "impact", 1000.0, timing, 0.001, HOME, PANDA, str(tmp_path / "bag"),
                      summary_path=str(tmp_path / "bridge.json"))
    with Graph(log_dir=tmp_path / "logs", stop_timeout=STOP_TIMEOUT) as g:
        for s in specs:
            g.start_node(s.key, s.module, params=s.parameters, expect_exit=False)
        node = g.nodes[target]
        g.forget_failure(target)  # its exit from here on is judged below
        if mode == "startup":
            # at once: the supervisor's SIGINT waits only until the node's stop handler is in (its SigCgt shows
            # SIGTERM caught, which Python alone never does), then it lands in the node's start-up
            g.signal(target, signal.SIGINT)
            assert node.sigint_at is not None and (not node.running() or _handler_installed(node.pid))
        else:
            _running(g)
            os.killpg(node.pid, signal.SIGINT)
        if mode == "double":
            gap = rng.uniform(0.001, 0.05)
            time.sleep(gap)  # (only spaces the two signals: nothing is judged by it)
            if node.running():
                os.killpg(node.pid, signal.SIGINT)
        _until(g, lambda: not node.running(), f"{target} to exit after the SIGINT ({mode})", STOP_TIMEOUT)
        _judge(target, node, node.returncode)
        codes = g.stop_all()
        for key, code in codes.items():
            if key != target:
                _judge(key, g.nodes[key], code)
