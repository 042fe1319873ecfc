"""Shared fixtures: the Panda model (built once), the paper's config, seeded generators."""
import os

import numpy as np
import pytest

from helpers.constants import LOOP_NICENESS, PEER_REAL_TIME_FACTOR  # test/ is on sys.path: this file is in it

@pytest.fixture(scope="session")
def panda_model():
    from adbsmc_ros.core.models import PinocchioModel

    return PinocchioModel()


@pytest.fixture(scope="session")
def panda_setup():
    """The Panda's setup file as the nodes load it (gains, reference), built once."""
    from adbsmc_ros.core.config import load_panda_setup

    return load_panda_setup()


@pytest.fixture(scope="session")
def paper_config():
    from adbsmc_ros.offline.two_dof import load_paper_config

    return load_paper_config()


@pytest.fixture
def rng():
    return np.random.default_rng(12345)


GRAPH_DIR = os.path.join(os.path.dirname(os.path.abspath(__file__)), "graph")


def pytest_collection_modifyitems(config, items):
    """The graph marker from the folder (test/graph/), and groups for pytest-xdist's ``--dist loadgroup`` (``make test``: ``-n 2``); inert without xdist.

    A test file is one group: its module-scoped fixtures (a graph run read by several tests) are built
    once, as in a serial run, not once per worker. Every test that uses franka-sim is in one group: one
    server per session, and two 1 kHz FCI loops never compete for the 2 cores."""
    for item in items:
        if os.path.commonpath([GRAPH_DIR, str(item.path)]) == GRAPH_DIR:
            item.add_marker(pytest.mark.graph)  # the folder says it: every test under test/graph/ is a graph test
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
