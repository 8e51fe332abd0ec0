"""IPPO: its CoPO defaults and networks (the SB3-style checks are in test_ppo_family.py)."""
from __future__ import annotations

import test_ppo_common as common
import torch

from baselines.ippo import IPPO, IPPOConfig
from baselines.ppo_common import GaussianPolicy, ValueNet
from coin_sumo.methods.registry import get_method, make_method

torch.set_num_threads(1)


def make(seed: int = 0, **kw) -> IPPO:
    return make_method("ippo", device="cpu", seed=seed, **{**common.FAST_PPO, **kw})


def test_defaults_are_copos_and_the_networks_are_2x256_tanh():
    cfg = IPPOConfig()
    assert (cfg.lr, cfg.batch_size, cfg.minibatch_size, cfg.num_epochs, cfg.clip, cfg.lam, cfg.gamma, cfg.hidden) == \
        (3e-4, 1600, 512, 5, 0.3, 0.95, 0.99, 256)
    assert (cfg.vf_clip, cfg.kl_coeff, cfg.kl_target, cfg.entropy_coeff) == (10.0, 0.2, 0.01, 0.0)
    # batch_size counts env steps, not agent transitions: test_update_is_due_every_batch_size_env_steps below
    m = get_method("ippo")(91, 10, 2, cfg, device="cpu")
    assert m.on_policy and isinstance(m.policy, GaussianPolicy) and set(m.values) == {"ind"}
    assert isinstance(m.values["ind"], ValueNet)
    lin = [x for x in m.policy.net if isinstance(x, torch.nn.Linear)]
    acts = [x for x in m.policy.net if not isinstance(x, torch.nn.Linear)]
    # the output layer gives the mean and the log std (CoPO's RLlib model, free_log_std=False)
    assert [layer.out_features for layer in lin] == [256, 256, 4] and all(isinstance(a, torch.nn.Tanh) for a in acts)
    assert (cfg.log_std, cfg.init) == ("network", "normc") and not hasattr(m.policy, "log_std")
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
