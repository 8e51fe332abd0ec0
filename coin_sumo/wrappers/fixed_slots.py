"""`FixedSlots`: the env as a ParallelEnv with a fixed set of slot agents that never appear or leave.

Most MARL libraries assume the agents of `reset` are the agents of every step until the episode ends
(TorchRL's PettingZooWrapper builds its specs once, SuperSuit's vector env refuses agent death,
AgileRL stacks a fixed agent list). Here vehicles come and go, so the wrapper maps each vehicle to a
slot for its life: `possible_agents == agents == [slot_0 .. slot_{K-1}]` from reset to the episode's
end, K = num_agents + min(spawn places, num_agents), the most vehicles one step can report (those that
acted, some of them ending, plus those that spawned into the room the ended ones left). An empty slot
reports a zero observation, reward 0 and `active = 0`; its action is ignored.

A slot's trajectory is a sequence of vehicles: `infos[slot]["ended"] == 1` marks the step its vehicle
ended (with its final observation and terminal reward) and `spawned == 1` the first step of the next
one. Slot terminations are all False until the wrapped episode ends, then all True; a learner that
bootstraps values must cut a slot's trajectory where `ended` is 1 (or mask by `active`).
"""
from __future__ import annotations

from typing import Any

import gymnasium
import numpy as np
from pettingzoo import ParallelEnv

from coin_sumo.env.env import OUTCOMES, STATE_DIM, ActionError, EnvUsageError

#: infos[slot]["outcome"] codes: 0 while driving or empty, then OUTCOMES order from 1
OUTCOME_CODES = {name: k + 1 for k, name in enumerate(OUTCOMES)}


def _vehicle_number(agent: str) -> int:
    return int(agent.rsplit("_", 1)[1])


class FixedSlots(ParallelEnv):
    """A ParallelEnv of K fixed slots over a CoinDrivingEnv (see the module docstring).

    infos[slot] always holds the same numeric keys: active, alive (acts next step), spawned, ended,
    outcome (OUTCOME_CODES), vehicle (the N of agent_N, -1 when empty), global_reward, state (10 floats,
    zeros when empty).
    """

    def __init__(self, env: Any):
        self.env = env
        n_init = int(env.num_agents_initial)
        self.capacity = n_init + min(len(env.geo.spawn_lanes), n_init)
        self.possible_agents = [f"slot_{k}" for k in range(self.capacity)]
        self.agents: list[str] = []
        self.metadata = dict(getattr(env, "metadata", {}), name="coin_sumo_fixed_slots_v0")
        self._obs_space = env.observation_space(env.possible_agents[0])
        self._act_space = env.action_space(env.possible_agents[0])
        self._obs_dim = int(np.prod(self._obs_space.shape))
        #: state(): [alive, state (10)] per slot, flattened
        self.state_space = gymnasium.spaces.Box(-np.inf, np.inf, (self.capacity * (1 + STATE_DIM),), np.float32)
        self._holder: list[str | None] = [None] * self.capacity  # slot -> vehicle that acts next
        self._slot_of: dict[str, int] = {}
        self._state = np.zeros((self.capacity, 1 + STATE_DIM), np.float32)

    @property
    def render_mode(self) -> str | None:
        return self.env.render_mode

    def observation_space(self, agent: str) -> gymnasium.spaces.Box:
        return self._obs_space

    def action_space(self, agent: str) -> gymnasium.spaces.Box:
        return self._act_space

    def slot_of(self, vehicle: str) -> int | None:
        """The slot that holds an alive vehicle (None when it holds none)."""
        return self._slot_of.get(vehicle)

    def holder(self, slot: str) -> str | None:
        """The vehicle id in a slot (the one that acts next), or None."""
        return self._holder[self.possible_agents.index(slot)]

    # -- episode -------------------------------------------------------------------------------
    def reset(self, seed: int | None = None, options: dict | None = None):
        obs, infos = self.env.reset(seed=seed, options=options)
        self._holder = [None] * self.capacity
        self._slot_of = {}
        self.agents = list(self.possible_agents)
        for a in obs:
            self._assign(a, busy=set())
        out_obs, _, out_infos = self._pack(obs, {}, infos, ended=set(), spawned=set(obs))
        if not self.env.agents:
            self.agents = []
        return out_obs, out_infos

    def _assign(self, vehicle: str, busy: set[int]) -> None:
        for k in range(self.capacity):
            if self._holder[k] is None and k not in busy:
                self._holder[k] = vehicle
                self._slot_of[vehicle] = k
                return
        raise RuntimeError(f"no free slot for {vehicle}: more than {self.capacity} vehicles in one step")

    def step(self, actions: dict):
        if not self.agents:
            raise EnvUsageError("the episode has ended (all slots are done): call reset() to start a new one")
        if not isinstance(actions, dict):
            raise ActionError(f"actions must be a dict slot -> array of shape (2,), got {type(actions).__name__}")
        acts = {}
        for k, veh in enumerate(self._holder):
            if veh is None:
                continue
            slot = self.possible_agents[k]
            if slot not in actions:
                raise ActionError(f"no action given for {slot}, which holds the alive vehicle {veh}")
            acts[veh] = np.asarray(actions[slot], dtype=np.float64).reshape(-1)
        obs, rew, term, trunc, infos = self.env.step(acts)
        ended = {a for a in rew if term.get(a) or trunc.get(a)}
        acted = set(acts)
        busy = {self._slot_of[a] for a in acted}  # an ended vehicle reports in its slot this step
        spawned = [a for a in obs if a not in acted]
        for a in ended:
            self._holder[self._slot_of[a]] = None
        for a in spawned:
            self._assign(a, busy)
        out_obs, out_rew, out_infos = self._pack(obs, rew, infos, ended=ended, spawned=set(spawned))
        for a in ended:
            del self._slot_of[a]
        over = not self.env.agents
        out_term = {s: over for s in self.possible_agents}
        out_trunc = {s: False for s in self.possible_agents}
        if over:
            self.agents = []
        return out_obs, out_rew, out_term, out_trunc, out_infos

    def _pack(self, obs: dict, rew: dict, infos: dict, ended: set[str], spawned: set[str]):
        """Per-slot observations, rewards and numeric infos of the vehicles this step reported."""
        out_obs, out_rew, out_infos = {}, {}, {}
        reported = {self._slot_of[a]: a for a in obs}
        alive = set(self.env.agents)
        self._state[:] = 0.0
        for k, slot in enumerate(self.possible_agents):
            a = reported.get(k)
            info = infos.get(a, {}) if a is not None else {}
            st = np.zeros(STATE_DIM, np.float32) if a is None else np.asarray(info["state"], np.float32)
            oc = info.get("outcome")
            out_obs[slot] = np.zeros(self._obs_dim, np.float32) if a is None else np.asarray(obs[a], np.float32)
            out_rew[slot] = float(rew.get(a, 0.0)) if a is not None else 0.0
            out_infos[slot] = {
                "active": np.float32(a is not None), "alive": np.float32(a in alive),
                "spawned": np.float32(a in spawned), "ended": np.float32(a in ended),
                "outcome": np.int64(OUTCOME_CODES[oc] if oc else 0),
                "vehicle": np.int64(_vehicle_number(a) if a is not None else -1),
                "global_reward": np.float32(info.get("global_reward", 0.0)), "state": st}
            if a in alive:
                self._state[k, 0] = 1.0
                self._state[k, 1:] = st
        return out_obs, out_rew, out_infos

    def state(self) -> np.ndarray:
        """[alive, state (10)] per slot (alive: its vehicle acts next), flattened; zeros for empty slots."""
        return self._state.reshape(-1).copy()

    def render(self, mode: str | None = None):
        return self.env.render(mode)

    def close(self) -> None:
        self.env.close()
        self.agents = []

    def episode_metrics(self) -> dict[str, float]:
        return self.env.episode_metrics()
