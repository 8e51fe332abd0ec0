"""coin-bench: the COIN multi-agent driving benchmark on SUMO.

`make_env(scenario, num_agents=None, seed=None, **overrides)` is the entry point to the environment. PettingZoo's
names are here too (docs/ecosystem.md): `parallel_env(...)` (the ParallelEnv, as make_env), `env(...)` (its AEC
form, PettingZoo's parallel_to_aec with its order checks) and `raw_env(...)` (the AEC form without them).
String ids for configs (`"coin_sumo/bottleneck-slots-v0"`, the fixed-slot form) are resolved by
`coin_sumo.wrappers.make`.
"""
from __future__ import annotations

__version__ = "0.1.0"

SCENARIOS = ("intersection", "roundabout", "bottleneck")


def make_env(scenario: str, num_agents: int | None = None, seed: int | None = None, **overrides):
    """Return the PettingZoo ParallelEnv of `scenario` (see coin_sumo.env.CoinDrivingEnv)."""
    from coin_sumo.env import CoinDrivingEnv

    return CoinDrivingEnv(scenario, num_agents=num_agents, seed=seed, **overrides)


def parallel_env(scenario: str = "bottleneck", num_agents: int | None = None, seed: int | None = None, **overrides):
    """PettingZoo's name for the ParallelEnv: the same as make_env (the benchmark scenario by default)."""
    return make_env(scenario, num_agents=num_agents, seed=seed, **overrides)


def env(scenario: str = "bottleneck", num_agents: int | None = None, seed: int | None = None, **overrides):
    """PettingZoo's name for the AEC form (parallel_to_aec, with its order-enforcing wrapper). Importing the
    subpackage coin_sumo.env puts it at this name; calling it does the same (coin_sumo/env/__init__.py)."""
    from coin_sumo.env import aec_env

    return aec_env(scenario, num_agents=num_agents, seed=seed, **overrides)


def raw_env(scenario: str = "bottleneck", num_agents: int | None = None, seed: int | None = None, **overrides):
    """The AEC form without PettingZoo's order-enforcing wrapper."""
    from coin_sumo.env import raw_aec_env

    return raw_aec_env(scenario, num_agents=num_agents, seed=seed, **overrides)


__all__ = ["make_env", "parallel_env", "env", "raw_env", "SCENARIOS", "__version__"]
