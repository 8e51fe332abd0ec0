"""IPPO: SB3-style checks (runs on every scenario, save/load, determinism, learns the straight road) and
its CoPO defaults."""
from __future__ import annotations

import dataclasses

import pytest
import test_ppo_common as common
import torch
from method_harness import (check_same_seed_same_updates, check_save_load_same_actions,
                            check_trains_on_scenario, untrained_and_trained_success)

from baselines.ippo import IPPO, IPPOConfig
from baselines.ppo_common import GaussianPolicy, ValueNet
from coin_sumo.methods.registry import get_method, make_method

torch.set_num_threads(1)


def make(seed: int = 0, **kw) -> IPPO:
    return make_method("ippo", device="cpu", seed=seed, **{**common.FAST_PPO, **kw})


@pytest.mark.parametrize("scenario", ["intersection", "roundabout", "bottleneck"])
def test_trains_on_each_scenario(scenario, tmp_path):
    check_trains_on_scenario(make, scenario, steps=200, tmp=tmp_path)


def test_save_load_gives_identical_actions():
    check_save_load_same_actions(make)


def test_same_seed_gives_identical_first_updates():
    check_same_seed_same_updates(make)


def test_learns_the_straight_road(tmp_path):
    """A single agent on the 100 m straight road: success rate well above the untrained policy's."""
    before, after = untrained_and_trained_success(
        lambda s: make_method("ippo", device="cpu", seed=s, **common.LEARN_PPO), common.LEARN_PPO_STEPS,
        eval_seeds=list(range(100, 106)), tmp=tmp_path, env_overrides=common.LEARN_ENV_PPO)
    assert before <= 20.0
    assert after >= 50.0 and after >= before + 40.0, (before, after)


def test_defaults_are_copos_and_the_networks_are_2x256_tanh():
    cfg = IPPOConfig()
    assert (cfg.lr, cfg.batch_size, cfg.minibatch_size, cfg.num_epochs, cfg.clip, cfg.lam, cfg.gamma, cfg.hidden) == \
        (3e-4, 1024, 512, 5, 0.3, 0.95, 0.99, 256)
    assert (cfg.vf_clip, cfg.kl_coeff, cfg.kl_target, cfg.entropy_coeff) == (10.0, 0.2, 0.01, 0.0)
    doc = {f.name: f for f in dataclasses.fields(cfg)}
    assert "batch_size" in doc
    from coin_sumo.methods.base import config_docs

    assert "env steps" in config_docs(IPPOConfig)["batch_size"]  # says exactly what it counts
    m = get_method("ippo")(91, 10, 2, cfg, device="cpu")
    assert m.on_policy and isinstance(m.policy, GaussianPolicy) and set(m.values) == {"ind"}
    assert isinstance(m.values["ind"], ValueNet)
    lin = [x for x in m.policy.mean if isinstance(x, torch.nn.Linear)]
    acts = [x for x in m.policy.mean if not isinstance(x, torch.nn.Linear)]
    assert [layer.out_features for layer in lin] == [256, 256, 2] and all(isinstance(a, torch.nn.Tanh) for a in acts)
    assert not set(map(id, m.policy.parameters())) & set(map(id, m.values.parameters()))  # separate value net


def test_update_is_due_every_batch_size_env_steps_whatever_the_agent_count():
    m = make(batch_size=5)
    from method_harness import feed_random_frames

    feed_random_frames(m, 4, n_agents=7)
    assert not m.update_due(4)
    feed_random_frames(m, 1, n_agents=7, seed=1)
    assert m.update_due(5)
    n = m.rollout.n
    stats = m.update()
    assert stats["samples"] == n and n > 5  # every agent transition of the 5 env steps is a sample
    assert not m.update_due(5) and m.rollout.n == 0
