"""Kinematic bicycle model for all agents at once, calibrated to MetaDrive's car.

Calibration targets (MetaDrive's car as measured: docs/background.md section 4):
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
from numba import njit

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


@njit(cache=True)
def _max_curvature_scalar(speed: float, speeds: np.ndarray, curv: np.ndarray, lat_limit: float) -> float:
    if speed <= speeds[-1]:
        return np.interp(speed, speeds, curv)
    return min(lat_limit / (speed * speed), curv[-1])


def max_curvature(speed: np.ndarray) -> np.ndarray:
    """Path curvature at full lock for each speed (1/m)."""
    speed = np.atleast_1d(np.asarray(speed, dtype=np.float64))
    return np.array([_max_curvature_scalar(v, _CURV_SPEEDS, _CURV_MAX, _LAT_ACCEL_LIMIT) for v in speed])


@njit(cache=True)
def _step(x, y, heading, speed, action, dt, speeds, curv, lat_limit, engine, brake_decel, roll, drag, vmax):
    n = x.shape[0]
    nx = np.empty(n)
    ny = np.empty(n)
    nh = np.empty(n)
    nv = np.empty(n)
    steer_frac = np.empty(n)
    for i in range(n):
        v = speed[i]
        pedal = action[i, 1]
        throttle = max(pedal, 0.0)
        brake = max(-pedal, 0.0)
        resist = roll + drag * v * v if v > 0 else 0.0
        accel = (engine * throttle if v < vmax else 0.0) - brake_decel * brake - resist
        v1 = min(max(v + accel * dt, 0.0), vmax)
        vm = 0.5 * (v + v1)
        k = action[i, 0] * _max_curvature_scalar(vm, speeds, curv, lat_limit)
        hm = heading[i] + 0.5 * vm * k * dt
        nx[i] = x[i] + vm * math.cos(hm) * dt
        ny[i] = y[i] + vm * math.sin(hm) * dt
        h1 = heading[i] + vm * k * dt
        nh[i] = (h1 + math.pi) % (2 * math.pi) - math.pi
        nv[i] = v1
        steer_frac[i] = k / curv[0]
    return nx, ny, nh, nv, steer_frac


def step_vehicles(x, y, heading, speed, action, dt: float = DT):
    """Advance the poses by one step; `action` is [N, 2] in [-1, 1] (steer, throttle/brake).

    Returns new (x, y, heading, speed, steer_fraction), where steer_fraction is the curvature used
    as a fraction of the curvature at full lock at rest (the "current steering" observation).
    Speed is never negative: there is no reverse. Midpoint integration over the 0.1 s step.
    """
    return _step(np.asarray(x, np.float64), np.asarray(y, np.float64), np.asarray(heading, np.float64),
                 np.asarray(speed, np.float64), np.asarray(action, np.float64), dt, _CURV_SPEEDS, _CURV_MAX,
                 _LAT_ACCEL_LIMIT, ENGINE_ACCEL, BRAKE_DECEL, ROLL_DECEL, DRAG_COEF, MAX_SPEED)
