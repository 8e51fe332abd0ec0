"""MFPO: the mean-field critic input (mean obs and action over exactly the agents within 10 m)."""
from __future__ import annotations

import numpy as np
import pytest
import test_ppo_common as common
import torch
from test_cppo import placed_frame

from baselines.mfpo import MFPO, MFPOConfig
from coin_sumo.methods.registry import make_method

torch.set_num_threads(1)


def make(seed: int = 0, **kw) -> MFPO:
    return make_method("mfpo", device="cpu", seed=seed, **{**common.FAST_PPO, **kw})


def test_mean_field_input_is_the_mean_over_exactly_the_agents_within_10m():
    """Ego at 0 m, agents at 5 m and 15 m: the mean obs/action is the 5 m agent's alone."""
    m = MFPO(91, 10, 2, MFPOConfig(hidden=8), device="cpu")
    assert m.critic_in_dim == 184
    f = placed_frame([0.0, 5.0, 15.0])
    m.observe(f)
    x = m.rollout.arrays()["crit_in"]
    np.testing.assert_array_equal(x[0, :91], f.obs[0])
    np.testing.assert_allclose(x[0, 91:182], f.obs[1])
    np.testing.assert_allclose(x[0, 182:], f.actions[1])
    # the 5 m agent has both others within 10 m (5 and 10 -> 10 is NOT within: strict), so only the ego
    np.testing.assert_allclose(x[1, 91:182], f.obs[0])
    # the 15 m agent: the 5 m agent is 10 m away (not within), the ego 15 m: nobody -> zeros
    assert not x[2, 91:].any()
    # two neighbours within 10 m: their mean
    m2 = MFPO(91, 10, 2, MFPOConfig(hidden=8), device="cpu")
    f2 = placed_frame([0.0, 5.0, -7.0, 10.5])
    m2.observe(f2)
    x2 = m2.rollout.arrays()["crit_in"]
    np.testing.assert_allclose(x2[0, 91:182], (f2.obs[1] + f2.obs[2]) / 2, rtol=1e-6)
    np.testing.assert_allclose(x2[0, 182:], (f2.actions[1] + f2.actions[2]) / 2, rtol=1e-6)


def test_config_errors():
    with pytest.raises(ValueError, match="radius"):
        MFPO(91, 10, 2, MFPOConfig(radius=-1.0), device="cpu")
