"""The PettingZoo multi-agent driving environment (docs/design.md section 4)."""
import sys
import types

from coin_sumo.env.env import OBS_DIM, OUTCOMES, STATE_DIM, ActionError, CoinDrivingEnv, EnvConfig, EnvUsageError
from coin_sumo.sim.sumo import SimulationInUseError

__all__ = ["CoinDrivingEnv", "EnvConfig", "ActionError", "EnvUsageError", "SimulationInUseError", "OBS_DIM",
           "STATE_DIM", "OUTCOMES", "aec_env", "raw_aec_env"]


def raw_aec_env(scenario: str = "bottleneck", num_agents: int | None = None, seed: int | None = None, **overrides):
    """The AEC form (agents act one at a time; the ParallelEnv steps after the last), without PettingZoo's
    order-enforcing wrapper (PettingZoo's raw_env)."""
    from pettingzoo.utils.conversions import parallel_to_aec_wrapper

    return parallel_to_aec_wrapper(CoinDrivingEnv(scenario, num_agents=num_agents, seed=seed, **overrides))


def aec_env(scenario: str = "bottleneck", num_agents: int | None = None, seed: int | None = None, **overrides):
    """The AEC form as PettingZoo's parallel_to_aec gives it (with its order-enforcing wrapper)."""
    from pettingzoo.utils.conversions import parallel_to_aec

    return parallel_to_aec(CoinDrivingEnv(scenario, num_agents=num_agents, seed=seed, **overrides))


class _CallableModule(types.ModuleType):
    """Importing this package sets the attribute `coin_sumo.env` to it, over PettingZoo's factory
    `coin_sumo.env(...)` (the AEC form): calling the package is calling that factory."""

    def __call__(self, *args, **kwargs):
        return aec_env(*args, **kwargs)


sys.modules[__name__].__class__ = _CallableModule
