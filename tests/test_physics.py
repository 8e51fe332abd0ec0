"""The vehicle model against hand calculation of MetaDrive's car (DESIGN.md section 3)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from coin_sumo.env.vehicle import LENGTH, MAX_SPEED, step_vehicles

KMH = 1 / 3.6


def _drive_one(action, v0=0.0, steps=1, hold_speed=False):
    x = y = h = np.zeros(1)
    v = np.array([v0])
    trace = []
    for _ in range(steps):
        x, y, h, v_new, _ = step_vehicles(x, y, h, v, np.array([action], float))
        v = np.array([v0]) if hold_speed else v_new
        trace.append((x[0], y[0], h[0], v_new[0]))
    return np.array(trace)


def _speed_kmh(obs):
    return obs[3] * (80 + 1) - 1


def test_full_throttle_reaches_80_kmh_in_7_to_9_s_in_the_env(make):
    """On the bottleneck's straight inner lane, full throttle from rest: 80 km/h after 7-9 s, then capped."""
    env = make("bottleneck", num_agents=1, allow_respawn=False)
    obs, _ = env.reset(seed=0, options={"spawns": [(3, 0, None)]})  # EB_in lane 3 runs straight through the neck
    agent = env.agents[0]
    t_80 = None
    for step in range(1, 101):  # 10 s: ~140 m, short of the 180 m road
        obs, *_ = env.step({agent: np.array([0.0, 1.0])})
        kmh = _speed_kmh(obs[agent])
        if t_80 is None and kmh >= 80 - 1e-3:
            t_80 = step * 0.1
        assert kmh <= 80 + 1e-3
    assert t_80 is not None and 7.0 <= t_80 <= 9.0
    # SUMO holds the same pose: front bumper = centre + half length along the heading
    i = env.slot_of[agent]
    sumo = env.sim.poses([agent])[0]
    assert sumo[0] == pytest.approx(env.x[i] + LENGTH / 2 * math.cos(env.h[i]), abs=1e-3)
    assert sumo[1] == pytest.approx(env.y[i] + LENGTH / 2 * math.sin(env.h[i]), abs=1e-3)


def test_speed_stays_capped():
    trace = _drive_one([0.0, 1.0], steps=200)
    assert trace[:, 3].max() <= MAX_SPEED + 1e-9
    assert trace[-1, 3] == pytest.approx(MAX_SPEED)


def test_full_brake_from_80_kmh_decelerates_13_to_16():
    trace = _drive_one([0.0, -1.0], v0=80 * KMH, steps=30)
    stop = int(np.argmax(trace[:, 3] <= 0.0)) + 1  # steps until standstill
    decel = 80 * KMH / (stop * 0.1)
    assert 13.0 <= decel <= 16.0


def test_coasting_loses_about_1_3_kmh_per_second():
    trace = _drive_one([0.0, 0.0], v0=80 * KMH, steps=10)
    assert (80 * KMH - trace[-1, 3]) / KMH == pytest.approx(1.3, abs=0.3)


@pytest.mark.parametrize("kmh, radius", [(9, 4.6), (17, 6.5), (25, 11.5), (35, 20.0)])
def test_full_lock_radius_grows_with_speed(kmh, radius):
    """Circle at constant speed with full lock: the radius is the measured MetaDrive one (+-15%)."""
    v = kmh * KMH
    steps = int(2 * math.pi * radius * 1.5 / v / 0.1)
    trace = _drive_one([1.0, 0.0], v0=v, steps=steps, hold_speed=True)
    centre = trace[:, :2].mean(axis=0)
    r = np.linalg.norm(trace[:, :2] - centre, axis=1).mean()
    assert r == pytest.approx(radius, rel=0.15)
    if kmh == 9:
        assert 4.0 <= r <= 5.0


def test_zero_action_from_rest_stays_at_rest(make):
    env = make("intersection", num_agents=1, allow_respawn=False)
    obs, _ = env.reset(seed=0, options={"spawns": [(0, 2, None)]})
    agent = env.agents[0]
    i = env.slot_of[agent]
    start = (env.x[i], env.y[i], env.h[i])
    for _ in range(50):
        obs, rew, *_ = env.step({agent: np.zeros(2)})
    assert (env.x[i], env.y[i], env.h[i]) == start
    assert env.v[i] == 0.0
    assert rew[agent] == 0.0
