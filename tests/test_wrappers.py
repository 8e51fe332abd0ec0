"""FixedSlots against the bare env: the same episode seen through slots, checked vehicle by vehicle."""
from __future__ import annotations

import zlib

import numpy as np
import pytest

from coin_sumo.env import OUTCOMES, STATE_DIM, ActionError, EnvUsageError
from coin_sumo.wrappers import OUTCOME_CODES, FixedSlots

KW = dict(horizon=80, max_agent_steps=70)
INFO_KEYS = {"active", "alive", "spawned", "ended", "outcome", "vehicle", "global_reward", "state"}


def action(vehicle: str, t: int) -> np.ndarray:
    """A fixed action per (vehicle, step), the same whichever slot the vehicle is in."""
    r = np.random.default_rng(zlib.crc32(f"{vehicle}/{t}".encode()))
    return np.array([r.uniform(-0.4, 0.4), r.uniform(-0.2, 1.0)])


def bare_episode(make, seed: int) -> list[dict]:
    env = make("bottleneck", **KW)
    obs, infos = env.reset(seed=seed)
    steps = [{"obs": obs, "rew": {}, "done": set(), "outcome": {}, "agents": list(env.agents)}]
    t = 0
    while env.agents:
        obs, rew, term, trunc, infos = env.step({a: action(a, t) for a in env.agents})
        t += 1
        steps.append({"obs": obs, "rew": rew, "done": {a for a in rew if term[a] or trunc[a]},
                      "outcome": {a: i["outcome"] for a, i in infos.items() if "outcome" in i},
                      "agents": list(env.agents), "state": {a: i["state"] for a, i in infos.items()}})
    env.close()
    return steps


def test_fixed_slots_report_every_vehicle_of_the_bare_episode(make):
    seed = 12
    ref = bare_episode(make, seed)
    env = FixedSlots(make("bottleneck", **KW))
    assert env.possible_agents == [f"slot_{k}" for k in range(env.capacity)]
    assert env.capacity == env.env.num_agents_initial + min(len(env.env.geo.spawn_lanes), env.env.num_agents_initial)
    obs, infos = env.reset(seed=seed)
    respawned = 0
    for t, want in enumerate(ref):
        if t > 0:
            acts = {s: action(env.holder(s), t - 1) if env.holder(s) else np.full(2, 7.0) for s in env.agents}
            obs, rew, term, trunc, infos = env.step(acts)  # empty slots' actions (out of range here) are ignored
            assert set(rew) == set(term) == set(trunc) == set(env.possible_agents)
            assert all(v == (t == len(ref) - 1) for v in term.values()) and not any(trunc.values())
        assert set(obs) == set(infos) == set(env.possible_agents)
        by_vehicle = {f"agent_{int(i['vehicle'])}": s for s, i in infos.items() if i["active"]}
        assert set(by_vehicle) == set(want["obs"])  # every reported vehicle, in one slot each
        for s, i in infos.items():
            assert set(i) == INFO_KEYS and all(np.isscalar(v) for k, v in i.items() if k != "state")
            assert i["state"].shape == (STATE_DIM,)
            if not i["active"]:
                assert i["vehicle"] == -1 and not obs[s].any() and (t == 0 or rew[s] == 0.0) and not i["state"].any()
        for a, s in by_vehicle.items():
            np.testing.assert_array_equal(obs[s], want["obs"][a])
            if t > 0:
                assert rew[s] == want["rew"].get(a, 0.0)
                assert infos[s]["ended"] == (a in want["done"])
                assert infos[s]["outcome"] == (OUTCOME_CODES[want["outcome"][a]] if a in want["outcome"] else 0)
                np.testing.assert_allclose(infos[s]["state"], want["state"][a], rtol=1e-6)
                respawned += int(infos[s]["spawned"])
            assert infos[s]["alive"] == (a in want["agents"])
        st = env.state().reshape(env.capacity, 1 + STATE_DIM)
        for k, s in enumerate(env.possible_agents):
            assert st[k, 0] == infos[s]["alive"]
            if st[k, 0]:
                np.testing.assert_array_equal(st[k, 1:], infos[s]["state"])
    assert respawned > 0  # vehicles respawned into freed slots during the episode
    assert env.agents == []
    with pytest.raises(EnvUsageError, match="reset"):
        env.step({})
    env.close()


def test_fixed_slots_refuse_a_missing_action_for_an_occupied_slot(make):
    env = FixedSlots(make("straight", num_agents=2))
    env.reset(seed=0)
    held = [s for s in env.agents if env.holder(s)]
    with pytest.raises(ActionError, match=f"no action given for {held[0]}"):
        env.step({s: np.zeros(2) for s in held[1:]})


def test_outcome_codes_follow_the_env_outcomes():
    assert [OUTCOME_CODES[o] for o in OUTCOMES] == [1, 2, 3, 4]


def test_fixed_slots_pass_pettingzoos_parallel_api_test(make):
    from pettingzoo.test import parallel_api_test

    parallel_api_test(FixedSlots(make("bottleneck", horizon=60)), num_cycles=300)
