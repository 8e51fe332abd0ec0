"""The one episode loop: an env stepped by a policy, one joint step at a time.

Training (``train.train``, and so the perf harness's training rates), testing
(``evaluate.run_episode``) and the latents a job collects (``bench/latents.py``) all step an env
through this loop, so the order of calls (reset, act, step) and the bookkeeping of agents that
appear and leave are written once. (The perf harness's env-throughput figure times the bare env in
a loop of its own, across episode ends.)

The stable signature::

    ep = Rollout(env, act, seed, episode=0, max_steps=None)   # resets env with seed (now)
    ep.reset_obs, ep.reset_infos                               # what the reset returned
    for step in ep:                                            # one RolloutStep per env step
        step.t, step.ids, step.obs, step.states, step.actions  # before the step; rows = step.ids
        step.next_obs, step.rewards, step.terminated, step.truncated, step.infos  # env.step's dicts
        step.frame                                             # the step's JointFrame (built on first use)
        # the consumer may update a method here; the next act() happens only when it asks for the next step
    ep.steps, ep.complete, ep.returns, ep.metrics()

``act(obs [N, 91], ids, states [N, 10]) -> actions [N, 2]`` is any policy; :func:`method_act` makes
one from a Method. Breaking out of the ``for`` stops the episode where it is (``complete`` is then
False); the next act and env step are never taken. The loop does not close the env.

The data flow is one way: this module knows the env only through its PettingZoo ``ParallelEnv``
interface and the method only through the contract's :class:`~coin_sumo.methods.base.JointFrame`
(docs/design.md section 1).
"""
from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np

from coin_sumo.methods.base import JointFrame
from coin_sumo.metrics import METRIC_KEYS

#: a policy: (obs [N, 91], agent ids, states [N, 10]) -> actions [N, 2]
ActFn = Callable[[np.ndarray, list[str], np.ndarray], np.ndarray]


def stack_rows(d: dict[str, Any], ids: list[str], what: str, width: int | None = None) -> np.ndarray:
    """Stack d[a] for a in ids (float32), naming the first missing id if any."""
    try:
        rows = [d[a] for a in ids]
    except KeyError as exc:
        raise RuntimeError(f"env step returned no {what} for agent {exc.args[0]!r} that acted") from None
    if not rows:
        return np.zeros((0, width or 0), np.float32)
    return np.asarray(np.stack(rows), np.float32)


def agent_states(infos: dict[str, dict], ids: list[str], state_dim: int = 10) -> np.ndarray:
    """The agents' 10-float world-frame states from ``infos[a]["state"]``."""
    try:
        return stack_rows({a: infos[a]["state"] for a in ids}, ids, "state", state_dim)
    except KeyError as exc:
        raise RuntimeError(f"env info of agent {exc.args[0]!r} has no 'state'") from None


def step_rewards(rewards: dict[str, Any], ids: list[str]) -> np.ndarray:
    """The agents' rewards of one step as float32, naming the first agent that has none."""
    try:
        return np.array([rewards[a] for a in ids], np.float32)
    except KeyError as exc:
        raise RuntimeError(f"env step returned no reward for agent {exc.args[0]!r} that acted") from None


def build_frame(ids: list[str], obs: np.ndarray, states: np.ndarray, actions: np.ndarray,
                step_out: tuple[dict, dict, dict, dict, dict], step: int = 0, episode: int = 0) -> JointFrame:
    """The JointFrame of one env step: rows = ``ids`` (the agents that acted), next values looked up BY ID.

    ``step_out`` is env.step's (obs, rewards, terminated, truncated, infos). Agents in those dicts
    that did not act (spawned this step) are ignored here: they enter the next frame.
    """
    nobs_d, rew_d, term_d, trunc_d, info_d = step_out
    next_obs = stack_rows(nobs_d, ids, "observation", obs.shape[1] if obs.ndim == 2 else 0)
    next_states = agent_states(info_d, ids, states.shape[1] if states.ndim == 2 else 10)
    rewards = step_rewards(rew_d, ids)
    terminated = np.array([bool(term_d[a]) for a in ids], bool)
    truncated = np.array([bool(trunc_d[a]) for a in ids], bool)
    g = [info_d[a].get("global_reward") for a in ids]
    global_reward = float(g[0]) if g and g[0] is not None else float(rewards.mean()) if len(ids) else 0.0
    outcomes = [info_d[a].get("outcome") for a in ids]
    frame = JointFrame(ids=list(ids), obs=obs, states=states, actions=np.asarray(actions, np.float32),
                       rewards=rewards, global_reward=global_reward, terminated=terminated,
                       truncated=truncated, next_obs=next_obs, next_states=next_states, step=step,
                       episode=episode, outcomes=outcomes)
    frame.check()
    return frame


def method_act(method: Any, deterministic: bool) -> ActFn:
    """The policy of a Method: ``method.act(obs, ids, states, deterministic=deterministic)``."""
    def act(obs: np.ndarray, ids: list[str], states: np.ndarray) -> np.ndarray:
        return method.act(obs, ids, states, deterministic=deterministic)

    return act


@dataclass
class RolloutStep:
    """One env step: what the agents saw and did before it, and env.step's five dicts after it."""

    t: int  #: 0-based index of this step within the episode (the frame's ``step``)
    episode: int  #: the episode index the rollout was given (the frame's ``episode``)
    ids: list[str]  #: the agents that acted (row order of obs, states, actions)
    obs: np.ndarray  #: [N, 91] observations before the step
    states: np.ndarray  #: [N, 10] world-frame states before the step
    actions: np.ndarray  #: [N, 2] what ``act`` returned
    next_obs: dict[str, Any]  #: env.step's observations: the agents that acted and those that spawned
    rewards: dict[str, float]  #: env.step's rewards
    terminated: dict[str, bool]  #: env.step's terminations
    truncated: dict[str, bool]  #: env.step's truncations
    infos: dict[str, dict]  #: env.step's infos (spawned agents carry ``spawned = True``)
    _frame: JointFrame | None = None

    @property
    def frame(self) -> JointFrame:
        """The step's JointFrame (built once, on first use: testing and perf never need it)."""
        if self._frame is None:
            self._frame = build_frame(self.ids, self.obs, self.states, self.actions,
                                      (self.next_obs, self.rewards, self.terminated, self.truncated, self.infos),
                                      step=self.t, episode=self.episode)
        return self._frame


class Rollout:
    """One episode of ``env`` under ``act``, reset with ``seed`` at construction; iterate it for the steps.

    :param env: a ``ParallelEnv`` with ``agents``, ``reset(seed=)``, ``step`` and (optionally)
        ``episode_metrics()``; every acting agent's info must carry its ``state``.
    :param act: the policy (see :data:`ActFn`, :func:`method_act`).
    :param seed: the reset seed.
    :param episode: the episode index the frames carry.
    :param max_steps: stop after this many env steps (None: until no agent is left).
    """

    def __init__(self, env: Any, act: ActFn, seed: int, episode: int = 0, max_steps: int | None = None):
        self.env, self.act, self.episode, self.max_steps = env, act, int(episode), max_steps
        self.seed = int(seed)
        self.reset_obs, self.reset_infos = env.reset(seed=self.seed)
        #: agent id -> summed reward, for every agent that appeared (spawned agents from their first step)
        self.returns: dict[str, float] = {a: 0.0 for a in env.agents}
        self.steps = 0  #: env steps taken so far

    @property
    def complete(self) -> bool:
        """The episode ended: no agent is left."""
        return not self.env.agents

    def __iter__(self) -> Iterator[RolloutStep]:
        env, obs_d, info_d = self.env, self.reset_obs, self.reset_infos
        while env.agents and (self.max_steps is None or self.steps < self.max_steps):
            ids = list(env.agents)
            obs = stack_rows(obs_d, ids, "observation")
            states = agent_states(info_d, ids)
            actions = self.act(obs, ids, states)
            nobs_d, rew_d, term_d, trunc_d, info_d = env.step({a: actions[i] for i, a in enumerate(ids)})
            for a, r in zip(ids, step_rewards(rew_d, ids).tolist(), strict=True):
                self.returns[a] = self.returns.get(a, 0.0) + r
            for a in env.agents:  # spawned this step: acted for from the next step on
                self.returns.setdefault(a, 0.0)
            step = RolloutStep(self.steps, self.episode, ids, obs, states, actions, nobs_d, rew_d, term_d, trunc_d,
                               info_d)
            self.steps += 1
            obs_d = nobs_d
            yield step

    def metrics(self) -> dict[str, Any]:
        """``env.episode_metrics()`` (the six METRIC_KEYS and the counts); NaN metrics for an env without it."""
        if hasattr(self.env, "episode_metrics"):
            return self.env.episode_metrics()
        return {k: float("nan") for k in METRIC_KEYS}

    def mean_return(self) -> float:
        """The mean over agents of their summed reward (0 when no agent appeared)."""
        return float(np.mean(list(self.returns.values()))) if self.returns else 0.0


__all__ = ["METRIC_KEYS", "ActFn", "Rollout", "RolloutStep", "agent_states", "build_frame", "method_act",
           "stack_rows", "step_rewards"]
