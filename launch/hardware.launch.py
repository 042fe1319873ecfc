"""``ros2 launch adbsmc_ros hardware.launch.py robot_ip:=172.16.0.2 [arm_id:=fr3] [controller:=adbsmc]
[scenario:=joint_step] [bag:=adbsmc_bag]``: franka_bringup's ``franka.launch.py`` (included), the
ros2_control forward effort controller ``effort_controller`` spawned into its controller_manager, our
``adbsmc_controller`` and ``disturbance_injector`` (target controller) on ``/franka/joint_states``,
and ``ros2 bag record`` of the regression topics — from
:func:`adbsmc_ros.graph.description.hardware_graph`. Not tried on hardware by us (docs/hardware.md):
check franka_bringup's launch-argument names for your franka_ros2 release.
"""
from __future__ import annotations

import os
import sys


def _specs(arm_id="fr3", robot_ip="172.16.0.2", controller="adbsmc", scenario="joint_step", bag="adbsmc_bag",
           config=""):
    from ament_index_python.packages import get_package_share_directory

    from adbsmc_ros.graph.description import hardware_graph

    return hardware_graph(controller, scenario, arm_id, robot_ip, bag, config=config,
                          share_dir=get_package_share_directory("adbsmc_ros"))


def _launch_setup(context, *args, **kwargs):
    sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
    from _description import to_actions

    get = context.launch_configurations.get
    return to_actions(_specs(get("arm_id"), get("robot_ip"), get("controller"), get("scenario"), get("bag"),
                             get("config")))


def generate_launch_description():
    from launch import LaunchDescription
    from launch.actions import DeclareLaunchArgument, OpaqueFunction

    return LaunchDescription([
        DeclareLaunchArgument("robot_ip", description="hostname or IP of the robot's FCI"),
        DeclareLaunchArgument("arm_id", default_value="fr3", description="fr3 (libfranka >= 0.10) or fer (Panda)"),
        DeclareLaunchArgument("controller", default_value="adbsmc",
                              description="adbsmc, smc, aismc, t2f_sfosmc, impedance, impedance_ed, ctpd"),
        DeclareLaunchArgument("scenario", default_value="joint_step", description="random, joint_step, impact, w_q"),
        DeclareLaunchArgument("bag", default_value="adbsmc_bag", description="output bag folder (must not exist)"),
        DeclareLaunchArgument("config", default_value="", description="panda setup file ('' = config/panda.yaml)"),
        OpaqueFunction(function=_launch_setup),
    ])
