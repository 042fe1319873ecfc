"""``colcon build`` of the package in a scratch workspace, then each executable resolved as ``ros2 run`` does.

``ros2 run <pkg> <exe>`` finds ``<prefix>/lib/<pkg>/<exe>`` with ``prefix =
ament_index_python.get_package_prefix(pkg)`` over ``AMENT_PREFIX_PATH`` and executes it. colcon's
default (isolated) layout puts the package prefix at ``install/<pkg>``; sourcing its setup files
would add that prefix to ``AMENT_PREFIX_PATH`` and its ``site-packages`` to ``PYTHONPATH`` — set
here by hand (there is no ``ros2`` CLI or shell sourcing in this environment).
"""
from __future__ import annotations

import contextlib
import glob
import importlib.util
import os
import subprocess
import sys
from pathlib import Path

import pytest

from helpers.paths import REPO

PKG = "adbsmc_ros"
REPO = Path(REPO)
VENV_BIN = Path(sys.executable).parent
#: executable -> module that provides its main() (setup.py console_scripts)
EXECUTABLES = {
    "mujoco_bridge": "sim_bridge.mujoco_bridge",
    "adbsmc": "adbsmc_ros.cli",
    "adbsmc_controller": "adbsmc_ros.nodes.controller_node",
    "disturbance_injector": "adbsmc_ros.nodes.injector_node",
    "bag_recorder": "adbsmc_ros.nodes.recorder_node",
}


@contextlib.contextmanager
def _environ(**values):
    old = {k: os.environ.get(k) for k in values}
    os.environ.update(values)
    try:
        yield
    finally:
        for k, v in old.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


@pytest.fixture(scope="module")
def workspace(tmp_path_factory):
    ws = tmp_path_factory.mktemp("colcon_ws")
    env = dict(os.environ)
    env["PATH"] = f"{VENV_BIN}{os.pathsep}{env.get('PATH', '')}"  # setup.py runs under the venv's python
    env.pop("AMENT_PREFIX_PATH", None)
    cmd = [str(VENV_BIN / "colcon"), "--log-base", str(ws / "log"), "build",
           "--base-paths", str(REPO), "--build-base", str(ws / "build"), "--install-base", str(ws / "install"),
           "--packages-select", PKG, "--event-handlers", "console_direct-"]
    proc = subprocess.run(cmd, cwd=ws, env=env, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, f"colcon build failed:\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}"
    prefix = ws / "install" / PKG
    site = glob.glob(str(prefix / "lib" / "python3*" / "site-packages"))
    assert len(site) == 1, f"no site-packages under {prefix}: {site}"
    run_env = dict(os.environ)
    run_env.update({
        "AMENT_PREFIX_PATH": str(prefix),
        "PYTHONPATH": site[0],
        "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST",
        "ROS_DOMAIN_ID": str(100 + os.getpid() % 130),
    })
    return {"ws": ws, "prefix": prefix, "site": Path(site[0]), "env": run_env}


def _ros2_run_path(workspace, exe: str) -> Path:
    """What ``ros2 run adbsmc_ros <exe>`` executes."""
    from ament_index_python.packages import get_package_prefix

    with _environ(AMENT_PREFIX_PATH=workspace["env"]["AMENT_PREFIX_PATH"]):
        prefix = get_package_prefix(PKG)
    assert Path(prefix) == workspace["prefix"], f"ament index resolved {PKG} to {prefix}"
    return Path(prefix) / "lib" / PKG / exe


def test_ament_index_and_share(workspace):
    from ament_index_python.packages import get_package_share_directory, get_packages_with_prefixes

    with _environ(AMENT_PREFIX_PATH=workspace["env"]["AMENT_PREFIX_PATH"]):
        assert PKG in get_packages_with_prefixes()
        share = Path(get_package_share_directory(PKG))
    assert (share / "package.xml").is_file()
    source_configs = sorted(p.name for p in (REPO / "config").glob("*.yaml"))
    installed = sorted(p.name for p in (share / "config").glob("*.yaml"))
    assert installed == source_configs, f"config/*.yaml not installed into {share / 'config'}"


def test_installed_modules_are_used(workspace):
    """With the install's site-packages first, the installed copy is imported (not the source tree)."""
    proc = subprocess.run([sys.executable, "-c", "import sim_bridge.mujoco_bridge as m; print(m.__file__)"],
                          env=workspace["env"], cwd=workspace["ws"], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    assert Path(proc.stdout.strip()).is_relative_to(workspace["site"]), proc.stdout


@pytest.mark.parametrize("exe", sorted(EXECUTABLES))
def test_ros2_run_help(workspace, exe):
    module = EXECUTABLES[exe]
    if importlib.util.find_spec(module.rsplit(".", 1)[0]) is None or not (
            REPO / (module.replace(".", "/") + ".py")).is_file():
        pytest.skip(f"{exe}: module {module} not written yet")
    path = _ros2_run_path(workspace, exe)
    assert path.is_file() and os.access(path, os.X_OK), f"{path} missing or not executable"
    shebang = path.read_text().splitlines()[0]
    assert shebang.startswith("#!") and Path(shebang[2:].split()[0]).exists(), shebang
    proc = subprocess.run([str(path), "--help"], env=workspace["env"], cwd=workspace["ws"],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, f"{exe} --help failed ({proc.returncode}):\n{proc.stdout}\n{proc.stderr}"
    assert "usage" in proc.stdout.lower(), proc.stdout
    if exe == "mujoco_bridge":
        for name in ("timing", "n_substeps", "joint_names", "duration", "command_timeout"):
            assert f"`{name}`" in proc.stdout, f"--help does not list parameter {name}"
