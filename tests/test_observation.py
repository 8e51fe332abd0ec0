"""Each observation feature and the state's 10 floats on constructed poses, against values worked out by hand
from the road's geometry (MetaDrive's LidarStateObservation layout, as docs/env.md describes it).

The straight road: one way along +x from x = 0 to 100 m, two 3.5 m lanes; lane 0 (the right one) has its
centre at y = -5.25, lane 1 at y = -1.75; the road's left edge is y = 0, its right edge y = -7.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from coin_sumo.env.kernels import OBS_INDEX
from coin_sumo.env.vehicle import WHEELBASE

KMH_MAX = 80.0
LEFT_EDGE, RIGHT_EDGE, LANE0_Y, LANE_W = 0.0, -7.0, -5.25, 3.5
K_REST = math.tan(math.radians(40.0)) / WHEELBASE  # path curvature at full lock at rest (1/m)
OUT_W_IN, OUT_N, OUT_E, OUT_S = 6, 0, 1, 2  # intersection: W_in spawn lanes 6 (outer) / 7 (inner); exits N, E, S


def nav(v_world: np.ndarray, h: float) -> tuple[float, float]:
    """Forward and lateral offset of a world vector in the ego frame, capped at 50 m, scaled (x/50 + 1)/2."""
    n = float(np.hypot(*v_world))
    v = v_world * (50.0 / n if n > 50.0 else 1.0)
    fwd = v[0] * math.cos(h) + v[1] * math.sin(h)
    lat = -v[0] * math.sin(h) + v[1] * math.cos(h)
    return (fwd / 50 + 1) / 2, (lat / 50 + 1) / 2


@pytest.fixture
def straight(make):
    env = make("straight", num_agents=1, allow_respawn=False)
    env.reset(seed=0, options={"spawns": [(0, 0, None)]})
    return env, env.agents[0]


def step_from(env, a, x, y, h, v, action):
    """Place the agent, take one step with `action`; the pose before and after, the obs and the state."""
    env.place_agent(a, x, y, h, v)
    obs, _, _, _, infos = env.step({a: np.asarray(action, float)})
    i = env.slot_of[a]
    return (x, y, h), (float(env.x[i]), float(env.y[i]), float(env.h[i]), float(env.v[i])), obs[a], infos[a]["state"]


@pytest.mark.parametrize("dy, h, action", [(0.0, 0.0, (0.0, 0.0)), (0.8, 0.3, (0.3, -0.4)),
                                           (-0.6, 0.15, (-0.6, 0.7))])
def test_ego_features_on_a_constructed_pose(straight, dy, h, action):
    env, a = straight
    (x0, y0, h0), (x, y, h1, v), o, _ = step_from(env, a, 40.0, LANE0_Y + dy, h, 10.0, action)
    assert o[0] == pytest.approx((LEFT_EDGE - y) / 18, abs=1e-5)  # distance to the left road edge / 18 m
    assert o[1] == pytest.approx((y - RIGHT_EDGE) / 18, abs=1e-5)  # to the right edge
    assert o[2] == pytest.approx(0.5 + math.sin(h1) / 2, abs=1e-5)  # heading against the lane (0.5 = aligned)
    assert o[3] == pytest.approx((v * 3.6 + 1) / (KMH_MAX + 1), abs=1e-5)
    dist = math.hypot(x - x0, y - y0)
    frac = (h1 - h0) / dist / K_REST  # the path's curvature this step, as a fraction of full lock at rest
    assert o[4] == pytest.approx((frac + 1) / 2, abs=1e-4)
    assert abs(frac) <= abs(action[0]) + 1e-9  # never more than the steering asked for
    np.testing.assert_allclose(o[5:7], (np.asarray(action) + 1) / 2, atol=1e-6)  # the action just applied
    assert o[7] == pytest.approx(min(abs(h1 - h0) / 0.1 / 10.0, 1.0), abs=1e-5)  # yaw rate, rad/s over 10 rad/s
    lat = y - LANE0_Y  # offset from the lane centre, left positive, scaled over a 4.5 m lane
    assert o[OBS_INDEX["lateral"]] == pytest.approx((lat * 2 / 4.5 + 1) / 2, abs=1e-5)
    assert np.all((o >= 0) & (o <= 1))


@pytest.mark.parametrize("dy, lat_in_lane", [(1.6, 1.6), (1.9, 1.9 - LANE_W), (LANE_W + 0.4, 0.4), (-0.5, -0.5)])
def test_lateral_offset_is_measured_from_the_lane_the_car_is_in(straight, dy, lat_in_lane):
    """MetaDrive's feature 8 (``ego.lane``): past the lane line into lane 1 the offset is from lane 1's centre
    (1.9 m left of lane 0's centre is 1.6 m right of lane 1's); the edge distances stay the road's."""
    env, a = straight
    _, (x, y, h, v), o, _ = step_from(env, a, 40.0, LANE0_Y + dy, 0.0, 0.0, (0.0, 0.0))
    assert y == pytest.approx(LANE0_Y + dy)
    assert o[OBS_INDEX["lateral"]] == pytest.approx((lat_in_lane * 2 / 4.5 + 1) / 2, abs=1e-5)
    assert o[0] == pytest.approx((LEFT_EDGE - y) / 18, abs=1e-5) and o[1] == pytest.approx((y - RIGHT_EDGE) / 18, abs=1e-5)


def test_yaw_rate_at_full_lock_and_speed_at_the_80_kmh_cap(straight):
    env, a = straight
    _, (x, y, h, v), o, _ = step_from(env, a, 20.0, LANE0_Y, 0.0, 80 / 3.6, (1.0, 1.0))
    assert v == pytest.approx(80 / 3.6, abs=0.05) and o[3] == pytest.approx((v * 3.6 + 1) / 81, abs=1e-5)  # the cap
    assert 0 < o[7] < 1  # full lock at speed: a finite yaw rate, below the 10 rad/s scale
    assert o[7] == pytest.approx(abs(h) / 0.1 / 10, abs=1e-5)


@pytest.mark.parametrize("x", [80.0, 40.0, 10.0])
def test_navigation_floats_on_the_straight_road(straight, x):
    """Both checkpoints are the route's end (one segment): forward/lateral offsets (capped at 50 m); no bend."""
    env, a = straight
    _, (px, py, h, v), o, st = step_from(env, a, x, LANE0_Y + 0.5, 0.1, 0.0, (0.0, 0.0))
    end = np.array([100.0, LANE0_Y])
    fwd, lat = nav(end - (px, py), h)
    for col in (9, 14):
        assert o[col] == pytest.approx(fwd, abs=1e-5) and o[col + 1] == pytest.approx(lat, abs=1e-5)
        np.testing.assert_allclose(o[col + 2:col + 5], [0.0, 0.5, 0.5], atol=1e-6)  # radius 0, no direction/angle
    if x == 80.0:  # 20 m ahead, 0.5 m to the right: not capped
        assert o[9] == pytest.approx((20 * math.cos(0.1) - 0.5 * math.sin(0.1)) / 50 / 2 + 0.5, abs=1e-5)
    else:  # capped at 50 m: the forward offset is at most 1
        assert o[9] > 0.99


def test_state_is_pose_velocity_and_unclipped_checkpoint_vectors(straight):
    env, a = straight
    _, (x, y, h, v), _, st = step_from(env, a, 10.0, LANE0_Y + 0.3, 0.2, 12.0, (0.2, 0.5))
    assert st.dtype == np.float32 and st.shape == (10,)
    np.testing.assert_allclose(st[:6], [x, y, math.cos(h), math.sin(h), v * math.cos(h), v * math.sin(h)],
                               atol=1e-4)
    np.testing.assert_allclose(st[6:], [100 - x, LANE0_Y - y] * 2, atol=1e-4)  # world frame, m, not capped
    assert st[6] > 50  # (the observation caps it; the state does not)
    sumo = env.sim.poses([a])[0]  # SUMO holds the same pose (front bumper 2.255 m ahead of the centre)
    assert sumo[0] == pytest.approx(x + 4.51 / 2 * math.cos(h), abs=1e-3)


@pytest.mark.parametrize("lane, exit_k, direction", [(7, OUT_N, 1.0), (OUT_W_IN, OUT_S, 0.0), (OUT_W_IN, OUT_E, 0.5)])
def test_next_checkpoint_is_the_junction_with_its_bend(make, lane, exit_k, direction):
    """Approaching the intersection from the west: checkpoint 1 is the end of the inbound lane (straight),
    checkpoint 2 the end of the passage through the junction: a left turn (direction 1), a right turn (0),
    or straight through (0.5, no bend); the state holds both as world-frame vectors."""
    env = make("intersection", num_agents=1, allow_respawn=False)
    route = env.geo.spawn_lanes[lane].routes[exit_k]
    obs, infos = env.reset(seed=0, options={"spawns": [(lane, 5, route)]})
    a = env.agents[0]
    o, st = obs[a], infos[a]["state"]
    i = env.slot_of[a]
    x, y = float(env.x[i]), float(env.y[i])
    assert env.h[i] == pytest.approx(0.0)  # heading east
    lane_y = y
    np.testing.assert_allclose(st[6:8], [-15.25 - x, 0.0], atol=1e-4)  # the W_in lane ends 15.25 m west of centre
    np.testing.assert_allclose(o[11:14], [0.0, 0.5, 0.5], atol=1e-6)  # the inbound lane is straight
    assert o[17] == pytest.approx(direction)
    exit_xy = {OUT_N: (1.75, 15.25), OUT_S: (-5.25, -15.25), OUT_E: (15.25, lane_y)}[exit_k]
    np.testing.assert_allclose(st[8:10], np.subtract(exit_xy, (x, y)), atol=1e-3)
    fwd, lat = nav(np.subtract(exit_xy, (x, y)), 0.0)
    assert o[14] == pytest.approx(fwd, abs=1e-5) and o[15] == pytest.approx(lat, abs=1e-5)
    if direction == 0.5:
        assert o[16] == 0.0 and o[18] == 0.5
    else:
        assert 0.05 < o[16] < 1.0  # a bend radius, over 67 m
        assert o[18] > 0.5  # a bend angle


@pytest.mark.parametrize("lane, exit_k, start, end", [(7, OUT_N, (-15.25, -1.75), (1.75, 15.25)),
                                                     (OUT_W_IN, OUT_S, (-15.25, -5.25), (-5.25, -15.25))])
def test_a_quarter_turn_reads_90_degrees_on_the_radius_of_its_arc(make, lane, exit_k, start, end):
    """The junction's bend is measured between the lanes it joins: 90 deg (MetaDrive: (deg / 135 + 1) / 2), on
    the radius of the quarter circle from the inbound lane's end to the outbound lane's start (17 m left, 10 m
    right), to within SUMO's own shaping of the internal lane."""
    env = make("intersection", num_agents=1, allow_respawn=False)
    obs, _ = env.reset(seed=0, options={"spawns": [(lane, 5, env.geo.spawn_lanes[lane].routes[exit_k])]})
    o = obs[env.agents[0]]
    assert o[18] == pytest.approx((90 / 135 + 1) / 2, abs=1e-3)
    r_arc = abs(end[0] - start[0])  # a quarter circle tangent to both lanes: |dx| = |dy| = r
    assert abs(end[1] - start[1]) == r_arc
    assert o[16] * (60 + 2 * 3.5) == pytest.approx(r_arc, rel=0.05)  # radius / (60 + lane_num x lane_width)


@pytest.mark.lint
def test_obs_fields_table_covers_the_observation_and_matches_the_docs():
    """``kernels.OBS_FIELDS`` spans the 91 floats in order, and docs/design.md section 4.3 lists each field at its index."""
    from pathlib import Path

    from coin_sumo.env.kernels import OBS_FIELDS

    assert OBS_FIELDS[0].start == 0 and OBS_FIELDS[-1].stop == 91
    assert all(a.stop == b.start for a, b in zip(OBS_FIELDS, OBS_FIELDS[1:]))
    doc = (Path(__file__).parents[1] / "docs" / "design.md").read_text()
    section = doc[doc.index("### 4.3"):doc.index("### 4.4")]
    rows = {line.split("|")[1].strip(): line for line in section.splitlines() if line.startswith("| ") and "|" in line[2:]}
    for f in OBS_FIELDS:
        first = str(f.start) if f.stop - f.start == 1 else next(k for k in rows if k.replace(",", "-").split("-")[0].strip() == str(f.start))
        assert first in rows, f
        if f.stop - f.start == 1:
            assert f.scaling.split(",")[0].replace("*", "x") in rows[first], (f, rows[first])

