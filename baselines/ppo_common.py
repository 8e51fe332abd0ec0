"""The shared PPO core of the PPO family (IPPO, CPPO, MFPO, CoPO), CoPO's RLlib PPO made explicit.

PPO (Schulman et al. 2017) with parameter sharing: one Gaussian policy (a 2 x 256 tanh MLP whose
output layer gives the mean and the log std, RLlib's default model with ``free_log_std=False``, as
CoPO trains it) and separate value networks, trained with the clipped surrogate, RLlib's adaptive KL
penalty and clipped value loss, on GAE advantages (gamma 0.99, lambda 0.95). The networks start from
RLlib's normc initialisation. docs/fidelity.md ("PPO family") lists where this differs from CoPO.

Agents appear and leave mid-rollout, so the rollout is stored per agent id:

- every agent transition of a frame is one sample; the sample is linked to the SAME agent's next
  sample (``next_index``), never to another agent's, and an id that ended is never linked again
  (a respawned vehicle is a new trajectory even if an id were reused);
- a trajectory that ends by termination (success, collision, off-road) bootstraps with 0;
- one that ends by truncation (step limit), or is still alive when the rollout is cut off for an
  update or the episode stops, bootstraps with V of its last next observation
  (RLlib's ``batch_mode="truncate_episodes"``).

Values and behaviour log-probabilities are computed in one batched pass at update time: the
networks do not change during a rollout, so they equal the values at acting time.

A subclass (one file per algorithm, with its config beside it) chooses the policy input, the
critic input, its value heads and their rewards, how the heads' advantages make the policy
advantage, and optionally a step after the PPO epochs (CoPO's meta-gradient).
"""
from __future__ import annotations

import copy
import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any, ClassVar
from typing import Annotated

import numpy as np
import torch
from torch import nn

from coin_sumo.methods.base import ACT_DIM, OBS_DIM, STATE_DIM, JointFrame, Method
from coin_sumo.methods.neighbours import neighbour_matrix, squared_distances, within
from coin_sumo.methods.nets import diag_gaussian_kl
from coin_sumo.methods import obs_norm
from coin_sumo.methods.ranges import OneOf, Range


@dataclass
class PPOConfig:
    """PPO-family hyperparameters; defaults are CoPO's IPPO (RLlib PPO as CoPO's TF code set it; docs/fidelity.md, "PPO family")."""

    lr: Annotated[float, Range(0, 1, open_lo=True)] = 3e-4  #: Adam learning rate of the policy and value networks (CoPO: 3e-4)
    batch_size: Annotated[int, Range(1, 100_000)] = 1600  #: env steps (joint frames) per rollout, every agent transition in them a sample (CoPO's benchmark: 1600)
    minibatch_size: Annotated[int, Range(1, 1_000_000)] = 512  #: agent transitions per SGD minibatch (CoPO: 512)
    num_epochs: Annotated[int, Range(1, 1000)] = 5  #: SGD passes over the rollout per update (CoPO: 5)
    clip: Annotated[float, Range(0, 1, open_lo=True)] = 0.3  #: PPO ratio clip epsilon (RLlib default kept by CoPO: 0.3)
    gamma: Annotated[float, Range(0, 1)] = 0.99  #: discount of the individual (and neighbour) reward (RLlib: 0.99)
    lam: Annotated[float, Range(0, 1)] = 0.95  #: GAE lambda (CoPO: 0.95)
    hidden: Annotated[int, Range(1, 4096)] = 256  #: units of each of the 2 tanh hidden layers of every network (RLlib: 2 x 256 tanh)
    init_log_std: Annotated[float, Range(-20, 2)] = 0.0  #: initial log std of the Gaussian policy: the log-std outputs' bias or the parameter (RLlib: 0)
    vf_coeff: Annotated[float, Range(0, None)] = 1.0  #: weight of each value head's loss (RLlib: 1.0)
    vf_clip: Annotated[float, Range(0, None)] = 10.0  #: value-loss clip around the rollout's values, 0 = no clip (RLlib: 10.0)
    kl_coeff: Annotated[float, Range(0, None)] = 0.2  #: initial KL penalty coefficient, adapted towards kl_target (RLlib: 0.2)
    kl_target: Annotated[float, Range(0, None, open_lo=True)] = 0.01  #: KL target of the adaptive penalty (RLlib: 0.01)
    entropy_coeff: Annotated[float, Range(0, None)] = 0.0  #: entropy bonus weight (RLlib: 0)
    max_grad_norm: Annotated[float, Range(0, None)] = 0.0  #: clip the global gradient norm to this, 0 = off (RLlib grad_clip: None)
    obs_norm: bool = False  #: policy and critics read observations standardised by running mean and std; False = CoPO's (exists for the learning tests)
    lr_anneal_updates: Annotated[int, Range(0, 1_000_000_000)] = 0  #: decay the learning rate linearly to 0 over this many updates (CleanRL's anneal_lr); 0 = constant, CoPO's (exists for the learning tests)
    log_std: Annotated[str, OneOf("network", "parameter")] = "network"  #: "network" = the policy's output layer gives mean and log std (CoPO's RLlib model); "parameter" = learned, state-free (CleanRL)
    init: Annotated[str, OneOf("normc", "orthogonal")] = "normc"  #: "normc" = RLlib's normalised columns (CoPO's); "orthogonal" = CleanRL's

    def validate(self) -> None:
        """Raise ValueError naming the first field with an impossible value."""
        checks = [("lr", self.lr > 0), ("batch_size", self.batch_size >= 1), ("minibatch_size", self.minibatch_size >= 1),
                  ("num_epochs", self.num_epochs >= 1), ("clip", self.clip > 0), ("gamma", 0.0 <= self.gamma <= 1.0),
                  ("lam", 0.0 <= self.lam <= 1.0), ("hidden", self.hidden >= 1), ("vf_clip", self.vf_clip >= 0),
                  ("kl_coeff", self.kl_coeff >= 0), ("kl_target", self.kl_target > 0),
                  ("max_grad_norm", self.max_grad_norm >= 0), ("lr_anneal_updates", self.lr_anneal_updates >= 0)]
        for name, ok in checks:
            if not ok:
                raise ValueError(f"{type(self).__name__}.{name} = {getattr(self, name)!r} is out of range")
        for name, choices in (("log_std", LOG_STD_FORMS), ("init", INITS)):
            if getattr(self, name) not in choices:
                raise ValueError(f"{type(self).__name__}.{name} = {getattr(self, name)!r} must be one of {choices}")


#: the two forms of the policy's log std (``PPOConfig.log_std``) and the two weight inits (``PPOConfig.init``)
LOG_STD_FORMS = ("network", "parameter")
INITS = ("normc", "orthogonal")


# ---- the pieces, as plain functions (hand-checked in tests/test_ppo_common.py) --------------------
def gae(rewards: np.ndarray, values: np.ndarray, terminated: np.ndarray, next_index: np.ndarray,
        boot_values: np.ndarray, gamma: float, lam: float,
        frame_starts: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """GAE over a flat rollout of many agents' trajectories; returns (advantages, value targets).

    ``next_index[k]`` is the index of the same agent's next sample (-1 if k is its trajectory's last
    in this rollout). The last sample's next value is 0 if it terminated, else ``boot_values[k]``
    (truncation or cut-off). Successors always come later, so a reverse sweep (per frame when
    ``frame_starts`` is given, else per sample) sees them first.
    """
    rewards = np.asarray(rewards, np.float64)
    values = np.asarray(values, np.float64)
    nxt = np.asarray(next_index, np.int64)
    has_next = nxt >= 0
    safe = np.maximum(nxt, 0)
    last_v = np.where(np.asarray(terminated, bool), 0.0, np.asarray(boot_values, np.float64))
    v_next = np.where(has_next, values[safe] if len(values) else values, last_v)
    delta = rewards + gamma * v_next - values
    n = len(rewards)
    adv = np.zeros(n, np.float64)
    starts = np.arange(n) if frame_starts is None else np.asarray(frame_starts, np.int64)
    ends = np.append(starts[1:], n)
    for s, e in zip(starts[::-1], ends[::-1], strict=True):
        adv[s:e] = delta[s:e] + gamma * lam * np.where(has_next[s:e], adv[safe[s:e]], 0.0)
    return adv.astype(np.float32), (adv + values).astype(np.float32)


def clipped_surrogate(ratio: torch.Tensor, adv: torch.Tensor, clip: float) -> torch.Tensor:
    """PPO's loss -mean(min(ratio A, clip(ratio, 1 - eps, 1 + eps) A))."""
    return -torch.minimum(ratio * adv, ratio.clamp(1.0 - clip, 1.0 + clip) * adv).mean()


def value_loss(v: torch.Tensor, v_old: torch.Tensor, target: torch.Tensor, vf_clip: float) -> torch.Tensor:
    """RLlib's clipped value loss mean(max((v - R)^2, (v_old + clip(v - v_old, +-c) - R)^2)); c = 0: plain MSE."""
    loss = (v - target) ** 2
    if vf_clip > 0:
        clipped = v_old + (v - v_old).clamp(-vf_clip, vf_clip)
        loss = torch.maximum(loss, (clipped - target) ** 2)
    return loss.mean()


def standardise(x: torch.Tensor) -> torch.Tensor:
    """(x - mean) / std over the whole batch (RLlib's ``standardized``: population std, + 1e-4)."""
    return (x - x.mean()) / (x.std(unbiased=False) + 1e-4)


def neighbour_mask(positions: np.ndarray, radius: float) -> np.ndarray:
    """[N, N] bool: j is a neighbour of i (j != i, distance < radius metres), from the frame's positions.

    CoPO's neighbour rewards and MFPO's mean field; distances in float64 (see :mod:`coin_sumo.methods.neighbours`)."""
    return neighbour_matrix(positions, radius, np.float64)


def neighbour_mean(values: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """Row i = mean of ``values[j]`` over i's neighbours j (``mask[i, j]``); zeros for an agent with none."""
    counts = mask.sum(1, keepdims=True)
    w = mask / np.maximum(counts, 1)
    return (w @ np.asarray(values, np.float64).reshape(len(mask), -1)).astype(np.float32)


def nearest_neighbours(positions: np.ndarray, radius: float, k: int) -> tuple[np.ndarray, np.ndarray]:
    """Each agent's up to ``k`` nearest others within ``radius``: (index [N, k], valid [N, k]), nearest first."""
    p = np.asarray(positions, np.float64)[:, :2]
    n = len(p)
    d2 = squared_distances(p, p)
    inside = within(d2, radius)  # the one radius test (strict), self excluded next
    inside[np.arange(n), np.arange(n)] = False
    d = np.where(inside, np.sqrt(d2), np.inf)
    kk = min(k, max(n - 1, 0))
    idx = np.zeros((n, k), np.int64)
    valid = np.zeros((n, k), bool)
    if kk > 0:
        order = np.argsort(d, axis=1, kind="stable")[:, :kk]
        idx[:, :kk] = order
        valid[:, :kk] = np.isfinite(np.take_along_axis(d, order, 1))
    return idx, valid


def layer_init(layer: nn.Linear, std: float = math.sqrt(2.0)) -> nn.Linear:
    """Orthogonal weights, zero bias (CleanRL's PPO init)."""
    nn.init.orthogonal_(layer.weight, std)
    nn.init.zeros_(layer.bias)
    return layer


def normc_init(layer: nn.Linear, std: float = 1.0) -> nn.Linear:
    """RLlib's ``normc_initializer``: standard normal weights, each output unit's weight vector scaled to norm
    ``std`` (a column of TF's [in, out] kernel, a row of torch's [out, in] weight); zero bias."""
    with torch.no_grad():
        w = torch.randn(layer.weight.shape)
        layer.weight.copy_(w * (std / w.pow(2).sum(1, keepdim=True).sqrt()))
        nn.init.zeros_(layer.bias)
    return layer


def tanh_mlp(in_dim: int, out_dim: int, hidden: int, out_std: float, init: str = "orthogonal") -> nn.Sequential:
    """Linear-tanh-Linear-tanh-Linear (RLlib's default 2 x 256 tanh model); ``init`` "normc" (RLlib: hidden
    layers norm 1) or "orthogonal" (CleanRL: hidden layers gain sqrt 2); the output layer's scale is ``out_std``."""
    lay, hid = (normc_init, 1.0) if init == "normc" else (layer_init, math.sqrt(2.0))
    return nn.Sequential(lay(nn.Linear(in_dim, hidden), hid), nn.Tanh(),
                         lay(nn.Linear(hidden, hidden), hid), nn.Tanh(),
                         lay(nn.Linear(hidden, out_dim), out_std))


class GaussianPolicy(nn.Module):
    """pi(a | x) = N(mu(x), diag(exp(log_std))^2) from a tanh MLP ``net``.

    ``log_std="network"`` (CoPO's RLlib model, ``free_log_std=False``): ``net`` has 2 x act_dim outputs, the
    first half the mean, the second the log std (RLlib's DiagGaussian splits them so), its bias started at
    ``init_log_std``; ``"parameter"``: ``net`` gives the mean and a learned state-independent ``log_std``
    parameter the spread. The output layer is started at scale 0.01 (RLlib and CleanRL), so both forms
    begin with mean ~0 and log std ~``init_log_std``.
    """

    def __init__(self, in_dim: int, act_dim: int, hidden: int = 256, init_log_std: float = 0.0,
                 log_std: str = "network", init: str = "normc") -> None:
        super().__init__()
        if log_std not in LOG_STD_FORMS:
            raise ValueError(f"log_std must be one of {LOG_STD_FORMS}, got {log_std!r}")
        self.act_dim, self.form = act_dim, log_std
        if log_std == "network":
            self.net = tanh_mlp(in_dim, 2 * act_dim, hidden, out_std=0.01, init=init)
            with torch.no_grad():
                self.net[-1].bias[act_dim:] = float(init_log_std)
        else:
            self.net = tanh_mlp(in_dim, act_dim, hidden, out_std=0.01, init=init)
            self.log_std = nn.Parameter(torch.full((act_dim,), float(init_log_std)))

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        out = self.net(x)
        if self.form == "network":
            return out[..., :self.act_dim], out[..., self.act_dim:]
        return out, self.log_std.expand_as(out)

    def log_prob(self, x: torch.Tensor, a: torch.Tensor) -> torch.Tensor:
        """Sum over action dims of the Gaussian log density of the (unclipped) actions ``a``."""
        mu, log_std = self(x)
        return gaussian_log_prob(mu, log_std, a)


def gaussian_log_prob(mu: torch.Tensor, log_std: torch.Tensor, a: torch.Tensor) -> torch.Tensor:
    return (-0.5 * ((a - mu) / log_std.exp()) ** 2 - log_std - 0.5 * math.log(2 * math.pi)).sum(-1)


class ValueNet(nn.Module):
    """V(x): a 2 x hidden tanh MLP with a scalar head (separate from the policy: RLlib vf_share_layers=False)."""

    def __init__(self, in_dim: int, hidden: int = 256, init: str = "orthogonal", out_std: float = 1.0) -> None:
        super().__init__()
        self.net = tanh_mlp(in_dim, 1, hidden, out_std=out_std, init=init)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.net(x).squeeze(-1)


# ---- rollout storage ---------------------------------------------------------------------------
class Rollout:
    """Per-sample arrays of one rollout plus each live agent's open trajectory (keyed by agent id).

    ``add`` appends one frame's agent transitions; ``close`` cuts every open trajectory (bootstrap);
    ``arrays`` concatenates everything for the update.
    """

    def __init__(self) -> None:
        self.clear()

    def clear(self) -> None:
        self.fields: dict[str, list[np.ndarray]] = {}
        self.n = 0  #: agent transitions stored
        self.frames = 0  #: env steps (frames) stored
        self.frame_starts: list[int] = []
        self.next_index: list[int] = []
        self.ids: list[str] = []
        self.open: dict[str, tuple[int, np.ndarray]] = {}  #: agent id -> (its last sample, next critic input)
        self.boot_index: list[int] = []  #: samples whose trajectory ends with a bootstrap (truncated / cut off)
        self.boot_input: list[np.ndarray] = []  #: their next critic inputs

    def add(self, ids: list[str], terminated: np.ndarray, truncated: np.ndarray, next_critic_input: np.ndarray,
            **fields: np.ndarray) -> None:
        start = self.n
        self.frame_starts.append(start)
        for k, v in {"terminated": np.asarray(terminated, bool), **fields}.items():
            self.fields.setdefault(k, []).append(v)
        self.next_index.extend([-1] * len(ids))
        self.ids.extend(ids)
        for i, a in enumerate(ids):
            k = start + i
            prev = self.open.pop(a, None)
            if prev is not None:  # the same agent's previous step: link it to this one
                self.next_index[prev[0]] = k
            if terminated[i]:
                continue  # ends here, bootstrap 0; the id is never linked again
            if truncated[i]:
                self.boot_index.append(k)
                self.boot_input.append(next_critic_input[i])
            else:
                self.open[a] = (k, next_critic_input[i])
        self.n += len(ids)
        self.frames += 1

    def close(self) -> None:
        """Cut every open trajectory here: it bootstraps from V of its last next observation."""
        for k, x in self.open.values():
            self.boot_index.append(k)
            self.boot_input.append(x)
        self.open.clear()

    def arrays(self) -> dict[str, np.ndarray]:
        out = {k: np.concatenate(v) for k, v in self.fields.items()}
        out["next_index"] = np.asarray(self.next_index, np.int64)
        out["frame_starts"] = np.asarray(self.frame_starts, np.int64)
        out["boot_index"] = np.asarray(self.boot_index, np.int64)
        return out


@dataclass
class PPOBatch:
    """One rollout ready for SGD: tensors with one row per agent transition."""

    pol_in: torch.Tensor  #: [n, policy input] policy inputs
    actions: torch.Tensor  #: [n, act] the sampled (unclipped) actions
    logp_old: torch.Tensor  #: [n] behaviour log-probabilities
    mu_old: torch.Tensor  #: [n, act] behaviour means (for the KL)
    log_std_old: torch.Tensor  #: [n, act] behaviour log stds
    crit_in: torch.Tensor  #: [n, critic input] critic inputs
    values: dict[str, torch.Tensor]  #: head -> [n] V at rollout time
    adv: dict[str, torch.Tensor]  #: head -> [n] raw GAE advantages
    returns: dict[str, torch.Tensor]  #: head -> [n] value targets
    pol_adv: torch.Tensor  #: [n] standardised advantage the policy is trained on
    extras: dict[str, torch.Tensor] = field(default_factory=dict)  #: method-specific per-sample fields

    def __len__(self) -> int:
        return len(self.logp_old)


class PPOCore(Method):
    """Base class of the PPO family: see the module docstring for what a subclass chooses."""

    Config: ClassVar[type] = PPOConfig
    on_policy: ClassVar[bool] = True
    #: names of the value heads (each a separate ValueNet over the critic input)
    value_heads: ClassVar[tuple[str, ...]] = ("ind",)
    #: keep a copy of the pre-update policy for ``after_ppo`` (CoPO's meta-gradient needs it)
    keep_old_policy: ClassVar[bool] = False
    #: scale of the value heads' output layer under ``init="normc"``: 0.01 in CoPO's TF models (IPPO's RLlib
    #: default model, CoPO's own), 1.0 in its torch centralised-critic model (CCPPO: CPPO and MFPO)
    value_out_std: ClassVar[float] = 0.01

    def __init__(self, obs_dim: int = OBS_DIM, state_dim: int = STATE_DIM, act_dim: int = ACT_DIM,
                 config: Any = None, device: str | torch.device = "auto", seed: int = 0) -> None:
        super().__init__(obs_dim, state_dim, act_dim, config, device, seed)
        cfg = self.config
        cfg.validate()
        with torch.random.fork_rng(devices=[]):  # seeded init without touching the global RNG
            torch.manual_seed(self.seed)
            self.policy = self._make_policy()
            v_std = self.value_out_std if cfg.init == "normc" else 1.0
            self.values = nn.ModuleDict({h: ValueNet(self.critic_in_dim, cfg.hidden, cfg.init, v_std)
                                         for h in self.value_heads})
            self.values.to(self.device)
            self.build_extra()
        self.opt = self._make_opt()
        self.kl_coeff = float(cfg.kl_coeff)
        self.gen = torch.Generator(device=self.device)  # action noise and minibatch order
        self.gen.manual_seed(self.seed + 1)
        self.np_rng = np.random.default_rng(self.seed + 2)  # method-specific draws (CoPO's LCFs)
        self.rollout = Rollout()
        #: running observation statistics (``obs_norm``), None = the networks read raw observations
        self.obs_normaliser = obs_norm.ObsNormaliser(obs_dim) if cfg.obs_norm else None
        self._raw_actions: dict[str, np.ndarray] = {}  # agent id -> its unclipped sampled action
        self.n_updates = 0
        self.sgd_steps = 0

    def _make_policy(self) -> GaussianPolicy:
        cfg = self.config
        return GaussianPolicy(self.policy_in_dim, self.act_dim, cfg.hidden, cfg.init_log_std, cfg.log_std,
                              cfg.init).to(self.device)

    def _make_opt(self) -> torch.optim.Adam:
        params = list(self.policy.parameters()) + list(self.values.parameters())
        return torch.optim.Adam(params, lr=self.config.lr, foreach=True)

    # ---- choices of a subclass -------------------------------------------------------------
    @property
    def policy_in_dim(self) -> int:
        return self.obs_dim

    @property
    def critic_in_dim(self) -> int:
        return self.obs_dim

    def build_extra(self) -> None:
        """Create extra modules/parameters under the method's seed (CoPO: the LCF distribution)."""

    def policy_inputs(self, obs: np.ndarray, ids: list[str], deterministic: bool) -> np.ndarray:
        """What the policy sees (IPPO: the local observation)."""
        return obs

    def critic_inputs(self, frame: JointFrame, pol_in: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(critic input at the step, critic input after it, for bootstraps); default: the local observations."""
        return frame.obs, frame.next_obs

    def head_rewards(self, frame: JointFrame) -> dict[str, np.ndarray]:
        """Reward of each value head per row; default: the individual reward."""
        return {"ind": frame.rewards}

    def head_gamma(self, head: str) -> float:
        return self.config.gamma

    def frame_extras(self, frame: JointFrame) -> dict[str, np.ndarray]:
        """Extra per-sample arrays to keep in the rollout (CoPO: each sample's LCF)."""
        return {}

    def forget(self, ids: list[str] | None) -> None:
        """Agents whose life ended, None = all (a subclass drops its per-agent bookkeeping)."""

    def policy_advantage(self, adv: dict[str, torch.Tensor], extras: dict[str, torch.Tensor]) -> torch.Tensor:
        """The advantage the policy is trained on, before standardisation; default: the individual one."""
        return adv["ind"]

    def after_ppo(self, batch: PPOBatch, old_policy: GaussianPolicy | None) -> dict[str, float]:
        """A step after the PPO epochs (CoPO's LCF meta-update); none by default."""
        return {}

    # ---- Method contract -------------------------------------------------------------------
    def _check_obs(self, obs: np.ndarray, n_ids: int, what: str) -> np.ndarray:
        obs = np.asarray(obs, np.float32)
        if obs.ndim != 2 or obs.shape[1] != self.obs_dim:
            raise ValueError(f"{self.name}: {what} must have shape [N, {self.obs_dim}], got {obs.shape}")
        if obs.shape[0] != n_ids:
            raise ValueError(f"{self.name}: {what} has {obs.shape[0]} rows for {n_ids} agent ids")
        if not np.isfinite(obs).all():
            raise ValueError(f"{self.name}: {what} contains NaN or infinite values")
        return obs

    def act(self, obs: np.ndarray, agent_ids: list[str], states: np.ndarray | None = None,
            deterministic: bool = False) -> np.ndarray:
        obs = self._check_obs(obs, len(agent_ids), "obs")
        if len(obs) == 0:
            return np.zeros((0, self.act_dim), np.float32)
        if self.obs_normaliser is not None:
            obs = self.obs_normaliser(obs)
        x = torch.as_tensor(self.policy_inputs(obs, list(agent_ids), deterministic), device=self.device)
        with torch.no_grad():
            mu, log_std = self.policy(x)
            if deterministic:
                return mu.clamp(-1.0, 1.0).cpu().numpy().astype(np.float32)
            eps = torch.randn(mu.shape, generator=self.gen, device=self.device)
            raw = (mu + log_std.exp() * eps).cpu().numpy().astype(np.float32)
        for a, r in zip(agent_ids, raw, strict=True):
            self._raw_actions[a] = r
        return np.clip(raw, -1.0, 1.0)

    def _raw_frame_actions(self, frame: JointFrame) -> np.ndarray:
        """The unclipped actions the policy sampled (its log-prob is of those); the frame's if it did not act."""
        out = np.asarray(frame.actions, np.float32).copy()
        for i, a in enumerate(frame.ids):
            r = self._raw_actions.pop(a, None)
            if r is not None and np.array_equal(np.clip(r, -1.0, 1.0), out[i]):
                out[i] = r
        return out

    def observe(self, frame: JointFrame) -> None:
        n = len(frame)
        if n == 0:
            return
        frame.check()
        self._check_obs(frame.obs, n, "frame.obs")
        self._check_obs(frame.next_obs, n, "frame.next_obs")
        for name in ("states", "next_states"):
            arr = getattr(frame, name)
            if arr.ndim != 2 or arr.shape[1] != self.state_dim:
                raise ValueError(f"{self.name}: frame.{name} must have shape [N, {self.state_dim}], got {arr.shape}")
        if frame.actions.ndim != 2 or frame.actions.shape[1] != self.act_dim:
            raise ValueError(f"{self.name}: frame.actions must have shape [N, {self.act_dim}], got {frame.actions.shape}")
        if not (np.isfinite(frame.rewards).all() and np.isfinite(frame.actions).all()):
            raise ValueError(f"{self.name}: frame rewards/actions contain NaN or infinite values")
        raw_obs = frame.obs
        if self.obs_normaliser is not None:  # the statistics the step's act() used; they advance below
            frame = dataclasses.replace(frame, obs=self.obs_normaliser(frame.obs),
                                        next_obs=self.obs_normaliser(frame.next_obs))
        pol_in = np.asarray(self.policy_inputs(frame.obs, frame.ids, False), np.float32)
        crit_now, crit_next = self.critic_inputs(frame, pol_in)
        rewards = {f"r_{h}": np.asarray(r, np.float32) for h, r in self.head_rewards(frame).items()}
        self.rollout.add(frame.ids, frame.terminated, frame.truncated, np.asarray(crit_next, np.float32),
                         pol_in=pol_in, actions=self._raw_frame_actions(frame),
                         crit_in=np.asarray(crit_now, np.float32), **rewards,
                         **{f"x_{k}": v for k, v in self.frame_extras(frame).items()})
        ended = [a for a, d in zip(frame.ids, frame.dones, strict=True) if d]
        if ended:
            self.forget(ended)
        if self.obs_normaliser is not None:
            self.obs_normaliser.update(raw_obs)

    def update_due(self, env_steps: int) -> bool:
        return self.rollout.frames >= self.config.batch_size

    def end_episode(self) -> None:
        """The episode stopped: agents still alive are cut off (bootstrapped), never joined to the next episode."""
        self.rollout.close()
        self._raw_actions.clear()
        self.forget(None)

    # ---- the update --------------------------------------------------------------------------
    def _values_of(self, x: torch.Tensor) -> dict[str, torch.Tensor]:
        with torch.no_grad():
            return {h: torch.cat([self.values[h](c) for c in x.split(8192)]) if len(x) else x.new_zeros(0)
                    for h in self.value_heads}

    def prepare_batch(self) -> PPOBatch:
        """Close the rollout, compute values, behaviour log-probs and each head's GAE; standardise the policy advantage."""
        self.rollout.close()
        arr = self.rollout.arrays()
        dev = self.device
        t = lambda a: torch.as_tensor(a, device=dev)  # noqa: E731
        pol_in, actions, crit_in = t(arr["pol_in"]), t(arr["actions"]), t(arr["crit_in"])
        values = self._values_of(crit_in)
        boot_in = (torch.as_tensor(np.stack(self.rollout.boot_input), device=dev) if self.rollout.boot_input
                   else crit_in.new_zeros((0, crit_in.shape[1])))
        boot_v = self._values_of(boot_in)
        with torch.no_grad():
            mu, log_std = self.policy(pol_in)
            log_std = log_std.clone()  # a copy, not a view of the parameter that SGD will change
            logp = gaussian_log_prob(mu, log_std, actions)
        adv, ret = {}, {}
        for h in self.value_heads:
            bv = np.zeros(self.rollout.n, np.float32)
            bv[arr["boot_index"]] = boot_v[h].cpu().numpy()
            a, r = gae(arr[f"r_{h}"], values[h].cpu().numpy(), arr["terminated"], arr["next_index"], bv,
                       self.head_gamma(h), self.config.lam, arr["frame_starts"])
            adv[h], ret[h] = t(a), t(r)
        extras = {k[2:]: t(v) for k, v in arr.items() if k.startswith("x_")}
        pol_adv = standardise(self.policy_advantage(adv, extras))
        return PPOBatch(pol_in, actions, logp, mu, log_std, crit_in, values, adv, ret, pol_adv, extras)

    def policy_loss(self, batch: PPOBatch, idx: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(clipped surrogate, mean KL to the behaviour policy, mean entropy) on the samples ``idx``."""
        mu, log_std = self.policy(batch.pol_in[idx])
        ratio = (gaussian_log_prob(mu, log_std, batch.actions[idx]) - batch.logp_old[idx]).exp()
        surr = clipped_surrogate(ratio, batch.pol_adv[idx], self.config.clip)
        kl = diag_gaussian_kl(batch.mu_old[idx], batch.log_std_old[idx], mu, log_std).mean()
        entropy = (log_std + 0.5 * math.log(2 * math.pi * math.e)).sum(-1).mean()
        return surr, kl, entropy

    def update(self) -> dict[str, float]:
        cfg = self.config
        if self.rollout.n == 0:
            self.rollout.clear()
            return {"n_updates": float(self.n_updates)}
        batch = self.prepare_batch()
        self.rollout.clear()
        old_policy = copy.deepcopy(self.policy) if self.keep_old_policy else None
        n = len(batch)
        sums = {"policy_loss": 0.0, "critic_loss": 0.0, "kl": 0.0, "entropy": 0.0}
        steps = 0
        params = [p for g in self.opt.param_groups for p in g["params"]]
        if cfg.lr_anneal_updates > 0:
            for g in self.opt.param_groups:
                g["lr"] = cfg.lr * max(0.0, 1.0 - self.n_updates / cfg.lr_anneal_updates)
        for _ in range(cfg.num_epochs):
            perm = torch.randperm(n, generator=self.gen, device=self.device)
            for s in range(0, n, cfg.minibatch_size):
                idx = perm[s:s + cfg.minibatch_size]
                surr, kl, ent = self.policy_loss(batch, idx)
                vloss = sum(value_loss(self.values[h](batch.crit_in[idx]), batch.values[h][idx],
                                       batch.returns[h][idx], cfg.vf_clip) for h in self.value_heads)
                loss = surr + self.kl_coeff * kl + cfg.vf_coeff * vloss - cfg.entropy_coeff * ent
                self.opt.zero_grad(set_to_none=True)
                loss.backward()
                if cfg.max_grad_norm > 0:
                    nn.utils.clip_grad_norm_(params, cfg.max_grad_norm)
                self.opt.step()
                steps += 1
                for k, v in (("policy_loss", surr), ("critic_loss", vloss), ("kl", kl), ("entropy", ent)):
                    sums[k] += float(v.detach())
        stats = {k: v / steps for k, v in sums.items()}
        # RLlib's adaptive KL coefficient, on the iteration's mean KL
        if stats["kl"] > 2.0 * cfg.kl_target:
            self.kl_coeff *= 1.5
        elif stats["kl"] < 0.5 * cfg.kl_target:
            self.kl_coeff *= 0.5
        stats.update(self.after_ppo(batch, old_policy))
        self.n_updates += 1
        self.sgd_steps += steps
        stats.update(actor_loss=stats["policy_loss"], kl_coeff=self.kl_coeff, samples=float(n), n_updates=float(self.n_updates))
        return stats

    # ---- persistence -----------------------------------------------------------------------
    def extra_state(self) -> dict[str, Any]:
        return {}

    def load_extra_state(self, state: dict[str, Any]) -> None:
        pass

    def state_dict(self) -> dict[str, Any]:
        """Networks, optimiser, KL coefficient, RNG streams (the open rollout is not saved: on-policy data)."""
        return {"policy": self.policy.state_dict(), "values": self.values.state_dict(), "opt": self.opt.state_dict(),
                "kl_coeff": self.kl_coeff, "n_updates": self.n_updates, "sgd_steps": self.sgd_steps,
                "torch_gen": self.gen.get_state(), "np_rng": self.np_rng.bit_generator.state,
                "config": dataclasses.asdict(self.config), **self.extra_state(),
                **obs_norm.checkpoint_entry(self.obs_normaliser)}

    def _adopt_old_policy_form(self, state: dict[str, Any]) -> dict[str, Any]:
        """A checkpoint written before the log std's form was a choice (no ``log_std`` in its config) holds the
        state-independent log std (keys ``mean.*`` and ``log_std``): rebuild the policy and the optimiser in
        that form, so such a checkpoint still loads (the config says so), and return its policy's weights."""
        pol = state["policy"]
        if "log_std" in state.get("config", {}) or "log_std" not in pol:
            return pol
        if self.config.log_std != "parameter":
            self.config = dataclasses.replace(self.config, log_std="parameter", init="orthogonal")
            with torch.random.fork_rng(devices=[]):  # the weights are loaded next; the global RNG stays as it was
                self.policy = self._make_policy()
            self.opt = self._make_opt()
        return {k.replace("mean.", "net.", 1) if k.startswith("mean.") else k: v for k, v in pol.items()}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        policy_state = self._adopt_old_policy_form(state)  # may rebuild self.policy: bind it only after
        self.policy.load_state_dict(policy_state)
        self.values.load_state_dict(state["values"])
        self.opt.load_state_dict(state["opt"])
        self.kl_coeff = float(state["kl_coeff"])
        self.n_updates = int(state["n_updates"])
        self.sgd_steps = int(state["sgd_steps"])
        self.gen.set_state(state["torch_gen"])
        self.np_rng.bit_generator.state = state["np_rng"]
        self.load_extra_state(state)
        obs_norm.restore(self.obs_normaliser, state)
        self.rollout.clear()
        self._raw_actions.clear()


__all__ = ["INITS", "LOG_STD_FORMS", "GaussianPolicy", "PPOBatch", "PPOConfig", "PPOCore", "Rollout", "ValueNet",
           "clipped_surrogate", "gae", "gaussian_log_prob", "layer_init", "nearest_neighbours", "neighbour_mask",
           "neighbour_mean", "normc_init", "standardise", "tanh_mlp", "value_loss"]
