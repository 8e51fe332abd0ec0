"""One COIN update written top to bottom in the paper's order: the reference reading of ``COIN.update()``.

``coin.py`` and ``networks.py`` compute COIN's update fast: the CVAE's first layers split into an ego
part and a pair part, the GAT's algebra rearranged, numba kernels, the update loop shared with every
TD3-family method in ``methods/td3.py``. This file is the same step as one function a reader can
follow beside the paper (section 4, Algorithm 1), in the style of CleanRL's single-file algorithms:

1. sample a mini-batch of ego transitions with their frames' other agents;
2. targets, no gradients: y^I (Eq. 8) from the target local critics, y^G (Eq. 11) from the target
   centralised network on the next step's graph, the actions a' smoothed target-policy actions;
3. the critic step: the CVAE latents z_ij (Eqs. 1-2), the twin local critics Q^I_k (Eq. 7), the twin
   dual-level GAT heads Q^G_k over x_j = [s_j, a_j, z_ij] (Eq. 9), the counterfactual baseline V^b over
   [s_j, a_j] with the ego's action zeroed (Eq. 10) and the CVAE's negative ELBO (Eq. 3), one loss
   and one Adam step;
4. every ``policy_delay``-th step, the actor step of Eq. 12 and Polyak averaging of every target.

It runs on the COIN method's own networks, optimisers, replay and random generator, with the graph
heads in their readable form (``reference_heads.py``) and the CVAE as one Linear on each layer's
concatenated inputs, so ``paper_update(coin)`` takes the same step as ``coin.update()`` (one gradient
step) to float rounding; tests/test_coin_paper_update.py checks it. It covers the paper's COIN
(``local="cvae"``, float32, no actor pre-activation penalty, any ``graph``) and is for reading and
checking; training uses ``COIN.update()``.
"""
from __future__ import annotations

import torch
import torch.nn.functional as F

from coin_sumo.coin.coin import COIN
from coin_sumo.coin.networks import LocalCVAE, radius_adjacency
from coin_sumo.coin.reference_heads import reference_head
from coin_sumo.methods.nets import normalise_state
from coin_sumo.methods.replay import ReplayBatch


# ---- the pieces, each one equation ----------------------------------------------------------------
def smoothed_target_action(coin: COIN, next_obs: torch.Tensor) -> torch.Tensor:
    """a' = clip(mu_targ(o') + clip(eps, -c, c), -1, 1), eps ~ N(0, sigma^2): TD3's target policy smoothing (Eq. 8)."""
    cfg = coin.config
    a = coin.actor_target(next_obs)
    eps = torch.randn(a.shape, generator=coin.gen, dtype=a.dtype) * cfg.target_noise
    return (a + eps.clamp(-cfg.target_noise_clip, cfg.target_noise_clip)).clamp(-1.0, 1.0)


def graph(coin: COIN, states: torch.Tensor, actions: torch.Tensor, o_states: torch.Tensor, o_actions: torch.Tensor,
          o_mask: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """The ego's graph: nodes j = (the ego, then its frame's others), normalised states s_j, actions a_j,
    the real nodes, and the edges each node attends over (every real node, or those within ``graph_radius``;
    every node keeps its self loop)."""
    raw = torch.cat([states[:, None], o_states], dim=1)
    s = normalise_state(raw)
    a = torch.cat([actions[:, None], o_actions], dim=1)
    mask = torch.cat([torch.ones_like(o_mask[:, :1]), o_mask], dim=1)
    allowed = mask[:, None, :].expand(-1, mask.shape[1], -1)
    if coin.config.graph_radius > 0:
        allowed = allowed & radius_adjacency(raw[..., :2], mask, coin.config.graph_radius)
    allowed = allowed | torch.eye(mask.shape[1], dtype=torch.bool)
    return s, a, mask, allowed


def cvae_encoder(cvae: LocalCVAE, o_i: torch.Tensor, s: torch.Tensor, a: torch.Tensor
                 ) -> tuple[torch.Tensor, torch.Tensor]:
    """q(z_ij | o_i, s_i, a_i, s_j, a_j) = N(mu_ij, diag exp(logvar_ij)) for every node j (Eq. 1)."""
    n = s.shape[1]
    ego = torch.cat([o_i, s[:, 0], a[:, 0]], dim=-1)[:, None].expand(-1, n, -1)
    x = torch.cat([ego, s, a], dim=-1)  # [o_i, s_i, a_i, s_j, a_j]
    w = torch.cat([cvae.enc_ego.weight, cvae.enc_node.weight], dim=1)  # the first layer on the whole input
    h = F.relu(F.linear(x, w, cvae.enc_ego.bias))
    h = F.relu(cvae.enc_mid(h))
    mu, logvar = cvae.enc_out(h).chunk(2, dim=-1)
    return mu, logvar.clamp(-10.0, 4.0)


def cvae_decoder(cvae: LocalCVAE, o_i: torch.Tensor, s: torch.Tensor, a: torch.Tensor, z: torch.Tensor,
                 j: torch.Tensor) -> torch.Tensor:
    """p(y | z_ij, o_i, s_i, a_i, s_j, a_j)'s mean y_hat for the pairs (i, j[:, k]) (Eq. 2), y = [o'_i, s'_i, r_i]."""
    m = j.shape[1]
    pick = lambda t: t.gather(1, j[..., None].expand(-1, -1, t.shape[-1]))  # noqa: E731 - node j's row
    ego = torch.cat([o_i, s[:, 0], a[:, 0]], dim=-1)[:, None].expand(-1, m, -1)
    x = torch.cat([ego, pick(s), pick(a), pick(z)], dim=-1)
    w = torch.cat([cvae.dec_ego.weight, cvae.dec_node.weight], dim=1)
    h = F.relu(F.linear(x, w, cvae.dec_ego.bias))
    return cvae.dec_out(F.relu(cvae.dec_mid(h)))


def negative_elbo(coin: COIN, batch: ReplayBatch, o_i: torch.Tensor, s: torch.Tensor, a: torch.Tensor,
                  mask: torch.Tensor, mu: torch.Tensor, logvar: torch.Tensor, z: torch.Tensor
                  ) -> tuple[torch.Tensor, torch.Tensor]:
    """Eq. 3 with a unit-variance Gaussian likelihood: (reconstruction 0.5 ||y - y_hat||^2 over ``vae_pairs``
    pairs drawn per ego among its real nodes, KL(q || N(0, I)) averaged over every real pair)."""
    cvae = coin.critic.central.cvae
    y = torch.cat([batch.next_obs, normalise_state(batch.next_states), batch.rewards[:, None]], dim=-1)
    j = torch.multinomial(mask.float(), coin.config.vae_pairs, replacement=True, generator=coin.gen)
    recon = (0.5 * (cvae_decoder(cvae, o_i, s, a, z, j) - y[:, None]).pow(2).sum(-1)).mean()
    kl = -0.5 * (1.0 + logvar - mu.pow(2) - logvar.exp()).sum(-1)
    return recon, kl[mask].mean()


def global_values(coin: COIN, net, o_i: torch.Tensor, s: torch.Tensor, a: torch.Tensor, mask: torch.Tensor,
                  allowed: torch.Tensor, z: torch.Tensor, heads: tuple[int, ...] = (0, 1)) -> list[torch.Tensor]:
    """Q^G_k(o_i, s_i, s_-i, a_i, a_-i) for the asked twin heads k: a GAT over x_j = [s_j, a_j, z_ij] (Eq. 9)."""
    x = torch.cat([s, a, z], dim=-1) * mask[..., None]  # padded nodes are zero
    return [reference_head(net.central.q.heads[k], o_i, x, mask, allowed)[0] for k in heads]


def baseline_value(net, o_i: torch.Tensor, s: torch.Tensor, a: torch.Tensor, mask: torch.Tensor,
                   allowed: torch.Tensor) -> torch.Tensor:
    """V^b(o_i, s_i, s_-i, a_-i): its own GAT over [s_j, a_j], the ego's action zeroed, no latents (Eq. 10)."""
    a_cf = torch.cat([torch.zeros_like(a[:, :1]), a[:, 1:]], dim=1)
    x = torch.cat([s, a_cf], dim=-1) * mask[..., None]
    return reference_head(net.central.v.heads[0], o_i, x, mask, allowed)[0]


# ---- Algorithm 1's update ------------------------------------------------------------------------
@torch.no_grad()
def targets(coin: COIN, batch: ReplayBatch) -> tuple[torch.Tensor, torch.Tensor]:
    """y^I = r^I + gamma (1 - d) min_k Q^I_k,targ(o', a') (Eq. 8) and y^G = r^G + gamma (1 - d)
    min_k Q^G_k,targ(o', s', s'_-i, a', a'_-i) (Eq. 11), latents the target CVAE's posterior means."""
    cfg, net = coin.config, coin.critic_target
    a2 = smoothed_target_action(coin, batch.next_obs)
    keep = 1.0 - batch.terminated
    y_i = batch.rewards + cfg.gamma * keep * torch.minimum(*net.local_q(batch.next_obs, a2))
    alive = batch.others_mask & (batch.others_terminated < 0.5)  # others that ended leave the next graph
    if cfg.others_next_actions == "stored":  # mu(o'_j) + eps kept when the frame was observed (Algorithm 1)
        rows = batch.others_rows.clip(min=0)
        o_a2 = torch.from_numpy(coin.next_actions[rows]) * batch.others_mask[..., None]
    else:  # "computed in the same way as a'_i" (Eq. 11's text)
        o_a2 = torch.zeros_like(batch.others_actions)
        o_a2[batch.others_mask] = smoothed_target_action(coin, batch.others_next_obs[batch.others_mask])
    s, a, mask, allowed = graph(coin, batch.next_states, a2, batch.others_next_states, o_a2, alive)
    z = cvae_encoder(net.central.cvae, batch.next_obs, s, a)[0] * mask[..., None]
    q1, q2 = global_values(coin, net, batch.next_obs, s, a, mask, allowed, z)
    y_g = batch.global_rewards + cfg.gamma * keep * torch.minimum(q1, q2)
    return y_i, y_g


def critic_loss(coin: COIN, batch: ReplayBatch) -> tuple[torch.Tensor, dict[str, float]]:
    """Eqs. 7, 9, 10 and 3 in one loss: everything the critic optimiser trains, trained jointly."""
    cfg, net = coin.config, coin.critic
    y_i, y_g = targets(coin, batch)
    q1, q2 = net.local_q(batch.obs, batch.actions)
    loss_i = F.mse_loss(q1, y_i) + F.mse_loss(q2, y_i)  # Eq. 7
    s, a, mask, allowed = graph(coin, batch.states, batch.actions, batch.others_states, batch.others_actions,
                                batch.others_mask)
    mu, logvar = cvae_encoder(net.central.cvae, batch.obs, s, a)
    eps = torch.randn(mu.shape, generator=coin.gen)
    z = (mu + eps * torch.exp(0.5 * logvar)) * mask[..., None]  # reparameterised sample of z_ij
    qg1, qg2 = global_values(coin, net, batch.obs, s, a, mask, allowed, z)
    loss_g = F.mse_loss(qg1, y_g) + F.mse_loss(qg2, y_g)  # Eq. 9
    v_b = baseline_value(net, batch.obs, s, a, mask, allowed)
    loss_v = F.mse_loss(v_b, y_g)  # Eq. 10
    recon, kl = negative_elbo(coin, batch, batch.obs, s, a, mask, mu, logvar, z)
    loss = loss_i + loss_g + loss_v + cfg.vae_weight * (recon + cfg.kl_weight * kl)
    stats = {"critic_loss": loss, "critic_loss_local": loss_i, "critic_loss_global": loss_g, "baseline_loss": loss_v,
             "vae_recon": recon, "vae_kl": kl, "q_local": q1.mean(), "q_global": qg1.mean(), "v_baseline": v_b.mean()}
    return loss, {k: float(v.detach()) for k, v in stats.items()}


def actor_loss(coin: COIN, batch: ReplayBatch) -> tuple[torch.Tensor, dict[str, float]]:
    """Eq. 12: L = -(Q^I_1(o, mu(o)) + Q^G_1(o, s, s_-i, mu(o), a_-i) - V^b(o, s, s_-i, a_-i)), latents the
    posterior means; V^b carries no gradient (it does not depend on the actor)."""
    net = coin.critic
    a_i = coin.actor(batch.obs)
    q_i1 = net.local_q.q1_only(batch.obs, a_i)
    s, a, mask, allowed = graph(coin, batch.states, a_i, batch.others_states, batch.others_actions, batch.others_mask)
    z = cvae_encoder(net.central.cvae, batch.obs, s, a)[0] * mask[..., None]  # z_ij depends on a_i too
    (q_g1,) = global_values(coin, net, batch.obs, s, a, mask, allowed, z, heads=(0,))
    with torch.no_grad():
        v_b = baseline_value(net, batch.obs, s, a, mask, allowed)
    loss = -(q_i1 + q_g1 - (v_b if coin.config.baseline else 0.0)).mean()
    return loss, {"actor_loss": float(loss.detach()), "advantage_global": float((q_g1 - v_b).detach().mean())}


def polyak(target: torch.nn.Module, net: torch.nn.Module, tau: float) -> None:
    """theta_targ <- tau theta + (1 - tau) theta_targ."""
    with torch.no_grad():
        for p_targ, p in zip(target.parameters(), net.parameters(), strict=True):
            p_targ.copy_(tau * p + (1.0 - tau) * p_targ)


def check_supported(coin: COIN) -> None:
    """This reading covers the paper's COIN; refuse the options it does not write out."""
    cfg = coin.config
    if cfg.local != "cvae" or coin.precision != "fp32" or cfg.actor_preact_l2 > 0 or coin.device.type != "cpu":
        raise ValueError("paper_update reads the paper's COIN on the CPU: local='cvae', precision fp32, "
                         f"actor_preact_l2 = 0 (got local={cfg.local!r}, precision {coin.precision!r}, "
                         f"actor_preact_l2={cfg.actor_preact_l2}, device {coin.device})")


def paper_update(coin: COIN) -> dict[str, float]:
    """One gradient step of Algorithm 1 on ``coin``'s own networks, optimisers, replay and generator."""
    check_supported(coin)
    cfg = coin.config
    batch = coin.sample_batch()  # B ego transitions, each with its frame's others (the replay's own sampling)
    coin.n_updates += 1

    loss, stats = critic_loss(coin, batch)  # the critic step
    coin.critic_opt.zero_grad(set_to_none=True)
    loss.backward()
    coin.critic_opt.step()

    if coin.n_updates % cfg.policy_delay == 0:  # the delayed actor step and the target networks
        a_loss, a_stats = actor_loss(coin, batch)
        coin.actor_opt.zero_grad(set_to_none=True)
        a_loss.backward(inputs=list(coin.actor.parameters()))  # the critic is not trained by Eq. 12
        coin.actor_opt.step()
        polyak(coin.critic_target, coin.critic, cfg.tau)
        polyak(coin.actor_target, coin.actor, cfg.tau)
        stats.update(a_stats)
    return stats


__all__ = ["actor_loss", "critic_loss", "paper_update", "targets"]
