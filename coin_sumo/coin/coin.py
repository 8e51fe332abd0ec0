"""COIN: CIG-TD3 with the dual-level interaction-aware centralised critic (paper section 4, Algorithm 1).

Per sampled ego transition (o_i, s_i, s_-i, a_i, a_-i, r^I_i, r^G_i, d_i, o'_i, s'_i, s'_-i, o'_-i):

- twin local critics Q^I_k(o_i, a_i), Eq. 7, target Eq. 8:
  y^I = r^I + gamma (1 - d) min_k Q^I_k,targ(o', a'), a' = clip(mu_targ(o') + clip(eps, -c, c), -1, 1);
- one centralised network producing Q^G_1, Q^G_2 and V^b (Algorithm 1): a CVAE local-interaction
  module gives z_ij for every (ego, agent) pair, twin GAT heads read x_j = [s_j, a_j, z_ij] over all
  present agents, the baseline V^b's GAT reads [s_j, a_j] with the ego's action zeroed and no latents;
  Eqs. 9-11: y^G = r^G + gamma (1 - d) min_k Q^G_k,targ(o', a', s', s'_-i, a'_-i); V^b regresses on y^G
  too (Eq. 10); the CVAE's negative ELBO (Eq. 3) is added to the same loss (trained jointly). The
  others' next actions a'_-i are, by default, the smoothed target policy on o'_-i at update time
  (Eq. 11's text: "computed in the same way as a'_i"); ``others_next_actions="stored"`` keeps
  mu(o'_j) + eps computed when the frame is observed, per replay row (Algorithm 1, lines 13-15),
  which saves an actor pass per other agent per sample but stays from the behaviour policy of that moment;
- delayed actor (policy delay 5), Eq. 12: L = -(Q^I_1(o, mu(o)) + Q^G_1(o, mu(o), s, s_-i, a_-i) - V^b(o, s, s_-i, a_-i));
- Polyak-averaged targets for the actor, the local critics and the centralised network.

Widths: 256 units wherever the paper says "the neural networks" (the actor, the local critics, the
CVAE, the node MLP's hidden layer, the GAT layers, the observation MLP), h^(0) 128-d, LeakyReLU after
both node-MLP layers (``widths="paper"``, the default). ``widths="narrow"`` (CVAE 32, node-MLP hidden
32, GAT 64) is this repository's cheaper setting for smoke runs and tests, not the paper's.

Choices the paper leaves open (documented in the config and in docs/fidelity.md): a unit-variance
Gaussian likelihood in the ELBO, latents = posterior means (no sampling) in targets and in the actor
loss (sampled, reparameterised, in the critic loss), the decoder run on ``vae_pairs`` sampled pairs
per ego (its KL term over all pairs), others that terminated at this step dropped from the next-step
graph. The node input is x_j = [s_j, a_j, z_ij]: read literally, the paper's "x_j = [s_i, a_i, z_ij]"
would give V^b (which drops a_i and z_ij) identical nodes, blind to s_-i and a_-i, contradicting
Eq. 10's V^b(o_i, s_i, s_-i, a_-i).

V^b does not depend on the actor's parameters and shares none with Q^G_1, so in Eq. 12 it shifts the
actor's loss by a constant: the actor's gradient is the same with and without it (``baseline=False``,
the ``coin-no-baseline`` variant, drops it; a test checks the gradients agree).
"""
from __future__ import annotations

from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any, ClassVar
from typing import Annotated

import numpy as np
import torch
from torch import nn

from coin_sumo.coin.networks import CentralCritic, radius_adjacency
from coin_sumo.coin.networks import GRAPHS, IMPLS, LOCALS
from coin_sumo.methods.base import JointFrame
from coin_sumo.methods.nets import Actor, TwinQ, normalise_state
from coin_sumo.methods.replay import ReplayBatch
from coin_sumo.methods.ranges import OneOf, Range
from coin_sumo.methods.td3 import TD3Config, TD3Core, mse, td_target


@dataclass
class COINConfig(TD3Config):
    """COIN hyperparameters: the TD3-family paper defaults plus the centralised critic's structure."""

    local: Annotated[str, OneOf(*LOCALS)] = "cvae"  #: pairwise module: "cvae" (paper), "attn" (attention fusion), "none" (no latents)
    graph: Annotated[str, OneOf(*GRAPHS)] = "gat"  #: global module: "gat" (paper), "gcn", "sage", "mean" (no graph: mean pooling)
    graph_radius: Annotated[float, Range(0, None)] = 0.0  #: 0 = fully connected graph (paper); > 0 = edges only within this many metres
    latent_dim: Annotated[int, Range(1, 4096)] = 20  #: size of z_ij (paper: 20)
    widths: Annotated[str, OneOf(*WIDTHS)] = "paper"  #: the centralised critic's widths: "paper" (256) or "narrow" (CVAE 32, node MLP 32, GAT 64; cheap, not the paper's)
    local_hidden: Annotated[int, Range(0, 4096)] = 0  #: hidden width of the CVAE encoder/decoder layers (0 = from ``widths``: paper 256, narrow 32)
    node_feat_dim: Annotated[int, Range(1, 4096)] = 128  #: width of h^(0) = MLP(x_j), the GAT's node features (paper: 128)
    gat_dim: Annotated[int, Range(0, 4096)] = 0  #: width of W h in both GAT layers (0 = from ``widths``: paper 256, narrow 64)
    gat_mlp_hidden: Annotated[int, Range(0, 4096)] = 0  #: hidden width of the node MLP x_j -> hidden -> 128 (0 = from ``widths``: paper 256, narrow 32)
    vae_pairs: Annotated[int, Range(1, 1000)] = 8  #: pairs per ego the CVAE decoder reconstructs each update (the KL covers all pairs)
    kl_weight: Annotated[float, Range(0, None)] = 1.0  #: weight of the KL term in the negative ELBO (1 = the ELBO of Eq. 3)
    vae_weight: Annotated[float, Range(0, None)] = 1.0  #: weight of the negative ELBO in the centralised critic's loss
    others_next_actions: Annotated[str, OneOf("target_policy", "stored")] = "target_policy"  #: a'_-i in y^G: "target_policy" = the smoothed mu_targ(o'_j) at update time (Eq. 11); "stored" = Algorithm 1's
    critic_impl: Annotated[str, OneOf(*IMPLS)] = "fused"  #: the graph heads: "fused" (the fast path) or "reference" (the paper's formulas one by one: same values, slower)
    baseline: bool = True  #: subtract the counterfactual baseline V^b in the actor loss (Eq. 12); False = without it (V^b still trained)


#: the centralised critic's width presets (``COINConfig.widths``): CVAE hidden, GAT width, node-MLP hidden
WIDTHS: dict[str, dict[str, int]] = {
    "paper": {"local_hidden": 256, "gat_dim": 256, "gat_mlp_hidden": 256},
    "narrow": {"local_hidden": 32, "gat_dim": 64, "gat_mlp_hidden": 32},
}


def resolved_widths(cfg: COINConfig) -> dict[str, int]:
    """The widths the networks are built with: the ``widths`` preset, with any field set > 0 taking precedence."""
    if cfg.widths not in WIDTHS:
        raise ValueError(f"widths must be one of {tuple(WIDTHS)}, got {cfg.widths!r}")
    return {k: (getattr(cfg, k) if getattr(cfg, k) > 0 else v) for k, v in WIDTHS[cfg.widths].items()}


def coin_actor_loss(q_i1: torch.Tensor, q_g1: torch.Tensor, v_b: torch.Tensor) -> torch.Tensor:
    """Eq. 12: -(Q^I_1 + Q^G_1 - V^b), averaged over the batch."""
    return -(q_i1 + q_g1 - v_b).mean()


class COINCritic(nn.Module):
    """Everything the critic optimiser trains: the twin local critics and the centralised network."""

    def __init__(self, obs_dim: int, state_dim: int, act_dim: int, cfg: COINConfig) -> None:
        super().__init__()
        w = resolved_widths(cfg)
        self.local_q = TwinQ(obs_dim, act_dim, cfg.hidden)
        self.central = CentralCritic(obs_dim, state_dim, act_dim, local=cfg.local, graph=cfg.graph,
                                     latent_dim=cfg.latent_dim, local_hidden=w["local_hidden"],
                                     feat_dim=cfg.node_feat_dim, gat_dim=w["gat_dim"], mlp_hidden=w["gat_mlp_hidden"],
                                     obs_hidden=cfg.hidden, impl=cfg.critic_impl)


@contextmanager
def frozen(module: nn.Module):
    """Build a graph without gradients for ``module``'s parameters (the actor step needs d/d(action) only)."""
    flags = [p.requires_grad for p in module.parameters()]
    for p in module.parameters():
        p.requires_grad_(False)
    try:
        yield
    finally:
        for p, f in zip(module.parameters(), flags, strict=True):
            p.requires_grad_(f)


class COIN(TD3Core):
    """CIG-TD3 (COIN). Variants are the same class with other ``Config`` defaults (see variants.py)."""

    name: ClassVar[str] = "coin"
    summary: ClassVar[str] = "CIG-TD3: local twin critics + CVAE/GAT centralised critic with counterfactual baseline"
    display_name: ClassVar[str] = "COIN"
    table_group: ClassVar[str] = "table1"
    table_rank: ClassVar[int] = 6  #: row 7 of the paper's Table 1
    Config: ClassVar[type] = COINConfig
    needs_state: ClassVar[bool] = True
    needs_neighbours: ClassVar[bool] = True
    sample_others: ClassVar[bool] = True

    def __init__(self, obs_dim: int = 91, state_dim: int = 10, act_dim: int = 2, config: Any = None,
                 device: str | torch.device = "auto", seed: int = 0) -> None:
        super().__init__(obs_dim, state_dim, act_dim, config, device, seed)
        cfg = self.config
        if cfg.others_next_actions not in ("stored", "target_policy"):
            raise ValueError(f"others_next_actions must be 'stored' or 'target_policy', got {cfg.others_next_actions!r}")
        #: o'_-i is sampled only when the others' next actions come from the target policy
        self.sample_others_next_obs = cfg.others_next_actions == "target_policy"
        #: per replay row: a' = clip(mu(o') + eps) computed at observe time (Algorithm 1, line 14); only kept
        #: (and only paid for) with ``others_next_actions="stored"``
        self.next_actions = np.zeros((self.replay.capacity if cfg.others_next_actions == "stored" else 0, act_dim),
                                     np.float32)

    def build(self) -> None:
        self.actor = Actor(self.obs_dim, self.act_dim, self.config.hidden)
        self.critic = COINCritic(self.obs_dim, self.state_dim, self.act_dim, self.config)

    def fp32_layers(self) -> list[nn.Linear]:
        """TD3Core's (the MLPs' first layers, the value and action heads) plus the centralised network's
        layers that read raw inputs outside an nn.Sequential: the CVAE's ego and pair input layers and
        every graph head's first node-MLP layer (x_j = [s_j, a_j, z_ij])."""
        c = self.critic.central
        extra: list[nn.Linear] = [h.w1 for heads in (c.q, c.v) for h in heads.heads]
        if c.local == "cvae":
            extra += [c.cvae.enc_ego, c.cvae.enc_node, c.cvae.dec_ego, c.cvae.dec_node]
        return super().fp32_layers() + extra

    # ---- batch -> graph inputs ---------------------------------------------------------------
    def graph_inputs(self, obs: torch.Tensor, states: torch.Tensor, actions: torch.Tensor,
                     o_states: torch.Tensor, o_actions: torch.Tensor, o_mask: torch.Tensor
                     ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor | None]:
        """Nodes = [ego, others]; states normalised; the ``graph_radius`` adjacency from raw positions."""
        node_raw = torch.cat([states[:, None], o_states], dim=1)
        node_s = normalise_state(node_raw)
        node_a = torch.cat([actions[:, None], o_actions], dim=1)
        mask = torch.cat([torch.ones_like(o_mask[:, :1]), o_mask], dim=1)
        adj = radius_adjacency(node_raw[..., :2], mask, self.config.graph_radius) if self.config.graph_radius > 0 else None
        return node_s, node_a, mask, adj

    def observe(self, frame: JointFrame) -> None:
        super().observe(frame)
        n = len(frame)
        if n == 0 or self.config.others_next_actions != "stored":
            return
        rows = slice(self.replay.write_row - n, self.replay.write_row)  # where the replay just put the frame
        with torch.no_grad():
            a = self.actor(self.norm_obs(frame.next_obs)).cpu().numpy()
        noise = self.np_rng.normal(0.0, self.config.exploration_noise, a.shape) if self.config.exploration_noise > 0 else 0.0
        self.next_actions[rows] = np.clip(a + noise, -1.0, 1.0)

    def replay_bytes_per_agent_transition(self) -> float:
        """The joint-frame replay plus the stored next actions a'_j (8 B per row, ``stored`` only)."""
        return super().replay_bytes_per_agent_transition() + self.next_actions.nbytes / self.replay.capacity

    def _others_next_actions(self, batch: ReplayBatch) -> torch.Tensor:
        """a'_-i for y^G: stored mu(o'_j) + eps (Algorithm 1), or the smoothed target policy on o'_-i (Eq. 11 text)."""
        m = batch.others_mask
        if self.config.others_next_actions == "stored":
            rows = np.where(batch.others_rows >= 0, batch.others_rows, 0)
            a = torch.from_numpy(self.next_actions[rows]).to(self.device)
            return a * m[..., None]
        out = torch.zeros_like(batch.others_actions)
        out[m] = self.smoothed_target_action(batch.others_next_obs[m])
        return out

    def state_dict(self) -> dict[str, Any]:
        out = super().state_dict()
        if "replay" in out and len(self.next_actions):
            out["replay_next_actions"] = torch.from_numpy(self.next_actions[: self.replay.high].copy())
        return out

    def load_state_dict(self, state: dict[str, Any]) -> None:
        super().load_state_dict(state)
        if "replay_next_actions" in state and len(self.next_actions):
            self.next_actions[:] = 0.0
            self.next_actions[: len(state["replay_next_actions"])] = state["replay_next_actions"].numpy()

    # ---- losses ---------------------------------------------------------------------------
    def targets(self, batch: ReplayBatch) -> tuple[torch.Tensor, torch.Tensor]:
        """(y^I, y^G) of Eqs. 8 and 11, from the target networks (no gradients)."""
        cfg = self.config
        with torch.no_grad():
            a2 = self.smoothed_target_action(batch.next_obs)
            q1n, q2n = self.critic_target.local_q(batch.next_obs, a2)
            y_i = td_target(batch.rewards, batch.terminated, q1n, q2n, cfg.gamma)
            next_mask = batch.others_mask & (batch.others_terminated < 0.5)  # ended agents leave the graph
            node_s, node_a, mask, adj = self.graph_inputs(batch.next_obs, batch.next_states, a2,
                                                          batch.others_next_states, self._others_next_actions(batch),
                                                          next_mask)
            qg = self.critic_target.central(batch.next_obs, node_s, node_a, mask, adj, sample=False, want="q")["q"]
            y_g = td_target(batch.global_rewards, batch.terminated, qg[0], qg[1], cfg.gamma)
        return y_i, y_g

    def critic_loss(self, batch: ReplayBatch) -> tuple[torch.Tensor, dict[str, float]]:
        cfg = self.config
        y_i, y_g = self.targets(batch)
        q1, q2 = (q.float() for q in self.critic.local_q(batch.obs, batch.actions))  # fp32 under bf16 autocast too
        loss_i = mse(q1, y_i) + mse(q2, y_i)
        node_s, node_a, mask, adj = self.graph_inputs(batch.obs, batch.states, batch.actions, batch.others_states,
                                                      batch.others_actions, batch.others_mask)
        central = self.critic.central
        out = central(batch.obs, node_s, node_a, mask, adj, sample=True, want="qv", generator=self.gen)
        qg = out["q"]
        loss_g = mse(qg[0], y_g) + mse(qg[1], y_g)
        loss_v = mse(out["v"], y_g)
        loss = loss_i + loss_g + loss_v
        stats = {"critic_loss_local": float(loss_i.detach()), "critic_loss_global": float(loss_g.detach()),
                 "baseline_loss": float(loss_v.detach()), "q_local": float(q1.detach().mean()),
                 "q_global": float(qg[0].detach().mean()), "v_baseline": float(out["v"].detach().mean())}
        if cfg.local == "cvae":
            y_vae = torch.cat([batch.next_obs, normalise_state(batch.next_states), batch.rewards[:, None]], dim=-1)
            pairs = torch.multinomial(mask.float(), cfg.vae_pairs, replacement=True, generator=self.gen)
            elbo = central.cvae.loss(out["ego"], out["node"], mask, out["mu"], out["logvar"], out["z"], y_vae, pairs,
                                     cfg.kl_weight)
            loss = loss + cfg.vae_weight * elbo["loss"]
            stats.update(vae_recon=float(elbo["recon"].detach()), vae_kl=float(elbo["kl"].detach()))
        stats["critic_loss"] = float(loss.detach())  # everything the critic optimiser minimises (Eqs. 3, 7, 9, 10)
        return loss, stats

    def actor_terms(self, batch: ReplayBatch) -> dict[str, torch.Tensor]:
        """Q^I_1(o, mu(o)), Q^G_1(o, mu(o), s, s_-i, a_-i) (gradients to the actor only) and V^b (no gradient)."""
        a = self.actor(batch.obs)
        node_s, node_a, mask, adj = self.graph_inputs(batch.obs, batch.states, a, batch.others_states,
                                                      batch.others_actions, batch.others_mask)
        with frozen(self.critic):
            q_i1 = self.critic.local_q.q1_only(batch.obs, a).float()
            q_g1 = self.critic.central(batch.obs, node_s, node_a, mask, adj, sample=False, want="q",
                                       q_heads=(0,))["q"][0]
        # V^b does not depend on the actor (a constant in Eq. 12), evaluated with the critic as it is now,
        # after this step's critic update (Algorithm 1's order); no value is carried over from the critic step
        with torch.no_grad():
            v_b = self.critic.central(batch.obs, node_s, node_a.detach(), mask, adj, want="v")["v"]
        return {"q_i1": q_i1, "q_g1": q_g1, "v_b": v_b}

    def actor_loss(self, batch: ReplayBatch) -> tuple[torch.Tensor, dict[str, float]]:
        t = self.actor_terms(batch)
        v_b = t["v_b"] if self.config.baseline else torch.zeros_like(t["v_b"])
        loss = coin_actor_loss(t["q_i1"], t["q_g1"], v_b)
        return loss, {"actor_loss": float(loss.detach()), "advantage_global": float((t["q_g1"] - t["v_b"]).detach().mean())}

    # ---- analysis -------------------------------------------------------------------------
    @torch.no_grad()
    def latents(self, frame: JointFrame) -> dict[str, np.ndarray] | None:
        """Posterior means z_ij for every ordered pair of the frame's agents: ``z`` [N, N, latent] (row i = ego)."""
        if self.config.local == "none" or len(frame) == 0:
            return None
        n = len(frame)
        dev = self.device
        obs = self.norm_obs(frame.obs)
        st = torch.as_tensor(frame.states, device=dev)
        ac = torch.as_tensor(frame.actions, device=dev)
        # ego i's nodes: itself first, then every agent in frame order (so j = k - 1 for k >= 1)
        o_states = st[None].expand(n, n, -1)
        o_actions = ac[None].expand(n, n, -1)
        o_mask = torch.ones(n, n, dtype=torch.bool, device=dev)
        node_s, node_a, mask, _ = self.graph_inputs(obs, st, ac, o_states, o_actions, o_mask)
        lat = self.critic.central.latents(obs, node_s, node_a, mask, sample=False)
        return {"z": lat["z"][:, 1:].cpu().numpy(), "ids": np.asarray(frame.ids)}


__all__ = ["WIDTHS", "COIN", "COINConfig", "COINCritic", "coin_actor_loss", "frozen", "resolved_widths"]
