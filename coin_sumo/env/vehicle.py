"""Kinematic bicycle model for all agents at once, calibrated to MetaDrive's car.

Calibration targets (reference/metadrive_copo.md section 3.5, DESIGN.md section 3):
- full throttle: 0 -> 80 km/h in about 8 s, then capped at 80 km/h;
- full brake: about 14-15 m/s^2; coasting loses about 1.3 km/h per second near 80 km/h;
- full lock: turning radius about 4.6 m at 9 km/h, 6.5 m at 17, 11.5 m at 25, 20 m at 35 km/h.
The radius growth is the tyres' grip limit, which a pure kinematic model lacks; it is modelled as
a speed-dependent cap on path curvature interpolated through the measured points (above 35 km/h a
constant lateral-acceleration limit).
"""
from __future__ import annotations

import math

import numpy as np

LENGTH = 4.51  # m
WIDTH = 1.852  # m
WHEELBASE = 2.47  # m (front 1.052 + rear 1.417)
MAX_STEER_DEG = 40.0
MAX_SPEED = 80.0 / 3.6  # m/s
DT = 0.1  # s per env step (SUMO --step-length 0.1)

ENGINE_ACCEL = 3.0  # m/s^2 at full throttle, before resistance
BRAKE_DECEL = 14.5  # m/s^2 at full brake
ROLL_DECEL = 0.10  # m/s^2 rolling resistance
DRAG_COEF = 5.5e-4  # 1/m: aerodynamic drag v^2 term; with ROLL_DECEL gives ~1.3 km/h/s coasting at 78 km/h

# speed (m/s) -> largest path curvature (1/m) at full lock, from MetaDrive measurements
_CURV_SPEEDS = np.array([0.0, 9 / 3.6, 17 / 3.6, 25 / 3.6, 35 / 3.6])
_CURV_MAX = np.array([math.tan(math.radians(MAX_STEER_DEG)) / WHEELBASE, 1 / 4.6, 1 / 6.5, 1 / 11.5, 1 / 20.0])
_LAT_ACCEL_LIMIT = (35 / 3.6) ** 2 / 20.0  # m/s^2, the grip limit implied at 35 km/h


def max_curvature(speed: np.ndarray) -> np.ndarray:
    """Path curvature at full lock for each speed (1/m)."""
    speed = np.asarray(speed, dtype=np.float64)
    low = np.interp(speed, _CURV_SPEEDS, _CURV_MAX)
    high = _LAT_ACCEL_LIMIT / np.maximum(speed, 1e-6) ** 2
    return np.where(speed <= _CURV_SPEEDS[-1], low, np.minimum(high, _CURV_MAX[-1]))


def step_vehicles(x, y, heading, speed, action, dt: float = DT):
    """Advance the poses by one step; `action` is [N, 2] in [-1, 1] (steer, throttle/brake).

    Returns new (x, y, heading, speed, steer_fraction), where steer_fraction is the curvature used
    as a fraction of the curvature at full lock at rest (the "current steering" observation).
    Speed is never negative: there is no reverse.
    """
    steer = action[:, 0]
    pedal = action[:, 1]
    throttle = np.maximum(pedal, 0.0)
    brake = np.maximum(-pedal, 0.0)
    resist = np.where(speed > 0, ROLL_DECEL + DRAG_COEF * speed * speed, 0.0)
    accel = ENGINE_ACCEL * throttle * (speed < MAX_SPEED) - BRAKE_DECEL * brake - resist
    new_speed = np.clip(speed + accel * dt, 0.0, MAX_SPEED)
    v_mid = 0.5 * (speed + new_speed)
    curvature = steer * max_curvature(v_mid)
    new_heading = heading + v_mid * curvature * dt
    h_mid = heading + 0.5 * v_mid * curvature * dt
    new_x = x + v_mid * np.cos(h_mid) * dt
    new_y = y + v_mid * np.sin(h_mid) * dt
    new_heading = (new_heading + np.pi) % (2 * np.pi) - np.pi
    return new_x, new_y, new_heading, new_speed, curvature / _CURV_MAX[0]
