"""TraCo as COIN's paper ran it: TD3-based, the coordinator's order an input of the acting policy.

Sources. TraCo (Liu et al., "Learning Virtual Traffic Coordinator", CoRL 2023, PMLR v229
pp. 2465-2477) is PPO-based (RLlib) and has no public code. COIN's paper counts TraCo among its
"TD3-related methods" (trained with the same TD3 hyperparameters as ITD3 and COIN) and describes it
in one sentence: cross-attention over nearby vehicles and a counterfactual advantage for credit
assignment within 40 m. So this module carries TraCo's own equations over to a deterministic TD3
actor; ``docs/fidelity.md`` lists every choice that neither paper fixes.

- Coordinator f_phi, part of the acting policy: a query from the ego's (o_i, s_i) cross-attends over
  its in-domain neighbours (the other live agents within ``radius`` = 40 m, TraCo section 8.2); each
  neighbour's key/value comes from its own observation o_j spliced with its state relative to the
  ego. The output is the order z_i (``d_z`` floats), issued afresh every step.
- Policy mu(o_i, z_i) (TraCo's pi(a | o_i, z_i)). ``act`` receives every live agent's observation
  and state, finds each agent's neighbours and runs the coordinator before the policy, in training
  and at test time alike (``acts_on_neighbours``).
- "No order" z_i^- is the zero vector: the policy's first layer then sees exactly the network with
  its order input cut off, and an agent with no neighbours gets the same z = 0 from the coordinator,
  so "nobody to coordinate with" and "not coordinated" are one input.
- Critics: twin Q^s(o_i, a_i) on the individual reward (TraCo's A^s), and twin Q^tot(s_i, a_i) on
  r^tot_i, the rewards of the ego and its neighbours, summed by default (TraCo Eq. 3); the in-domain
  state s_i is o_i with the critic's own cross-attention encoding of the same neighbours (no
  neighbour actions: TraCo's Q_tot takes the in-domain state and the ego's action only).
- Counterfactual advantage (TraCo Eq. 5) with the same critic and the action changed:
  A^D_i = Q^tot_1(s_i, mu(o_i, z_i)) - Q^tot_1(s_i, mu(o_i, z_i^-)); the actor (theta and phi)
  maximises Q^s_1(o_i, mu(o_i, z_i)) + alpha A^D_i (Eq. 6). The subtracted term is a baseline, as in
  TraCo's PPO (advantages carry no gradient there): it is detached unless
  ``counterfactual_gradient`` is set, so by default A^D's value is logged and its gradient is
  alpha dQ^tot/da at the ordered action (the baseline changes nothing in the update, as a baseline
  changes nothing in PPO's expected gradient).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar
from typing import Annotated

import numpy as np
import torch
from torch import nn

from coin_sumo.methods.neighbours import within_radius
from coin_sumo.methods.nets import TwinQ, ego_frame, mlp, neighbour_matrix, normalise_state
from coin_sumo.methods.replay import ReplayBatch
from coin_sumo.methods.td3 import TD3Config, TD3Core, mse, td_target
from coin_sumo.methods.ranges import OneOf, Range

#: scale of the relative neighbour features: position (m), heading cos/sin, velocity (m/s, 80 km/h)
_REL_SCALE = (40.0, 40.0, 1.0, 1.0, 22.2, 22.2)


@dataclass
class TraCoConfig(TD3Config):
    """TD3-family defaults (COIN's paper) plus the coordinator's and the counterfactual's settings."""

    radius: Annotated[float, Range(0, None, open_lo=True)] = 40.0  #: domain radius in metres (TraCo section 8.2 and COIN's paper: 40 m)
    d_model: Annotated[int, Range(1, 4096)] = 64  #: width of the coordinator's and the domain critic's attention (ours; not in either paper)
    heads: Annotated[int, Range(1, 64)] = 4  #: attention heads of the coordinator and the domain critic's encoder (ours)
    d_z: Annotated[int, Range(1, 4096)] = 32  #: size of the order z_i (TraCo's d_z; its value is not stated: ours)
    alpha: Annotated[float, Range(0, None)] = 1.0  #: weight of A^D in A = A^s + alpha A^D (TraCo Eq. 6; its value is not stated: ours)
    domain_reward: Annotated[str, OneOf("sum", "mean")] = "sum"  #: r^tot over ego + neighbours: "sum" (TraCo Eq. 3) or "mean" (ours, for scale)
    counterfactual_gradient: bool = False  #: also differentiate Q^tot(s, mu(o, z^-)) through the actor (not TraCo)

    def validate(self) -> None:
        """Refuse settings that are each in range but conflict (checked when a run is planned)."""
        if self.d_model % self.heads:
            raise ValueError(f"d_model ({self.d_model}) must be divisible by heads ({self.heads})")


def neighbour_mask(ego_states: torch.Tensor, other_states: torch.Tensor, valid: torch.Tensor,
                   radius: float) -> torch.Tensor:
    """[B, M] True for real others whose position is within ``radius`` metres of the ego (the shared strict test)."""
    return valid & within_radius(ego_states[:, None, :2], other_states[..., :2], radius)[:, 0]


class CrossAttention(nn.Module):
    """The ego (query) attends over its neighbours (keys/values) -> [B, d_out]; zero for an ego without neighbours.

    Neighbours come packed: ``nb_states`` / ``nb_obs`` [P, ...] hold the P = mask.sum() real neighbours in
    the row-major order of ``mask`` [B, M] (so ``x[mask]`` packs a padded [B, M, ...] tensor), which keeps
    the work proportional to the real neighbours, not to B x M slots.
    """

    def __init__(self, obs_dim: int, state_dim: int, d_model: int = 64, heads: int = 4, d_out: int = 32) -> None:
        super().__init__()
        if d_model % heads:
            raise ValueError(f"d_model ({d_model}) must be divisible by heads ({heads})")
        self.heads, self.dh = heads, d_model // heads
        self.query = mlp(obs_dim + state_dim, d_model, (d_model,))
        self.encode = mlp(6 + obs_dim, d_model, (d_model,))
        self.key = nn.Linear(d_model, d_model, bias=False)
        self.value = nn.Linear(d_model, d_model, bias=False)
        self.out = nn.Linear(d_model, d_out, bias=False)
        self.d_out = d_out

    @staticmethod
    def neighbour_features(ego_states: torch.Tensor, nb_states: torch.Tensor, nb_obs: torch.Tensor) -> torch.Tensor:
        """[P, 6 + obs_dim]: the neighbour's state in the ego's frame (scaled to O(1)) spliced with its observation."""
        rel = ego_frame(ego_states, nb_states[:, None])[:, 0]
        return torch.cat([rel / rel.new_tensor(_REL_SCALE), nb_obs], dim=-1)

    def forward(self, obs: torch.Tensor, ego_states: torch.Tensor, mask: torch.Tensor, nb_states: torch.Tensor,
                nb_obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Return (out [B, d_out], attention [B, heads, M]); an all-False row of ``mask`` gives out = 0."""
        b, m = mask.shape
        if nb_states.shape[0] == 0:  # nobody has a neighbour: no work, no order
            return obs.new_zeros(b, self.d_out), obs.new_zeros(b, self.heads, m)
        q = self.query(torch.cat([obs, normalise_state(ego_states)], dim=-1)).view(b, self.heads, self.dh)
        ib, im = mask.nonzero(as_tuple=True)
        h = self.encode(self.neighbour_features(ego_states[ib], nb_states, nb_obs))
        k, v = (h @ torch.cat([self.key.weight, self.value.weight]).t()).view(-1, 2, self.heads, self.dh).unbind(1)
        # scores of the real pairs, softmax over each ego's slots (padding at -1e9), context summed back per ego
        # (scores, softmax and the context sum in float32: under bf16 autocast only the Linear layers run in bf16)
        s = (q[ib] * k).float().sum(-1) / math.sqrt(self.dh)  # [P, heads]
        attn = torch.softmax(s.new_full((b, m, self.heads), -1e9).index_put((ib, im), s), dim=1)
        ctx = s.new_zeros(b, self.heads, self.dh).index_add_(0, ib, attn[ib, im][..., None] * v.float()).reshape(b, -1)
        has = mask.any(dim=1, keepdim=True).to(ctx.dtype)
        attn = attn.transpose(1, 2) * mask[:, None, :]
        return self.out(ctx) * has, attn


class TraCoActor(nn.Module):
    """The acting policy: the coordinator f_phi (orders) and mu(o, z) (actions), trained together."""

    def __init__(self, obs_dim: int, state_dim: int, act_dim: int, cfg: TraCoConfig) -> None:
        super().__init__()
        self.coordinator = CrossAttention(obs_dim, state_dim, cfg.d_model, cfg.heads, cfg.d_z)
        self.mu = mlp(obs_dim + cfg.d_z, act_dim, (cfg.hidden, cfg.hidden), out_activation=nn.Tanh)

    def forward(self, obs: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        """mu(o, z); z = 0 is "no order"."""
        return self.mu(torch.cat([obs, z], dim=-1))


class TraCoCritic(nn.Module):
    """Individual twin critic Q^s(o, a) and the domain twin critic Q^tot(s, a) with its own neighbour encoder."""

    def __init__(self, obs_dim: int, state_dim: int, act_dim: int, cfg: TraCoConfig) -> None:
        super().__init__()
        self.individual = TwinQ(obs_dim, act_dim, cfg.hidden)
        self.encoder = CrossAttention(obs_dim, state_dim, cfg.d_model, cfg.heads, cfg.d_model)
        self.domain = TwinQ(obs_dim + cfg.d_model, act_dim, cfg.hidden)


@dataclass
class Domain:
    """One batch's in-domain neighbours, packed (see :class:`CrossAttention`)."""

    obs: torch.Tensor  #: [B, obs_dim] the egos' observations
    states: torch.Tensor  #: [B, state_dim] the egos' states
    mask: torch.Tensor  #: [B, M] True where a slot holds a neighbour within the radius
    nb_states: torch.Tensor  #: [P, state_dim] the neighbours' states
    nb_obs: torch.Tensor  #: [P, obs_dim] the neighbours' observations

    def attend(self, net: CrossAttention) -> torch.Tensor:
        return net(self.obs, self.states, self.mask, self.nb_states, self.nb_obs)[0]


class TraCo(TD3Core):
    """TD3-based TraCo: the 40 m coordinator's order z_i is an input of mu(o_i, z_i), at execution too."""

    name: ClassVar[str] = "traco"
    summary: ClassVar[str] = ("TD3-based TraCo: mu(o, z) with a 40 m cross-attention coordinator, "
                              "counterfactual advantage (no public code)")
    display_name: ClassVar[str] = "TraCo"
    table_group: ClassVar[str] = "table1"
    table_rank: ClassVar[int] = 5  #: row 6 of the paper's Table 1
    Config: ClassVar[type] = TraCoConfig
    needs_state: ClassVar[bool] = True
    needs_neighbours: ClassVar[bool] = True
    #: act() needs every live agent's observation AND state: the coordinator (part of the policy) finds the neighbours
    acts_on_neighbours: ClassVar[bool] = True
    sample_others: ClassVar[bool] = True
    sample_others_next_obs: ClassVar[bool] = False  # the neighbours' observations are gathered packed, below

    actor: TraCoActor
    critic: TraCoCritic

    def build(self) -> None:
        c = self.config
        if c.domain_reward not in ("mean", "sum"):
            raise ValueError(f"domain_reward must be 'mean' or 'sum', got {c.domain_reward!r}")
        if c.d_model % c.heads:
            raise ValueError(f"d_model ({c.d_model}) must be divisible by heads ({c.heads})")
        self.actor = TraCoActor(self.obs_dim, self.state_dim, self.act_dim, c)
        self.critic = TraCoCritic(self.obs_dim, self.state_dim, self.act_dim, c)

    # ---- execution -------------------------------------------------------------------------
    def execution_domain(self, obs: torch.Tensor, states: torch.Tensor) -> Domain:
        """Every live agent's neighbours within the radius, from one step's observations and states."""
        nm = torch.as_tensor(neighbour_matrix(states.cpu().numpy(), self.config.radius), device=obs.device)
        _, jj = nm.nonzero(as_tuple=True)
        return Domain(obs, states, nm, states[jj], obs[jj])

    def act(self, obs: np.ndarray, agent_ids: list[str], states: np.ndarray | None = None,
            deterministic: bool = False) -> np.ndarray:
        n = len(obs)
        if n == 0:
            return np.zeros((0, self.act_dim), np.float32)
        if states is None or len(states) != n:
            raise ValueError("traco acts on every live agent's state (its coordinator finds the neighbours): "
                             f"act() needs states [{n}, {self.state_dim}], got "
                             f"{None if states is None else np.shape(states)}")
        if not deterministic and self.transitions_seen < self.config.warmup_transitions:
            return self.np_rng.uniform(-1.0, 1.0, (n, self.act_dim)).astype(np.float32)
        with torch.no_grad():
            o = self.norm_obs(obs)
            s = torch.as_tensor(np.asarray(states, np.float32), device=self.device)
            z = self.execution_domain(o, s).attend(self.actor.coordinator)
            a = self.actor(o, z).cpu().numpy()
        if not deterministic and self.config.exploration_noise > 0:
            a = a + self.exploration_noise(agent_ids, a.shape)  # TD3Core's: honours exploration_noise_rho
        return np.clip(a, -1.0, 1.0).astype(np.float32)

    # ---- pieces (public so tests can check each equation) ----------------------------------
    def _rows_obs(self, rows: np.ndarray, source: np.ndarray) -> torch.Tensor:
        return self.norm_obs(torch.from_numpy(np.ascontiguousarray(source[rows], np.float32)))

    def domain(self, batch: ReplayBatch) -> Domain:
        """The egos' in-domain neighbours at the sampled step (the others of the frame within the radius)."""
        mask = neighbour_mask(batch.states, batch.others_states, batch.others_mask, self.config.radius)
        rows = batch.others_rows[mask.cpu().numpy()]
        return Domain(batch.obs, batch.states, mask, batch.others_states[mask], self._rows_obs(rows, self.replay.obs))

    def next_domain(self, batch: ReplayBatch) -> Domain:
        """The same at the next step: the frame's others that are still live (not terminated) within the radius."""
        valid = batch.others_mask & (batch.others_terminated < 0.5)
        mask = neighbour_mask(batch.next_states, batch.others_next_states, valid, self.config.radius)
        rows = batch.others_rows[mask.cpu().numpy()]
        return Domain(batch.next_obs, batch.next_states, mask, batch.others_next_states[mask],
                      self._rows_obs(rows, self.replay.next_obs))

    def domain_reward(self, batch: ReplayBatch, mask: torch.Tensor) -> torch.Tensor:
        """r^tot_i over the ego and its neighbours within the radius (sum, TraCo Eq. 3; or mean)."""
        total = batch.rewards + (batch.others_rewards * mask).sum(-1)
        if self.config.domain_reward == "sum":
            return total
        return total / (1.0 + mask.sum(-1).to(total.dtype))

    @torch.no_grad()
    def targets(self, batch: ReplayBatch, dom: Domain) -> tuple[torch.Tensor, torch.Tensor]:
        """(y^s, y^tot): clipped double-Q targets; a' = smoothed mu_targ(o', z'), z' from the target coordinator."""
        g = self.config.gamma
        nxt = self.next_domain(batch)
        a2 = self.smoothed_target_action(batch.next_obs, nxt.attend(self.actor_target.coordinator))
        q1, q2 = self.critic_target.individual(batch.next_obs, a2)
        y_s = td_target(batch.rewards, batch.terminated, q1, q2, g)
        e2 = nxt.attend(self.critic_target.encoder)
        d1, d2 = self.critic_target.domain(torch.cat([batch.next_obs, e2], -1), a2)
        y_tot = td_target(self.domain_reward(batch, dom.mask), batch.terminated, d1, d2, g)
        return y_s, y_tot

    @torch.no_grad()
    def smoothed_target_action(self, next_obs: torch.Tensor, z: torch.Tensor | None = None) -> torch.Tensor:
        """a' = clip(mu_targ(o', z') + clip(eps, -c, c), -1, 1), eps ~ N(0, target_noise); z' = None is no order."""
        if z is None:
            z = next_obs.new_zeros(next_obs.shape[0], self.config.d_z)
        a = self.actor_target(next_obs, z)
        eps = torch.randn(a.shape, generator=self.gen, device=a.device, dtype=a.dtype) * self.config.target_noise
        eps = eps.clamp(-self.config.target_noise_clip, self.config.target_noise_clip)
        return (a + eps).clamp(-1.0, 1.0)

    def critic_loss(self, batch: ReplayBatch) -> tuple[torch.Tensor, dict[str, float]]:
        dom = self.domain(batch)
        y_s, y_tot = self.targets(batch, dom)
        q1, q2 = (q.float() for q in self.critic.individual(batch.obs, batch.actions))  # fp32 under bf16 autocast too
        e = dom.attend(self.critic.encoder)
        d1, d2 = (q.float() for q in self.critic.domain(torch.cat([batch.obs, e], -1), batch.actions))
        loss_s = mse(q1, y_s) + mse(q2, y_s)
        loss_tot = mse(d1, y_tot) + mse(d2, y_tot)
        loss = loss_s + loss_tot
        return loss, {"critic_loss": float(loss.detach()), "critic_loss_individual": float(loss_s.detach()),
                      "critic_loss_domain": float(loss_tot.detach()), "q1": float(q1.detach().mean()),
                      "neighbours": float(dom.mask.sum(-1).float().mean())}

    def actor_objective(self, batch: ReplayBatch, dom: Domain | None = None
                        ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """(Q^s_1(o, a), A^D, a, a^-) with a = mu(o, z), a^- = mu(o, z^- = 0), z from the coordinator.

        A^D = Q^tot_1(s, a) - Q^tot_1(s, a^-): the same critic, the action changed. The subtracted
        term is detached (a baseline) unless ``counterfactual_gradient``.
        """
        dom = self.domain(batch) if dom is None else dom
        z = dom.attend(self.actor.coordinator)
        a = self.actor(batch.obs, z)
        with torch.set_grad_enabled(self.config.counterfactual_gradient and torch.is_grad_enabled()):
            a_minus = self.actor(batch.obs, torch.zeros_like(z))
        with torch.no_grad():
            e = dom.attend(self.critic.encoder)
        x = torch.cat([batch.obs, e], -1)
        q_s = self.critic.individual.q1_only(batch.obs, a)
        q_tot = self.critic.domain.q1_only(x, a)
        with torch.set_grad_enabled(self.config.counterfactual_gradient and torch.is_grad_enabled()):
            q_tot_minus = self.critic.domain.q1_only(x, a_minus)
        return q_s.float(), q_tot.float() - q_tot_minus.float(), a, a_minus

    def actor_loss(self, batch: ReplayBatch) -> tuple[torch.Tensor, dict[str, float]]:
        q_s, adv, _, _ = self.actor_objective(batch)
        loss = -(q_s + self.config.alpha * adv).mean()
        return loss, {"actor_loss": float(loss.detach()), "counterfactual_advantage": float(adv.detach().mean())}
