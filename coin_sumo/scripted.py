"""A rule-based reference driver: pure pursuit along the route plus gap keeping.

It acts only from what the env exposes to any caller: the route preview
(`env.route_points_ahead`, points of the agent's route ahead of it in its own frame) and the
observation (speed, lidar). It proves the scenarios are drivable (with one agent it reaches the
end of every route) and gives a non-learning reference row for the tables.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from coin_sumo.env.env import N_BEAMS
from coin_sumo.env.vehicle import MAX_SPEED, max_curvature


@dataclass
class ScriptedConfig:
    """Settings of the scripted driver."""

    cruise_speed: float = 30 / 3.6  #: cruise speed on open road (m/s)
    lateral_accel: float = 2.0  #: lateral acceleration allowed in bends (m/s^2)
    lookahead_base: float = 3.0  #: pure-pursuit lookahead at standstill: lookahead = base + gain * speed (m)
    lookahead_gain: float = 0.6  #: pure-pursuit lookahead per m/s of speed (s)
    gap_cone_deg: float = 15.0  #: lidar half-angle of the cone searched for a leader (deg)
    standstill_distance: float = 6.0  #: lidar distance (centre to obstacle) at which the driver wants to stand still (m)
    time_gap: float = 1.2  #: time gap kept to the leader (s)
    speed_gain: float = 0.6  #: proportional gain from speed error (m/s) to pedal


class ScriptedDriver:
    """Acts for every alive agent of a CoinDrivingEnv: `actions = driver.act(env, obs)`."""

    PREVIEW = np.arange(2.0, 30.0, 2.0)
    SPEEDS = np.arange(1.0, 23.0, 0.5)  # candidate speeds (m/s) for the full-lock check

    def __init__(self, config: ScriptedConfig | None = None):
        self.config = config or ScriptedConfig()
        k = int(round(self.config.gap_cone_deg / 5))
        self.cone = np.r_[np.arange(0, k + 1), np.arange(N_BEAMS - k, N_BEAMS)]

    def act(self, env, observations: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        agents = list(env.agents)
        if not agents:
            return {}
        cfg = self.config
        obs = np.stack([observations[a] for a in agents])
        speed = (obs[:, 3] * (MAX_SPEED * 3.6 + 1) - 1) / 3.6
        speed = np.maximum(speed, 0.0)
        lookahead = cfg.lookahead_base + cfg.lookahead_gain * speed
        preview = env.route_points_ahead(agents, self.PREVIEW)  # [n, k, 2] ego frame
        # pure pursuit towards the route point at the lookahead distance
        n = len(agents)
        rows = np.arange(n)
        pos = np.interp(lookahead, self.PREVIEW, np.arange(len(self.PREVIEW)))
        lo = np.floor(pos).astype(int)
        hi = np.minimum(lo + 1, len(self.PREVIEW) - 1)
        f = (pos - lo)[:, None]
        target = preview[rows, lo] * (1 - f) + preview[rows, hi] * f
        dist2 = np.maximum((target ** 2).sum(axis=1), 1e-6)
        curvature = 2.0 * target[:, 1] / dist2
        steer = np.clip(curvature / max_curvature(speed), -1.0, 1.0)

        # speed: the fastest speed at which both the grip and full lock still make the bends ahead
        heading = np.unwrap(np.arctan2(np.diff(preview[:, :, 1], axis=1), np.diff(preview[:, :, 0], axis=1)), axis=1)
        bend = np.abs(np.diff(heading, axis=1)) / np.diff(self.PREVIEW)[1:]
        bend_max = bend.max(axis=1)
        v_bend = np.sqrt(cfg.lateral_accel / np.maximum(bend_max, 1e-3))
        lock_ok = max_curvature(self.SPEEDS)[None, :] >= 1.3 * bend_max[:, None]  # [n, speeds]
        v_lock = np.where(lock_ok.any(axis=1), self.SPEEDS[np.argmin(lock_ok, axis=1) - 1], self.SPEEDS[0])
        v_lock = np.where(lock_ok.all(axis=1), self.SPEEDS[-1], v_lock)
        v_bend = np.maximum(np.minimum(v_bend, v_lock), self.SPEEDS[0])
        gap = obs[:, 19:][:, self.cone].min(axis=1) * 40.0
        v_gap = np.maximum(0.0, (gap - cfg.standstill_distance) / cfg.time_gap)
        v_target = np.minimum.reduce([np.full(len(agents), cfg.cruise_speed), v_bend, v_gap])
        pedal = np.clip(cfg.speed_gain * (v_target - speed), -1.0, 1.0)
        pedal = np.where(v_target < 0.1, -1.0, pedal)
        actions = np.stack([steer, pedal], axis=1).astype(np.float32)
        return dict(zip(agents, actions))
