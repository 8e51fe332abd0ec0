"""COIN and every registered variant, in the style of Stable-Baselines3's method tests: trains on each
scenario without error, save/load gives identical actions, the same seed gives identical first
updates, the Method contract holds; and COIN learns the small "straight" task.

Budgets are tiny (small widths, batch 16, few hundred env steps) so that all variants stay fast.
"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
import torch

sys.path.insert(0, str(Path(__file__).parent))
from method_harness import (  # noqa: E402
    FAST_TD3,
    LEARN_ENV,
    LEARN_STEPS,
    LEARN_TD3,
    check_same_seed_same_updates,
    check_save_load_same_actions,
    check_trains_on_scenario,
    feed_random_frames,
    untrained_and_trained_success,
)

from coin_sumo.coin import VARIANTS  # noqa: E402
from coin_sumo.methods.base import validate_method_class  # noqa: E402
from coin_sumo.methods.registry import get_method  # noqa: E402

torch.set_num_threads(1)

NAMES = list(VARIANTS)
SMALL = dict(FAST_TD3, batch_size=16, hidden=32, local_hidden=16, node_feat_dim=16, gat_dim=16, gat_mlp_hidden=8, latent_dim=8)


def factory(name: str, **over):
    cls = VARIANTS[name]

    def make(seed: int, **kw):
        return cls(config=cls.Config(**{**SMALL, **over, **kw}), device="cpu", seed=seed)

    return make


@pytest.mark.parametrize("name", NAMES)
def test_registered_and_satisfies_contract(name):
    cls = get_method(name)  # through the entry point, as a third party's method would be found
    assert cls is VARIANTS[name]
    validate_method_class(cls)
    assert cls.needs_state and cls.needs_neighbours and not cls.on_policy
    cfg = cls.Config()
    # the paper's TD3-family defaults (DESIGN section 7)
    assert (cfg.exploration_noise, cfg.batch_size, cfg.gamma, cfg.tau, cfg.actor_lr, cfg.critic_lr, cfg.target_noise,
            cfg.target_noise_clip, cfg.policy_delay, cfg.hidden, cfg.latent_dim) == (
        0.05, 256, 0.99, 0.005, 2e-4, 3e-4, 0.1, 0.5, 5, 256, 20)


def test_variants_differ_only_in_structure():
    base = VARIANTS["coin"].Config()
    expect = {"coin-no-gat": {"graph": "mean"}, "coin-no-vae": {"local": "none"},
              "coin-no-vae-gat": {"local": "none", "graph": "mean"}, "coin-attn-local": {"local": "attn"},
              "coin-sparse-graph": {"graph_radius": 40.0}, "coin-gcn": {"graph": "gcn"}, "coin-sage": {"graph": "sage"}}
    for name, diff in expect.items():
        cfg = VARIANTS[name].Config()
        changed = {k: getattr(cfg, k) for k in vars(base) if getattr(cfg, k) != getattr(base, k)}
        assert changed == diff, name
        assert issubclass(VARIANTS[name], VARIANTS["coin"])


@pytest.mark.parametrize("name", NAMES)
def test_save_load_gives_identical_actions(name):
    check_save_load_same_actions(factory(name))


@pytest.mark.parametrize("name", NAMES)
def test_same_seed_gives_identical_first_updates(name):
    check_same_seed_same_updates(factory(name))  # 6 updates: includes one delayed actor step


@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize("scenario", ["intersection", "roundabout", "bottleneck"])
def test_trains_on_each_scenario(name, scenario, tmp_path):
    res = check_trains_on_scenario(factory(name, update_every=4), scenario, steps=200, num_agents=4, tmp=tmp_path)
    assert res["updates"] >= 20


def test_update_touches_all_three_objectives():
    """One update moves the actor (when due), both local critics and all of Q^G_1, Q^G_2, V^b and the CVAE."""
    m = factory("coin", policy_delay=1)(0)
    feed_random_frames(m, 40)
    before = {k: v.clone() for k, v in m.critic.state_dict().items()}
    actor_before = [p.clone() for p in m.actor.parameters()]
    stats = m.update()
    for prefix in ("local_q.q1", "local_q.q2", "central.q.heads.0", "central.q.heads.1", "central.v.heads.0",
                   "central.cvae.enc", "central.cvae.dec"):
        moved = [not torch.equal(before[k], v) for k, v in m.critic.state_dict().items() if k.startswith(prefix)]
        assert moved and any(moved), prefix
    assert any(not torch.equal(a, b) for a, b in zip(actor_before, m.actor.parameters(), strict=True))
    for key in ("critic_loss_local", "critic_loss_global", "baseline_loss", "vae_recon", "vae_kl", "actor_loss"):
        assert np.isfinite(stats[key]), key


def test_stored_next_actions_follow_algorithm_1():
    """a'_j is mu(o'_j) + exploration noise, computed when the frame is observed, kept per replay row."""
    m = factory("coin", exploration_noise=0.0)(0)
    feed_random_frames(m, 5, n_agents=4)
    rows = np.arange(m.replay.write_row)
    with torch.no_grad():
        expect = m.actor(torch.from_numpy(m.replay.next_obs[rows].astype(np.float32))).numpy()
    np.testing.assert_allclose(m.next_actions[rows], expect, atol=1e-6)


def test_coin_learns_straight(tmp_path):
    """Single agent on the 100 m straight road: the success rate after a short budget is well above untrained.

    The harness's small-task TD3 settings (more exploration, faster learning rates than the paper's
    1M-step defaults) with small COIN widths; reached 100% on all 6 test seeds (and 67% after 3000 steps)."""
    make = factory("coin", **LEARN_TD3, local_hidden=16, node_feat_dim=32, gat_dim=32, gat_mlp_hidden=16, latent_dim=20)
    before, after = untrained_and_trained_success(make, LEARN_STEPS, list(range(100, 106)), tmp_path,
                                                  env_overrides=LEARN_ENV)
    assert before <= 20.0
    assert after >= 80.0 and after >= before + 60.0, (before, after)


def test_update_timing_reports_every_part_and_replay_fits_budget():
    """The perf entry point runs (tiny sizes here; timings are benchmarks, never asserted)."""
    from coin_sumo.coin.perf import coin_update_timing, format_timing

    res = coin_update_timing(batch_size=16, n_agents=4, threads=None, repeats=1, warmup=1,
                             config=dict(hidden=32, local_hidden=8, node_feat_dim=16, gat_dim=8, gat_mlp_hidden=8))
    for key in ("update_ms_critic_only", "update_ms_with_actor", "update_ms_mean_over_delay_cycle", "sample_ms",
                "targets_ms", "local_critic_fwd_bwd_ms", "central_critic_fwd_bwd_ms", "critic_optimizer_step_ms",
                "actor_step_ms", "soft_target_update_ms", "update_cpu_ms_with_actor"):
        assert np.isfinite(res[key]) and res[key] >= 0, key
    # DESIGN section 10: <= 1 GB per 1M agent transitions (the joint-frame replay + COIN's stored a')
    assert res["replay_bytes_per_transition"] <= 1000
    assert "COIN update" in format_timing(res)
