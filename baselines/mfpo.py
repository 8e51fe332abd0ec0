"""MFPO: PPO with a mean-field critic (CoPO's CCPPO in "mf" mode, the benchmark's "Mean Field").

The critic sees the agent's observation, the mean observation and the mean action of the other
agents within ``radius`` (10 m) in the same frame (positions ``states[:, :2]``), zeros when there
are none: 91 + 91 + 2 = 184 inputs. The policy stays decentralised: pi(a | o). Bootstrap inputs
after a truncated or cut-off step use the frame's next observations and positions with that
step's actions.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar
from typing import Annotated

import numpy as np

from baselines.ppo_common import PPOConfig, PPOCore, neighbour_mask, neighbour_mean
from coin_sumo.methods.base import JointFrame
from coin_sumo.methods.ranges import Range


@dataclass
class MFPOConfig(PPOConfig):
    """CoPO's PPO settings plus the mean-field neighbourhood."""

    radius: Annotated[float, Range(0, None, open_lo=True)] = 10.0  #: mean-field neighbourhood radius in metres (CoPO: mf_nei_distance = 10)

    def validate(self) -> None:
        super().validate()
        if self.radius <= 0:
            raise ValueError(f"MFPOConfig.radius = {self.radius!r} must be > 0")


def mean_field_critic_input(obs: np.ndarray, actions: np.ndarray, positions: np.ndarray, radius: float) -> np.ndarray:
    """[N, 2 obs + act]: own obs, mean obs and mean action over the others within ``radius`` (zeros if none)."""
    mask = neighbour_mask(positions, radius)
    return np.concatenate([obs, neighbour_mean(obs, mask), neighbour_mean(actions, mask)], -1).astype(np.float32)


class MFPO(PPOCore):
    """PPO whose value net sees own obs + the mean obs and mean action of the neighbours within 10 m."""

    name: ClassVar[str] = "mfpo"
    summary: ClassVar[str] = "PPO with a mean-field critic: own obs + mean obs and action of neighbours within 10 m"
    display_name: ClassVar[str] = "MFPO"
    table_group: ClassVar[str] = "table1"
    table_rank: ClassVar[int] = 1  #: row 2 of the paper's Table 1
    Config: ClassVar[type] = MFPOConfig
    needs_state: ClassVar[bool] = True
    needs_neighbours: ClassVar[bool] = True
    value_out_std: ClassVar[float] = 1.0  #: CoPO's torch CCPPO model starts its value output at normc 1.0

    @property
    def critic_in_dim(self) -> int:
        return 2 * self.obs_dim + self.act_dim

    def critic_inputs(self, frame: JointFrame, pol_in: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        act = np.asarray(frame.actions, np.float32)
        return (mean_field_critic_input(frame.obs, act, frame.states, self.config.radius),
                mean_field_critic_input(frame.next_obs, act, frame.next_states, self.config.radius))
