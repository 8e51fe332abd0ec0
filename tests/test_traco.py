"""TraCo (TD3-based): SB3-style checks, and its equations against hand-written reference forms.

The references below are written out per agent (loops over each ego's neighbours, the ego-frame
rotation by hand, explicit softmax), never by calling the module's own batched helpers.
"""
from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from method_harness import (FAST_TD3, check_same_seed_same_updates, check_save_load_same_actions,
                            check_losses_fall_on_a_fixed_batch, check_runs_on_scenario, feed_random_frames)

from baselines.traco import CrossAttention, TraCo, TraCoConfig, neighbour_mask
from coin_sumo.methods.registry import make_method

torch.set_num_threads(1)


def make(seed: int = 0, **kw) -> TraCo:
    return make_method("traco", device="cpu", seed=seed, **{**FAST_TD3, **kw})


# ---- SB3-style checks ----------------------------------------------------------------------------
@pytest.mark.parametrize("scenario", ["intersection", "roundabout", "bottleneck"])
def test_runs_and_updates_on_each_scenario(scenario, tmp_path):
    res = check_runs_on_scenario(make, scenario, steps=200, tmp=tmp_path)
    assert res["last_stats"]["neighbours"] > 0  # the coordinator saw neighbours in real traffic


def test_critic_loss_falls_on_a_fixed_batch():
    check_losses_fall_on_a_fixed_batch(make)


def test_save_load_gives_identical_actions():
    check_save_load_same_actions(make)


def test_same_seed_gives_identical_first_updates():
    check_same_seed_same_updates(make)


# ---- hand-written references ---------------------------------------------------------------------
def naive_attention(net: CrossAttention, obs_i: torch.Tensor, s_i: torch.Tensor,
                    nb: list[tuple[torch.Tensor, torch.Tensor]]) -> torch.Tensor:
    """One ego's cross-attention output, written out: nb = [(state_j, obs_j), ...] of its neighbours."""
    if not nb:
        return torch.zeros(net.d_out)
    scale = torch.tensor([100.0, 100.0, 1.0, 1.0, 22.2, 22.2, 50.0, 50.0, 50.0, 50.0])
    q = net.query(torch.cat([obs_i, s_i / scale]))
    c, s = float(s_i[2]), float(s_i[3])
    keys, values = [], []
    for s_j, o_j in nb:
        dx, dy = float(s_j[0] - s_i[0]), float(s_j[1] - s_i[1])
        dvx, dvy = float(s_j[4] - s_i[4]), float(s_j[5] - s_i[5])
        rel = [(c * dx + s * dy) / 40.0, (-s * dx + c * dy) / 40.0,
               c * float(s_j[2]) + s * float(s_j[3]), -s * float(s_j[2]) + c * float(s_j[3]),
               (c * dvx + s * dvy) / 22.2, (-s * dvx + c * dvy) / 22.2]
        h = net.encode(torch.cat([torch.tensor(rel), o_j]))
        keys.append(net.key(h))
        values.append(net.value(h))
    ctx = []
    for hd in range(net.heads):
        sl = slice(hd * net.dh, (hd + 1) * net.dh)
        scores = torch.stack([(q[sl] * k[sl]).sum() / math.sqrt(net.dh) for k in keys])
        w = torch.exp(scores - scores.max())
        w = w / w.sum()
        ctx.append(sum(wj * v[sl] for wj, v in zip(w, values, strict=True)))
    return net.out(torch.cat(ctx))


def neighbours_of(b: int, ego: torch.Tensor, others: torch.Tensor, others_obs: torch.Tensor, valid: torch.Tensor,
                  radius: float = 40.0) -> list[tuple[torch.Tensor, torch.Tensor]]:
    out = []
    for j in range(others.shape[1]):
        d = math.hypot(float(others[b, j, 0] - ego[b, 0]), float(others[b, j, 1] - ego[b, 1]))
        if bool(valid[b, j]) and d < radius:
            out.append((others[b, j], others_obs[b, j]))
    return out


def scene(b: int = 6, m: int = 5, seed: int = 0) -> tuple[torch.Tensor, ...]:
    g = torch.Generator().manual_seed(seed)
    obs = torch.rand(b, 91, generator=g)
    ego = torch.zeros(b, 10)
    ego[:, 0:2] = torch.randn(b, 2, generator=g) * 5
    h = torch.rand(b, generator=g) * 6.28
    ego[:, 2], ego[:, 3] = torch.cos(h), torch.sin(h)
    ego[:, 4:6] = torch.randn(b, 2, generator=g) * 5
    others = torch.zeros(b, m, 10)
    others[..., 0:2] = ego[:, None, 0:2] + torch.randn(b, m, 2, generator=g) * 25
    ho = torch.rand(b, m, generator=g) * 6.28
    others[..., 2], others[..., 3] = torch.cos(ho), torch.sin(ho)
    others[..., 4:6] = torch.randn(b, m, 2, generator=g) * 5
    others_obs = torch.rand(b, m, 91, generator=g)
    valid = torch.ones(b, m, dtype=torch.bool)
    return obs, ego, others, others_obs, valid


# ---- the coordinator -----------------------------------------------------------------------------
def test_neighbourhood_is_the_40m_radius():
    obs, ego, others, _, valid = scene()
    others[0, 0, :2] = ego[0, :2] + torch.tensor([39.9, 0.0])
    others[0, 1, :2] = ego[0, :2] + torch.tensor([0.0, -40.1])
    valid[0, 2] = False  # padding
    mask = neighbour_mask(ego, others, valid, 40.0)
    assert bool(mask[0, 0]) and not bool(mask[0, 1]) and not bool(mask[0, 2])


def test_cross_attention_equals_the_per_agent_form_and_ignores_padding():
    torch.manual_seed(0)
    net = CrossAttention(91, 10, d_model=16, heads=4, d_out=8)
    obs, ego, others, others_obs, valid = scene()
    valid[:, -1] = False  # the last slot is padding in every row
    valid[2] = False  # ego 2 has nobody
    mask = neighbour_mask(ego, others, valid, 40.0)
    assert 0 < int(mask.sum()) < int(valid.sum())  # some real others are beyond 40 m
    with torch.no_grad():
        z, attn = net(obs, ego, mask, others[mask], others_obs[mask])
        for b in range(obs.shape[0]):
            ref = naive_attention(net, obs[b], ego[b], neighbours_of(b, ego, others, others_obs, valid))
            torch.testing.assert_close(z[b], ref, rtol=1e-5, atol=1e-6)
    assert (z[2] == 0).all()  # no neighbours: no order
    has = mask.any(1)
    torch.testing.assert_close(attn.sum(-1)[has], torch.ones(int(has.sum()), 4))
    assert (attn[~mask[:, None, :].expand_as(attn)] == 0).all()


def test_act_hears_a_neighbour_within_40m_and_nobody_beyond_and_itd3_hears_nobody():
    traco = make(0)
    itd3 = make_method("itd3", device="cpu", seed=0, **FAST_TD3)
    obs = np.random.default_rng(1).uniform(0, 1, (3, 91)).astype(np.float32)  # held fixed throughout

    def states(p1: tuple[float, float], p2: tuple[float, float]) -> np.ndarray:
        s = np.zeros((3, 10), np.float32)
        s[:, 2] = 1.0  # everyone heads east
        s[1, :2], s[2, :2] = p1, p2
        return s

    ids = ["a", "b", "c"]
    base = states((20.0, 3.0), (100.0, 0.0))  # agent 1 is 20.2 m from agent 0, agent 2 is 100 m away
    a0 = traco.act(obs, ids, base, deterministic=True)
    near_moved = traco.act(obs, ids, states((25.0, -5.0), (100.0, 0.0)), deterministic=True)
    far_moved = traco.act(obs, ids, states((20.0, 3.0), (0.0, 70.0)), deterministic=True)
    left = traco.act(obs, ids, states((50.0, 3.0), (100.0, 0.0)), deterministic=True)
    assert np.abs(near_moved[0] - a0[0]).max() > 1e-5  # the neighbour moved within the domain
    assert np.abs(left[0] - a0[0]).max() > 1e-5  # the neighbour left the domain: no order any more
    np.testing.assert_array_equal(far_moved[0], a0[0])  # an agent beyond 40 m moved: nothing changes
    # without anybody within 40 m the action is the policy's with no order, mu(o, 0)
    with torch.no_grad():
        no_order = traco.actor(torch.as_tensor(obs[:1]), torch.zeros(1, traco.config.d_z)).numpy()
    np.testing.assert_allclose(left[0], no_order[0], rtol=0, atol=1e-6)
    for s in (base, states((25.0, -5.0), (100.0, 0.0)), states((50.0, 3.0), (0.0, 70.0))):
        np.testing.assert_array_equal(itd3.act(obs, ids, s, deterministic=True), itd3.act(obs, ids, base, True))


def test_act_without_states_is_refused_with_one_line():
    m = make(0)
    with pytest.raises(ValueError, match="needs states") as err:
        m.act(np.zeros((2, 91), np.float32), ["a", "b"], None, deterministic=True)
    assert "\n" not in str(err.value)


# ---- the equations on replay batches -------------------------------------------------------------
def batch_with_neighbours(m: TraCo, size: int = 16, seed: int = 0):
    feed_random_frames(m, 40, n_agents=6, seed=seed)
    batch = m.replay.sample(size, others=True)
    assert bool(neighbour_mask(batch.states, batch.others_states, batch.others_mask, 40.0).any())
    return batch


def others_obs(batch, source: np.ndarray) -> torch.Tensor:
    """[B, M, obs_dim]: the stored observations of every slot's agent (padding reads row 0)."""
    rows = np.where(batch.others_rows >= 0, batch.others_rows, 0)
    return torch.from_numpy(source[rows].astype(np.float32))


def test_domain_reward_is_the_sum_over_the_domain_by_default_or_the_mean():
    m, m_mean = make(), make(domain_reward="mean")
    assert m.config.domain_reward == "sum"
    batch = batch_with_neighbours(m)
    mask = neighbour_mask(batch.states, batch.others_states, batch.others_mask, 40.0)
    for b in range(batch.batch_size):
        nb = [j for j in range(mask.shape[1]) if bool(batch.others_mask[b, j])
              and math.dist(batch.others_states[b, j, :2].tolist(), batch.states[b, :2].tolist()) < 40.0]
        total = float(batch.rewards[b]) + sum(float(batch.others_rewards[b, j]) for j in nb)
        assert math.isclose(float(m.domain_reward(batch, mask)[b]), total, rel_tol=1e-5, abs_tol=1e-5)
        assert math.isclose(float(m_mean.domain_reward(batch, mask)[b]), total / (1 + len(nb)),
                            rel_tol=1e-5, abs_tol=1e-5)


def test_targets_use_the_target_coordinators_order_and_the_next_domain():
    m = make(gamma=0.9, target_noise=0.0)  # no smoothing noise: a' = mu_targ(o', z') exactly
    batch = batch_with_neighbours(m, seed=1)
    batch.terminated[:4] = torch.tensor([1.0, 0.0, 1.0, 0.0])
    with torch.no_grad():  # targets that differ from the online nets, so a mix-up shows
        for p in list(m.actor_target.parameters()) + list(m.critic_target.parameters()):
            p.add_(torch.randn_like(p) * 0.05)
    dom = m.domain(batch)
    y_s, y_tot = m.targets(batch, dom)
    nobs = others_obs(batch, m.replay.next_obs)
    live = batch.others_mask & (batch.others_terminated < 0.5)
    at, ct = m.actor_target, m.critic_target
    with torch.no_grad():
        for b in range(batch.batch_size):
            nb = neighbours_of(b, batch.next_states, batch.others_next_states, nobs, live)
            z2 = naive_attention(at.coordinator, batch.next_obs[b], batch.next_states[b], nb)
            a2 = at.mu(torch.cat([batch.next_obs[b], z2]))
            xa = torch.cat([batch.next_obs[b], a2])
            q_s = min(float(ct.individual.q1(xa)), float(ct.individual.q2(xa)))
            e2 = naive_attention(ct.encoder, batch.next_obs[b], batch.next_states[b], nb)
            xe = torch.cat([batch.next_obs[b], e2, a2])
            q_tot = min(float(ct.domain.q1(xe)), float(ct.domain.q2(xe)))
            keep = 1.0 - float(batch.terminated[b])
            r_tot = float(m.domain_reward(batch, dom.mask)[b])  # checked by hand above
            assert math.isclose(float(y_s[b]), float(batch.rewards[b]) + 0.9 * keep * q_s, rel_tol=1e-4, abs_tol=1e-5)
            assert math.isclose(float(y_tot[b]), r_tot + 0.9 * keep * q_tot, rel_tol=1e-4, abs_tol=1e-5)


def reference_objective_parts(m: TraCo, batch):
    """Per-ego a = mu(o, z), a^- = mu(o, 0), e, from the written-out attention."""
    cur = others_obs(batch, m.replay.obs)
    zs, es = [], []
    for b in range(batch.batch_size):
        nb = neighbours_of(b, batch.states, batch.others_states, cur, batch.others_mask)
        zs.append(naive_attention(m.actor.coordinator, batch.obs[b], batch.states[b], nb))
        with torch.no_grad():
            es.append(naive_attention(m.critic.encoder, batch.obs[b], batch.states[b], nb))
    z, e = torch.stack(zs), torch.stack(es)
    a = m.actor.mu(torch.cat([batch.obs, z], -1))
    a_minus = m.actor.mu(torch.cat([batch.obs, torch.zeros_like(z)], -1))
    return z, e, a, a_minus


def test_actor_loss_is_minus_q_s_plus_alpha_counterfactual_advantage():
    m = make(alpha=0.7)
    batch = batch_with_neighbours(m, seed=2)
    loss, st = m.actor_loss(batch)
    with torch.no_grad():
        z, e, a, a_minus = reference_objective_parts(m, batch)
        assert (z.abs().sum(-1) > 0).any()  # some egos get an order
        q_s = m.critic.individual.q1(torch.cat([batch.obs, a], -1)).squeeze(-1)
        q_tot = m.critic.domain.q1(torch.cat([batch.obs, e, a], -1)).squeeze(-1)
        q_tot_minus = m.critic.domain.q1(torch.cat([batch.obs, e, a_minus], -1)).squeeze(-1)
    adv = q_tot - q_tot_minus
    torch.testing.assert_close(loss, -(q_s + 0.7 * adv).mean(), rtol=1e-5, atol=1e-6)
    assert math.isclose(st["counterfactual_advantage"], float(adv.mean()), rel_tol=1e-4, abs_tol=1e-7)
    # an ego without neighbours gets no order: a = a^-, so A^D = 0 and its loss is ITD3's -Q^s
    far = m.replay.sample(16, others=True)
    far.others_mask[:] = False
    _, adv_far, a_far, a_minus_far = m.actor_objective(far)
    assert (adv_far == 0).all() and torch.equal(a_far, a_minus_far)


@pytest.mark.parametrize("through_baseline", [False, True])
def test_actor_gradient_is_the_chain_rule_of_the_objective(through_baseline):
    """d loss / d(theta, phi) = -1/B sum [(dQ^s/da + alpha dQ^tot/da)(a) da/dparams
                                    - {alpha dQ^tot/da(a^-) da^-/dparams}]

    (the braced term only with ``counterfactual_gradient``); nothing differentiates a critic
    evaluated at the taken action with the order removed.
    """
    alpha = 0.7
    m = make(alpha=alpha, counterfactual_gradient=through_baseline)
    batch = batch_with_neighbours(m, seed=3)
    params = list(m.actor.parameters())
    for p in m.critic.parameters():  # as in the delayed actor step
        p.requires_grad_(False)
    loss, _ = m.actor_loss(batch)
    got = torch.autograd.grad(loss, params, allow_unused=True)

    z, e, a, a_minus = reference_objective_parts(m, batch)
    act = a.detach().requires_grad_(True)
    act_minus = a_minus.detach().requires_grad_(True)
    x = torch.cat([batch.obs, e], -1)
    g_plus = torch.autograd.grad(m.critic.individual.q1(torch.cat([batch.obs, act], -1)).sum()
                                 + alpha * m.critic.domain.q1(torch.cat([x, act], -1)).sum(), act)[0]
    g_minus = torch.autograd.grad(alpha * m.critic.domain.q1(torch.cat([x, act_minus], -1)).sum(), act_minus)[0]
    b = batch.batch_size
    surrogate = (g_plus * a).sum() - (g_minus * a_minus).sum() * float(through_baseline)
    want = torch.autograd.grad(-surrogate / b, params, allow_unused=True, retain_graph=True)
    other = torch.autograd.grad(-((g_plus * a).sum() - (g_minus * a_minus).sum() * float(not through_baseline)) / b,
                                params, allow_unused=True)

    def flat(gs):
        return torch.cat([(g if g is not None else torch.zeros_like(p)).flatten() for g, p in zip(gs, params)])

    torch.testing.assert_close(flat(got), flat(want), rtol=1e-4, atol=1e-7)
    assert (flat(want) - flat(other)).abs().max() > 1e-5  # the two forms differ: the check can fail
    coord = [i for i, (n, _) in enumerate(m.actor.named_parameters()) if n.startswith("coordinator")]
    assert any(got[i] is not None and got[i].abs().sum() > 0 for i in coord)  # the coordinator learns from the actor


def test_config_validation():
    with pytest.raises(ValueError, match="domain_reward"):
        TraCo(91, 10, 2, TraCoConfig(domain_reward="max", buffer_size=10), device="cpu")
    with pytest.raises(ValueError, match="divisible"):
        TraCo(91, 10, 2, TraCoConfig(d_model=30, heads=4, buffer_size=10), device="cpu")
    c = TraCoConfig()
    assert c.radius == 40.0 and c.policy_delay == 5 and c.domain_reward == "sum" and not c.counterfactual_gradient
