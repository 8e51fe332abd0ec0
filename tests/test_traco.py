"""TraCo (TD3 variant): SB3-style checks and the coordinator / counterfactual-advantage equations."""
from __future__ import annotations

import numpy as np
import pytest
import torch
from method_harness import (FAST_TD3, LEARN_ENV, LEARN_STEPS, LEARN_TD3, check_same_seed_same_updates,
                            check_save_load_same_actions, check_trains_on_scenario, feed_random_frames,
                            untrained_and_trained_success)

import baselines.traco as traco_mod
from baselines.traco import Coordinator, TraCo, TraCoConfig, neighbour_mask
from coin_sumo.methods.registry import make_method

torch.set_num_threads(1)


def make(seed: int = 0, **kw) -> TraCo:
    return make_method("traco", device="cpu", seed=seed, **{**FAST_TD3, **kw})


def test_docstring_says_it_is_a_td3_reimplementation_of_a_ppo_method_without_code():
    doc = traco_mod.__doc__ + TraCo.__doc__
    assert "PPO-based" in doc and "no public code" in doc.lower() and "TD3" in doc


@pytest.mark.parametrize("scenario", ["intersection", "roundabout", "bottleneck"])
def test_trains_on_each_scenario(scenario, tmp_path):
    pytest.importorskip("coin_sumo.env")
    res = check_trains_on_scenario(make, scenario, steps=200, tmp=tmp_path)
    assert res["last_stats"]["neighbours"] > 0  # the coordinator saw neighbours in real traffic


def test_save_load_gives_identical_actions():
    check_save_load_same_actions(make)


def test_same_seed_gives_identical_first_updates():
    check_same_seed_same_updates(make)


def test_learns_the_straight_road(tmp_path):
    pytest.importorskip("coin_sumo.env")
    before, after = untrained_and_trained_success(
        lambda s: make_method("traco", device="cpu", seed=s, **LEARN_TD3), LEARN_STEPS,
        eval_seeds=list(range(100, 106)), tmp=tmp_path, env_overrides=LEARN_ENV)
    assert before <= 20.0
    assert after >= 80.0 and after >= before + 60.0, (before, after)


# ---- the coordinator -----------------------------------------------------------------------------
def scene(b: int = 6, m: int = 5, seed: int = 0) -> tuple[torch.Tensor, ...]:
    g = torch.Generator().manual_seed(seed)
    obs = torch.rand(b, 91, generator=g)
    ego = torch.zeros(b, 10)
    ego[:, 0:2] = torch.randn(b, 2, generator=g) * 5
    h = torch.rand(b, generator=g) * 6.28
    ego[:, 2], ego[:, 3] = torch.cos(h), torch.sin(h)
    others = torch.zeros(b, m, 10)
    others[..., 0:2] = ego[:, None, 0:2] + torch.randn(b, m, 2, generator=g) * 15
    others[..., 2] = 1.0
    acts = torch.rand(b, m, 2, generator=g) * 2 - 1
    valid = torch.ones(b, m, dtype=torch.bool)
    return obs, ego, others, acts, valid


def test_neighbourhood_is_the_40m_radius():
    obs, ego, others, acts, valid = scene()
    others[0, 0, :2] = ego[0, :2] + torch.tensor([39.9, 0.0])
    others[0, 1, :2] = ego[0, :2] + torch.tensor([0.0, -40.1])
    valid[0, 2] = False  # padding
    mask = neighbour_mask(ego, others, valid, 40.0)
    assert bool(mask[0, 0]) and not bool(mask[0, 1]) and not bool(mask[0, 2])


def test_order_ignores_padding_and_agents_beyond_the_radius_and_is_zero_without_neighbours():
    torch.manual_seed(0)
    coord = Coordinator(91, 10, 2, d_model=16, heads=4, d_z=8)
    obs, ego, others, acts, valid = scene()
    mask = neighbour_mask(ego, others, valid, 40.0)
    mask[:, -1] = False  # the last slot is padding in every row
    z, attn = coord(obs, ego, others, acts, mask)
    # attention rows sum to 1 over the neighbours only
    torch.testing.assert_close(attn.sum(-1)[mask.any(1)], torch.ones(int(mask.any(1).sum()), 4))
    assert (attn[~mask[:, None, :].expand_as(attn)] == 0).all()
    # garbage in masked slots changes nothing
    others2, acts2 = others.clone(), acts.clone()
    others2[:, -1] = 1e3
    acts2[:, -1] = -7.0
    z2, _ = coord(obs, ego, others2, acts2, mask)
    torch.testing.assert_close(z, z2)
    # a neighbour's action changes the order; no neighbours -> no order (z = 0)
    i, j = map(int, mask.nonzero()[0])
    acts3 = acts.clone()
    acts3[i, j] = -acts3[i, j]
    z3, _ = coord(obs, ego, others, acts3, mask)
    assert not torch.allclose(z[i], z3[i])
    z0, _ = coord(obs, ego, others, acts, torch.zeros_like(mask))
    assert (z0 == 0).all()


def test_domain_reward_and_actor_loss_equal_the_equations():
    m = make(alpha=0.7, domain_reward="mean")
    feed_random_frames(m, 30, n_agents=6)
    batch = m.replay.sample(16, others=True, others_next_obs=True)
    z, mask = m.orders(m.critic, batch)
    r_tot = m.domain_reward(batch, mask)
    by_hand = (batch.rewards + (batch.others_rewards * mask).sum(-1)) / (1 + mask.sum(-1))
    torch.testing.assert_close(r_tot, by_hand)
    m_sum = make(domain_reward="sum")
    torch.testing.assert_close(m_sum.domain_reward(batch, mask), batch.rewards + (batch.others_rewards * mask).sum(-1))
    # actor loss = -(Q^s_1(o, mu(o)) + alpha (Q^tot_1(o, mu(o), z) - Q^tot_1(o, mu(o), 0)))
    loss, _ = m.actor_loss(batch)
    a = m.actor(batch.obs)
    q_s = m.critic.individual.q1(torch.cat([batch.obs, a], -1)).squeeze(-1)
    q_z = m.critic.domain.q1(torch.cat([batch.obs, z.detach(), a], -1)).squeeze(-1)
    q_0 = m.critic.domain.q1(torch.cat([batch.obs, torch.zeros_like(z), a], -1)).squeeze(-1)
    torch.testing.assert_close(loss, -(q_s + 0.7 * (q_z - q_0)).mean())
    # with no neighbours the counterfactual advantage vanishes: TraCo reduces to ITD3's actor loss
    far = m.replay.sample(16, others=True, others_next_obs=True)
    far.others_mask[:] = False
    _, adv = m.actor_objective(far, m.actor(far.obs))
    assert (adv == 0).all()


def test_config_validation():
    with pytest.raises(ValueError, match="domain_reward"):
        TraCo(91, 10, 2, TraCoConfig(domain_reward="max", buffer_size=10), device="cpu")
    assert np.isclose(TraCoConfig().radius, 40.0) and TraCoConfig().policy_delay == 5
