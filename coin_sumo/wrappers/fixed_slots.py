"""`FixedSlots`: the env as a ParallelEnv with a fixed set of slot agents that never appear or leave.

Most MARL libraries assume the agents of `reset` are the agents of every step until the episode ends
(TorchRL's PettingZooWrapper builds its specs once, SuperSuit's vector env refuses agent death,
AgileRL stacks a fixed agent list). Here vehicles come and go, so the wrapper maps each vehicle to a
slot for its life: `possible_agents == agents == [slot_0 .. slot_{K-1}]` from reset to the episode's
end, K = num_agents + min(spawn places, num_agents). An empty slot reports a zero observation, reward 0
and `active = 0`; its action is ignored.

A slot's trajectory is a sequence of vehicles, and (with ``autoreset=True``, the default) each vehicle's
end is a done, in the autoreset convention of vector envs (SB3, SuperSuit, gymnasium's vector envs):
the step a slot's vehicle ends reports ``terminated`` (success, collision, off-road) or ``truncated``
(timeout) for that slot, the vehicle's last observation is in ``infos[slot]["final_observation"]`` (and
``"terminal_observation"``, SB3's name; ``"TimeLimit.truncated"`` marks a timeout, so SB3 bootstraps it
from that observation), and the slot's observation is the first one of the vehicle that spawned into
it that step, or the ended vehicle's last one when none did (the slot is then empty from the next step
on). So GAE (SB3's, TorchRL's, AgileRL's) stops at each vehicle's end. K exceeds num_agents, so one
slot at least is never done before the episode's end, and the episode's end (the wrapped env has no
agent left) is the only step where every slot is done: every slot then reports truncated (the episode is
cut there; RLlib ends an episode when all agents are terminated or all truncated), and a slot whose
vehicle crashed, left the road or arrived in that step reports terminated as well.

PettingZoo's own parallel API forbids an agent that acts again after its done; ``autoreset=False`` keeps
that contract (all slots are done together, at the episode's end, and a learner must cut trajectories
where ``infos[slot]["ended"]`` is 1 itself).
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

    infos[slot] always holds the same keys (TorchRL builds its info specs from the first reset):
    active (the observation is a vehicle's), alive (that vehicle acts next step), spawned (it is the
    vehicle's first observation), vehicle (the N of its agent_N, -1 when empty), state (its 10 floats,
    zeros when empty); and of the vehicle that acted in the slot this step: ended, outcome
    (OUTCOME_CODES), global_reward, final_observation and terminal_observation (its last observation
    when it ended, zeros otherwise) and TimeLimit.truncated (it timed out).
    """

    def __init__(self, env: Any, autoreset: bool = True):
        self.env = env
        #: a vehicle's end is its slot's done, and a vehicle spawning that step takes the freed slot
        self.autoreset = bool(autoreset)
        n_init = int(env.num_agents_initial)
        self.capacity = n_init + min(len(env.geo.spawn_lanes), n_init)
        self.possible_agents = [f"slot_{k}" for k in range(self.capacity)]
        self.agents: list[str] = []
        self.metadata = dict(getattr(env, "metadata", {}), name="coin_sumo_fixed_slots_v0")
        self._obs_space = env.observation_space(env.possible_agents[0])
        self._act_space = env.action_space(env.possible_agents[0])
        self._obs_dim = int(np.prod(self._obs_space.shape))
        self._n_background = int(getattr(getattr(env, "config", None), "background", 0) or 0)
        #: state(): [alive, state (10)] per slot, then the bare env's background rows, flattened
        self.state_space = gymnasium.spaces.Box(
            -np.inf, np.inf, ((self.capacity + self._n_background) * (1 + STATE_DIM),), np.float32)
        self._holder: list[str | None] = [None] * self.capacity  # slot -> vehicle that acts next
        self._slot_of: dict[str, int] = {}
        self._state = np.zeros((self.capacity + self._n_background, 1 + STATE_DIM), np.float32)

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
            self._assign(a, free=range(self.capacity))
        out_obs, _, _, _, out_infos = self._pack(obs, {}, {}, {}, infos, acted_in={}, spawned=set(obs))
        if not self.env.agents:
            self.agents = []
        return out_obs, out_infos

    def _assign(self, vehicle: str, free: Any) -> None:
        for k in free:
            if self._holder[k] is None:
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
        acted_in = {self._slot_of[a]: a for a in acts}  # slot -> the vehicle whose transition this step is
        ended = {a for a in acts if term.get(a) or trunc.get(a)}
        spawned = [a for a in obs if a not in acts]
        freed = sorted(self._slot_of[a] for a in ended)
        for a in ended:
            self._holder[self._slot_of.pop(a)] = None
        # autoreset: a new vehicle takes a slot freed this step first (the slot's next observation is its
        # first); without it, a freed slot still reports its ended vehicle this step and is taken later
        taken_now = set() if self.autoreset else set(freed)
        order = freed + [k for k in range(self.capacity) if k not in freed] if self.autoreset else range(self.capacity)
        for a in spawned:
            self._assign(a, free=[k for k in order if k not in taken_now])
        return self._pack(obs, rew, term, trunc, infos, acted_in=acted_in, spawned=set(spawned))

    def _pack(self, obs: dict, rew: dict, term: dict, trunc: dict, infos: dict, acted_in: dict[int, str],
              spawned: set[str]):
        """Per-slot observations, rewards, dones and infos of the step the bare env reported."""
        out_obs, out_rew, out_term, out_trunc, out_infos = {}, {}, {}, {}, {}
        alive = set(self.env.agents)
        over = not alive
        zeros = np.zeros(self._obs_dim, np.float32)
        self._state[:] = 0.0
        for k, slot in enumerate(self.possible_agents):
            actor = acted_in.get(k)  # acted this step (its reward and done are the slot's)
            a = self._holder[k]  # the vehicle the slot's observation shows: the one acting next ...
            if a is None and actor is not None:  # ... or the vehicle that ended with no successor
                a = actor
            info = infos.get(a, {}) if a is not None else {}
            st = np.zeros(STATE_DIM, np.float32) if a is None else np.asarray(info["state"], np.float32)
            done_now = actor is not None and bool(term.get(actor) or trunc.get(actor))
            oc = infos[actor].get("outcome") if done_now else None
            out_obs[slot] = zeros.copy() if a is None else np.asarray(obs[a], np.float32)
            out_rew[slot] = float(rew[actor]) if actor is not None else 0.0
            if self.autoreset:  # the episode's end truncates every slot (all() of either is what RLlib reads)
                out_term[slot] = done_now and bool(term.get(actor))
                out_trunc[slot] = over or (done_now and bool(trunc.get(actor)))
            else:
                out_term[slot], out_trunc[slot] = over, False
            final = np.asarray(obs[actor], np.float32) if done_now else zeros
            out_infos[slot] = {
                "active": np.float32(a is not None), "alive": np.float32(a in alive),
                "spawned": np.float32(a in spawned), "ended": np.float32(done_now),
                "outcome": np.int64(OUTCOME_CODES[oc] if oc else 0),
                "vehicle": np.int64(_vehicle_number(a) if a is not None else -1),
                "global_reward": np.float32(infos[actor].get("global_reward", 0.0) if actor is not None else 0.0),
                "state": st, "final_observation": final, "terminal_observation": final.copy(),
                "TimeLimit.truncated": np.bool_(done_now and bool(trunc.get(actor)))}
            if a in alive:
                self._state[k, 0] = 1.0
                self._state[k, 1:] = st
        if self._n_background:  # the bare env's background rows, as its own state() has them
            self._state[self.capacity:] = self.env.state().reshape(-1, 1 + STATE_DIM)[-self._n_background:]
        if over:
            self.agents = []
        return out_obs, out_rew, out_term, out_trunc, out_infos

    def state(self) -> np.ndarray:
        """[alive, state (10)] per slot (alive: its vehicle acts next; zeros for empty slots), then the bare
        env's background rows ([1, state] of a running SUMO-driven vehicle), flattened (state_space)."""
        return self._state.reshape(-1).copy()

    def render(self, mode: str | None = None):
        return self.env.render(mode)

    def close(self) -> None:
        self.env.close()
        self.agents = []

    def episode_metrics(self) -> dict[str, float]:
        return self.env.episode_metrics()
