"""``obs_norm``: running observation normalisation (coin_sumo/methods/obs_norm.py), checked against numpy.

The statistics are compared with numpy's mean and variance of the same data; a method with ``obs_norm``
on is compared with its twin (same seed, same weights) with it off, fed observations normalised by hand.
"""
from __future__ import annotations

import numpy as np
import pytest
import torch

from coin_sumo.bench.perf.frames import synthetic_frames
from coin_sumo.methods.obs_norm import ObsNormaliser
from coin_sumo.methods.registry import make_method

SMALL_TD3 = dict(hidden=16, batch_size=8, buffer_size=1000, warmup_transitions=0, learning_starts=8)
SMALL = {"itd3": SMALL_TD3, "traco": SMALL_TD3,
         "coin": dict(SMALL_TD3, local_hidden=16, gat_dim=16, gat_mlp_hidden=16, node_feat_dim=16),
         **{m: dict(hidden=16, batch_size=20, minibatch_size=10, num_epochs=1) for m in ("ippo", "cppo", "mfpo", "copo")}}


def by_hand(obs: np.ndarray, seen: np.ndarray) -> np.ndarray:
    """(obs - mean) / sqrt(var + 1e-8), clipped to +-10, with numpy's mean and variance of ``seen``."""
    seen = np.asarray(seen, np.float64)
    return np.clip((obs - seen.mean(0)) / np.sqrt(seen.var(0) + 1e-8), -10, 10).astype(np.float32)


def test_normaliser_matches_numpy_over_batches() -> None:
    rng = np.random.default_rng(0)
    data = np.concatenate([rng.normal(3.0, 0.05, (900, 1)), rng.uniform(0, 1, (900, 1)), np.ones((900, 1))], 1)
    norm = ObsNormaliser(3)
    for chunk in np.array_split(data, 37):  # uneven batches: the parallel-variance merge
        norm.update(chunk)
    np.testing.assert_allclose(norm.stats.mean, data.mean(0), rtol=1e-6)
    np.testing.assert_allclose(norm.stats.var, data.var(0), rtol=1e-6, atol=1e-12)
    probe = np.array([[3.1, 0.5, 1.0], [2.0, 0.0, 1.0]], np.float32)
    out = norm(probe)
    np.testing.assert_allclose(out, by_hand(probe, data), rtol=1e-4, atol=1e-4)
    assert out[0, 0] == pytest.approx(2.0, rel=0.05)  # 0.1 above a mean of 3 with std 0.05: two stds
    assert out[1, 0] == -10.0  # 20 stds below: clipped
    assert (out[:, 2] == 0).all()  # a constant feature reads 0, not NaN
    t = norm(torch.as_tensor(probe))
    assert isinstance(t, torch.Tensor) and t.dtype == torch.float32
    np.testing.assert_allclose(t.numpy(), out, rtol=1e-6)
    other = ObsNormaliser(3)
    other.load_state_dict(norm.state_dict())
    np.testing.assert_array_equal(other(probe), out)


def feed(method, frames) -> np.ndarray:
    """Observe every frame; return all their observations stacked (what the statistics should have seen)."""
    for f in frames:
        method.observe(f)
    return np.concatenate([f.obs for f in frames])


@pytest.mark.parametrize("name", list(SMALL))
def test_networks_read_the_normalised_observations(name: str) -> None:
    """With ``obs_norm`` on, act() on raw observations equals its twin with it off acting on observations
    normalised by hand with numpy's statistics of everything observed; the default is off."""
    on = make_method(name, device="cpu", seed=3, obs_norm=True, **SMALL[name])
    off = make_method(name, device="cpu", seed=3, **SMALL[name])
    assert off.config.obs_norm is False and off.obs_normaliser is None
    frames = list(synthetic_frames(12, 3, seed=1))
    seen = feed(on, frames)
    probe = next(synthetic_frames(1, 4, seed=9))
    probe_obs = probe.obs * 3.0 - 1.0  # away from the data: a wrong statistic shows
    a_on = on.act(probe_obs, probe.ids, probe.states, deterministic=True)
    a_off = off.act(by_hand(probe_obs, seen), probe.ids, probe.states, deterministic=True)
    np.testing.assert_allclose(a_on, a_off, rtol=1e-4, atol=1e-5)
    assert not np.allclose(a_on, off.act(probe_obs, probe.ids, probe.states, deterministic=True), atol=1e-4)


@pytest.mark.parametrize("name", ["itd3", "traco", "coin"])
def test_replayed_observations_are_read_with_the_latest_statistics(name: str) -> None:
    """The replay keeps raw observations; a sampled batch's obs and next obs are normalised with the
    statistics of every frame observed so far (SB3's way), and an update runs on them."""
    m = make_method(name, device="cpu", seed=0, obs_norm=True, **SMALL[name])
    frames = list(synthetic_frames(20, 3, seed=2))
    seen = feed(m, frames)
    assert np.array_equal(m.replay.obs[:len(seen)], seen)  # raw in the replay
    batch = m.sample_batch()
    np.testing.assert_allclose(batch.obs.numpy(), by_hand(m.replay.obs[batch.rows], seen), rtol=1e-4, atol=1e-5)
    np.testing.assert_allclose(batch.next_obs.numpy(), by_hand(m.replay.next_obs[batch.rows], seen),
                               rtol=1e-4, atol=1e-5)
    stats = m.update()
    assert np.isfinite([v for v in stats.values()]).all()


@pytest.mark.parametrize("name", ["ippo", "mfpo"])
def test_rollout_keeps_inputs_normalised_with_the_statistics_the_action_used(name: str) -> None:
    """PPO stores what the policy read: frame k's observations normalised with the statistics of frames
    0..k-1 (those act() used at that step), and the statistics advance after the frame."""
    m = make_method(name, device="cpu", seed=0, obs_norm=True, **SMALL[name])
    frames = list(synthetic_frames(6, 2, seed=4, terminate_p=0.0))
    seen = feed(m, frames[:5])
    m.observe(frames[5])
    want = by_hand(frames[5].obs, seen)
    np.testing.assert_allclose(m.rollout.fields["pol_in"][-1][:, :m.obs_dim], want, rtol=1e-4, atol=1e-5)
    np.testing.assert_allclose(m.rollout.fields["crit_in"][-1][:, :m.obs_dim], want, rtol=1e-4, atol=1e-5)
    np.testing.assert_allclose(m.obs_normaliser.stats.mean, np.concatenate([seen, frames[5].obs]).mean(0), rtol=1e-5)


@pytest.mark.parametrize("name", ["itd3", "coin", "ippo"])
def test_statistics_are_saved_and_a_checkpoint_without_them_is_refused(name: str) -> None:
    m = make_method(name, device="cpu", seed=0, obs_norm=True, **SMALL[name])
    feed(m, list(synthetic_frames(10, 3, seed=5)))
    probe = next(synthetic_frames(1, 3, seed=6))
    fresh = make_method(name, device="cpu", seed=0, obs_norm=True, **SMALL[name])
    fresh.load_state_dict(m.state_dict())
    np.testing.assert_array_equal(fresh.act(probe.obs, probe.ids, probe.states, deterministic=True),
                                  m.act(probe.obs, probe.ids, probe.states, deterministic=True))
    plain = make_method(name, device="cpu", seed=0, **SMALL[name])
    with pytest.raises(ValueError, match="observation statistics"):
        fresh.load_state_dict(plain.state_dict())


def test_traco_exploration_noise_is_correlated_as_configured() -> None:
    """TraCo's act() draws TD3Core's exploration noise, so ``exploration_noise_rho`` holds for it too."""
    m = make_method("traco", device="cpu", seed=0, obs_norm=False, exploration_noise=0.1, exploration_noise_rho=0.9,
                    actor_init_scale=3e-3, **SMALL_TD3)
    f = next(synthetic_frames(1, 1, seed=0))
    det = m.act(f.obs, ["a"], f.states, deterministic=True)
    assert np.abs(det).max() < 0.5  # no clipping of the noise at +-1
    x = np.array([m.act(f.obs, ["a"], f.states)[0] - det[0] for _ in range(3000)])
    lag1 = [np.corrcoef(x[1:, d], x[:-1, d])[0, 1] for d in range(2)]
    assert np.allclose(lag1, 0.9, atol=0.04), lag1
    assert np.allclose(x.std(0), 0.1, rtol=0.15)
