"""The Franka arms' (Panda / FER and FR3) constants that FCI fixes, in one place and importing nothing:
the joint count, the rated torques (FCI's recommended bound) and FCI's torque-rate bound. Sources:
../shared/reference/FCI.md; per-robot limits (q, q̇) live in :mod:`adbsmc_ros.core.robots`.
"""
from __future__ import annotations

__all__ = ["FRANKA_N_JOINTS", "FRANKA_TAU_MAX", "FCI_TAU_RATE_MAX"]

#: the Franka arms' joints (Panda and FR3)
FRANKA_N_JOINTS = 7
#: N·m per joint: FCI's recommended torque bound, the Panda's and the FR3's rated torques
FRANKA_TAU_MAX = (87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0)
#: N·m/s per joint: FCI's torque-rate bound (1 N·m per 1 ms cycle)
FCI_TAU_RATE_MAX = 1000.0
