"""ITD3: SB3-style checks (runs on every scenario, save/load, determinism) and the TD3 equations on
hand-set tiny networks (its learning test is in test_learning.py)."""
from __future__ import annotations

import numpy as np
import pytest
import torch
from method_harness import (FAST_TD3, check_same_seed_same_updates, check_save_load_same_actions,
                            check_losses_fall_on_a_fixed_batch, check_runs_on_scenario)

from baselines.itd3 import ITD3, ITD3Config
from coin_sumo.methods.registry import make_method
from coin_sumo.methods.replay import ReplayBatch

torch.set_num_threads(1)


def make(seed: int = 0, **kw) -> ITD3:
    return make_method("itd3", device="cpu", seed=seed, **{**FAST_TD3, **kw})


@pytest.mark.parametrize("scenario", ["intersection", "roundabout", "bottleneck"])
def test_runs_and_updates_on_each_scenario(scenario, tmp_path):
    check_runs_on_scenario(make, scenario, steps=200, tmp=tmp_path)


def test_critic_loss_falls_on_a_fixed_batch():
    check_losses_fall_on_a_fixed_batch(make)


def test_save_load_gives_identical_actions():
    check_save_load_same_actions(make)


def test_same_seed_gives_identical_first_updates():
    check_same_seed_same_updates(make)


# ---- the TD3 equations on hand-set tiny networks -------------------------------------------------
def set_chain(seq: torch.nn.Sequential, w0: list[float], b0: float, w_last: float, b_last: float) -> None:
    """An MLP of width 1: first layer w0.x + b0, identity middle layers, last layer w_last.h + b_last."""
    lin = [m for m in seq if isinstance(m, torch.nn.Linear)]
    with torch.no_grad():
        lin[0].weight.copy_(torch.tensor([w0]))
        lin[0].bias.fill_(b0)
        for m in lin[1:-1]:
            m.weight.fill_(1.0)
            m.bias.fill_(0.0)
        lin[-1].weight.fill_(w_last)
        lin[-1].bias.fill_(b_last)


def tiny_itd3(**cfg) -> ITD3:
    """obs_dim = act_dim = 1, hidden = 1; mu_targ(o) = tanh(0.5 o - 0.2); Q1 = o + 2a + 5; Q2 = 3o - a + 2."""
    m = ITD3(1, 10, 1, ITD3Config(hidden=1, buffer_size=100, gamma=0.9, **cfg), device="cpu", seed=0)
    set_chain(m.actor_target.net, [1.0], 0.0, 0.5, -0.2)
    set_chain(m.critic_target.q1, [1.0, 2.0], 5.0, 1.0, 0.0)
    set_chain(m.critic_target.q2, [3.0, -1.0], 2.0, 1.0, 0.0)
    return m


def hand_batch(next_obs: list[float], rewards: list[float], terminated: list[float],
               truncated: list[float]) -> ReplayBatch:
    b = len(next_obs)
    col = lambda v: torch.tensor(v, dtype=torch.float32)  # noqa: E731
    return ReplayBatch(obs=torch.zeros(b, 1), states=torch.zeros(b, 10), actions=torch.zeros(b, 1),
                       rewards=col(rewards), global_rewards=torch.zeros(b), terminated=col(terminated),
                       truncated=col(truncated), next_obs=col(next_obs)[:, None], next_states=torch.zeros(b, 10))


def test_td3_target_min_of_twin_targets_and_clipped_smoothing_noise():
    m = tiny_itd3(target_noise=5.0, target_noise_clip=0.5)  # huge noise: most draws get clipped
    o2 = [0.1, 1.0, 2.0, 3.0, 0.5, 2.5, 1.5, 0.0]
    r = [1.0, -2.0, 0.5, 3.0, 0.0, 1.0, -1.0, 2.0]
    term = [0, 1, 0, 0, 1, 0, 0, 0]
    trunc = [0, 0, 1, 0, 0, 1, 0, 0]  # truncated agents still bootstrap
    batch = hand_batch(o2, r, term, trunc)
    g = torch.Generator().set_state(m.gen.get_state())
    y = m.target(batch)
    # by hand
    eps = torch.randn((8, 1), generator=g).numpy()[:, 0] * 5.0
    o2n, rn, dn = np.array(o2), np.array(r), np.array(term, float)
    mu = np.tanh(0.5 * o2n - 0.2)
    a2 = np.clip(mu + np.clip(eps, -0.5, 0.5), -1.0, 1.0)
    q1 = o2n + 2 * a2 + 5
    q2 = 3 * o2n - a2 + 2
    expected = rn + 0.9 * (1 - dn) * np.minimum(q1, q2)
    np.testing.assert_allclose(y.numpy(), expected, rtol=1e-5, atol=1e-5)
    assert (np.abs(eps) > 0.5).sum() >= 6  # the clip was exercised ...
    assert (q1 < q2).any() and (q2 < q1).any()  # ... and both twins were the minimum somewhere
    assert not np.allclose(expected, rn + 0.9 * (1 - dn) * np.maximum(q1, q2))


def test_target_smoothing_noise_is_bounded_and_actions_stay_in_range():
    m = tiny_itd3(target_noise=100.0, target_noise_clip=0.3)
    o = torch.linspace(0, 3, 500)[:, None]
    mu = torch.tanh(0.5 * o - 0.2)
    a = m.smoothed_target_action(o)
    assert ((a - mu).abs() <= 0.3 + 1e-6).all() and a.min() >= -1 and a.max() <= 1
    assert torch.isclose((a - mu).abs().max(), torch.tensor(0.3), atol=1e-6)


def test_delayed_actor_and_soft_target_updates():
    m = make(policy_delay=3, tau=0.25)
    from method_harness import feed_random_frames

    feed_random_frames(m, 40)
    actor0 = [p.detach().clone() for p in m.actor.parameters()]
    targ0 = [p.detach().clone() for p in m.actor_target.parameters()]
    m.update()
    m.update()
    assert all(torch.equal(a, b) for a, b in zip(actor0, m.actor.parameters(), strict=True))  # no actor step yet
    assert all(torch.equal(a, b) for a, b in zip(targ0, m.actor_target.parameters(), strict=True))
    stats = m.update()  # the 3rd critic update brings the delayed actor update and the Polyak step
    assert "actor_loss" in stats
    for old_t, new_a, new_t in zip(targ0, m.actor.parameters(), m.actor_target.parameters(), strict=True):
        torch.testing.assert_close(new_t, 0.25 * new_a + 0.75 * old_t)
    assert not all(torch.equal(a, b) for a, b in zip(actor0, m.actor.parameters(), strict=True))


def test_warmup_acts_uniformly_then_from_the_actor():
    m = make(warmup_transitions=10, exploration_noise=0.0)
    obs = np.full((4, 91), 0.5, np.float32)
    a_warm = m.act(obs, list("abcd"))
    assert not np.allclose(a_warm, a_warm[0])  # independent uniform draws
    m.transitions_seen = 10
    np.testing.assert_array_equal(m.act(obs, list("abcd")), m.act(obs, list("abcd"), deterministic=True))
