"""coin-bench: the COIN multi-agent driving benchmark on SUMO.

`make_env(scenario, num_agents=None, seed=None, **overrides)` is the entry point to the environment.
"""
from __future__ import annotations

__version__ = "0.1.0"

SCENARIOS = ("intersection", "roundabout", "bottleneck")


def make_env(scenario: str, num_agents: int | None = None, seed: int | None = None, **overrides):
    """Return the PettingZoo ParallelEnv of `scenario` (see coin_sumo.env.CoinDrivingEnv)."""
    from coin_sumo.env import CoinDrivingEnv

    return CoinDrivingEnv(scenario, num_agents=num_agents, seed=seed, **overrides)


__all__ = ["make_env", "SCENARIOS", "__version__"]
