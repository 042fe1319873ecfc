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
    from adbsmc_ros.experiments.two_dof import load_paper_config

    return load_paper_config()


@pytest.fixture
def rng():
    return np.random.default_rng(12345)


@pytest.fixture(scope="session")
def franka_sim(tmp_path_factory):
    """franka-sim on a private 127.0.0.1:1337 (its own network namespace), for the fci_bridge tests.

    Session-scoped but only started when a test asks for it (the idle server costs a quarter core);
    stopped by PID (SIGTERM) at the end of the session."""
    from adbsmc_ros.experiments.franka_sim_peer import FrankaSimPeer

    peer = FrankaSimPeer(tmp_path_factory.mktemp("franka_sim") / "server.log")
    peer.start()
    try:
        yield peer
    finally:
        peer.stop()
