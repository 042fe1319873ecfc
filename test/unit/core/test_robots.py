"""Robot models: panda | fr3 | a URDF path | robot_description, with the robot's joints and limits."""
import xml.etree.ElementTree as ET

import numpy as np
import pytest
from numpy.testing import assert_allclose

from adbsmc_ros.core.params import ParameterError
from adbsmc_ros.core.config import load_panda_setup
from adbsmc_ros.core.robots import FR3_ARM_JOINTS, HOME, fr3_urdf_path, robot_model, robot_spec

FR3_START = [0.0, 0.0, 0.0, -1.57, 0.0, 1.57, 0.785]  # franka-sim's start pose


def _urdf_masses(path):
    root = ET.parse(path).getroot()
    return sum(float(m.get("value")) for m in root.iter("mass"))


def test_fr3_model_is_the_urdf_with_its_joints_and_published_limits():
    spec = robot_spec("fr3")
    assert spec.joint_names == FR3_ARM_JOINTS
    model = robot_model(spec)
    # total mass of the Pinocchio model (every link, fixed frames merged) = the URDF's <mass> tags
    assert_allclose(sum(i.mass for i in model.model.inertias), _urdf_masses(fr3_urdf_path()), rtol=1e-12)
    # Franka's published FR3 limits lie inside the URDF's (slightly wider) joint ranges and velocities
    assert np.all(np.asarray(spec.q_min) >= model.lower - 1e-12)
    assert np.all(np.asarray(spec.q_max) <= model.upper + 1e-12)
    # home and franka-sim's start pose are within the FR3 limits (the Panda's q6 range differs)
    for q in (HOME, FR3_START):
        assert np.all(np.asarray(q) > spec.q_min) and np.all(np.asarray(q) < spec.q_max)
    # the FR3 differs from the Panda: heavier links (URDF: 2.2-2.9 kg against 0.65-4.97 kg)
    panda = robot_model(robot_spec("panda"))
    assert not np.allclose(model.mass_matrix(HOME), panda.mass_matrix(HOME), rtol=0.05)


def test_urdf_path_and_robot_description_give_the_same_model():
    by_name = robot_model(robot_spec("fr3"))
    by_path = robot_model(robot_spec(fr3_urdf_path()))
    with open(fr3_urdf_path(), encoding="utf-8") as fh:
        by_text = robot_model(robot_spec("ignored", robot_description=fh.read()))
    spec_path = robot_spec(fr3_urdf_path())
    assert spec_path.joint_names == FR3_ARM_JOINTS
    for m in (by_path, by_text):
        assert_allclose(m.mass_matrix(FR3_START), by_name.mass_matrix(FR3_START), rtol=0, atol=1e-14)
        assert_allclose(m.gravity(FR3_START), by_name.gravity(FR3_START), rtol=0, atol=1e-12)
    with pytest.raises(ParameterError, match="robot"):
        robot_spec("ur5")


def test_armature_adds_to_the_mass_matrix_diagonal_only():
    spec = robot_spec("fr3")
    a = np.array([0.6057, 0.6057, 0.4625, 0.4625, 0.2055, 0.2055, 0.2055])
    bare, with_a = robot_model(spec), robot_model(spec, a)
    assert_allclose(with_a.mass_matrix(FR3_START) - bare.mass_matrix(FR3_START), np.diag(a), atol=1e-12)
    # forward dynamics agree with M⁻¹(τ − G) of the same (armature) model: ABA includes it too
    tau = np.linspace(-1, 1, 7)
    assert_allclose(with_a.aba(FR3_START, np.zeros(7), tau),
                    np.linalg.solve(with_a.mass_matrix(FR3_START), tau - with_a.gravity(FR3_START)), atol=1e-10)


def test_fr3_setup_follows_the_robot():
    fr3 = load_panda_setup("fr3", {"reference.q0": FR3_START})
    assert fr3.robot.name == "fr3" and fr3.joint_names == FR3_ARM_JOINTS
    # the observer rule is computed from the FR3 model (with its armature) at reference.q0
    M = fr3.model.mass_matrix(FR3_START)
    assert_allclose(fr3.gains["adbsmc"]["X_inv"], 50.0 * np.diag(M), rtol=1e-12)
    lam = np.linalg.eigvals(np.diag(fr3.gains["adbsmc"]["X_inv"]) @ np.linalg.inv(M)).real
    assert lam.max() * fr3.control_dt < 0.2  # well inside the 1 ms hold's stability (the Panda's: 0.19)
    panda = load_panda_setup()
    assert panda.robot.name == "panda" and panda.joint_names[0] == "panda_joint1"
    with pytest.raises(ParameterError, match="joint_names"):
        load_panda_setup("fr3", {"joint_names": [f"panda_joint{i}" for i in range(1, 8)]})
