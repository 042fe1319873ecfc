"""Shared fixtures: the Panda model (built once), the paper's config, seeded generators."""
import os

import numpy as np
import pytest

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


@pytest.fixture(scope="session")
def panda_model():
    from adbsmc_ros.core.models import PinocchioModel

    return PinocchioModel()


@pytest.fixture(scope="session")
def paper_config():
    from adbsmc_ros.offline.two_dof import load_paper_config

    return load_paper_config()


@pytest.fixture
def rng():
    return np.random.default_rng(12345)


#: nice value of franka-sim, fci_bridge and the controller in the fci_bridge tests: the 1 kHz loop
#: runs with real-time priority on a robot PC; on this shared 2-core machine (load often > 5) it
#: needs a larger CPU share to keep up. Timing is never asserted; robot time is judged.
LOOP_NICENESS = -10
#: franka-sim paced at this fraction of real time in the fci_bridge tests: the Python bridge and
#: controller, a recorder and franka-sim share 2 cores with other jobs (load 10-15 seen), and answering
#: a state within 1 ms of wall time is what a real-time robot PC is for. Robot time, the dynamics and
#: FCI's cycle-counted rules are unchanged (tools/franka_sim_server.py slow_down).
PEER_REAL_TIME_FACTOR = 0.25


def pytest_collection_modifyitems(config, items):
    """Groups for pytest-xdist's ``--dist loadgroup`` (``make test``: ``-n 2``); inert without xdist.

    A test file is one group: its module-scoped fixtures (a graph run read by several tests) are built
    once, as in a serial run, not once per worker. Every test that uses franka-sim is in one group: one
    server per session, and two 1 kHz FCI loops never compete for the 2 cores."""
    for item in items:
        uses_peer = "franka_sim" in getattr(item, "fixturenames", ())
        item.add_marker(pytest.mark.xdist_group("franka_sim" if uses_peer else item.nodeid.split("::", 1)[0]))


@pytest.fixture(scope="session")
def franka_sim(tmp_path_factory):
    """franka-sim on a private 127.0.0.1:1337 (its own network namespace), for the fci_bridge tests.

    Session-scoped but only started when a test asks for it (the idle server costs a quarter core);
    stopped by PID (SIGTERM) at the end of the session."""
    from adbsmc_ros.graph.franka_sim_peer import FrankaSimPeer

    peer = FrankaSimPeer(tmp_path_factory.mktemp("franka_sim") / "server.log", niceness=LOOP_NICENESS,
                         real_time_factor=PEER_REAL_TIME_FACTOR)
    peer.start()
    try:
        yield peer
    finally:
        peer.stop()
