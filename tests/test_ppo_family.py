"""SB3-style checks of the four PPO methods: each runs on every scenario, save/load gives identical
actions, the same seed gives identical first updates (their learning tests are in test_learning.py)."""
from __future__ import annotations

import pytest
import test_ppo_common as common
import torch
from method_harness import (check_losses_fall_on_a_fixed_batch, check_runs_on_scenario, check_same_seed_same_updates,
                            check_save_load_same_actions)

from coin_sumo.methods.registry import make_method

torch.set_num_threads(1)

PPO_FAMILY = ["ippo", "cppo", "mfpo", "copo"]


def factory(name: str):
    def make(seed: int = 0, **kw):
        return make_method(name, device="cpu", seed=seed, **{**common.FAST_PPO, **kw})

    return make


@pytest.mark.parametrize("scenario", ["intersection", "roundabout", "bottleneck"])
@pytest.mark.parametrize("name", PPO_FAMILY)
def test_runs_and_updates_on_each_scenario(name, scenario, tmp_path):
    res = check_runs_on_scenario(factory(name), scenario, steps=200, tmp=tmp_path)
    if name == "copo":
        assert "lcf_mean" in res["last_stats"] and -1 < res["last_stats"]["lcf_mean"] < 1


@pytest.mark.parametrize("name", PPO_FAMILY)
def test_value_and_surrogate_losses_fall_on_the_updates_batch(name):
    check_losses_fall_on_a_fixed_batch(factory(name))


@pytest.mark.parametrize("name", PPO_FAMILY)
def test_save_load_gives_identical_actions(name):
    check_save_load_same_actions(factory(name))


@pytest.mark.parametrize("name", PPO_FAMILY)
def test_same_seed_gives_identical_first_updates(name):
    check_same_seed_same_updates(factory(name))

