"""ITD3: independent TD3 with parameter sharing, individual reward only (COIN paper's ITD3 baseline).

Every agent transition is an independent single-agent sample: one shared actor mu(o) and one
shared pair of critics Q(o, a) trained on the individual reward with TD3's clipped double-Q
target. It ignores every other agent, which is what makes it the "selfish" reference point.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import torch

from coin_sumo.methods.nets import Actor, TwinQ
from coin_sumo.methods.replay import ReplayBatch
from coin_sumo.methods.td3 import TD3Config, TD3Core, mse, td_target


@dataclass
class ITD3Config(TD3Config):
    """ITD3 uses the TD3-family defaults unchanged (paper section 5.1)."""


class ITD3(TD3Core):
    """TD3 with parameter sharing over agents and the individual reward (Fujimoto et al. 2018)."""

    name: ClassVar[str] = "itd3"
    summary: ClassVar[str] = "TD3 with parameter sharing, individual reward only"
    display_name: ClassVar[str] = "ITD3"
    table_group: ClassVar[str] = "table1"
    table_rank: ClassVar[int] = 4  #: row 5 of the paper's Table 1
    Config: ClassVar[type] = ITD3Config
    needs_state: ClassVar[bool] = False
    needs_neighbours: ClassVar[bool] = False

    def build(self) -> None:
        self.actor = Actor(self.obs_dim, self.act_dim, self.config.hidden)
        self.critic = TwinQ(self.obs_dim, self.act_dim, self.config.hidden)

    def target(self, batch: ReplayBatch) -> torch.Tensor:
        """y = r + gamma (1 - terminated) min_k Q_k,targ(o', a'), a' the smoothed target action (Eq. 8)."""
        with torch.no_grad():
            a2 = self.smoothed_target_action(batch.next_obs)
            q1n, q2n = self.critic_target(batch.next_obs, a2)
            return td_target(batch.rewards, batch.terminated, q1n, q2n, self.config.gamma)

    def critic_loss(self, batch: ReplayBatch) -> tuple[torch.Tensor, dict[str, float]]:
        y = self.target(batch)
        q1, q2 = (q.float() for q in self.critic(batch.obs, batch.actions))  # fp32 under bf16 autocast too
        loss = mse(q1, y) + mse(q2, y)
        return loss, {"critic_loss": float(loss.detach()), "q1": float(q1.detach().mean())}

    def actor_loss(self, batch: ReplayBatch) -> tuple[torch.Tensor, dict[str, float]]:
        loss = -self.critic.q1_only(batch.obs, self.actor(batch.obs)).float().mean()
        return loss, {"actor_loss": float(loss.detach())}
