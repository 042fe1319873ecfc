"""``ros2 launch adbsmc_ros sim.launch.py [controller:=adbsmc] [scenario:=impact] [timing:=lockstep] [duration:=8.0]
[out:=out/launch] [params_file:=FILE]``: the graph of ``adbsmc run`` — bag_recorder, mujoco_bridge, disturbance_injector,
adbsmc_controller — from :func:`adbsmc_ros.graph.description.sim_graph`, the description ``adbsmc run``
starts too. ``adbsmc report out/launch/bag`` computes the metrics afterwards.
"""
from __future__ import annotations

import os
import sys


def _specs(controller="adbsmc", scenario="impact", timing="lockstep", duration=None, out="out/launch", config="",
           params_file=""):
    from adbsmc_ros.core.config import load_panda_setup
    from adbsmc_ros.core.scenarios import load_scenario
    from adbsmc_ros.graph.description import sim_graph

    setup = load_panda_setup(config or None)
    T = load_scenario(scenario).duration if duration in (None, "") else float(duration)
    out = os.path.abspath(out)
    return sim_graph(controller, scenario, T, timing, setup.control_dt, setup.reference(0.0).q_d, setup.joint_names,
                     os.path.join(out, "bag"), summary_path=os.path.join(out, "bridge.json"),
                     config=os.path.abspath(config) if config else "", params_file=params_file or "")


def _launch_setup(context, *args, **kwargs):
    sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
    from _description import to_actions

    get = context.launch_configurations.get
    return to_actions(_specs(get("controller"), get("scenario"), get("timing"), get("duration"), get("out"),
                             get("config"), get("params_file")))


def generate_launch_description():
    from launch import LaunchDescription
    from launch.actions import DeclareLaunchArgument, OpaqueFunction

    return LaunchDescription([
        DeclareLaunchArgument("controller", default_value="adbsmc",
                              description="adbsmc, smc, aismc, t2f_sfosmc, impedance, impedance_ed, ctpd"),
        DeclareLaunchArgument("scenario", default_value="impact", description="random, joint_step, impact, w_q"),
        DeclareLaunchArgument("timing", default_value="lockstep", description="lockstep or realtime"),
        DeclareLaunchArgument("duration", default_value="", description="sim seconds ('' = the scenario's)"),
        DeclareLaunchArgument("out", default_value="out/launch", description="bag and summary folder"),
        DeclareLaunchArgument("config", default_value="", description="panda setup file ('' = config/panda.yaml)"),
        DeclareLaunchArgument("params_file", default_value="", description="a ROS 2 parameter file for every node "
                              "(e.g. config/graph.yaml); a /** key no node declares stops the launch"),
        OpaqueFunction(function=_launch_setup),
    ])
