"""Wrappers that let MARL libraries written for a fixed set of agents drive the env, and string ids.

`FixedSlots(env)`: a fixed set of slot agents (TorchRL, SuperSuit's vector envs and SB3, AgileRL-style
trainers). `coin_sumo.wrappers.rllib`: an RLlib MultiAgentEnv over the dynamic agents (needs ray[rllib]).
`make(env_id, **kw)`: the env a string id names, for configs ("coin_sumo/bottleneck-slots-v0"). Gymnasium's
registry is not used: it holds single-agent `gymnasium.Env`s, and `gymnasium.make` wraps what it builds in
single-agent checkers these dict-of-agents forms do not fit.
"""
from __future__ import annotations

import re
from typing import Any

from coin_sumo.wrappers.fixed_slots import OUTCOME_CODES, FixedSlots

#: the forms an id can name: "" the ParallelEnv, "slots" FixedSlots over it, "aec" the AEC form
ENV_FORMS = ("", "slots", "aec")
#: the built-in scenarios' ids (a scenario file read in this process is named the same way)
ENV_IDS = tuple(f"coin_sumo/{s}{'-' + f if f else ''}-v0"
                for s in ("intersection", "roundabout", "bottleneck", "straight") for f in ENV_FORMS)
_ID = re.compile(r"coin_sumo/(?P<scenario>.+?)(?:-(?P<form>slots|aec))?-v0")


def make(env_id: str, **kwargs: Any):
    """The env a string id names (ENV_IDS; "coin_sumo/<scenario>[-slots|-aec]-v0"); kwargs go to make_env."""
    import coin_sumo

    m = _ID.fullmatch(env_id) if isinstance(env_id, str) else None
    if m is None:
        from coin_sumo.names import nearest

        raise ValueError(f"unknown env id {env_id!r}{nearest(str(env_id), list(ENV_IDS))}; ids look like "
                         f"coin_sumo/<scenario>-v0, coin_sumo/<scenario>-slots-v0 or coin_sumo/<scenario>-aec-v0 "
                         f"(built in: {', '.join(ENV_IDS[::3])} ...)")
    scenario, form = m["scenario"], m["form"] or ""
    if form == "aec":
        return coin_sumo.env(scenario, **kwargs)
    par = coin_sumo.make_env(scenario, **kwargs)
    return FixedSlots(par) if form == "slots" else par


__all__ = ["FixedSlots", "OUTCOME_CODES", "make", "ENV_IDS"]
