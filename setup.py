"""ament_python package adbsmc_ros: the controller side (adbsmc_ros) and the plant side (sim_bridge)."""
from glob import glob

from setuptools import find_packages, setup

package_name = "adbsmc_ros"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(include=["adbsmc_ros", "adbsmc_ros.*", "sim_bridge", "sim_bridge.*"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        ("share/" + package_name + "/config", glob("config/*.yaml")),
        ("share/" + package_name + "/launch", glob("launch/*.py")),
    ],
    package_data={"adbsmc_ros": ["models/*.urdf"]},
    include_package_data=True,
    install_requires=["setuptools"],
    zip_safe=False,
    maintainer="adbsmc_ros developers",
    maintainer_email="dev@adbsmc-ros.invalid",
    description="ADBSMC controller, baselines, FCI-like MuJoCo Panda bridge, injector and reports for ROS 2 Jazzy",
    license="BSD-3-Clause",
    tests_require=["pytest"],
    entry_points={
        "console_scripts": [
            "adbsmc = adbsmc_ros.cli:main",
            "mujoco_bridge = sim_bridge.mujoco_bridge:main",
            "fci_bridge = adbsmc_ros.hardware.fci_bridge:main",
            "adbsmc_controller = adbsmc_ros.nodes.controller_node:main",
            "disturbance_injector = adbsmc_ros.nodes.injector_node:main",
            "bag_recorder = adbsmc_ros.nodes.recorder_node:main",
        ],
    },
)
