"""The PettingZoo multi-agent driving environment (docs/design.md section 4)."""
from coin_sumo.env.env import OBS_DIM, OUTCOMES, STATE_DIM, ActionError, CoinDrivingEnv, EnvConfig, EnvUsageError
from coin_sumo.sim.sumo import SimulationInUseError

__all__ = ["CoinDrivingEnv", "EnvConfig", "ActionError", "EnvUsageError", "SimulationInUseError", "OBS_DIM",
           "STATE_DIM", "OUTCOMES"]
