"""What ``adbsmc bench`` times, and its targets, by name: one import for the bench command
(:mod:`~adbsmc_ros.bench.record`) and its tests. Each job is its own module; this one only names them.

- :mod:`~adbsmc_ros.bench.targets`: the record's keys, the targets (every figure beside the floor it is
  judged against, measured in the same run: absolute times on shared 2-core machines are not stable;
  ratios compare), the table;
- :mod:`~adbsmc_ros.bench.timers`: in this process (controller steps, the node cycle, offline runs);
- :mod:`~adbsmc_ros.bench.probes`: on graphs of processes (echo floor, lockstep, realtime);
- :mod:`~adbsmc_ros.bench.fci_peer`: the hardware path against franka-sim;
- :mod:`~adbsmc_ros.bench.make_run`: ``make run`` as a user runs it;
- :mod:`~adbsmc_ros.bench.profile`: py-spy on every node.

Every key and target: docs/speed.md.
"""
from __future__ import annotations

from adbsmc_ros.bench.fci_peer import (FCI_PEER_SECONDS, FCI_PEER_SERVER_NICENESS, FCI_PEER_SERVER_PRIORITY,
                                       SERVER_PACE_HELD, fci_peer, fci_peer_record)
from adbsmc_ros.bench.make_run import make_run
from adbsmc_ros.bench.probes import (REALTIME_STARTUP, RT_PRIORITIES, RT_TIME_LIMIT_S, SAMPLE_PERIOD, bridge_lockstep,
                                     echo_cpu, echo_floor, graph_accounting, graph_lockstep, graph_realtime,
                                     realtime_record, rss_mb)
from adbsmc_ros.bench.profile import format_profile, profile_graph
from adbsmc_ros.bench.targets import (CONTROLLER_NAMES, GRAPH_NODES, REQUIRED_KEYS, TARGETS, evaluate_targets,
                                      format_table, missing_keys, percentiles_us, under_fifo)
from adbsmc_ros.bench.timers import offline_rtf, time_controller_steps, time_node_cycle

__all__ = [
    "FCI_PEER_SECONDS", "FCI_PEER_SERVER_NICENESS", "FCI_PEER_SERVER_PRIORITY", "SERVER_PACE_HELD", "fci_peer",
    "fci_peer_record", "make_run", "REALTIME_STARTUP", "RT_PRIORITIES", "RT_TIME_LIMIT_S", "SAMPLE_PERIOD",
    "bridge_lockstep", "echo_cpu", "echo_floor", "graph_accounting", "graph_lockstep", "graph_realtime",
    "realtime_record", "rss_mb", "format_profile", "profile_graph", "CONTROLLER_NAMES", "GRAPH_NODES", "REQUIRED_KEYS",
    "TARGETS", "evaluate_targets", "format_table", "missing_keys", "percentiles_us", "under_fifo", "offline_rtf",
    "time_controller_steps", "time_node_cycle",
]
