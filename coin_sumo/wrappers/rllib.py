"""An RLlib `MultiAgentEnv` over the env's dynamic agents (needs `ray[rllib]`; see docs/env.md).

RLlib's own `ParallelPettingZooEnv` takes its spaces from the first reset's agents and ends the
episode when every agent of one step is done, which drops the agents that spawn in that step. This
adapter follows RLlib's multi-agent contract for agents that come and go: a step's observations hold
the agents that act next plus those that ended in it (their final observation, with terminated or
truncated set, and in its infos `vehicle_return`, the sum of its rewards: RLlib's own episode returns
exist only once the whole episode has ended); an agent that spawned gets its first observation and no
reward; `__all__` is set when no agent is left. Every agent shares one observation and action space, so
one shared policy fits:

    config.environment(RLlibCoinEnv, env_config={"scenario": "bottleneck", "horizon": 200})
    config.multi_agent(policies={"shared"}, policy_mapping_fn=lambda agent_id, *a, **k: "shared")

Env runners may be processes (`num_env_runners >= 1`) or the driver (`num_env_runners=0`); with
`num_envs_per_env_runner > 1` a runner's first env runs on libsumo and the others over TraCI (slower:
docs/ecosystem.md).
"""
from __future__ import annotations

from typing import Any

from ray.rllib.env.multi_agent_env import MultiAgentEnv

import coin_sumo


class RLlibCoinEnv(MultiAgentEnv):
    """`env_config`: scenario (default bottleneck) plus any make_env keyword (num_agents, seed, horizon...)."""

    def __init__(self, config: dict[str, Any] | None = None):
        super().__init__()
        cfg = dict(config or {})
        scenario = cfg.pop("scenario", "bottleneck")
        self.env = coin_sumo.make_env(scenario, **cfg)
        self.possible_agents = list(self.env.possible_agents)
        self.agents: list[str] = []
        self._obs_space = self.env.observation_space(self.possible_agents[0])
        self._act_space = self.env.action_space(self.possible_agents[0])
        # one space object behind every id, so the dicts cost a pointer per possible agent
        self.observation_spaces = dict.fromkeys(self.possible_agents, self._obs_space)
        self.action_spaces = dict.fromkeys(self.possible_agents, self._act_space)
        self.render_mode = self.env.render_mode

    def get_observation_space(self, agent_id: str):
        return self._obs_space

    def get_action_space(self, agent_id: str):
        return self._act_space

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        obs, infos = self.env.reset(seed=seed, options=options)
        self.agents = list(self.env.agents)
        self._returns = dict.fromkeys(self.agents, 0.0)
        return obs, {a: _plain(i) for a, i in infos.items()}

    def step(self, action_dict: dict):
        acts = {a: action_dict[a] for a in self.env.agents}
        obs, rew, term, trunc, infos = self.env.step(acts)
        new = [a for a in obs if a not in acts]
        for a in new:  # RLlib starts an agent's episode at its first observation, without a reward
            rew.pop(a, None)
            term.pop(a, None)
            trunc.pop(a, None)
        infos = {a: _plain(i) for a, i in infos.items()}
        for a, r in rew.items():
            self._returns[a] += r
            if term[a] or trunc[a]:
                infos[a]["vehicle_return"] = self._returns.pop(a)
        self._returns.update(dict.fromkeys(new, 0.0))
        over = not self.env.agents
        term["__all__"] = over
        trunc["__all__"] = False
        self.agents = list(self.env.agents)
        return obs, rew, term, trunc, infos

    def render(self):
        return self.env.render()

    def close(self) -> None:
        self.env.close()


def _plain(info: dict) -> dict:
    """Numbers only (RLlib keeps infos in its episodes): the outcome string becomes its code."""
    from coin_sumo.wrappers.fixed_slots import OUTCOME_CODES

    out = {k: v for k, v in info.items() if k != "outcome"}
    if "outcome" in info:
        out["outcome"] = OUTCOME_CODES[info["outcome"]]
    return out
