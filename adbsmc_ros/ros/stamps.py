"""builtin_interfaces/Time in place: integer nanoseconds in and out (no allocation).
"""
from __future__ import annotations



def stamp_ns(stamp) -> int:
    """builtin_interfaces/Time → integer nanoseconds."""
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def set_stamp(stamp, t_ns: int) -> None:
    """Write integer nanoseconds ``t_ns`` ≥ 0 into a builtin_interfaces/Time in place."""
    stamp.sec = t_ns // 1_000_000_000
    stamp.nanosec = t_ns % 1_000_000_000
