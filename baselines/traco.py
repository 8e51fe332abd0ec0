"""TraCo, TD3-based, as COIN's comparison ran it (a from-paper reimplementation).

The original TraCo (Liu et al., "Learning Virtual Traffic Coordinator", CoRL 2023, PMLR v229
pp. 2465-2477) is PPO-based (RLlib) and has NO public code. COIN's paper compares against a
TD3-based TraCo ("cross-attention over nearby vehicles within 40 m and a counterfactual advantage
for credit assignment"); this module is that TD3 variant, rebuilt from both papers:

- Coordinator f_phi: an ego query from (o_i, s_i) cross-attends over the neighbours j within
  ``radius`` (40 m): keys/values from their states relative to the ego (position, heading and
  velocity in the ego frame) and their actions a_j. Its output is the "order" z_i (``d_z`` floats);
  no neighbours = no order = z_i = 0.
- Critics: twin individual critics Q^s(o, a) on the individual reward (TraCo's A^s), and twin domain
  critics Q^tot(o, a, z) on the in-domain reward r^tot_i (mean, or sum, of the rewards of the ego and
  its neighbours within the radius; TraCo Eq. 3). Q^tot is also trained with the order removed
  (z = 0) to the same target, so Q^tot(o, a, 0) is the counterfactual "no order" value.
- Counterfactual advantage A^D = Q^tot_1(o, a, z) - Q^tot_1(o, a, 0) (TraCo Eq. 5, with the order
  removed from the critic input as COIN's comparison describes); actor loss
  -(Q^s_1(o, mu(o)) + alpha * A^D(o, mu(o))) (TraCo Eq. 6: A = A^s + alpha A^D).
- Execution uses the local observation only (the actor is mu(o)), like every method here.

alpha and d_z are not stated in the TraCo paper; the defaults below are this suite's choice.
Everything else (noise, delays, learning rates, batch) is the TD3-family defaults of COIN's paper.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import torch
from torch import nn

from coin_sumo.methods.nets import Actor, TwinQ, ego_frame, mlp, normalise_state
from coin_sumo.methods.replay import ReplayBatch
from coin_sumo.methods.td3 import TD3Config, TD3Core, mse, td_target


@dataclass
class TraCoConfig(TD3Config):
    """TD3-family defaults plus the coordinator's settings."""

    radius: float = 40.0  #: neighbourhood ("domain") radius in metres (TraCo section 8.2: 40 m)
    d_model: int = 64  #: width of the coordinator's attention
    heads: int = 4  #: attention heads of the coordinator
    d_z: int = 32  #: size of the order z (not stated in TraCo; this suite's choice)
    alpha: float = 1.0  #: weight of the counterfactual advantage in the actor loss (TraCo Eq. 6; not stated)
    domain_reward: str = "mean"  #: in-domain reward over ego + neighbours: "mean" or "sum" (TraCo Eq. 3)


def neighbour_mask(ego_states: torch.Tensor, other_states: torch.Tensor, valid: torch.Tensor,
                   radius: float) -> torch.Tensor:
    """[B, M] True for real others whose position is within ``radius`` metres of the ego."""
    d2 = ((other_states[..., :2] - ego_states[:, None, :2]) ** 2).sum(-1)
    return valid & (d2 < radius * radius)


class Coordinator(nn.Module):
    """Cross-attention from the ego (query) over its neighbours (keys/values) -> the order z (zero without neighbours)."""

    def __init__(self, obs_dim: int, state_dim: int, act_dim: int, d_model: int = 64, heads: int = 4,
                 d_z: int = 32, radius: float = 40.0) -> None:
        super().__init__()
        assert d_model % heads == 0, "d_model must be divisible by heads"
        self.heads, self.dh, self.radius = heads, d_model // heads, radius
        self.query = mlp(obs_dim + state_dim, d_model, (d_model,))
        self.encode = mlp(6 + act_dim, d_model, (d_model,))
        self.key = nn.Linear(d_model, d_model, bias=False)
        self.value = nn.Linear(d_model, d_model, bias=False)
        self.out = nn.Linear(d_model, d_z, bias=False)

    def neighbour_features(self, ego_states: torch.Tensor, other_states: torch.Tensor,
                           other_actions: torch.Tensor) -> torch.Tensor:
        rel = ego_frame(ego_states, other_states)  # rel pos (m), rel heading cos/sin, rel vel (m/s)
        scale = rel.new_tensor([self.radius, self.radius, 1.0, 1.0, 22.2, 22.2])
        return torch.cat([rel / scale, other_actions], dim=-1)

    def forward(self, obs: torch.Tensor, ego_states: torch.Tensor, other_states: torch.Tensor,
                other_actions: torch.Tensor, mask: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Return (z [B, d_z], attention [B, heads, M]); rows of ``mask`` that are all False give z = 0."""
        b, m = mask.shape
        q = self.query(torch.cat([obs, normalise_state(ego_states)], dim=-1)).view(b, self.heads, self.dh)
        # keys/values only for the real neighbours (packed): typically a fraction of the B x M slots
        ib, im = mask.nonzero(as_tuple=True)
        feats = self.neighbour_features(ego_states[ib], other_states[ib, im][:, None], other_actions[ib, im][:, None])
        h = self.encode(feats[:, 0])
        k = self.key(h).view(-1, self.heads, self.dh)
        v_packed = self.value(h).view(-1, self.heads, self.dh)
        scores = q.new_full((b, m, self.heads), -1e9)
        scores = scores.index_put((ib, im), (q[ib] * k).sum(-1) / math.sqrt(self.dh)).transpose(1, 2)
        v = q.new_zeros((b, m, self.heads, self.dh)).index_put((ib, im), v_packed)
        attn = torch.softmax(scores, dim=-1) * mask[:, None, :]
        ctx = torch.einsum("bhm,bmhd->bhd", attn, v).reshape(b, self.heads * self.dh)
        has = mask.any(dim=1, keepdim=True).to(ctx.dtype)
        return self.out(ctx) * has, attn


class TraCoCritic(nn.Module):
    """Individual twin critic Q^s(o, a), the coordinator, and the domain twin critic Q^tot(o, a, z)."""

    def __init__(self, obs_dim: int, state_dim: int, act_dim: int, cfg: TraCoConfig) -> None:
        super().__init__()
        self.individual = TwinQ(obs_dim, act_dim, cfg.hidden)
        self.coordinator = Coordinator(obs_dim, state_dim, act_dim, cfg.d_model, cfg.heads, cfg.d_z, cfg.radius)
        self.domain = TwinQ(obs_dim + cfg.d_z, act_dim, cfg.hidden)


class TraCo(TD3Core):
    """TD3-based TraCo (cross-attention coordinator + counterfactual advantage); see the module docstring.

    The original TraCo is PPO-based with no public code; this is the TD3 variant COIN compared against.
    """

    name: ClassVar[str] = "traco"
    summary: ClassVar[str] = "TD3-based TraCo: 40 m cross-attention coordinator, counterfactual advantage (no public code)"
    Config: ClassVar[type] = TraCoConfig
    needs_state: ClassVar[bool] = True
    needs_neighbours: ClassVar[bool] = True
    sample_others: ClassVar[bool] = True
    sample_others_next_obs: ClassVar[bool] = True

    critic: TraCoCritic

    def build(self) -> None:
        if self.config.domain_reward not in ("mean", "sum"):
            raise ValueError(f"domain_reward must be 'mean' or 'sum', got {self.config.domain_reward!r}")
        self.actor = Actor(self.obs_dim, self.act_dim, self.config.hidden)
        self.critic = TraCoCritic(self.obs_dim, self.state_dim, self.act_dim, self.config)

    # ---- pieces (public so tests can check each equation) ----------------------------------
    def domain_reward(self, batch: ReplayBatch, mask: torch.Tensor) -> torch.Tensor:
        """r^tot_i over the ego and its neighbours within the radius (mean or sum)."""
        total = batch.rewards + (batch.others_rewards * mask).sum(-1)
        if self.config.domain_reward == "sum":
            return total
        return total / (1.0 + mask.sum(-1).to(total.dtype))

    def orders(self, critic: TraCoCritic, batch: ReplayBatch) -> tuple[torch.Tensor, torch.Tensor]:
        """(z, neighbour mask) at the sampled step, from the others' states and the actions they took."""
        mask = neighbour_mask(batch.states, batch.others_states, batch.others_mask, self.config.radius)
        if not bool(mask.any()):  # nobody within the radius anywhere in the batch: no orders (z = 0), skip the work
            return batch.obs.new_zeros(batch.obs.shape[0], self.config.d_z), mask
        z, _ = critic.coordinator(batch.obs, batch.states, batch.others_states, batch.others_actions, mask)
        return z, mask

    @torch.no_grad()
    def next_orders(self, batch: ReplayBatch) -> torch.Tensor:
        """z' from the next states and the others' smoothed TARGET next actions (others that ended are gone)."""
        valid = batch.others_mask & (batch.others_terminated < 0.5)
        mask = neighbour_mask(batch.next_states, batch.others_next_states, valid, self.config.radius)
        if not bool(mask.any()):
            return batch.next_obs.new_zeros(batch.next_obs.shape[0], self.config.d_z)
        a_next = torch.zeros_like(batch.others_actions)  # target actions only for the neighbours that matter
        a_next[mask] = self.smoothed_target_action(batch.others_next_obs[mask])
        z, _ = self.critic_target.coordinator(batch.next_obs, batch.next_states, batch.others_next_states,
                                              a_next, mask)
        return z

    def targets(self, batch: ReplayBatch, mask: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(y^s, y^tot): clipped double-Q targets of the individual and the domain critics."""
        g = self.config.gamma
        with torch.no_grad():
            a2 = self.smoothed_target_action(batch.next_obs)
            q1, q2 = self.critic_target.individual(batch.next_obs, a2)
            y_s = td_target(batch.rewards, batch.terminated, q1, q2, g)
            z2 = self.next_orders(batch)
            d1, d2 = self.critic_target.domain(torch.cat([batch.next_obs, z2], -1), a2)
            y_tot = td_target(self.domain_reward(batch, mask), batch.terminated, d1, d2, g)
        return y_s, y_tot

    def critic_loss(self, batch: ReplayBatch) -> tuple[torch.Tensor, dict[str, float]]:
        z, mask = self.orders(self.critic, batch)
        y_s, y_tot = self.targets(batch, mask)
        q1, q2 = self.critic.individual(batch.obs, batch.actions)
        b = batch.obs.shape[0]
        x_z = torch.cat([batch.obs, z], -1)
        x_0 = torch.cat([batch.obs, torch.zeros_like(z)], -1)  # the same input with the order removed
        q_both = self.critic.domain(torch.cat([x_z, x_0]), torch.cat([batch.actions, batch.actions]))
        (d1, c1), (d2, c2) = (q.split(b) for q in q_both)
        loss_s = mse(q1, y_s) + mse(q2, y_s)
        loss_tot = mse(d1, y_tot) + mse(d2, y_tot) + mse(c1, y_tot) + mse(c2, y_tot)
        loss = loss_s + loss_tot
        return loss, {"critic_loss": float(loss.detach()), "critic_loss_individual": float(loss_s.detach()),
                      "critic_loss_domain": float(loss_tot.detach()), "q1": float(q1.detach().mean()),
                      "neighbours": float(mask.sum(-1).float().mean())}

    def actor_objective(self, batch: ReplayBatch, actions: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(Q^s_1(o, a), A^D(o, a) = Q^tot_1(o, a, z) - Q^tot_1(o, a, 0)) for given ego actions."""
        with torch.no_grad():
            z, _ = self.orders(self.critic, batch)
        q_s = self.critic.individual.q1_only(batch.obs, actions)
        q_z = self.critic.domain.q1_only(torch.cat([batch.obs, z], -1), actions)
        q_0 = self.critic.domain.q1_only(torch.cat([batch.obs, torch.zeros_like(z)], -1), actions)
        return q_s, q_z - q_0

    def actor_loss(self, batch: ReplayBatch) -> tuple[torch.Tensor, dict[str, float]]:
        q_s, adv = self.actor_objective(batch, self.actor(batch.obs))
        loss = -(q_s + self.config.alpha * adv).mean()
        return loss, {"actor_loss": float(loss.detach()), "counterfactual_advantage": float(adv.detach().mean())}
