"""IPPO: independent PPO with parameter sharing on the individual reward (CoPO's IPPO baseline).

Every agent transition is a sample for one shared Gaussian policy pi(a | o) and one shared value
net V(o), trained with PPO on GAE of the agent's own reward. The rollout machinery (agents that
appear and leave, bootstrapping on truncation and cut-off, none on termination) is
``baselines.ppo_common``; IPPO adds nothing to it, which is what makes it the reference point.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

from baselines.ppo_common import PPOConfig, PPOCore


@dataclass
class IPPOConfig(PPOConfig):
    """IPPO uses CoPO's PPO settings unchanged (lr 3e-4, 1024 env steps, minibatch 512, 5 epochs, clip 0.3)."""


class IPPO(PPOCore):
    """PPO with parameter sharing over agents and the individual reward (CoPO: ``algo_ippo``)."""

    name: ClassVar[str] = "ippo"
    summary: ClassVar[str] = "PPO with parameter sharing, individual reward (CoPO's IPPO)"
    display_name: ClassVar[str] = "IPPO"
    table_group: ClassVar[str] = "table1"
    table_rank: ClassVar[int] = 0  #: row 1 of the paper's Table 1
    Config: ClassVar[type] = IPPOConfig
    needs_state: ClassVar[bool] = False
    needs_neighbours: ClassVar[bool] = False
