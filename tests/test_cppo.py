"""CPPO: the centralised critic's input (4 nearest neighbours within 40 m, zero-padded, masked)."""
from __future__ import annotations

import numpy as np
import pytest
import test_ppo_common as common
import torch

from baselines.cppo import CPPO, CPPOConfig
from coin_sumo.methods.base import JointFrame
from coin_sumo.methods.registry import make_method

torch.set_num_threads(1)


def make(seed: int = 0, **kw) -> CPPO:
    return make_method("cppo", device="cpu", seed=seed, **{**common.FAST_PPO, **kw})


def placed_frame(xs: list[float]) -> JointFrame:
    """Agents on a line at x = xs (metres); agent i's obs is all i/100 and its action (i/10, -i/10)."""
    n = len(xs)
    st = np.zeros((n, 10), np.float32)
    st[:, 0], st[:, 2] = xs, 1.0
    obs = np.repeat((np.arange(n) / 100.0)[:, None], 91, 1).astype(np.float32)
    act = np.stack([np.arange(n) / 10.0, -np.arange(n) / 10.0], 1).astype(np.float32)
    nst = st.copy()
    nst[:, 0] += 1000.0 * np.arange(n)  # after the step everyone is far apart
    return JointFrame(ids=[f"v{i}" for i in range(n)], obs=obs, states=st, actions=act,
                      rewards=np.zeros(n, np.float32), global_reward=0.0, terminated=np.zeros(n, bool),
                      truncated=np.ones(n, bool), next_obs=obs + 0.5, next_states=nst)


def test_critic_input_is_own_obs_then_the_4_nearest_within_40m_zero_padded_with_a_mask():
    m = CPPO(91, 10, 2, CPPOConfig(hidden=8), device="cpu")
    assert m.critic_in_dim == 91 + 4 * (91 + 2 + 1) == 467
    # ego v0 at 0; others at 30, -5, 45 (too far), 12, 39.5, 20 metres
    f = placed_frame([0.0, 30.0, -5.0, 45.0, 12.0, 39.5, 20.0])
    m.observe(f)
    x = m.rollout.arrays()["crit_in"]
    np.testing.assert_array_equal(x[0, :91], f.obs[0])
    slots = x[0, 91:].reshape(4, 94)
    for s, j in zip(slots, [2, 4, 6, 1], strict=True):  # nearest first: 5, 12, 20, 30 m (39.5 is 5th, 45 out)
        np.testing.assert_array_equal(s[:91], f.obs[j])
        np.testing.assert_array_equal(s[91:93], f.actions[j])
        assert s[93] == 1.0
    # v3 at 45 m: within 40 m are v5 (5.5), v1 (15), v6 (25), v4 (33), not v0 (45) or v2 (50)
    np.testing.assert_array_equal(x[3, 91:].reshape(4, 94)[:, 0] * 100, [5, 1, 6, 4])
    # fewer than 4 neighbours: the rest zero with mask 0
    m2 = CPPO(91, 10, 2, CPPOConfig(hidden=8), device="cpu")
    m2.observe(placed_frame([0.0, 30.0, 80.0, 100.0]))
    slots = m2.rollout.arrays()["crit_in"][0, 91:].reshape(4, 94)
    assert slots[:, 93].tolist() == [1.0, 0.0, 0.0, 0.0] and slots[0, 0] == np.float32(0.01)
    assert not slots[1:].any()
    # the bootstrap input after the (truncated) step uses the next positions: nobody is near any more
    boot = np.stack(m.rollout.boot_input)
    np.testing.assert_array_equal(boot[:, :91], f.next_obs)
    assert not boot[:, 91:].any()


def test_a_lone_agent_sees_only_zeros_in_the_neighbour_slots():
    m = CPPO(91, 10, 2, CPPOConfig(hidden=8), device="cpu")
    m.observe(placed_frame([0.0]))
    x = m.rollout.arrays()["crit_in"]
    assert x.shape == (1, 467) and not x[0, 91:].any()


def test_config_errors():
    with pytest.raises(ValueError, match="num_neighbours"):
        CPPO(91, 10, 2, CPPOConfig(num_neighbours=-1), device="cpu")
    with pytest.raises(ValueError, match="radius"):
        CPPO(91, 10, 2, CPPOConfig(radius=0.0), device="cpu")
