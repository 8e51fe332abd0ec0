"""CoPO: Coordinated Policy Optimization with local coordination factors (Peng et al., NeurIPS 2021).

As CoPO's code does it (the TF code's settings; the meta-gradient written as its torch port,
decisionforce/CoPO ``torch_copo/algo_copo.py``, writes it; docs/fidelity.md lists the differences):

- Local coordination. Each new agent draws its LCF from N(mu, sigma) clipped to [-1, 1] and keeps
  it for its life; phi = LCF x pi/2. The policy (and the critics) see (LCF + 1)/2 appended to the
  observation. The neighbour reward of a step is the mean reward of the OTHER agents within
  ``radius`` (40 m), 0 if none, with distances from the frame's positions after the step
  (``next_states[:, :2]``: CoPO's env measures them after stepping). Three separate value nets:
  individual V_i and neighbour V_N (gamma 0.99) and global V_G on the step's global reward with
  gamma = 1. The policy is trained with PPO on A = cos(phi) A_i + sin(phi) A_N, each sample with
  its own LCF, standardised over the batch.
- Global coordination (meta-gradient on mu, sigma), after the PPO epochs, ``lcf_num_iters`` passes
  of minibatches, Adam with ``lcf_lr``: g_new = grad_theta of the clipped surrogate loss of the
  UPDATED policy on the standardised global advantage; g_old = grad_theta_old of mean log pi_old of
  the batch actions (the pre-update policy); loss = <g_new, g_old> x mean(A(phi)) where A(phi) uses
  phi = rsample(N(mu, sigma)) x pi/2 per sample, normalised by the batch's raw mean/std of A. This is
  CoPO's first-order chain rule through one PPO step, with the expectation factorised into a product
  of means, kept as CoPO has it. mu = tanh(p0) (p0 = 0 at the start: 0 degrees), sigma =
  exp(clip(p1, -20, 2)), p1 = log(initial std 0.1).

Acting deterministically (the test protocol) uses LCF = mu for every agent; stochastic acting draws
each new agent's LCF as above.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, ClassVar
from typing import Annotated

import numpy as np
import torch
from torch import nn

from baselines.ppo_common import (GaussianPolicy, PPOBatch, PPOConfig, PPOCore, clipped_surrogate,
                                  neighbour_mask, neighbour_mean, standardise)
from coin_sumo.methods.base import JointFrame
from coin_sumo.methods.ranges import Range


@dataclass
class CoPOConfig(PPOConfig):
    """CoPO's PPO settings plus the LCF distribution and its meta-gradient (``train_all_copo_dist.py``'s values)."""

    radius: Annotated[float, Range(0, None, open_lo=True)] = 40.0  #: neighbour-reward radius in metres (CoPO: neighbours_distance = 40)
    initial_lcf_mean: Annotated[float, Range(-1, 1, open_lo=True, open_hi=True)] = 0.0  #: initial LCF mean mu in (-1, 1) (CoPO: 0, i.e. 0 degrees)
    initial_lcf_std: Annotated[float, Range(0, None, open_lo=True)] = 0.1  #: initial LCF std sigma (CoPO's scripts: 0.1)
    lcf_lr: Annotated[float, Range(0, 1)] = 1e-4  #: Adam learning rate of (mu, sigma)'s parameters (CoPO: 1e-4)
    lcf_num_iters: Annotated[int, Range(0, 1000)] = 5  #: meta-gradient passes over the rollout per update (CoPO: 5)
    lcf_minibatch_size: Annotated[int, Range(0, 1_000_000)] = 0  #: agent transitions per meta-gradient step, 0 = minibatch_size (CoPO: 512)

    def validate(self) -> None:
        super().validate()
        if not -1.0 < self.initial_lcf_mean < 1.0:
            raise ValueError(f"CoPOConfig.initial_lcf_mean = {self.initial_lcf_mean!r} must be in (-1, 1)")
        checks = [("radius", self.radius > 0), ("initial_lcf_std", self.initial_lcf_std > 0),
                  ("lcf_lr", self.lcf_lr >= 0), ("lcf_num_iters", self.lcf_num_iters >= 0),
                  ("lcf_minibatch_size", self.lcf_minibatch_size >= 0)]
        for name, ok in checks:
            if not ok:
                raise ValueError(f"CoPOConfig.{name} = {getattr(self, name)!r} is out of range")


def neighbour_rewards(rewards: np.ndarray, positions: np.ndarray, radius: float) -> np.ndarray:
    """[N]: mean reward of the other agents within ``radius`` metres of each agent; 0 where there are none."""
    return neighbour_mean(rewards, neighbour_mask(positions, radius))[:, 0]


class CoPO(PPOCore):
    """PPO on LCF-mixed advantages with a meta-gradient on the LCF distribution (see the module docstring)."""

    name: ClassVar[str] = "copo"
    summary: ClassVar[str] = "CoPO: PPO with local coordination factors (neighbours within 40 m) and meta-learned LCF"
    display_name: ClassVar[str] = "CoPO"
    table_group: ClassVar[str] = "table1"
    table_rank: ClassVar[int] = 3  #: row 4 of the paper's Table 1
    Config: ClassVar[type] = CoPOConfig
    needs_state: ClassVar[bool] = True
    needs_neighbours: ClassVar[bool] = True
    value_heads: ClassVar[tuple[str, ...]] = ("ind", "nei", "glob")
    keep_old_policy: ClassVar[bool] = True

    @property
    def policy_in_dim(self) -> int:
        return self.obs_dim + 1

    @property
    def critic_in_dim(self) -> int:
        return self.obs_dim + 1

    def build_extra(self) -> None:
        cfg = self.config
        self.lcf_params = nn.Parameter(torch.tensor([math.atanh(cfg.initial_lcf_mean), math.log(cfg.initial_lcf_std)],
                                                    device=self.device))
        self.lcf_opt = torch.optim.Adam([self.lcf_params], lr=cfg.lcf_lr)
        self.lcf_map: dict[str, float] = {}  # agent id -> its LCF, drawn once when it first appears
        self._raw_adv_mean, self._raw_adv_std = 0.0, 1.0

    # ---- the LCF distribution ----------------------------------------------------------------
    @property
    def lcf_mean(self) -> torch.Tensor:
        return torch.clamp(torch.tanh(self.lcf_params[0]), -1 + 1e-6, 1 - 1e-6)

    @property
    def lcf_std(self) -> torch.Tensor:
        return torch.exp(torch.clamp(self.lcf_params[1], -20.0, 2.0))

    def lcfs(self, ids: list[str], deterministic: bool = False) -> np.ndarray:
        """Each agent's LCF in [-1, 1]: drawn from N(mu, sigma) (clipped) the first time an id is seen, then kept."""
        if deterministic:
            return np.full(len(ids), self.lcf_mean.item(), np.float32)
        new = [a for a in dict.fromkeys(ids) if a not in self.lcf_map]
        if new:
            draws = np.clip(self.np_rng.normal(self.lcf_mean.item(), self.lcf_std.item(), len(new)), -1.0, 1.0)
            self.lcf_map.update(zip(new, draws.tolist(), strict=True))
        return np.array([self.lcf_map[a] for a in ids], np.float32)

    def forget(self, ids: list[str] | None) -> None:
        if ids is None:
            self.lcf_map.clear()
        else:
            for a in ids:
                self.lcf_map.pop(a, None)

    # ---- PPO choices ---------------------------------------------------------------------------
    def policy_inputs(self, obs: np.ndarray, ids: list[str], deterministic: bool) -> np.ndarray:
        lcf = self.lcfs(ids, deterministic)
        return np.concatenate([obs, ((lcf + 1.0) / 2.0)[:, None]], 1).astype(np.float32)

    def critic_inputs(self, frame: JointFrame, pol_in: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return pol_in, np.concatenate([frame.next_obs, pol_in[:, -1:]], 1)

    def head_rewards(self, frame: JointFrame) -> dict[str, np.ndarray]:
        nei = neighbour_rewards(frame.rewards, frame.next_states, self.config.radius)
        return {"ind": frame.rewards, "nei": nei, "glob": np.full(len(frame), frame.global_reward, np.float32)}

    def head_gamma(self, head: str) -> float:
        return 1.0 if head == "glob" else self.config.gamma

    def frame_extras(self, frame: JointFrame) -> dict[str, np.ndarray]:
        return {"lcf": np.array([self.lcf_map[a] for a in frame.ids], np.float32)}

    def coordinated(self, adv: dict[str, torch.Tensor], lcf: torch.Tensor) -> torch.Tensor:
        """cos(phi) A_i + sin(phi) A_N with phi = LCF x pi/2."""
        phi = lcf * (math.pi / 2)
        return torch.cos(phi) * adv["ind"] + torch.sin(phi) * adv["nei"]

    def policy_advantage(self, adv: dict[str, torch.Tensor], extras: dict[str, torch.Tensor]) -> torch.Tensor:
        raw = self.coordinated(adv, extras["lcf"])
        self._raw_adv_mean = float(raw.mean())
        self._raw_adv_std = max(1e-4, float(raw.std(unbiased=False))) if len(raw) > 1 else 1.0
        return raw

    # ---- global coordination: the meta-gradient on (mu, sigma) ---------------------------------
    def meta_step(self, batch: PPOBatch, idx: torch.Tensor, old_policy: GaussianPolicy,
                  adv_glob: torch.Tensor) -> dict[str, float]:
        """One LCF step on the samples ``idx``; ``adv_glob`` = the standardised global advantage."""
        params = list(self.policy.parameters())
        ratio = (self.policy.log_prob(batch.pol_in[idx], batch.actions[idx]) - batch.logp_old[idx]).exp()
        g_new = torch.autograd.grad(clipped_surrogate(ratio, adv_glob[idx], self.config.clip), params)
        old_params = list(old_policy.parameters())
        g_old = torch.autograd.grad(old_policy.log_prob(batch.pol_in[idx], batch.actions[idx]).mean(), old_params)
        grad_value = sum((a * b).sum() for a, b in zip(g_new, g_old, strict=True)).detach()
        eps = torch.randn(len(idx), generator=self.gen, device=self.device)
        lcf = self.lcf_mean + self.lcf_std * eps  # reparameterised draw, one per sample
        sub = {h: batch.adv[h][idx] for h in ("ind", "nei")}
        adv_lcf = (self.coordinated(sub, lcf) - self._raw_adv_mean) / self._raw_adv_std
        loss = grad_value * adv_lcf.mean()
        self.lcf_opt.zero_grad(set_to_none=True)
        loss.backward()
        self.lcf_opt.step()
        return {"grad_value": float(grad_value), "lcf_loss": float(loss.detach())}

    def after_ppo(self, batch: PPOBatch, old_policy: GaussianPolicy | None) -> dict[str, float]:
        cfg = self.config
        assert old_policy is not None
        for p in old_policy.parameters():
            p.requires_grad_(True)
        adv_glob = standardise(batch.adv["glob"])
        mb = cfg.lcf_minibatch_size or cfg.minibatch_size
        n = len(batch)
        gv = []
        for _ in range(cfg.lcf_num_iters):
            perm = torch.randperm(n, generator=self.gen, device=self.device)
            for s in range(0, n, mb):
                gv.append(self.meta_step(batch, perm[s:s + mb], old_policy, adv_glob)["grad_value"])
        mu, sigma = self.lcf_mean.item(), self.lcf_std.item()
        return {"lcf_mean": mu, "lcf_std": sigma, "lcf_deg": mu * 90.0, "grad_value": float(np.mean(gv)) if gv else 0.0}

    # ---- persistence -----------------------------------------------------------------------
    def extra_state(self) -> dict[str, Any]:
        ids = list(self.lcf_map)
        return {"lcf_params": self.lcf_params.detach().clone(), "lcf_opt": self.lcf_opt.state_dict(),
                "lcf_ids": ids, "lcf_values": torch.tensor([self.lcf_map[a] for a in ids], dtype=torch.float64)}

    def load_extra_state(self, state: dict[str, Any]) -> None:
        with torch.no_grad():
            self.lcf_params.copy_(state["lcf_params"])
        self.lcf_opt.load_state_dict(state["lcf_opt"])
        self.lcf_map = dict(zip(state["lcf_ids"], state["lcf_values"].tolist(), strict=True))
