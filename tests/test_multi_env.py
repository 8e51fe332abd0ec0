"""Several envs in one process: the first holds libsumo, the others run SUMO over TraCI, with the same episodes;
PettingZoo's seed tests (which open two envs side by side) pass; the factory names and string ids."""
from __future__ import annotations

import gc
import importlib

import numpy as np
import pytest

import coin_sumo
from coin_sumo.env import SimulationInUseError
from coin_sumo.sim.sumo import replay_raw
from coin_sumo.wrappers import ENV_IDS, FixedSlots
from coin_sumo.wrappers import make as make_id

KW = dict(num_agents=6, horizon=25, max_agent_steps=40, background=4)


def _episode(env, seed: int, steps: int) -> list:
    """Observations, SUMO's own poses of the agents and the background vehicles' poses SUMO drove, per step."""
    obs, _ = env.reset(seed=seed)
    out = [(obs, None, None)]
    for t in range(steps):
        if not env.agents:
            break
        obs, *_ = env.step({a: np.array([0.1 * np.sin(t + k), 0.7]) for k, a in enumerate(env.agents)})
        ids = sorted(env.sim.vehicles)
        bg = env.background_table()
        out.append((obs, env.sim.poses(ids), np.c_[bg["x"], bg["y"], bg["heading"], bg["speed"]]))
    return out


def test_a_second_env_in_one_process_runs_over_traci_with_the_same_episode(make):
    first, second = make("bottleneck", **KW), make("bottleneck", **KW)
    first.reset(seed=0)
    second.reset(seed=0)
    assert (first.sim.backend, second.sim.backend) == ("libsumo", "traci")
    # stepped in turn, side by side: each sees its own simulation, and both are the same episode
    a, b = _episode(first, 5, 30), _episode(second, 5, 30)
    assert len(a) == len(b) == 31 and (first.sim.backend, second.sim.backend) == ("libsumo", "traci")
    assert max(len(s[2]) for s in a[1:]) > 0  # SUMO drove background vehicles (its own models, its own seed)
    for (oa, pa, ba), (ob, pb, bb) in zip(a, b):
        assert oa.keys() == ob.keys()
        for k in oa:
            np.testing.assert_array_equal(oa[k], ob[k])
        if pa is not None:
            np.testing.assert_array_equal(pa, pb)  # SUMO's poses of the agents
            np.testing.assert_array_equal(ba, bb)  # and of the vehicles SUMO drives
    with pytest.raises(SimulationInUseError, match="one SUMO simulation per process"):
        replay_raw(first.sim.net_file, first.sim.routes, [])  # bare libsumo (the perf baseline) still refuses
    first.close()
    third = make("straight", num_agents=1)
    third.reset(seed=0)
    assert third.sim.backend == "libsumo" and second.sim.backend == "traci"  # libsumo was free again
    second.reset(seed=1)  # a reload keeps its backend
    assert second.sim.backend == "traci" and len(second.agents) == KW["num_agents"]


def test_a_traci_env_dropped_without_close_ends_its_sumo_process(make):
    holder = make("straight", num_agents=1)
    holder.reset(seed=0)
    env = coin_sumo.make_env("straight", num_agents=1)
    env.reset(seed=0)
    proc = env.sim._api._process  # the SUMO process behind the TraCI connection
    assert env.sim.backend == "traci" and proc.poll() is None
    del env
    gc.collect()
    assert proc.wait(timeout=30) is not None


def test_pettingzoos_seed_tests_pass():
    """They build two envs from one constructor in this process and compare them step by step."""
    from pettingzoo.test import parallel_seed_test, seed_test

    parallel_seed_test(lambda: coin_sumo.parallel_env("bottleneck", num_agents=4, horizon=20, max_agent_steps=15))
    parallel_seed_test(lambda: FixedSlots(coin_sumo.make_env("straight", num_agents=2, horizon=20, max_agent_steps=15)))
    seed_test(lambda: coin_sumo.env("straight", num_agents=2, horizon=20, max_agent_steps=15), num_cycles=30)


def test_factory_names_and_string_ids(make):
    from pettingzoo import AECEnv, ParallelEnv
    from pettingzoo.test import api_test
    from pettingzoo.utils.wrappers import OrderEnforcingWrapper

    par = coin_sumo.parallel_env("straight", num_agents=2)
    assert isinstance(par, ParallelEnv) and par.scenario == "straight"
    importlib.import_module("coin_sumo.env")  # puts the subpackage at coin_sumo.env: still the factory
    assert coin_sumo.env.CoinDrivingEnv is type(par)
    aec = coin_sumo.env("straight", num_agents=2, horizon=10, max_agent_steps=8)
    raw = coin_sumo.raw_env("straight", num_agents=2)
    assert isinstance(aec, OrderEnforcingWrapper) and isinstance(raw, AECEnv)
    assert not isinstance(raw, OrderEnforcingWrapper)
    api_test(aec, num_cycles=40)
    slots = make_id("coin_sumo/straight-slots-v0", num_agents=2)
    assert isinstance(slots, FixedSlots) and slots.possible_agents == ["slot_0", "slot_1", "slot_2", "slot_3"]
    bare = make_id("coin_sumo/bottleneck-v0", num_agents=3, seed=1)
    assert isinstance(bare, ParallelEnv) and bare.num_agents_initial == 3
    assert isinstance(make_id("coin_sumo/straight-aec-v0", num_agents=1), AECEnv)
    assert "coin_sumo/intersection-slots-v0" in ENV_IDS
    for env_ in (par, aec, raw, slots, bare):
        env_.close()
    with pytest.raises(ValueError, match="unknown env id 'bottleneck-v0'.*coin_sumo/<scenario>-slots-v0"):
        make_id("bottleneck-v0")
