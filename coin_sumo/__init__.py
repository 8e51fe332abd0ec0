"""coin-bench: the COIN multi-agent driving benchmark on SUMO.

`make_env(scenario, num_agents=None, seed=None, **overrides)` is the entry point to the environment. The names
MARL code looks for are here too (docs/ecosystem.md):

- PettingZoo's: `parallel_env(...)` (the ParallelEnv, as make_env), `env(...)` (its AEC form, PettingZoo's
  parallel_to_aec with its order checks) and `raw_env(...)` (the AEC form without them);
- string ids for configs: `make("coin_sumo/bottleneck-v0")` (the ParallelEnv), `"coin_sumo/bottleneck-slots-v0"`
  (`FixedSlots`, the fixed agent set TorchRL, SuperSuit/SB3 and AgileRL need), `"coin_sumo/bottleneck-aec-v0"`;
  keyword arguments go to make_env. Gymnasium's registry is not used: it holds single-agent `gymnasium.Env`s,
  and `gymnasium.make` wraps what it builds in single-agent checkers these multi-agent forms do not fit.
"""
from __future__ import annotations

import re
from typing import Any

__version__ = "0.1.0"

SCENARIOS = ("intersection", "roundabout", "bottleneck")
#: the forms a string id can name: "" the ParallelEnv, "slots" FixedSlots, "aec" the AEC env
ENV_FORMS = ("", "slots", "aec")
#: every built-in scenario's ids (a scenario file read in this process is named the same way)
ENV_IDS = tuple(f"coin_sumo/{s}{'-' + f if f else ''}-v0" for s in (*SCENARIOS, "straight") for f in ENV_FORMS)
_ID = re.compile(r"coin_sumo/(?P<scenario>.+?)(?:-(?P<form>slots|aec))?-v0")


def make_env(scenario: str, num_agents: int | None = None, seed: int | None = None, **overrides):
    """Return the PettingZoo ParallelEnv of `scenario` (see coin_sumo.env.CoinDrivingEnv)."""
    from coin_sumo.env import CoinDrivingEnv

    return CoinDrivingEnv(scenario, num_agents=num_agents, seed=seed, **overrides)


def parallel_env(scenario: str = "bottleneck", num_agents: int | None = None, seed: int | None = None, **overrides):
    """PettingZoo's name for the ParallelEnv: the same as make_env (the benchmark scenario by default)."""
    return make_env(scenario, num_agents=num_agents, seed=seed, **overrides)


def raw_env(scenario: str = "bottleneck", num_agents: int | None = None, seed: int | None = None, **overrides):
    """The AEC form (agents act one at a time; a step of the ParallelEnv after the last), without PettingZoo's
    order-enforcing wrapper."""
    from pettingzoo.utils.conversions import parallel_to_aec_wrapper

    return parallel_to_aec_wrapper(parallel_env(scenario, num_agents=num_agents, seed=seed, **overrides))


def aec_env(scenario: str = "bottleneck", num_agents: int | None = None, seed: int | None = None, **overrides):
    """The AEC form, as PettingZoo's parallel_to_aec gives it (with its order-enforcing wrapper)."""
    from pettingzoo.utils.conversions import parallel_to_aec

    return parallel_to_aec(parallel_env(scenario, num_agents=num_agents, seed=seed, **overrides))


#: PettingZoo's name for the AEC factory. Once the subpackage coin_sumo.env is imported, the attribute
#: `coin_sumo.env` is that package, which is callable to the same effect (coin_sumo/env/__init__.py)
env = aec_env


def make(env_id: str, **kwargs: Any):
    """The env a string id names (ENV_IDS; "coin_sumo/<scenario>[-slots|-aec]-v0"); kwargs go to make_env."""
    m = _ID.fullmatch(env_id) if isinstance(env_id, str) else None
    if m is None:
        from coin_sumo.names import nearest

        raise ValueError(f"unknown env id {env_id!r}{nearest(str(env_id), list(ENV_IDS))}; ids look like "
                         f"coin_sumo/<scenario>-v0, coin_sumo/<scenario>-slots-v0 or coin_sumo/<scenario>-aec-v0 "
                         f"(built in: {', '.join(ENV_IDS[::3])} ...)")
    scenario, form = m["scenario"], m["form"] or ""
    if form == "aec":
        return aec_env(scenario, **kwargs)
    par = make_env(scenario, **kwargs)
    if form == "slots":
        from coin_sumo.wrappers import FixedSlots

        return FixedSlots(par)
    return par


__all__ = ["make_env", "parallel_env", "env", "aec_env", "raw_env", "make", "ENV_IDS", "SCENARIOS", "__version__"]
