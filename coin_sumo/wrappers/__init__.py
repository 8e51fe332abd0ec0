"""Wrappers that let MARL libraries written for a fixed set of agents drive the env.

`FixedSlots(env)`: a fixed set of slot agents (TorchRL, SuperSuit's vector envs, AgileRL-style
trainers). `coin_sumo.wrappers.rllib`: an RLlib MultiAgentEnv over the dynamic agents (needs ray[rllib]).
"""
from coin_sumo.wrappers.fixed_slots import OUTCOME_CODES, FixedSlots

__all__ = ["FixedSlots", "OUTCOME_CODES"]
