"""Constructed situations: collisions, off-road, wrecks, lidar, success, timeout."""
from __future__ import annotations

import math

import numpy as np
import pytest

from coin_sumo.env.vehicle import LENGTH

# intersection spawn lanes: N_in 0/1, E_in 0/1, S_in 0/1, W_in 0/1; exits per lane ordered N, E, S, W
W_IN_0, W_IN_1, S_IN_1, N_IN_0 = 6, 7, 5, 0
TO_N, TO_E = 0, 1


def _route(env, lane, exit_k):
    return env.geo.spawn_lanes[lane].routes[exit_k]


def _run(env, actions_of, steps, stop_at_first_end=False):
    """Step with fixed actions per agent; return the outcome and step of every agent that ended."""
    ended = {}
    for t in range(1, steps + 1):
        acts = {a: np.asarray(actions_of.get(a, (0.0, 0.0)), float) for a in env.agents}
        _, _, term, trunc, infos = env.step(acts)
        for a, info in infos.items():
            if "outcome" in info:
                ended[a] = (info["outcome"], t)
        if not env.agents or (stop_at_first_end and ended):
            break
    return ended


def test_head_on_collision(make):
    env = make("intersection", num_agents=2, allow_respawn=False)
    env.reset(seed=0, options={"spawns": [(W_IN_1, 4, _route(env, W_IN_1, TO_E)), (W_IN_1, 0, _route(env, W_IN_1, TO_E))]})
    a, b = env.agents
    ia = env.slot_of[a]
    env.place_agent(b, env.x[ia] + 12.0, env.y[ia], math.pi)  # facing a, 12 m apart
    ended = _run(env, {a: (0, 0.5), b: (0, 0.5)}, 60)
    assert ended[a][0] == ended[b][0] == "collision"
    assert ended[a][1] == ended[b][1]


def test_rear_end_collision(make):
    env = make("intersection", num_agents=2, allow_respawn=False)
    env.reset(seed=0, options={"spawns": [(W_IN_1, 4, None), (W_IN_1, 2, None)]})
    front, back = env.agents
    ended = _run(env, {front: (0, 0), back: (0, 1.0)}, 60)
    assert ended[front][0] == ended[back][0] == "collision"
    # 16 m between centres, 11.5 m of gap closed at about 3 m/s^2: about 2.8 s
    assert 20 <= ended[back][1] <= 40


def test_side_on_collision_in_the_junction(make):
    env = make("intersection", num_agents=2, allow_respawn=False)
    env.reset(seed=0, options={"spawns": [(W_IN_1, 5, _route(env, W_IN_1, TO_E)), (S_IN_1, 5, _route(env, S_IN_1, TO_N))]})
    a, b = env.agents
    # both 10 m from the crossing point (1.75, -1.75) of their lane centres, at 5 m/s
    env.place_agent(a, 1.75 - 10.0, -1.75, 0.0, speed=5.0)
    env.place_agent(b, 1.75, -1.75 - 10.0, math.pi / 2, speed=5.0)
    ended = _run(env, {}, 40)
    assert ended[a][0] == ended[b][0] == "collision"


def test_steered_over_the_road_edge_is_off_road(make):
    env = make("intersection", num_agents=1, allow_respawn=False)
    env.reset(seed=0, options={"spawns": [(W_IN_0, 2, _route(env, W_IN_0, TO_E))]})
    a = env.agents[0]
    i = env.slot_of[a]
    ended = _run(env, {a: (-1.0, 0.5)}, 80)  # full right lock
    assert ended[a][0] == "off_road"
    assert env.y[i] < -5.25  # it left towards the right edge (y = -7), not the centre line


def test_steered_over_the_centre_line_is_off_road(make):
    env = make("intersection", num_agents=1, allow_respawn=False)
    env.reset(seed=0, options={"spawns": [(W_IN_1, 2, _route(env, W_IN_1, TO_E))]})
    a = env.agents[0]
    i = env.slot_of[a]
    ended = _run(env, {a: (0.5, 0.5)}, 80)
    assert ended[a][0] == "off_road"
    assert env.x[i] < -15.25  # still on the arm, not in the junction
    corners_y = env.y[i] + np.array([-1, 1]) * (LENGTH / 2 * abs(math.sin(env.h[i])) + 0.926 * abs(math.cos(env.h[i])))
    assert corners_y.max() > 0.0  # the body reached over the centre line y = 0


def test_wreck_blocks_for_25_steps_then_disappears(make):
    env = make("intersection", num_agents=3, allow_respawn=False)
    env.reset(seed=0, options={"spawns": [(W_IN_1, 4, None), (W_IN_1, 2, None), (N_IN_0, 0, None)]})
    front, back, bystander = env.agents
    ended = _run(env, {front: (0, 0), back: (0, 1.0)}, 60, stop_at_first_end=True)
    assert ended[back][0] == "collision"
    names = set(env.vehicle_table()["name"])
    assert {front, back} <= names  # the wrecks stay in place
    for k in range(1, 26):
        env.step({bystander: np.zeros(2)})
        names = set(env.vehicle_table()["name"])
        sumo_ids = set(env.sim.id_list())
        if k < 25:
            assert {front, back} <= names and {front, back} <= sumo_ids, k
        else:
            assert not ({front, back} & names) and not ({front, back} & sumo_ids)


def test_driving_into_a_wreck_is_a_collision(make):
    env = make("intersection", num_agents=3, allow_respawn=False)
    env.reset(seed=0, options={"spawns": [(W_IN_1, 5, None), (W_IN_1, 4, None), (W_IN_1, 3, None)]})
    a, b, c = env.agents
    ended = _run(env, {a: (0, 0), b: (0, 1.0), c: (0, 0)}, 30, stop_at_first_end=True)
    assert ended[a][0] == ended[b][0] == "collision" and c not in ended
    ended = _run(env, {c: (0, 1.0)}, 60)  # the wrecks are obstacles, not agents
    assert ended[c][0] == "collision"


def test_lidar_reads_a_quarter_for_a_car_10_m_ahead(make):
    env = make("straight", num_agents=2, allow_respawn=False)
    env.reset(seed=0, options={"spawns": [(0, 1, None), (0, 4, None)]})
    a, b = env.agents
    ia = env.slot_of[a]
    env.place_agent(b, env.x[ia] + 10.0 + LENGTH / 2, env.y[ia], 0.0)  # b's rear bumper 10 m ahead of a's centre
    obs, *_ = env.step({a: np.zeros(2), b: np.zeros(2)})
    lidar_a, lidar_b = obs[a][19:], obs[b][19:]
    assert lidar_a[0] == pytest.approx(0.25, abs=0.01)
    assert lidar_b[36] == pytest.approx(0.25, abs=0.01)  # b sees a's front bumper 10 m behind
    assert lidar_a[18] == 1.0 and lidar_a[54] == 1.0  # nothing to the sides
    assert np.all(lidar_a[10:62] == 1.0)


def test_success_within_5_m_of_the_route_end(make):
    env = make("straight", num_agents=1, allow_respawn=False)
    env.reset(seed=0, options={"spawns": [(0, 0, None)]})
    a = env.agents[0]
    i = env.slot_of[a]
    env.place_agent(a, 100.0 - 5.5, env.y[i], 0.0)
    ended = _run(env, {a: (0, 0)}, 1)
    assert a not in ended  # 5.5 m from the end: not yet
    env.place_agent(a, 100.0 - 4.5, env.y[i], 0.0)
    ended = _run(env, {a: (0, 0)}, 1)
    assert ended[a][0] == "success"
    assert a not in env.sim.id_list() and a not in set(env.vehicle_table()["name"])  # removed at once


def test_timeout_truncates(make):
    env = make("straight", num_agents=1, allow_respawn=False, max_agent_steps=20)
    env.reset(seed=0)
    a = env.agents[0]
    for t in range(20):
        _, rew, term, trunc, infos = env.step({a: np.zeros(2)})
    assert trunc[a] and not term[a] and infos[a]["outcome"] == "timeout"
    assert env.episode_metrics()["num_timeout"] == 1
