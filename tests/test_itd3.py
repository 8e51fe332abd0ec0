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


def test_td_target_keeps_float64_and_upcasts_only_bf16():
    """y = r + gamma (1 - d) min(Q1', Q2') in the inputs' precision: float64 values stay float64 (a rounding to
    float32 would lose the 1e-10 here), bf16 critic outputs are upcast to float32."""
    from coin_sumo.methods.td3 import td_target

    r = torch.tensor([1.0, 2.0], dtype=torch.float64)
    d = torch.tensor([0.0, 1.0], dtype=torch.float64)
    q1 = torch.tensor([1.0 + 1e-10, 5.0], dtype=torch.float64)
    q2 = torch.tensor([3.0, 0.5], dtype=torch.float64)
    y = td_target(r, d, q1, q2, 0.5)
    assert y.dtype == torch.float64 and y.tolist() == [1.0 + 0.5 * (1.0 + 1e-10), 2.0]
    yb = td_target(r.float(), d.float(), q1.bfloat16(), q2.bfloat16(), 0.5)
    assert yb.dtype == torch.float32 and yb.tolist() == [1.5, 2.0]


def test_actor_preactivation_penalty_is_added_with_its_weight():
    """``actor_preact_l2`` = c adds c mean(u^2) of the actor's tanh pre-activations u to its loss. Hand-set:
    mu(o) = tanh(u), u = 0.5 o - 0.2; Q1(o, a) = o + 2a + 5, so the ITD3 loss is -mean(o + 2 tanh(u) + 5);
    o = 0, 1, 2, 3 gives u = -0.2, 0.3, 0.8, 1.3 and mean(u^2) = 0.615. With c = 0 nothing is added or logged."""
    obs = torch.tensor([[0.0], [1.0], [2.0], [3.0]])
    batch = hand_batch([0.0] * 4, [0.0] * 4, [0.0] * 4, [0.0] * 4)
    batch.obs = obs
    u = 0.5 * obs[:, 0] - 0.2
    plain = float(-(obs[:, 0] + 2 * torch.tanh(u) + 5).mean())
    for c in (0.0, 0.5):
        m = tiny_itd3(actor_preact_l2=c)
        set_chain(m.actor.net, [1.0], 0.0, 0.5, -0.2)
        set_chain(m.critic.q1, [1.0, 2.0], 5.0, 1.0, 0.0)
        loss, stats = m.regularised_actor_loss(batch)
        assert float(loss.detach()) == pytest.approx(plain + c * 0.615, rel=1e-6)
        if c == 0:
            assert "actor_preact_sq" not in stats
        else:
            assert stats["actor_preact_sq"] == pytest.approx(0.615, rel=1e-6)
            assert stats["actor_loss"] == pytest.approx(plain, rel=1e-6)
    # a loss that runs the tanh without a gradient gives the penalty nothing to act on: one clear error
    with torch.no_grad(), pytest.raises(RuntimeError) as err:
        m.regularised_actor_loss(batch)
    assert str(err.value) == ("ITD3.actor_loss did not run the actor's tanh with a gradient: "
                              "actor_preact_l2 has nothing to act on")


def test_act_is_the_clipped_actor_plus_gaussian_noise_drawn_from_the_methods_seed():
    """After warm-up: a = clip(mu(o) + eps, -1, 1), eps ~ N(0, 0.9) from the method's own numpy stream
    (seed + 1), replayed here; mu(o) = tanh(0.5 o - 0.2) over o in [0, 8], so both clip bounds are hit.
    Deterministic: mu(o) alone. During warm-up: uniform in [-1, 1] from the same stream. One agent gets one
    row, none gets an empty float32 array."""
    o = np.linspace(0.0, 8.0, 300, dtype=np.float32)[:, None]
    ids = [f"a{k}" for k in range(300)]
    mu = np.tanh(0.5 * o.astype(np.float64) - 0.2)
    m = tiny_itd3(exploration_noise=0.9, warmup_transitions=5)
    set_chain(m.actor.net, [1.0], 0.0, 0.5, -0.2)
    rng = np.random.default_rng(m.seed + 1)
    warm = m.act(o, ids)
    assert warm.dtype == np.float32
    np.testing.assert_array_equal(warm, rng.uniform(-1.0, 1.0, (300, 1)).astype(np.float32))
    m.transitions_seen = 5
    a = m.act(o, ids)
    expect = np.clip(mu + rng.normal(0.0, 0.9, (300, 1)), -1.0, 1.0)
    assert a.dtype == np.float32
    np.testing.assert_allclose(a, expect, rtol=0, atol=1e-6)
    assert (a == -1.0).sum() > 3 and (a == 1.0).sum() > 3  # both bounds were exercised
    np.testing.assert_allclose(m.act(o, ids, deterministic=True), mu, rtol=0, atol=1e-6)
    assert m.act(o[:1], ids[:1]).shape == (1, 1)
    empty = m.act(o[:0], [])
    assert empty.shape == (0, 1) and empty.dtype == np.float32


def test_exploration_noise_is_ar1_per_agent_with_its_std_kept():
    """rho = 0.6: an agent's first noise is eps, then n_t = 0.6 n_(t-1) + 0.8 eps_t (sqrt(1 - 0.36) = 0.8);
    a newcomer starts from its own eps, an agent no longer listed is forgotten, and end_episode forgets all.
    Through ``act`` with mu(o) = 0 (o = 0.4) and a small std, so no clip: the actions are the noise itself."""
    m = tiny_itd3(exploration_noise=0.05, exploration_noise_rho=0.6, warmup_transitions=0)
    set_chain(m.actor.net, [1.0], 0.0, 0.5, -0.2)
    rng = np.random.default_rng(m.seed + 1)
    obs = np.full((2, 1), 0.4, np.float32)
    n1 = rng.normal(0.0, 0.05, (2, 1))
    np.testing.assert_allclose(m.act(obs, ["a", "b"]), n1, rtol=0, atol=1e-6)
    n2 = 0.6 * n1 + 0.8 * rng.normal(0.0, 0.05, (2, 1))
    np.testing.assert_allclose(m.act(obs, ["a", "b"]), n2, rtol=0, atol=1e-6)
    e3 = rng.normal(0.0, 0.05, (2, 1))
    n3 = np.array([0.6 * n2[1] + 0.8 * e3[0], e3[1]])  # "b" goes on, "c" is new
    np.testing.assert_allclose(m.act(obs, ["b", "c"]), n3, rtol=0, atol=1e-6)
    assert set(m.noise_state) == {"b", "c"}
    np.testing.assert_allclose(m.noise_state["b"], n3[0], rtol=0, atol=1e-12)
    m.end_episode()
    assert m.noise_state == {}
    np.testing.assert_allclose(m.act(obs, ["b", "c"]), rng.normal(0.0, 0.05, (2, 1)), rtol=0, atol=1e-6)


def test_a_checkpoint_restores_every_counter_the_noise_state_and_the_replay():
    """state_dict -> a fresh method: the update and transition counters, the per-agent schedule's last frame
    size, each agent's AR(1) noise, the config and (``checkpoint_replay``) the replay's rows come back; a
    checkpoint written before the frame size and the noise state were kept loads with 0 and no noise."""
    import dataclasses

    from method_harness import feed_random_frames

    cfg = dict(checkpoint_replay=True, exploration_noise_rho=0.5, update_schedule="per_agent")
    m = make(**cfg)
    feed_random_frames(m, 40, n_agents=5)
    m.act(np.full((3, 91), 0.5, np.float32), ["x", "y", "z"])
    stats = m.update()
    assert stats["n_updates"] == float(m.n_updates) == float(m.last_frame_agents) == stats["gradient_steps"]
    assert m.last_frame_agents > 1 and m.transitions_seen == m.replay.transitions_added > 40
    sd = m.state_dict()
    assert sd["config"] == dataclasses.asdict(m.config)
    back = make(**cfg, seed=1)
    back.load_state_dict(sd)
    assert (back.n_updates, back.transitions_seen, back.last_frame_agents) == (m.n_updates, m.transitions_seen,
                                                                               m.last_frame_agents)
    assert set(back.noise_state) == {"x", "y", "z"}
    for k, v in m.noise_state.items():
        np.testing.assert_array_equal(back.noise_state[k], v)
    assert len(back.replay) == len(m.replay)
    for k, v in m.replay.state_dict().items():
        w = back.replay.state_dict()[k]
        assert torch.equal(v, w) if isinstance(v, torch.Tensor) else v == w, k
    old = {k: v for k, v in sd.items() if k not in ("last_frame_agents", "noise_state")}
    older = make(**cfg, seed=2)
    older.load_state_dict(old)
    assert older.last_frame_agents == 0 and older.noise_state == {} and older.n_updates == m.n_updates
    fresh = make()  # a method that never observed: its checkpoint loads too
    assert fresh.transitions_seen == 0
    fresh.load_state_dict(make().state_dict())
    assert (fresh.n_updates, fresh.transitions_seen, fresh.last_frame_agents) == (0, 0, 0)


def test_construction_defaults_and_the_refused_settings():
    """No device or seed given: seed 0 on CUDA when there is one, else the CPU. Observations are kept as
    float32 in the replay (float16 with ``obs_float16``). The actor's output layer keeps PyTorch's init
    (bound 1/sqrt(64)) unless ``actor_init_scale`` sets it uniform in +-scale. An AR(1) coefficient of 1
    (noise that never forgets) is refused with one clear message."""
    from coin_sumo.methods.td3 import last_module

    m = ITD3(config=ITD3Config(**FAST_TD3))
    assert m.seed == 0 and m.device == torch.device("cuda" if torch.cuda.is_available() else "cpu")
    assert m.replay.obs.dtype == np.float32 and make(obs_float16=True).replay.obs.dtype == np.float16
    out = last_module(m.actor, torch.nn.Linear)
    assert out.weight.abs().max() > 0.01
    small = last_module(make(actor_init_scale=0.003).actor, torch.nn.Linear)
    for p in (small.weight, small.bias):
        assert p.abs().max() <= 0.003 and (p < 0).any() and (p > 0).any()
    with pytest.raises(ValueError) as err:
        ITD3(config=ITD3Config(exploration_noise_rho=1.0), device="cpu")
    assert str(err.value) == "exploration_noise_rho must be in [0, 1), got 1.0"


def test_the_first_adam_steps_move_each_parameter_by_its_learning_rate():
    """Adam's first step is lr g / (|g| + eps): every parameter with a gradient moves by its optimiser's
    learning rate (critic 0.0123, actor 0.0045 here, policy delay 1), whatever the gradient's size."""
    from method_harness import feed_random_frames

    m = make(critic_lr=0.0123, actor_lr=0.0045, policy_delay=1)
    feed_random_frames(m, 40)
    before = [[p.detach().clone() for p in net.parameters()] for net in (m.critic, m.actor)]
    m.update()
    for net, old, lr in ((m.critic, before[0], 0.0123), (m.actor, before[1], 0.0045)):
        step = torch.cat([(p.detach() - q).abs().flatten() for p, q in zip(net.parameters(), old, strict=True)])
        moved = step[step > 0]
        assert moved.numel() > 0.5 * step.numel()  # (units dead on this batch get no gradient)
        assert float(moved.median()) == pytest.approx(lr, rel=1e-3) and float(moved.max()) <= lr * 1.001


def test_methods_of_different_seeds_sample_different_batches():
    """The replay's sampling stream is the method's seed: the same frames, seeds 0 and 1, other rows."""
    from method_harness import feed_random_frames

    a, b = make(seed=0), make(seed=1)
    for m in (a, b):
        feed_random_frames(m, 40)
    assert not np.array_equal(a.replay.sample_rows(64), b.replay.sample_rows(64))


def test_last_module_is_the_last_of_its_kind_or_one_clear_error():
    from coin_sumo.methods.td3 import last_module

    seq = torch.nn.Sequential(torch.nn.Linear(2, 3), torch.nn.Tanh(), torch.nn.Linear(3, 4), torch.nn.Tanh(),
                              torch.nn.Linear(4, 5))
    assert last_module(seq, torch.nn.Linear) is seq[4] and last_module(seq, torch.nn.Tanh) is seq[3]
    with pytest.raises(ValueError) as err:
        last_module(torch.nn.Sequential(torch.nn.ReLU()), torch.nn.Linear)
    assert str(err.value) == "Sequential has no Linear"


def test_mse_of_bf16_predictions_is_computed_in_float32():
    """(1 - 1.001)^2 = 1e-6: float32 keeps it to 1e-6 relative; bf16 arithmetic (8 bits of mantissa) cannot."""
    from coin_sumo.methods.td3 import mse

    got = mse(torch.ones(4, dtype=torch.bfloat16), torch.full((4,), 1.001))
    assert got.dtype == torch.float32
    assert float(got) == pytest.approx(0.001 ** 2, rel=1e-3)


def test_observations_reach_the_networks_as_float32_and_every_batch_field_is_normalised():
    """float64 or list observations become float32 tensors; with ``obs_norm`` the batch's o, o' and o'_-i
    are all read through the running statistics (a batch without o'_-i keeps None)."""
    m = make(obs_norm=True)
    from method_harness import feed_random_frames

    feed_random_frames(m, 20)
    raw64 = np.full((2, 91), 0.25)
    for x in (raw64, raw64.tolist()):
        assert m.norm_obs(x).dtype == torch.float32
        assert make().norm_obs(x).dtype == torch.float32  # without obs_norm: as they are, in float32
    torch.testing.assert_close(m.norm_obs(raw64), m.obs_normaliser(torch.full((2, 91), 0.25)))
    batch = m.replay.sample(8, "cpu", others=True, others_next_obs=True)
    nb = m.normalise_batch(batch)
    for f in ("obs", "next_obs", "others_next_obs"):
        torch.testing.assert_close(getattr(nb, f), m.obs_normaliser(getattr(batch, f)))
        assert not torch.allclose(getattr(nb, f), getattr(batch, f))
    assert m.normalise_batch(m.replay.sample(8, "cpu", others=False)).others_next_obs is None


def test_updates_are_due_once_the_replay_holds_learning_starts_and_a_batch_every_update_every_steps():
    """One-agent frames, so the replay's length is the frames observed: learning_starts 5, batch 3,
    update_every 2 -> due at 5 rows on even steps only; learning_starts 2 < batch 3 -> the batch decides;
    learning_starts 0, batch 1 -> due from the first row."""
    from coin_sumo.methods.replay import frame_from_arrays

    def fed(n, **cfg):
        m = ITD3(1, 10, 1, ITD3Config(hidden=1, buffer_size=100, **cfg), device="cpu")
        for _ in range(n):
            m.observe(frame_from_arrays(["a"], np.zeros((1, 1)), np.zeros((1, 10)), np.zeros((1, 1)), np.zeros(1),
                                        np.zeros((1, 1)), np.zeros((1, 10))))
        return m

    assert not fed(4, learning_starts=5, batch_size=3, update_every=2).update_due(4)
    m = fed(5, learning_starts=5, batch_size=3, update_every=2)
    assert m.update_due(4) and not m.update_due(5)
    assert not fed(2, learning_starts=2, batch_size=3).update_due(1) and fed(3, learning_starts=2, batch_size=3).update_due(1)
    assert fed(1, learning_starts=0, batch_size=1).update_due(1) and not fed(0, learning_starts=0, batch_size=1).update_due(1)
