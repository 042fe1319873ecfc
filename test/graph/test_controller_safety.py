"""What keeps a torque from lingering on the arm: the controller node's watchdog (a real node in a subprocess,
crafted states). The smooth start's bound and ramp-down alone: test/unit/core/test_smooth_start.py."""
from __future__ import annotations

import numpy as np
from numpy.testing import assert_allclose

from adbsmc_ros.graph.supervisor import Graph

STEP = 0.9  # N·m per 1 ms cycle: SmoothStart's default rate bound (0.9 · FCI's 1000 N·m/s)


TIMEOUT = 120.0  # s: a bound on each wait (start-up, discovery, an answer) on a loaded 2-core machine, never a window
#: s (wall) without a state before the node's watchdog ramps: the burst must build up a torque between two
#: ramps, and a round trip state → answer → next state took > 50 ms on the loaded machine (peak 0.9 N·m);
#: any value tests the same mechanism, this one only makes a ramp in the middle of the burst need a 2 s stall
WATCHDOG = 2.0


def test_watchdog_ramps_the_command_to_zero_when_states_stop(tmp_path):
    """Answer states far from the reference (the output ramps up), then stop: with watchdog_timeout = WATCHDOG
    the node itself ramps its command to exactly 0 at the rate bound, and then stays silent.

    Lockstep with the node: state k+1 is sent once the answer to state k came (the step tag), so no state
    is lost or read late. Judged by the commands' tags and the node's own counters (/diagnostics: commands
    answered, watchdog_cycles): every command received is an answer (the first with its tag) or a watchdog
    ramp command (repeating the tag of the last answer); a ramp in the middle of the burst (this process
    stalled WATCHDOG between two states) is told apart by its tag and counted, never taken for the last one."""
    import time

    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray

    from helpers.msgs import home_state

    CONTROLLER = "adbsmc_ros.nodes.controller_node"

    n_states = 21  # state 0 at the reference, then 20 states 0.3 rad off
    got = []  # (tag, torques) in arrival order
    diag = []  # the node's counters, one dict per /diagnostics status
    with Graph(log_dir=tmp_path / "logs") as g:
        g.start_node("controller", CONTROLLER, expect_exit=False,
                     params={"max_state_age": 0.0, "warn_period": 0.0, "watchdog_timeout": WATCHDOG,
                             "state_reliability": "reliable", "command_depth": 1000})
        g.wait_for_output("controller", "ready", timeout=TIMEOUT)
        rel = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
        with g.participant("crafted_states") as (node, ex):
            node.create_subscription(Float64MultiArray, "/effort_controller/commands",
                                     lambda m: got.append((int(m.layout.data_offset), np.array(m.data))), rel)
            node.create_subscription(DiagnosticArray, "/diagnostics", lambda m: diag.extend(
                {kv.key: kv.value for kv in st.values} for st in m.status
                if st.name == "adbsmc_controller: control loop"), rel)
            pub = node.create_publisher(JointState, "/joint_states", rel)

            def until(cond, what):
                deadline = time.monotonic() + TIMEOUT
                while not cond():
                    assert time.monotonic() < deadline, f"waited {TIMEOUT:.0f} s for {what}"
                    g.check()
                    ex.spin_once(timeout_sec=0.01)

            def answered(k):
                return any(tag == k for tag, _ in got)

            deadline = time.monotonic() + TIMEOUT
            while not answered(0):  # discovery: state 0 again until answered (the node skips the repeats)
                assert time.monotonic() < deadline, f"waited {TIMEOUT:.0f} s for the answer to state 0"
                g.check()
                pub.publish(home_state(0))
                for _ in range(10):
                    ex.spin_once(timeout_sec=0.01)
            off = home_state(0).position.tolist()
            off[0] += 0.3  # 0.3 rad off the reference on joint 1: the law asks for a large torque
            for k in range(1, n_states):
                pub.publish(home_state(k, q=off))
                until(lambda k=k: answered(k), f"the answer to state {k}")
            until(lambda: got[-1][0] == n_states - 1 and np.all(got[-1][1] == 0.0),
                  "the command ramped to 0 after the last state")

            def explained(d):  # the node's counters say it sent exactly what was received
                return (int(d["commands"]) == n_states and int(d["watchdog_cycles"]) == len(got) - n_states
                        and d["tau_max_abs"] == "0.000")

            until(lambda: diag and explained(diag[-1]), "/diagnostics counting every command received")
            n_diag, n_got = len(diag), len(got)
            until(lambda: len(diag) > n_diag, "the next /diagnostics status")  # a period later: still silent
            assert explained(diag[-1]) and len(got) == n_got, (diag[-1], len(got) - n_got)
    tags = [tag for tag, _ in got]
    taus = np.array([tau for _, tau in got])
    first = [i for i, tag in enumerate(tags) if tag not in tags[:i]]
    assert [tags[i] for i in first] == list(range(n_states)), tags  # one answer per state, in order
    assert tags == sorted(tags), tags  # a ramp command repeats the tag of the last answer, never an older one
    assert np.all(np.abs(np.diff(taus, axis=0)) <= STEP + 1e-9), "a step above the rate bound"
    last = first[-1]  # the answer to the last state; after it, the watchdog's ramp alone
    peak = np.abs(taus[last]).max()
    assert peak > 2 * STEP, f"the burst must build up a torque to ramp down (peak {peak:.2f} N·m)"
    ramp = np.abs(taus[last:]).max(axis=1)
    # SmoothStart.ramp_down: the largest torque falls by STEP every cycle, to 0 (1e-9 N·m: float sums of steps)
    assert_allclose(ramp, np.maximum(peak - STEP * np.arange(len(ramp)), 0.0), rtol=0.0, atol=1e-9)
    assert np.all(taus[-1] == 0.0), f"the last command is not zero: {taus[-1]}"
    assert "ramping the torque to 0" in g.nodes["controller"].output()
