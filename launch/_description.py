"""Shared helper of the launch files: turn the plain-data graph description into launch actions.

Imported lazily by ``sim.launch.py`` / ``hardware.launch.py`` (``launch`` and ``launch_ros`` are only
needed when ``ros2 launch`` runs them; the description itself is :mod:`adbsmc_ros.graph.description`).
"""
from __future__ import annotations


def to_actions(specs, launch_dir: str | None = None):
    """NodeSpec / ProcessSpec / IncludeSpec → launch_ros.Node / ExecuteProcess / IncludeLaunchDescription."""
    import os

    from launch.actions import ExecuteProcess, IncludeLaunchDescription
    from launch.launch_description_sources import PythonLaunchDescriptionSource
    from launch_ros.actions import Node

    from adbsmc_ros.graph.description import IncludeSpec, NodeSpec, ProcessSpec

    actions = []
    for spec in specs:
        if isinstance(spec, NodeSpec):
            actions.append(Node(**spec.launch_kwargs()))
        elif isinstance(spec, ProcessSpec):
            actions.append(ExecuteProcess(cmd=list(spec.cmd), output="screen", name=spec.key))
        elif isinstance(spec, IncludeSpec):
            from ament_index_python.packages import get_package_share_directory

            path = os.path.join(get_package_share_directory(spec.package), "launch", spec.launch_file)
            actions.append(IncludeLaunchDescription(PythonLaunchDescriptionSource(path),
                                                    launch_arguments=list(spec.arguments.items())))
        else:  # pragma: no cover - the description only has these three kinds
            raise TypeError(f"unknown graph element {spec!r}")
    return actions
