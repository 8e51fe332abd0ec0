"""Shared TD3 core of the TD3 family (ITD3, TraCo and COIN all subclass it).

TD3 (Fujimoto et al. 2018, "Addressing Function Approximation Error in Actor-Critic Methods"):
twin critics with clipped double-Q targets, target policy smoothing (clipped Gaussian noise on the
target action), delayed actor updates and Polyak-averaged targets. Here with parameter sharing: one
actor for all agents, each agent transition of the joint-frame replay is one sample.

A subclass sets ``Config`` (a subclass of :class:`TD3Config`), builds its networks in ``build()``
(``self.actor`` and ``self.critic``; targets and optimisers are made here), and implements
``critic_loss(batch)`` and ``actor_loss(batch)``. Everything else (acting with exploration,
warm-up, replay, the update schedule, persistence, seeding) lives here once.
"""
from __future__ import annotations

import copy
import dataclasses
import math
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any, ClassVar
from typing import Annotated

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from coin_sumo.methods.base import ACT_DIM, OBS_DIM, STATE_DIM, JointFrame, Method
from coin_sumo.methods.nets import freeze, soft_update
from coin_sumo.methods import obs_norm
from coin_sumo.methods.replay import JointReplay, ReplayBatch
from coin_sumo.precision import autocast, input_and_output_layers, keep_fp32, resolve_precision
from coin_sumo.precision import PRECISIONS
from coin_sumo.methods.ranges import OneOf, Range


@dataclass
class TD3Config:
    """TD3-family hyperparameters; defaults are the COIN paper's (docs/background.md section 7) unless noted."""

    hidden: Annotated[int, Range(1, 4096)] = 256  #: hidden units of every MLP layer (paper: 256)
    actor_lr: Annotated[float, Range(0, 1, open_lo=True)] = 2e-4  #: actor Adam learning rate (paper: 2e-4)
    critic_lr: Annotated[float, Range(0, 1, open_lo=True)] = 3e-4  #: critic Adam learning rate (paper: 3e-4)
    gamma: Annotated[float, Range(0, 1)] = 0.99  #: discount factor (paper: 0.99)
    tau: Annotated[float, Range(0, 1, open_lo=True)] = 0.005  #: Polyak rate of the target networks (paper: 0.005)
    batch_size: Annotated[int, Range(1, 100_000)] = 256  #: agent transitions per gradient step (paper: 256)
    exploration_noise: Annotated[float, Range(0, 10)] = 0.05  #: std of the Gaussian exploration noise on actions (paper: 0.05)
    exploration_noise_rho: Annotated[float, Range(0, 1, open_hi=True)] = 0.0  #: step-to-step AR(1) correlation of each agent's exploration noise, its std kept; 0 = the paper's (exists for the learning tests)
    target_noise: Annotated[float, Range(0, 10)] = 0.1  #: std of the target policy smoothing noise (paper: 0.1)
    target_noise_clip: Annotated[float, Range(0, 10)] = 0.5  #: the smoothing noise is clipped to +-this (paper: 0.5)
    policy_delay: Annotated[int, Range(1, 1000)] = 5  #: one actor + target update every this many critic updates (paper: 5)
    buffer_size: Annotated[int, Range(1, 10_000_000, why="about 0.8 kB of memory per agent transition")] = 1_000_000  #: replay capacity in agent transitions
    warmup_transitions: Annotated[int, Range(0, 1_000_000_000)] = 5_000  #: act uniformly at random for the first this many agent transitions
    learning_starts: Annotated[int, Range(0, 1_000_000_000)] = 5_000  #: agent transitions in replay before the first update
    update_every: Annotated[int, Range(1, 1_000_000)] = 1  #: env steps between two update calls
    gradient_steps: Annotated[int, Range(1, 10_000)] = 1  #: gradient steps per update call and per agent unit of ``update_schedule``
    update_schedule: Annotated[str, OneOf(*UPDATE_SCHEDULES)] = "per_env_step"  #: "per_env_step" = ``gradient_steps`` per update call; "per_agent" = that per live agent of the last frame (Algorithm 1)
    obs_float16: bool = False  #: store observations as float16 in the replay (halves its size)
    checkpoint_replay: bool = False  #: put the replay buffer in state_dict (exact resume; large files)
    actor_preact_l2: Annotated[float, Range(0, None)] = 0.0  #: weight of the mean square of the actor's tanh pre-activations in its loss; 0 = the paper's (exists for the learning tests)
    obs_norm: bool = False  #: networks read observations standardised by running mean and std, replay keeps raw; False = the paper's (exists for the learning tests)
    actor_init_scale: Annotated[float, Range(0, None)] = 0.0  #: > 0: the actor's output layer starts uniform in +-this (DDPG's 3e-3); 0 = PyTorch's init (exists for the learning tests)
    precision: Annotated[str, OneOf(*PRECISIONS)] = "fp32"  #: the update's forward passes: "fp32", "bf16" (autocast, fp32 weights) or "auto" (bf16 on a bf16 matrix engine; docs/precision.md)


#: the update schedules of :class:`TD3Config` (see ``update_schedule``)
UPDATE_SCHEDULES = ("per_env_step", "per_agent")


def init_output_layer(module: nn.Module, scale: float) -> None:
    """Weights and bias of ``module``'s last Linear uniform in +-scale: outputs start near 0 (DDPG, Lillicrap et al.).

    With PyTorch's default init the actor's first steering is a few tenths of lock, a constant bias
    that leaves a 3.5 m lane within about 2 s; see tests/test_learning.py for what that does to learning.
    """
    last = last_module(module, nn.Linear)
    with torch.no_grad():
        last.weight.uniform_(-scale, scale)
        last.bias.uniform_(-scale, scale)


def last_module(module: nn.Module, kind: type[nn.Module]) -> nn.Module:
    """The last submodule of type ``kind`` in ``module`` (an actor's output layer, its action-squashing tanh)."""
    found = [m for m in module.modules() if isinstance(m, kind)]
    if not found:
        raise ValueError(f"{type(module).__name__} has no {kind.__name__}")
    return found[-1]


def td_target(reward: torch.Tensor, terminated: torch.Tensor, next_q1: torch.Tensor, next_q2: torch.Tensor,
              gamma: float) -> torch.Tensor:
    """Clipped double-Q target y = r + gamma (1 - d) min(Q1', Q2'); d = terminated only (truncation bootstraps).

    Always float32 (or wider): under bf16 autocast the critics' outputs are upcast before the target is formed."""
    q = torch.minimum(next_q1, next_q2)
    return reward + gamma * (1.0 - terminated) * (q.float() if q.dtype == torch.bfloat16 else q)


class TD3Core(Method):
    """Base class of the TD3 family: see the module docstring for what a subclass provides."""

    Config: ClassVar[type] = TD3Config
    on_policy: ClassVar[bool] = False
    #: whether update batches carry the frame's other agents (states, actions, next states)
    sample_others: ClassVar[bool] = False
    #: whether update batches also carry the others' next observations (for their target actions)
    sample_others_next_obs: ClassVar[bool] = False

    actor: nn.Module
    critic: nn.Module

    def __init__(self, obs_dim: int = OBS_DIM, state_dim: int = STATE_DIM, act_dim: int = ACT_DIM,
                 config: Any = None, device: str | torch.device = "auto", seed: int = 0) -> None:
        super().__init__(obs_dim, state_dim, act_dim, config, device, seed)
        cfg = self.config
        #: "fp32" or "bf16": ``config.precision`` resolved for this device ("auto" decided here, once)
        self.precision = resolve_precision(cfg.precision, self.device)
        if self.precision == "bf16" and self.device.type == "cuda":
            # the layers kept in fp32 use TF32 tensor cores on CUDA (a process-wide setting: bf16 asked for less)
            torch.backends.cuda.matmul.allow_tf32 = True
        with torch.random.fork_rng(devices=[]):  # seeded init without touching the global RNG
            torch.manual_seed(self.seed)
            self.build()
            keep_fp32(self.fp32_layers(), self.act_dim)  # run in fp32 under bf16 autocast too (precision.py)
            if cfg.actor_init_scale > 0:
                init_output_layer(self.actor, cfg.actor_init_scale)
        self.actor.to(self.device)
        self.critic.to(self.device)
        self.actor_target = freeze(copy.deepcopy(self.actor))
        self.critic_target = freeze(copy.deepcopy(self.critic))
        # fused Adam (one kernel over all parameters): COIN's critic has 68 tensors, and the fused step was
        # measured faster than the multi-tensor (foreach) one (docs/performance.md, "Method costs")
        self.actor_opt = torch.optim.Adam(self.actor.parameters(), lr=cfg.actor_lr, fused=True)
        self.critic_opt = torch.optim.Adam(self.critic.parameters(), lr=cfg.critic_lr, fused=True)
        self.replay = JointReplay(cfg.buffer_size, obs_dim, state_dim, act_dim,
                                  np.float16 if cfg.obs_float16 else np.float32, seed=self.seed)
        #: running observation statistics (``obs_norm``), None = networks read raw observations
        self.obs_normaliser = obs_norm.ObsNormaliser(obs_dim) if cfg.obs_norm else None
        self.np_rng = np.random.default_rng(self.seed + 1)  # exploration / warm-up actions
        self.gen = torch.Generator(device=self.device)  # target policy smoothing noise
        self.gen.manual_seed(self.seed + 2)
        if cfg.update_schedule not in UPDATE_SCHEDULES:
            raise ValueError(f"update_schedule must be one of {UPDATE_SCHEDULES}, got {cfg.update_schedule!r}")
        self.n_updates = 0  # critic gradient steps so far
        self.transitions_seen = 0  # agent transitions observed so far
        self.last_frame_agents = 0  # agents in the last observed frame (the per-agent schedule's N)
        self.last_actor_stats: dict[str, float] = {}  # stats of the latest delayed actor step
        self.noise_state: dict[str, np.ndarray] = {}  # each live agent's last exploration noise (exploration_noise_rho > 0)
        if not 0.0 <= cfg.exploration_noise_rho < 1.0:
            raise ValueError(f"exploration_noise_rho must be in [0, 1), got {cfg.exploration_noise_rho!r}")

    # ---- to implement ----------------------------------------------------------------------
    def build(self) -> None:
        """Create ``self.actor`` and ``self.critic`` (called under the method's seed)."""
        raise NotImplementedError

    def critic_loss(self, batch: ReplayBatch) -> tuple[torch.Tensor, dict[str, float]]:
        raise NotImplementedError

    def actor_loss(self, batch: ReplayBatch) -> tuple[torch.Tensor, dict[str, float]]:
        raise NotImplementedError

    def fp32_layers(self) -> list[nn.Linear]:
        """The layers that stay float32 under ``precision = "bf16"``: those reading raw inputs
        (observations, states, actions) and the value and action heads (see ``precision.FP32Linear``).
        The default finds the MLPs' first layers and every layer with at most ``act_dim`` outputs; a
        subclass with input layers outside an nn.Sequential adds them."""
        return input_and_output_layers(self.actor, self.act_dim) + input_and_output_layers(self.critic, self.act_dim)

    # ---- shared TD3 pieces -----------------------------------------------------------------
    def norm_obs(self, obs: np.ndarray | torch.Tensor) -> torch.Tensor:
        """Observations [..., obs_dim] as the networks read them: a float32 tensor on the method's device,
        normalised with the running statistics where ``obs_norm`` is on. Every network input that is an
        observation goes through here."""
        x = torch.as_tensor(np.asarray(obs, np.float32) if not isinstance(obs, torch.Tensor) else obs,
                            device=self.device)
        return x if self.obs_normaliser is None else self.obs_normaliser(x)

    def sample_batch(self) -> ReplayBatch:
        """One replay batch of ``batch_size``, its observation fields read through ``norm_obs``."""
        return self.normalise_batch(self.replay.sample(self.config.batch_size, self.device, others=self.sample_others,
                                                       others_next_obs=self.sample_others_next_obs))

    def normalise_batch(self, batch: ReplayBatch) -> ReplayBatch:
        """The batch's observations (o, o', o'_-i) normalised (option ``obs_norm``; the replay keeps raw ones)."""
        if self.obs_normaliser is None:
            return batch
        return dataclasses.replace(
            batch, obs=self.norm_obs(batch.obs), next_obs=self.norm_obs(batch.next_obs),
            others_next_obs=None if batch.others_next_obs is None else self.norm_obs(batch.others_next_obs))

    @torch.no_grad()
    def smoothed_target_action(self, next_obs: torch.Tensor) -> torch.Tensor:
        """a' = clip(mu_targ(o') + clip(eps, -c, c), -1, 1), eps ~ N(0, target_noise) (paper Eq. 8)."""
        a = self.actor_target(next_obs).float()  # float32 even under bf16 autocast (the noise is drawn in float32)
        eps = torch.randn(a.shape, generator=self.gen, device=a.device, dtype=a.dtype) * self.config.target_noise
        eps = eps.clamp(-self.config.target_noise_clip, self.config.target_noise_clip)
        return (a + eps).clamp(-1.0, 1.0)

    # ---- Method contract -------------------------------------------------------------------
    def act(self, obs: np.ndarray, agent_ids: list[str], states: np.ndarray | None = None,
            deterministic: bool = False) -> np.ndarray:
        n = len(obs)
        if n == 0:
            return np.zeros((0, self.act_dim), np.float32)
        if not deterministic and self.transitions_seen < self.config.warmup_transitions:
            return self.np_rng.uniform(-1.0, 1.0, (n, self.act_dim)).astype(np.float32)
        with torch.no_grad():
            a = self.actor(self.norm_obs(obs)).cpu().numpy()
        if not deterministic and self.config.exploration_noise > 0:
            a = a + self.exploration_noise(agent_ids, a.shape)
        return np.clip(a, -1.0, 1.0).astype(np.float32)

    def exploration_noise(self, agent_ids: list[str], shape: tuple[int, ...]) -> np.ndarray:
        """Gaussian noise of std ``exploration_noise`` per row; with ``exploration_noise_rho`` = rho > 0 each
        agent's noise is AR(1) in time, n_t = rho n_(t-1) + sqrt(1 - rho^2) eps_t (same std, correlated)."""
        cfg = self.config
        eps = self.np_rng.normal(0.0, cfg.exploration_noise, shape)
        rho = cfg.exploration_noise_rho
        if rho <= 0:
            return eps
        prev = self.noise_state
        noise = np.array([eps[k] if aid not in prev else rho * prev[aid] + math.sqrt(1 - rho * rho) * eps[k]
                          for k, aid in enumerate(agent_ids)]).reshape(shape)
        self.noise_state = dict(zip(agent_ids, noise))  # only the agents alive now: ended ones are dropped
        return noise

    def end_episode(self) -> None:
        self.noise_state = {}

    def observe(self, frame: JointFrame) -> None:
        self.replay.add(frame)
        if self.obs_normaliser is not None:
            self.obs_normaliser.update(frame.obs)
        self.transitions_seen += len(frame)
        self.last_frame_agents = len(frame)

    def replay_bytes_per_agent_transition(self) -> float:
        """Replay storage per agent transition, including any per-row arrays a subclass keeps beside it."""
        return self.replay.bytes_per_agent_transition()

    def update_due(self, env_steps: int) -> bool:
        cfg = self.config
        return len(self.replay) >= max(cfg.learning_starts, cfg.batch_size, 1) and env_steps % cfg.update_every == 0

    def gradient_steps_due(self) -> int:
        """Gradient steps of the next ``update()`` call: ``gradient_steps``, times the last frame's agent
        count under the per-agent schedule (Algorithm 1 samples one mini-batch per agent i = 1..N)."""
        cfg = self.config
        if cfg.update_schedule == "per_agent":
            return cfg.gradient_steps * max(self.last_frame_agents, 1)
        return cfg.gradient_steps

    # ---- the update: TD3's loop, then one small piece per option -------------------------------
    def update(self) -> dict[str, float]:
        """TD3's update, ``gradient_steps_due()`` times: sample a batch, one critic step on ``critic_loss``
        and, every ``policy_delay``-th critic step, one actor step on ``actor_loss`` and Polyak averaging of
        both targets. The options each live in one piece below (docs/td3-core.md): the schedule in
        ``gradient_steps_due``, observation normalisation in ``sample_batch``, bf16 in ``under_precision``, the
        actor's pre-activation penalty in ``regularised_actor_loss``. Returns the last step's stats."""
        cfg = self.config
        stats: dict[str, float] = {}
        steps = self.gradient_steps_due()
        for _ in range(steps):
            batch = self.sample_batch()
            self.n_updates += 1
            critic_loss, critic_stats = self.under_precision(self.critic_loss, batch)
            self.gradient_step(self.critic_opt, critic_loss)
            stats.update(critic_stats)
            if self.n_updates % cfg.policy_delay == 0:
                with self.critic_weights_frozen():
                    actor_loss, actor_stats = self.under_precision(self.regularised_actor_loss, batch)
                    self.gradient_step(self.actor_opt, actor_loss)
                soft_update(self.critic_target, self.critic, cfg.tau)
                soft_update(self.actor_target, self.actor, cfg.tau)
                self.last_actor_stats = actor_stats
        stats.update(self.last_actor_stats)  # the latest actor step's stats, also between delayed steps
        stats["n_updates"] = float(self.n_updates)
        stats["gradient_steps"] = float(steps)
        return stats

    @staticmethod
    def gradient_step(opt: torch.optim.Optimizer, loss: torch.Tensor) -> None:
        """One optimiser step on ``loss`` (backward outside any autocast, as autocast wants)."""
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()

    def under_precision(self, loss_fn, batch: ReplayBatch) -> tuple[torch.Tensor, dict[str, float]]:
        """``loss_fn(batch)``'s forward passes in the update's precision (option ``precision``)."""
        with self.precision_context():
            return loss_fn(batch)

    def precision_context(self):
        """The context the losses' forward passes run in: bf16 autocast where ``self.precision`` is "bf16".

        Why autocast rather than bf16 copies of the networks: the parameters, their gradients and the
        Adam state stay float32 (bf16 master weights would lose Polyak's tau = 0.005 steps and small
        Adam updates), and autocast runs exactly the matrix products in bf16. Backward runs outside it,
        as autocast wants; losses, targets and reductions are float32 (``mse``, ``td_target``)."""
        return autocast(self.precision, self.device)

    @contextmanager
    def critic_weights_frozen(self):
        """The actor step needs dQ/da only: no gradients for the critic's weights while it runs (saves
        their backward; the flags are restored after)."""
        critic_params = [p for p in self.critic.parameters() if p.requires_grad]
        for p in critic_params:
            p.requires_grad_(False)
        try:
            yield
        finally:
            for p in critic_params:
                p.requires_grad_(True)

    def regularised_actor_loss(self, batch: ReplayBatch) -> tuple[torch.Tensor, dict[str, float]]:
        """``actor_loss(batch)`` plus ``actor_preact_l2`` x the mean square of every pre-activation that entered the
        actor's last tanh with a gradient during it (a hook on that module, so it holds for any subclass's loss)."""
        c = self.config.actor_preact_l2
        if c <= 0:
            return self.actor_loss(batch)
        seen: list[torch.Tensor] = []
        handle = last_module(self.actor, nn.Tanh).register_forward_pre_hook(lambda _module, args: seen.append(args[0]))
        try:
            loss, stats = self.actor_loss(batch)
        finally:
            handle.remove()
        pre = [x for x in seen if x.requires_grad]
        if not pre:
            raise RuntimeError(f"{type(self).__name__}.actor_loss did not run the actor's tanh with a gradient: "
                               "actor_preact_l2 has nothing to act on")
        penalty = torch.stack([x.float().pow(2).mean() for x in pre]).mean()
        return loss + c * penalty, {**stats, "actor_preact_sq": float(penalty.detach())}

    def state_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "actor": self.actor.state_dict(), "critic": self.critic.state_dict(),
            "actor_target": self.actor_target.state_dict(), "critic_target": self.critic_target.state_dict(),
            "actor_opt": self.actor_opt.state_dict(), "critic_opt": self.critic_opt.state_dict(),
            "n_updates": self.n_updates, "transitions_seen": self.transitions_seen,
            "last_frame_agents": self.last_frame_agents,
            "np_rng": self.np_rng.bit_generator.state, "torch_gen": self.gen.get_state(),
            "noise_state": {k: v.copy() for k, v in self.noise_state.items()},
            "config": dataclasses.asdict(self.config), **obs_norm.checkpoint_entry(self.obs_normaliser),
        }
        if self.config.checkpoint_replay:
            out["replay"] = self.replay.state_dict()
        return out

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.actor.load_state_dict(state["actor"])
        self.critic.load_state_dict(state["critic"])
        self.actor_target.load_state_dict(state["actor_target"])
        self.critic_target.load_state_dict(state["critic_target"])
        self.actor_opt.load_state_dict(state["actor_opt"])
        self.critic_opt.load_state_dict(state["critic_opt"])
        self.n_updates = int(state["n_updates"])
        self.transitions_seen = int(state["transitions_seen"])
        self.last_frame_agents = int(state.get("last_frame_agents", 0))
        self.np_rng.bit_generator.state = state["np_rng"]
        self.gen.set_state(state["torch_gen"])
        self.noise_state = {k: np.asarray(v) for k, v in state.get("noise_state", {}).items()}
        if "replay" in state:
            self.replay.load_state_dict(state["replay"])
        obs_norm.restore(self.obs_normaliser, state)


def mse(x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
    """Mean squared error in float32 at least (bf16 predictions from autocast are upcast first)."""
    if x.dtype == torch.bfloat16:
        x = x.float()
    return F.mse_loss(x, y)


__all__ = ["UPDATE_SCHEDULES", "TD3Config", "TD3Core", "mse", "td_target"]
