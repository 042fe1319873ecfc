"""ament_python package adbsmc_ros: the controller side (adbsmc_ros) and the plant side (sim_bridge).

Four small C extensions (the compiled path, docs/speed.md) are built against the installed numpy's
headers; they are optional: without a compiler the package installs and runs on its numpy path.
"""
from glob import glob

from setuptools import Extension, find_packages, setup

package_name = "adbsmc_ros"


def _kernel_extensions():
    try:
        import numpy
    except ImportError:  # no numpy at build time: the numpy path only
        return []
    # the C of each layer (docs/speed.md, "The compiled path"): an extension sees the headers of its own
    # layer and of the layers below it, no others (the layers of .importlinter, for the C)
    core, fci, sim = "adbsmc_ros/core/csrc", "adbsmc_ros/fci/csrc", "sim_bridge/csrc"
    # IEEE arithmetic as numpy's: no fused multiply-add, no fast-math
    flags = {"extra_compile_args": ["-O2", "-ffp-contract=off", "-fno-fast-math", "-std=c11"], "optional": True}

    def ext(name, sources, layers, **kw):
        return Extension(name, sources, include_dirs=[numpy.get_include(), *layers],
                         depends=sorted(h for d in layers for h in glob(d + "/*.h")), **flags, **kw)

    return [
        ext("adbsmc_ros.core._kernels",
            ["adbsmc_ros/core/_kernels.c", *(f"{core}/bind_{part}.c" for part in ("laws", "signals", "marshal"))],
            [core], define_macros=[("K_ARRAY_API", "adbsmc_core_kernels_ARRAY_API")]),
        ext("adbsmc_ros.fci._fci_kernels", ["adbsmc_ros/fci/_fci_kernels.c"], [core, fci]),
        ext("sim_bridge._plant_kernels", ["sim_bridge/_plant_kernels.c"], [core, sim]),
        ext("adbsmc_ros.offline._loop_kernels", ["adbsmc_ros/offline/_loop_kernels.c"], [core, sim]),
    ]


setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(include=["adbsmc_ros", "adbsmc_ros.*", "sim_bridge", "sim_bridge.*"]),
    ext_modules=_kernel_extensions(),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        ("share/" + package_name + "/config", glob("config/*.yaml")),
        ("share/" + package_name + "/launch", glob("launch/*.py")),
    ],
    package_data={"adbsmc_ros": ["models/*.urdf", "report/assets/*"]},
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
            "foxglove_relay = adbsmc_ros.nodes.foxglove_relay:main",
        ],
    },
)
