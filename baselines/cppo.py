"""CPPO: PPO with a centralised critic over the agent and its nearest neighbours (CoPO's CCPPO, concat mode).

The critic sees the agent's observation, then for each of its up to ``num_neighbours`` nearest other
agents within ``radius`` metres (nearest first, from the frame's positions ``states[:, :2]``) that
agent's observation and action and a 1 for "present"; missing slots are zeros (mask 0). With the
defaults: 91 + 4 x (91 + 2 + 1) = 467 inputs (CoPO's 463 plus the 4 mask flags). The policy stays
decentralised: pi(a | o).

The bootstrap input after a truncated or cut-off step is built from the same frame's next
observations and positions, with the neighbours' actions of that step (their next actions are not
known yet); within a rollout the next value is the next sample's own critic input.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar
from typing import Annotated

import numpy as np

from baselines.ppo_common import PPOConfig, PPOCore, nearest_neighbours
from coin_sumo.methods.base import JointFrame
from coin_sumo.methods.ranges import Range


@dataclass
class CPPOConfig(PPOConfig):
    """CoPO's PPO settings plus the centralised critic's neighbourhood."""

    num_neighbours: Annotated[int, Range(0, 256)] = 4  #: neighbour slots in the critic input (CoPO: 4)
    radius: Annotated[float, Range(0, None, open_lo=True)] = 40.0  #: neighbourhood radius in metres (CoPO: neighbours_distance = 40)

    def validate(self) -> None:
        super().validate()
        if self.num_neighbours < 0 or self.radius <= 0:
            raise ValueError(f"CPPOConfig: num_neighbours ({self.num_neighbours}) must be >= 0 and radius "
                             f"({self.radius}) > 0")


def concat_critic_input(obs: np.ndarray, actions: np.ndarray, positions: np.ndarray, k: int,
                        radius: float) -> np.ndarray:
    """[N, obs + k (obs + act + 1)]: own obs, then the k nearest neighbours' (obs, action, 1), zero-padded."""
    idx, valid = nearest_neighbours(positions, radius, k)
    n = len(obs)
    slot = np.concatenate([obs[idx], actions[idx], np.ones((n, k, 1), np.float32)], -1) if n else \
        np.zeros((0, k, obs.shape[1] + actions.shape[1] + 1), np.float32)
    slot = slot * valid[..., None]
    return np.concatenate([obs, slot.reshape(n, -1)], -1).astype(np.float32)


class CPPO(PPOCore):
    """PPO whose value net sees the agent and its k nearest neighbours within the radius, concatenated."""

    name: ClassVar[str] = "cppo"
    summary: ClassVar[str] = "PPO with a centralised critic over the agent and its 4 nearest neighbours within 40 m"
    display_name: ClassVar[str] = "CPPO"
    table_group: ClassVar[str] = "table1"
    table_rank: ClassVar[int] = 2  #: row 3 of the paper's Table 1
    Config: ClassVar[type] = CPPOConfig
    needs_state: ClassVar[bool] = True
    needs_neighbours: ClassVar[bool] = True
    value_out_std: ClassVar[float] = 1.0  #: CoPO's torch CCPPO model starts its value output at normc 1.0

    @property
    def critic_in_dim(self) -> int:
        return self.obs_dim + self.config.num_neighbours * (self.obs_dim + self.act_dim + 1)

    def critic_inputs(self, frame: JointFrame, pol_in: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        k, r = self.config.num_neighbours, self.config.radius
        act = np.asarray(frame.actions, np.float32)
        return (concat_critic_input(frame.obs, act, frame.states, k, r),
                concat_critic_input(frame.next_obs, act, frame.next_states, k, r))
