"""my_method.py: a complete coin-bench method plugin (copy it, rename the class and `name`, edit).

A small independent DDPG with parameter sharing: one actor mu(o) and one critic Q(o, a) shared by
all agents, trained from the joint-frame replay buffer on the individual reward.

    coin-bench list --plugin my_method.py
    coin-bench train --plugin my_method.py --method my-ddpg --scenario bottleneck --steps 20000 --out runs/my-ddpg
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

from coin_sumo.methods.base import JointFrame, Method
from coin_sumo.methods.replay import JointReplay


@dataclass
class MyDDPGConfig:
    hidden: int = 64  #: hidden units of the actor and the critic
    lr: float = 1e-3  #: Adam learning rate of both networks
    gamma: float = 0.99  #: discount factor
    batch_size: int = 128  #: agent transitions per update
    noise: float = 0.2  #: std of the Gaussian exploration noise
    buffer_size: int = 100_000  #: replay capacity, in agent transitions
    learning_starts: int = 500  #: agent transitions stored before the first update


class MyDDPG(Method):
    name = "my-ddpg"
    summary = "example plugin: independent DDPG with parameter sharing"
    display_name = "MyDDPG"  # its label in the report (default: name); a Table 1 row after the paper's methods
    Config = MyDDPGConfig
    on_policy = False  # learns from a replay buffer
    needs_state = False  # no centralised state in training
    needs_neighbours = False  # ignores the other agents

    def __init__(self, obs_dim, state_dim, act_dim, config=None, device="auto", seed=0):
        super().__init__(obs_dim, state_dim, act_dim, config, device, seed)  # sets self.config, self.device
        c = self.config
        torch.manual_seed(seed)
        self.actor = nn.Sequential(nn.Linear(obs_dim, c.hidden), nn.ReLU(), nn.Linear(c.hidden, act_dim),
                                   nn.Tanh()).to(self.device)
        self.critic = nn.Sequential(nn.Linear(obs_dim + act_dim, c.hidden), nn.ReLU(),
                                    nn.Linear(c.hidden, 1)).to(self.device)
        self.actor_opt = torch.optim.Adam(self.actor.parameters(), lr=c.lr)
        self.critic_opt = torch.optim.Adam(self.critic.parameters(), lr=c.lr)
        self.replay = JointReplay(c.buffer_size, obs_dim, state_dim, act_dim, seed=seed)
        self.rng = np.random.default_rng(seed)

    def act(self, obs: np.ndarray, agent_ids: list[str], states: np.ndarray | None = None,
            deterministic: bool = False) -> np.ndarray:
        with torch.no_grad():
            a = self.actor(torch.as_tensor(obs, dtype=torch.float32, device=self.device)).cpu().numpy()
        if not deterministic:
            a = a + self.rng.normal(0.0, self.config.noise, a.shape)
        return np.clip(a, -1.0, 1.0).astype(np.float32)

    def observe(self, frame: JointFrame) -> None:
        self.replay.add(frame)  # the whole step, once; agents are indexed into it

    def update_due(self, env_steps: int) -> bool:
        return len(self.replay) >= self.config.learning_starts

    def q(self, obs: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        return self.critic(torch.cat([obs, actions], dim=-1)).squeeze(-1)

    def update(self) -> dict[str, float]:
        c = self.config
        b = self.replay.sample(c.batch_size, self.device, others=False)
        with torch.no_grad():  # truncated agents bootstrap; only terminated ones do not
            y = b.rewards + c.gamma * (1.0 - b.terminated) * self.q(b.next_obs, self.actor(b.next_obs))
        critic_loss = ((self.q(b.obs, b.actions) - y) ** 2).mean()
        self.critic_opt.zero_grad()
        critic_loss.backward()
        self.critic_opt.step()
        actor_loss = -self.q(b.obs, self.actor(b.obs)).mean()
        self.actor_opt.zero_grad()
        actor_loss.backward()
        self.actor_opt.step()
        return {"critic_loss": float(critic_loss.detach()), "actor_loss": float(actor_loss.detach())}

    def state_dict(self) -> dict:
        return {"actor": self.actor.state_dict(), "critic": self.critic.state_dict(),
                "actor_opt": self.actor_opt.state_dict(), "critic_opt": self.critic_opt.state_dict(),
                "rng": self.rng.bit_generator.state}

    def load_state_dict(self, state: dict) -> None:
        self.actor.load_state_dict(state["actor"])
        self.critic.load_state_dict(state["critic"])
        self.actor_opt.load_state_dict(state["actor_opt"])
        self.critic_opt.load_state_dict(state["critic_opt"])
        self.rng.bit_generator.state = state["rng"]
