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
