"""COIN and every registered variant, in the style of Stable-Baselines3's method tests: trains on each
scenario without error, save/load gives identical actions, the same seed gives identical first
updates, the Method contract holds (COIN's learning test is in test_learning.py).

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
    check_losses_fall_on_a_fixed_batch,
    check_same_seed_same_updates,
    check_save_load_same_actions,
    check_runs_on_scenario,
    feed_random_frames,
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
    # the paper's TD3-family defaults (docs/background.md section 7)
    assert (cfg.exploration_noise, cfg.batch_size, cfg.gamma, cfg.tau, cfg.actor_lr, cfg.critic_lr, cfg.target_noise,
            cfg.target_noise_clip, cfg.policy_delay, cfg.hidden, cfg.latent_dim) == (
        0.05, 256, 0.99, 0.005, 2e-4, 3e-4, 0.1, 0.5, 5, 256, 20)
    # the paper's widths: 256 units in every network, h^(0) 128-d; a'_-i from the smoothed target policy (Eq. 11)
    assert cfg.widths == "paper" and cfg.node_feat_dim == 128 and cfg.others_next_actions == "target_policy"


def test_networks_are_built_at_the_papers_widths_or_the_narrow_preset():
    """Layer shapes read off the built networks: paper widths by default, the narrow preset on request,
    explicit width fields over either preset."""
    from coin_sumo.coin.coin import COINCritic

    def shapes(**over):
        c = COINCritic(91, 10, 2, VARIANTS["coin"].Config(**over)).central
        head = c.q.heads[0]
        return (c.cvae.enc_mid.in_features, head.w1.out_features, head.w2.out_features, head.g1.out_features,
                head.g2.out_features, head.obs_mlp[0].out_features)

    assert shapes() == (256, 256, 128, 256, 256, 256)
    assert shapes(widths="narrow") == (32, 32, 128, 64, 64, 256)
    assert shapes(widths="narrow", gat_dim=48) == (32, 32, 128, 48, 48, 256)
    assert shapes(local_hidden=32, gat_dim=64, gat_mlp_hidden=32) == shapes(widths="narrow")
    with pytest.raises(ValueError, match="widths"):
        VARIANTS["coin"](config=VARIANTS["coin"].Config(widths="wide"), device="cpu")


def test_variants_differ_only_in_structure():
    base = VARIANTS["coin"].Config()
    expect = {"coin-no-gat": {"graph": "mean"}, "coin-no-vae": {"local": "none"},
              "coin-no-vae-gat": {"local": "none", "graph": "mean"}, "coin-attn-local": {"local": "attn"},
              "coin-sparse-graph": {"graph_radius": 40.0}, "coin-gcn": {"graph": "gcn"}, "coin-sage": {"graph": "sage"},
              "coin-no-baseline": {"baseline": False}}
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
def test_runs_and_updates_on_each_scenario(name, scenario, tmp_path):
    res = check_runs_on_scenario(factory(name, update_every=4), scenario, steps=200, num_agents=4, tmp=tmp_path)
    assert res["updates"] >= 20


def test_critic_loss_falls_on_a_fixed_batch():
    check_losses_fall_on_a_fixed_batch(factory("coin"))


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
    for key in ("critic_loss", "critic_loss_local", "critic_loss_global", "baseline_loss", "vae_recon", "vae_kl",
                "actor_loss"):
        assert np.isfinite(stats[key]), key


def test_train_log_records_critic_loss_every_row_and_the_latest_actor_loss(tmp_path):
    """COIN's train log: critic_loss on every row after learning starts, and actor_loss too even when the
    episode's last update was a critic-only step (the latest delayed actor step's loss is carried)."""
    from coin_sumo.train import read_log, train

    m = factory("coin", learning_starts=16, warmup_transitions=16, policy_delay=7)(0)
    train(m, "bottleneck", 60, 0, tmp_path, num_agents=3, env_overrides={"horizon": 20, "max_agent_steps": 20})
    rows = [r for r in read_log(tmp_path) if int(r["updates"]) > 7]
    assert rows
    for r in rows:
        assert np.isfinite(float(r["critic_loss"])) and np.isfinite(float(r["actor_loss"])), r
    assert m.n_updates % 7 != 0 or len(rows) > 1


def test_stored_next_actions_follow_algorithm_1():
    """a'_j is mu(o'_j) + exploration noise, computed when the frame is observed, kept per replay row."""
    m = factory("coin", exploration_noise=0.0, others_next_actions="stored")(0)
    feed_random_frames(m, 5, n_agents=4)
    rows = np.arange(m.replay.write_row)
    with torch.no_grad():
        expect = m.actor(torch.from_numpy(m.replay.next_obs[rows].astype(np.float32))).numpy()
    np.testing.assert_allclose(m.next_actions[rows], expect, atol=1e-6)

