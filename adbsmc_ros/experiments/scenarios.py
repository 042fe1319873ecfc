"""Re-export of :mod:`adbsmc_ros.core.robot_setup` (the scenarios and the Panda setup moved there, below
the nodes); kept so that ``from adbsmc_ros.experiments.scenarios import ...`` still works."""
from adbsmc_ros.core.robot_setup import (  # noqa: F401
    PANDA_SCHEMA,
    SCENARIO_SCHEMAS,
    SCENARIOS,
    PandaSetup,
    Scenario,
    load_panda_setup,
    load_scenario,
)

__all__ = ["SCENARIOS", "SCENARIO_SCHEMAS", "Scenario", "load_scenario", "PANDA_SCHEMA", "PandaSetup",
           "load_panda_setup"]
