"""The step tag: which state a Float64MultiArray (a command, a joint disturbance) answers.

``layout.dim[0].label == STEP_LABEL`` and ``layout.data_offset == k mod 2³²`` mean "answers state k"
(:class:`~adbsmc_ros.fci.bridge_loop.BridgeLoop` matches commands by it; ros2_control ignores the
layout). The one home of the label, the bound and reading / writing a message's tag: the loop, the
nodes, the bags and replay all use these. Duck-typed on the message layout (no rclpy). docs/ros_graph.md.
"""
from __future__ import annotations

__all__ = ["STEP_LABEL", "U32", "step_of_stamp", "read_tag", "write_tag"]

#: layout.dim[0].label of a Float64MultiArray tagged with the step k of the state it answers
STEP_LABEL = "step"
#: the tag lives in layout.data_offset (uint32): k mod 2³²
U32 = 0xFFFFFFFF


def step_of_stamp(t_ns: int, dt_ns: int) -> int:
    """The tag of a state stamped ``t_ns`` [ns] at control period ``dt_ns`` [ns]: round(t / dt) mod 2³²."""
    return int(round(t_ns / dt_ns)) & U32


def read_tag(layout) -> int | None:
    """The step a message's ``layout`` (std_msgs/MultiArrayLayout) is tagged with, or None when untagged."""
    dims = layout.dim
    return int(layout.data_offset) if (len(dims) > 0 and dims[0].label == STEP_LABEL) else None


def write_tag(layout, k: int) -> None:
    """Tag ``layout`` with step ``k`` (its ``dim[0]`` must be labelled :data:`STEP_LABEL`, set once)."""
    layout.data_offset = int(k) & U32
