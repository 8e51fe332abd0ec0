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


# ---- outcome ties: several outcomes in one step (docs/design.md: timeout < off-road < collision < success) ----
LANE0_Y = -5.25  # the straight road: lane 0's centre; the road is y in [-7, 0], 100 m long, success from s = 95 m


def _one_step(env, places):
    """Place the agents (name -> (x, y, heading)), step once with zero actions: (outcome, reward, term, trunc) per agent."""
    for a, pose in places.items():
        env.place_agent(a, *pose)
    _, rew, term, trunc, infos = env.step({a: np.zeros(2) for a in env.agents})
    return {a: (infos[a].get("outcome"), rew[a], term[a], trunc[a]) for a in places}


def test_success_on_the_last_allowed_step_is_success_not_timeout(make):
    env = make("straight", num_agents=2, allow_respawn=False, max_agent_steps=1)
    env.reset(seed=0, options={"spawns": [(0, 0, None), (1, 2, None)]})
    a, b = env.agents
    got = _one_step(env, {a: (96.0, LANE0_Y, 0.0), b: (60.0, -1.75, 0.0)})
    assert got[a] == ("success", 10.0, True, False)  # arrived on its last step: a success, not truncated
    assert got[b][0] == "timeout" and got[b][2:] == (False, True)  # the same step times out a car not arrived


def test_a_collision_on_the_success_line_counts_as_success_for_the_car_that_arrived(make):
    env = make("straight", num_agents=2, allow_respawn=False)
    env.reset(seed=0, options={"spawns": [(0, 0, None), (0, 3, None)]})
    a, b = env.agents
    # a at s = 96 m (inside the last 5 m), b 4 m behind: the 4.51 m bodies overlap by 0.51 m
    got = _one_step(env, {a: (96.0, LANE0_Y, 0.0), b: (92.0, LANE0_Y, 0.0)})
    assert got[a] == ("success", 10.0, True, False)
    assert got[b] == ("collision", -5.0, True, False)  # b had not arrived: its collision stands


@pytest.mark.parametrize("y", [-6.5, -9.0])  # one corner 0.43 m over the edge; the whole car off the road
def test_a_car_off_the_road_at_the_success_line_does_not_succeed(make, y):
    env = make("straight", num_agents=1, allow_respawn=False)
    env.reset(seed=0, options={"spawns": [(0, 0, None)]})
    a = env.agents[0]
    env.place_agent(a, 97.0, y, 0.0)
    assert env.s[env.slot_of[a]] >= 95.0  # its progress is past the success line
    got = _one_step(env, {a: (97.0, y, 0.0)})
    assert got[a] == ("off_road", -5.0, True, False)


def test_a_collision_off_the_road_is_a_collision(make):
    env = make("straight", num_agents=2, allow_respawn=False)
    env.reset(seed=0, options={"spawns": [(0, 0, None), (0, 3, None)]})
    a, b = env.agents
    # a hangs 0.43 m over the road's edge (y = -7); b, on the road, overlaps it by 0.51 m
    got = _one_step(env, {a: (50.0, -6.5, 0.0), b: (46.0, -6.0, 0.0)})
    assert got[a] == ("collision", -5.0, True, False) and got[b] == ("collision", -5.0, True, False)


def test_a_collision_on_the_last_allowed_step_is_a_collision_not_a_timeout(make):
    env = make("straight", num_agents=2, allow_respawn=False, max_agent_steps=1)
    env.reset(seed=0, options={"spawns": [(0, 0, None), (0, 3, None)]})
    a, b = env.agents
    got = _one_step(env, {a: (50.0, LANE0_Y, 0.0), b: (46.0, LANE0_Y, 0.0)})
    assert got[a] == got[b] == ("collision", -5.0, True, False)


# ---- oriented boxes at an angle: bounding boxes overlap, bodies do not --------------------------
HL, HW = LENGTH / 2, 0.926  # the car's half length and half width


@pytest.mark.parametrize("rotated_first", [True, False])  # the rotated car as the pair's first or second box
@pytest.mark.parametrize("angle_deg", [30.0, 45.0])
@pytest.mark.parametrize("gap, hit", [(0.3, False), (-0.3, True)])
def test_rotated_cars_collide_only_when_their_bodies_touch(make, angle_deg, rotated_first, gap, hit):
    """Car A axis-aligned at (50, -5); car B at -angle, its long side ``gap`` metres from A's front-left corner
    C = A + (HL, HW): B's centre is C + (HW + gap) n, n = (sin th, cos th) B's lateral axis. A lies in the
    half-plane n.p <= n.C (C is A's support point along n), B in n.p >= n.C + gap: apart for gap > 0; for
    gap < 0, C is inside B. Their axis-aligned bounding boxes overlap in both cases (checked by hand below),
    so a separating-axis test that tries only one car's axes reports a false hit when that car is A."""
    th = math.radians(angle_deg)
    n = np.array([math.sin(th), math.cos(th)])
    ax, ay = 50.0, -5.0
    bx, by = np.array([ax + HL, ay + HW]) + (HW + gap) * n
    ex, ey = HL * math.cos(th) + HW * math.sin(th), HL * math.sin(th) + HW * math.cos(th)  # B's AABB half sizes
    assert abs(bx - ax) < HL + ex and abs(by - ay) < HW + ey  # the bounding boxes overlap
    assert by + ey < 0.0 and ay - HW > -7.0  # both on the road
    env = make("straight", num_agents=2, allow_respawn=False)
    env.reset(seed=0, options={"spawns": [(0, 0, None), (0, 3, None)]})
    first, second = env.agents
    assert env.slot_of[first] < env.slot_of[second]
    rot, aligned = (first, second) if rotated_first else (second, first)
    got = _one_step(env, {aligned: (ax, ay, 0.0), rot: (float(bx), float(by), -th)})
    want = "collision" if hit else None
    assert got[rot][0] == want and got[aligned][0] == want


# ---- the lidar's direction: beams clockwise from the heading, beam k at heading - 5k degrees --------
def _slab_entry(o, d, centre, hl, hw):
    """Hand ray-vs-axis-aligned-box distance: the largest of the per-axis entry distances, if below the smallest exit."""
    t_in, t_out = [], []
    for k, half in ((0, hl), (1, hw)):
        t1, t2 = (centre[k] - half - o[k]) / d[k], (centre[k] + half - o[k]) / d[k]
        t_in.append(min(t1, t2))
        t_out.append(max(t1, t2))
    assert max(t_in) < min(t_out)
    return max(t_in)


def test_a_car_30_degrees_to_the_left_lights_the_left_beam_at_the_slab_distance(make):
    env = make("straight", num_agents=2, allow_respawn=False)
    env.reset(seed=0, options={"spawns": [(0, 0, None), (0, 3, None)]})
    a, b = env.agents
    ego = np.array([20.0, -5.5])
    other = ego + np.array([3.0 / math.tan(math.radians(30)), 3.0])  # bearing +30 deg (to the left), 3 m across
    env.place_agent(a, *ego, 0.0)
    env.place_agent(b, *other, 0.0)
    obs, *_ = env.step({a: np.zeros(2), b: np.zeros(2)})
    lid = obs[a][19:]
    d = np.array([math.cos(math.radians(30)), math.sin(math.radians(30))])
    expect = _slab_entry(ego, d, other, HL, HW)  # (3 - 0.926) / sin 30 = 4.148 m: the rear-right corner side
    assert expect == pytest.approx(4.148, abs=1e-3)
    assert lid[66] == pytest.approx(expect / 40.0, abs=1e-6)  # beam 66 = heading - 330 deg = +30 deg
    assert lid[6] == 1.0  # its mirror (-30 deg, to the right) sees nothing
    lit = np.flatnonzero(lid < 1.0)
    assert len(lit) >= 3 and all(54 < k < 72 for k in lit)  # every lit beam is on the left, ahead


def test_a_car_ahead_of_an_ego_heading_30_degrees_left_lights_its_right_beam(make):
    env = make("straight", num_agents=2, allow_respawn=False)
    env.reset(seed=0, options={"spawns": [(0, 0, None), (0, 3, None)]})
    a, b = env.agents
    env.place_agent(a, 20.0, -4.5, math.radians(30))  # the ego turned 30 deg to the left
    env.place_agent(b, 26.0, -4.5, 0.0)  # straight down the road from the ego's centre: 30 deg to its right
    obs, *_ = env.step({a: np.zeros(2), b: np.zeros(2)})
    lid = obs[a][19:]
    expect = _slab_entry(np.array([20.0, -4.5]), np.array([1.0, 0.0]), np.array([26.0, -4.5]), HL, HW)
    assert expect == pytest.approx(6.0 - HL)  # b's rear face
    assert lid[6] == pytest.approx(expect / 40.0, abs=1e-6)  # beam 6 = heading - 30 deg
    assert lid[66] == 1.0
