"""The vehicle model against hand calculation and MetaDrive's measured car (throttle, brake, coasting, full-lock radii)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from coin_sumo.env.vehicle import LENGTH, MAX_SPEED, WHEELBASE, step_vehicles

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


def _circle_fit(xy: np.ndarray) -> tuple[float, float]:
    """Least-squares circle through the points (Kasa fit): radius and the largest residual (m)."""
    x, y = xy[:, 0], xy[:, 1]
    (cx, cy, c), *_ = np.linalg.lstsq(np.c_[2 * x, 2 * y, np.ones(len(x))], x * x + y * y, rcond=None)
    r = math.sqrt(c + cx * cx + cy * cy)
    return r, float(np.abs(np.hypot(x - cx, y - cy) - r).max())


def _full_lock_radius(kmh: float) -> float:
    """Drive full lock at a held speed for more than one lap; fit a circle to the driven positions."""
    v = kmh * KMH
    trace = _drive_one([1.0, 0.0], v0=v, steps=int(2 * math.pi * 100 / v / 0.1), hold_speed=True)
    xy = trace[:, :2]
    assert np.ptp(np.unwrap(trace[:, 2])) > 2 * math.pi  # at least one whole lap
    r, resid = _circle_fit(xy)
    assert resid < 0.01 * r  # it is a circle
    return r


#: MetaDrive's car, full steering held (reference measurements of the source benchmark): radius (m) by speed
METADRIVE_RADIUS = {9: 4.6, 17: 6.5, 25: 11.5, 35: 20.0}


@pytest.mark.parametrize("kmh, radius", list(METADRIVE_RADIUS.items()))
def test_full_lock_radius_from_a_driven_circle_matches_metadrive(kmh, radius):
    assert _full_lock_radius(kmh) == pytest.approx(radius, rel=0.05)


def test_full_lock_radius_grows_with_speed():
    """Strictly growing with speed (the grip limit), from the bicycle's kinematic radius at walking pace."""
    speeds = [3, 9, 17, 25, 35, 50, 70]
    radii = [_full_lock_radius(k) for k in speeds]
    assert all(a < b for a, b in zip(radii, radii[1:])), radii
    kinematic = WHEELBASE / math.tan(math.radians(40.0))  # 2.94 m: steering 40 deg, no grip limit
    assert kinematic < radii[0] < METADRIVE_RADIUS[9]
    # above 35 km/h a constant lateral acceleration: r grows with v^2
    assert radii[-1] / radii[-3] == pytest.approx((70 / 35) ** 2, rel=0.05)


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
