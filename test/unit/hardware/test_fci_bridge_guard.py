"""fci_bridge's CommandGuard and backend without a robot: the safety rules as unit tests (injected time)."""
import numpy as np
import pytest
from numpy.testing import assert_array_equal

from adbsmc_ros.hardware.command_guard import CommandGuard
from adbsmc_ros.hardware.pylibfranka_backend import error_names, PylibfrankaBackend, resolve_realtime

DT = 0.001
RATE = 950.0  # N·m/s → 0.95 N·m per cycle
STEP = RATE * DT
TAU_MAX = np.array([87.0] * 4 + [12.0] * 3)
TIMEOUT = 0.05


def guard():
    return CommandGuard(7, DT, RATE, TAU_MAX, TIMEOUT)


def run(g, t0, cycles, applied=None):
    out = []
    for k in range(cycles):
        out.append(g.torque(t0 + k * DT, applied).copy())
    return np.array(out)


def test_fci_bridge_guard_first_torque_zero_then_rate_limited():
    g = guard()
    assert g.offer([5.0, -5.0, 0, 0, 0, 0, 0], 0.0)
    tau = run(g, 0.0, 8)
    assert_array_equal(tau[0], 0.0)  # FCI: the first command is 0
    # then at most one step per cycle towards the target: k·STEP until 5 is reached
    expected = np.minimum(np.arange(8) * STEP, 5.0)
    np.testing.assert_allclose(tau[:, 0], expected, rtol=0, atol=1e-12)
    np.testing.assert_allclose(tau[:, 1], -expected, rtol=0, atol=1e-12)


def test_fci_bridge_guard_rejects_nonfinite_and_wrong_size_keeps_last_valid():
    g = guard()
    g.offer([0.5] + [0.0] * 6, 0.0)
    run(g, 0.0, 3)
    for bad in ([np.nan] + [0.0] * 6, [0.0] * 6 + [np.inf], [1.0, 2.0], [0.0] * 8, []):
        assert not g.offer(bad, 0.002)
    c = g.counters
    assert (c.nonfinite, c.wrong_size, c.accepted, c.received) == (2, 3, 1, 6)
    tau = run(g, 0.003, 5)
    assert np.all(np.isfinite(tau))
    assert_array_equal(tau[:, 0], 0.5)  # the last valid command holds (within the timeout)


def test_fci_bridge_guard_timeout_ramps_to_zero_at_the_rate_bound_and_reports():
    g = guard()
    g.offer([10.0, -3.0, 0, 0, 2.0, 0, 0], 0.0)
    run(g, 0.0, 20)  # reach the target (10 / 0.95 < 11 cycles)
    assert_array_equal(g.tau, [10.0, -3.0, 0, 0, 2.0, 0, 0])
    # no command for TIMEOUT: ramp starts in the first cycle after it, one step per cycle, to exactly 0
    t_first_late = TIMEOUT + DT
    before = g.torque(TIMEOUT - DT).copy()
    assert not g.timed_out and before[0] == 10.0
    tau = run(g, t_first_late, 15)
    assert g.timed_out and g.counters.timeouts == 1
    np.testing.assert_allclose(tau[:, 0], np.maximum(10.0 - STEP * np.arange(1, 16), 0.0), atol=1e-12)
    assert_array_equal(tau[-1], 0.0)
    assert np.all(np.abs(np.diff(np.vstack([before, tau]), axis=0)) <= STEP + 1e-12)
    # a new command ends the timeout and ramps up again from 0
    g.offer([1.0] + [0.0] * 6, t_first_late + 0.02)
    tau = run(g, t_first_late + 0.021, 3)
    assert not g.timed_out
    np.testing.assert_allclose(tau[:, 0], [STEP, 1.0, 1.0], atol=1e-12)


def test_fci_bridge_guard_clips_to_tau_max_and_shutdown_ramps():
    g = guard()
    for k in range(200):  # a fresh command every cycle
        g.offer([200.0, 0, 0, 0, 30.0, 0, 0], k * DT)
        g.torque(k * DT)
    assert g.tau[0] == 87.0 and g.tau[4] == 12.0 and g.counters.clipped > 0
    g.shutdown()
    tau = run(g, 0.2, 100)  # a fresh command does not matter any more
    assert g.at_zero and np.all(np.abs(np.diff(tau, axis=0)) <= STEP + 1e-12)
    assert int(np.argmax(np.all(tau == 0.0, axis=1))) == int(np.ceil(87.0 / STEP)) - 1


def test_fci_bridge_guard_rate_bound_from_the_robots_last_received_torque():
    g = guard()
    g.offer([5.0] + [0.0] * 6, 0.0)
    run(g, 0.0, 3)  # 0, 0.95, 1.9 written
    # the robot reports it still has 0.95 (the last write did not land yet): the next write is bounded
    # from there, so two writes landing in one robot cycle still move the robot by one step
    applied = np.array([STEP] + [0.0] * 6)
    tau = g.torque(0.003, applied)
    assert tau[0] == pytest.approx(2 * STEP)
    # restart (after recovery): the first torque is 0 whatever the robot reports
    g.restart()
    assert_array_equal(g.torque(0.004, np.array([3.0] * 7)), 0.0)
    assert_array_equal(g.torque(0.005, np.array([0.0] * 7)), 0.0)  # no new command since the restart


class _FakeErrors:
    def __init__(self, names):
        self.names = names

    def __str__(self):
        return "[" + ", ".join(f'"{n}"' for n in self.names) + "]"

    def __bool__(self):  # as pylibfranka's Errors: true when any error is set
        return bool(self.names)


class _FakeState:
    def __init__(self, t, mode="RobotMode.Move", errors=()):
        self.q, self.dq, self.tau_J, self.tau_J_d = [0.1] * 7, [0.0] * 7, [0.2] * 7, [0.3] * 7
        self.time = t
        self.robot_mode = mode
        self.control_command_success_rate = 0.97
        self.current_errors = _FakeErrors(list(errors))


class _FakePf:
    """A stand-in for pylibfranka: a robot whose state time advances 1 ms per read, and whose active
    control's ``readOnce`` raises a ControlException while ``fail`` is set (enough for the backend's paths)."""

    class ControlException(Exception):
        pass

    class RealtimeConfig:
        kEnforce, kIgnore = "enforce", "ignore"

    class Torques:
        def __init__(self, tau):
            self.tau_J = list(tau)
            self.motion_finished = False

    def __init__(self):
        pf = self
        self.written = []
        self.recovered = 0
        self.fail = False
        self.t = 1.0
        self.read_once_mode = "RobotMode.Idle"

        def next_state(mode):
            pf.t += 0.001
            return _FakeState(pf.t, mode)

        class Control:
            def readOnce(self):
                if pf.fail:
                    raise pf.ControlException('libfranka: Move command aborted: motion aborted by reflex! '
                                              '["communication_constraints_violation"]')
                return next_state("RobotMode.Move"), 0.001

            def writeOnce(self, t):
                pf.written.append(t.tau_J)

        class Robot:
            def __init__(self, ip, cfg):
                self.cfg = cfg

            def start_torque_control(self):
                return Control()

            def automatic_error_recovery(self):
                pf.recovered += 1

            def read_once(self):
                return next_state(pf.read_once_mode)

            def stop(self):
                pass

        self.Robot = Robot


def test_fci_bridge_backend_control_exception_deletes_control_and_recovers():
    pf = _FakePf()
    b = PylibfrankaBackend("127.0.0.1", "ignore", pf=pf)
    assert b.robot.cfg == "ignore"
    b.start()
    b.read()
    assert b.running and b.write(np.zeros(7)) == () and pf.written == [[0.0] * 7]
    pf.fail = True
    pf.read_once_mode = "RobotMode.Reflex"
    st = b.read()  # the ControlException ends torque control; the cycle's state comes from read_once
    assert not b.controlling and b.ctl is None  # deleted before any recovery
    assert b.last_error == ["communication_constraints_violation"] and b.exceptions == 1
    assert st.mode == "Reflex" and not b.running
    # the cycle's write reports the errors (once) and writes nothing without control
    assert b.write(np.ones(7)) == ("communication_constraints_violation",) and len(pf.written) == 1
    assert b.write(np.ones(7)) == () and len(pf.written) == 1
    assert b.errors() == ("communication_constraints_violation",)
    b.read()  # read_once while stopped
    pf.fail = False
    ok, msg = b.recover()
    assert ok and "communication_constraints_violation" in msg and pf.recovered == 1 and b.controlling
    # recovered inside a cycle whose state came from read_once: nothing is written for that state
    assert not b.running and b.write(np.zeros(7)) == () and len(pf.written) == 1
    b.read()  # the first readOnce of the new control session
    assert b.running and b.errors() == () and b.last_error == []
    assert b.write(np.zeros(7)) == () and len(pf.written) == 2


def test_fci_bridge_backend_refuses_recovery_while_torque_control_runs():
    pf = _FakePf()
    b = PylibfrankaBackend("127.0.0.1", "ignore", pf=pf)
    b.start()
    b.read()
    ok, msg = b.recover()
    assert not ok and "running" in msg and pf.recovered == 0 and b.running


def test_fci_bridge_error_names_and_realtime_setting():
    assert error_names(_FakeErrors(["joint_reflex", "cartesian_reflex"])) == ["joint_reflex", "cartesian_reflex"]
    assert error_names(_FakeErrors([])) == []
    assert resolve_realtime("enforce") == "enforce" and resolve_realtime("ignore") == "ignore"
    assert resolve_realtime("auto") in ("enforce", "ignore")


def test_fci_bridge_backend_is_a_robot_paced_robot_backend():
    from adbsmc_ros.fci.backend import RobotBackend

    pf = _FakePf()
    b = PylibfrankaBackend("10.0.0.2", "ignore", pf=pf)
    assert isinstance(b, RobotBackend) and b.paced and b.n == 7 and b.hardware_id == "franka@10.0.0.2"
    st = b.read()  # no torque control yet: read_once
    assert st is b.state  # one RobotState, filled in place
    assert st.time_ns == 1_001_000_000 and np.all(st.q == 0.1) and np.all(st.tau_J == 0.2)
    assert np.all(st.tau_J_d == 0.3) and st.success_rate == 0.97 and st.errors == ()
    assert b.mode() == "Idle" and b.errors() == () and not b.running
    b.start()
    assert b.read() is st and st.time_ns == 1_002_000_000 and b.mode() == "Move" and b.running
    assert b.write(None) == ()  # None: the robot's last received torque (tau_J_d) again
    assert pf.written[-1] == [0.3] * 7
    b.abort("communication_constraints_violation")
    assert not b.running and b.errors() == ("communication_constraints_violation",)


def test_fci_bridge_without_robot_ip_exits_2_naming_it():
    import subprocess
    import sys

    out = subprocess.run([sys.executable, "-m", "adbsmc_ros.hardware.fci_bridge"], capture_output=True, text=True, timeout=60,
                         env={**__import__("os").environ, "ROS_DOMAIN_ID": "231", "ROS_AUTOMATIC_DISCOVERY_RANGE": "OFF"})
    assert out.returncode == 2, out.stderr
    assert "robot_ip" in out.stderr
