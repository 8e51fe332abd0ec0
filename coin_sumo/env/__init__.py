"""The PettingZoo multi-agent driving environment (docs/design.md section 4)."""
import sys
import types

from coin_sumo.env.env import OBS_DIM, OUTCOMES, STATE_DIM, ActionError, CoinDrivingEnv, EnvConfig, EnvUsageError
from coin_sumo.sim.sumo import SimulationInUseError

__all__ = ["CoinDrivingEnv", "EnvConfig", "ActionError", "EnvUsageError", "SimulationInUseError", "OBS_DIM",
           "STATE_DIM", "OUTCOMES"]


class _CallableModule(types.ModuleType):
    """Importing this package sets the attribute `coin_sumo.env` to it, over PettingZoo's factory
    `coin_sumo.env(...)` (the AEC form): calling the package is calling that factory."""

    def __call__(self, *args, **kwargs):
        from coin_sumo import aec_env

        return aec_env(*args, **kwargs)


sys.modules[__name__].__class__ = _CallableModule
