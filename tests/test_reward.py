"""The reward, case by case on constructed situations: metres advanced along the route plus the speed term,
the terminal +10 / -5 / -5 that replace it, their overrides, the timeout, and the global reward.

The straight road runs along +x (0 to 100 m); lane 0's centre is y = -5.25, lane 1's y = -1.75; the road's
right edge is y = -7. Progress along it is the gain in x.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

V_MAX = 80 / 3.6
LANE0_Y, LANE1_Y = -5.25, -1.75


def one_agent(make, **overrides):
    env = make("straight", num_agents=1, allow_respawn=False, **overrides)
    env.reset(seed=0, options={"spawns": [(0, 0, None)]})
    return env, env.agents[0]


def two_agents(make, **overrides):
    env = make("straight", num_agents=2, allow_respawn=False, **overrides)
    env.reset(seed=0, options={"spawns": [(0, 0, None), (1, 0, None)]})
    return env, env.agents[0], env.agents[1]


def step(env, actions):
    obs, rew, term, trunc, infos = env.step({a: np.asarray(v, float) for a, v in actions.items()})
    return rew, term, trunc, infos


@pytest.mark.parametrize("h, v, action", [(0.0, 10.0, (0.0, 0.0)), (0.5, 15.0, (0.0, 1.0)), (-0.3, 5.0, (0.4, -0.5))])
def test_dense_reward_is_progress_along_the_route_plus_the_speed_term(make, h, v, action):
    env, a = one_agent(make)
    env.place_agent(a, 30.0, LANE0_Y, h, v)
    i = env.slot_of[a]
    rew, term, trunc, infos = step(env, {a: action})
    x1, y1, v1 = float(env.x[i]), float(env.y[i]), float(env.v[i])
    progress = x1 - 30.0  # along the route, not the distance driven (which is longer when h != 0)
    assert rew[a] == pytest.approx(1.0 * progress + 0.1 * v1 / V_MAX, abs=1e-5)
    if h != 0.0:
        assert progress < math.hypot(x1 - 30.0, y1 - LANE0_Y) - 1e-3
    assert not term[a] and not trunc[a] and "outcome" not in infos[a]


def test_standing_still_earns_nothing(make):
    env, a = one_agent(make)
    rew, *_ = step(env, {a: (0.0, 0.0)})
    assert rew[a] == 0.0


def test_dense_weights_are_overridable(make):
    env, a = one_agent(make, driving_reward=2.0, speed_reward=0.5)
    env.place_agent(a, 30.0, LANE0_Y, 0.0, 12.0)
    i = env.slot_of[a]
    rew, *_ = step(env, {a: (0.0, 0.0)})
    assert rew[a] == pytest.approx(2.0 * (float(env.x[i]) - 30.0) + 0.5 * float(env.v[i]) / V_MAX, abs=1e-5)


@pytest.mark.parametrize("overrides, expected", [({}, 10.0), ({"success_reward": 3.0}, 3.0)])
def test_success_replaces_the_dense_reward(make, overrides, expected):
    env, a = one_agent(make, **overrides)
    env.place_agent(a, 94.5, LANE0_Y, 0.0, 10.0)  # 1 m further: within 5 m of the end (x = 95)
    rew, term, trunc, infos = step(env, {a: (0.0, 0.0)})
    assert infos[a]["outcome"] == "success" and term[a] and not trunc[a]
    assert rew[a] == expected


@pytest.mark.parametrize("overrides, expected", [({}, -5.0), ({"off_road_penalty": -2.0}, -2.0)])
def test_off_road_replaces_the_dense_reward(make, overrides, expected):
    env, a = one_agent(make, **overrides)
    env.place_agent(a, 40.0, -6.0, -0.4, 10.0)  # heading over the right edge (y = -7)
    rew, term, trunc, infos = step(env, {a: (0.0, 0.0)})
    assert infos[a]["outcome"] == "off_road" and term[a]
    assert rew[a] == expected


@pytest.mark.parametrize("overrides, expected", [({}, -5.0), ({"collision_penalty": -1.5}, -1.5)])
def test_collision_replaces_the_dense_reward_of_both(make, overrides, expected):
    env, a, b = two_agents(make, **overrides)
    env.place_agent(a, 40.0, LANE0_Y, 0.0, 10.0)
    env.place_agent(b, 43.5, LANE0_Y, 0.0, 0.0)  # 3.5 m ahead in the same lane: overlap after the step
    rew, term, trunc, infos = step(env, {a: (0.0, 0.0), b: (0.0, 0.0)})
    assert infos[a]["outcome"] == infos[b]["outcome"] == "collision" and term[a] and term[b]
    assert rew[a] == rew[b] == expected


def test_collision_outranks_off_road_on_the_same_step(make):
    env, a, b = two_agents(make, off_road_penalty=-2.0, collision_penalty=-7.0)
    env.place_agent(a, 40.0, -6.2, -0.3, 8.0)  # going off over the right edge ...
    env.place_agent(b, 42.0, -6.6, -0.3, 0.0)  # ... into a car standing there
    rew, term, trunc, infos = step(env, {a: (0.0, 0.0), b: (0.0, 0.0)})
    assert infos[a]["outcome"] == "collision" and rew[a] == -7.0
    env.reset(seed=0, options={"spawns": [(0, 0, None)]})  # the same move without the standing car: off-road
    a = env.agents[0]
    env.place_agent(a, 40.0, -6.2, -0.3, 8.0)
    rew, term, trunc, infos = step(env, {a: (0.0, 0.0)})
    assert infos[a]["outcome"] == "off_road" and rew[a] == -2.0


def test_timeout_keeps_the_dense_reward(make):
    env, a = one_agent(make, max_agent_steps=3)
    env.place_agent(a, 20.0, LANE0_Y, 0.0, 10.0)
    i = env.slot_of[a]
    for _ in range(3):
        x0 = float(env.x[i])
        rew, term, trunc, infos = step(env, {a: (0.0, 0.0)})
    assert infos[a]["outcome"] == "timeout" and trunc[a] and not term[a]
    assert rew[a] == pytest.approx(float(env.x[i]) - x0 + 0.1 * float(env.v[i]) / V_MAX, abs=1e-5)


def test_global_reward_is_the_mean_of_all_agents_that_acted(make):
    env, a, b = two_agents(make)
    env.place_agent(a, 94.5, LANE0_Y, 0.0, 10.0)  # arrives: +10
    env.place_agent(b, 50.0, LANE1_Y, 0.0, 10.0)  # drives on: dense
    rew, term, trunc, infos = step(env, {a: (0.0, 0.0), b: (0.0, 0.0)})
    assert rew[a] == 10.0 and 0.5 < rew[b] < 1.5
    assert infos[a]["global_reward"] == infos[b]["global_reward"] == pytest.approx((10.0 + rew[b]) / 2)


def test_agents_spawned_in_a_step_get_reward_0_no_ending_and_their_own_first_state(make):
    """Both cars arrive in one step, so two new agents take lane 0's and lane 1's first slots (x = 4 m) in
    that step: each is answered with reward 0.0, not terminated, not truncated, no global reward (it did not
    act) and its own first state (the second one's is the second new row, not an acting agent's)."""
    env = make("straight", num_agents=2, horizon=60)
    env.reset(seed=0, options={"spawns": [(0, 0, None), (1, 0, None)]})
    a, b = env.agents
    env.place_agent(a, 94.5, LANE0_Y, 0.0, 10.0)
    env.place_agent(b, 94.5, LANE1_Y, 0.0, 10.0)
    rew, term, trunc, infos = step(env, {a: (0.0, 0.0), b: (0.0, 0.0)})
    assert (rew[a], rew[b], term[a], term[b]) == (10.0, 10.0, True, True)
    new = [x for x in infos if x not in (a, b)]
    assert len(new) == 2 and sorted(env.agents) == sorted(new)
    ys = []
    for x in new:
        assert rew[x] == 0.0 and isinstance(rew[x], float)
        assert term[x] is False and trunc[x] is False
        assert set(infos[x]) == {"state", "spawned"} and infos[x]["spawned"] is True
        assert infos[x]["state"][0] == pytest.approx(4.0, abs=1e-6)
        ys.append(float(infos[x]["state"][1]))
    assert sorted(ys) == pytest.approx(sorted([LANE0_Y, LANE1_Y]), abs=1e-6)
