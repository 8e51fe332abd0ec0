"""Compiled per-step kernels: route projection, outcomes (oriented-box collisions, off-road, arrival),
observations with the lidar, free-box tests for respawn places, and route points ahead of an agent.

These are the env's hot spots (docs/design.md section 9). Each kernel loops over agents inside
numba, so the Python side calls each once a step (`assess` after the move, `observe` for the returned
observations and states), with the flat arrays grouped into named tuples:
:class:`Vehicles` (every slot's pose and controls), :class:`RouteGeometry` (the scenario's routes and
raster) and :class:`ObsConstants` (the observation's scales), so a call reads
``observe(idx, vehicles, geometry, constants)``. The compiled bodies (``_observe``, ``_assess``) take the
arrays flat: numba dispatches plain array arguments faster than named tuples of them (measured: a
named tuple cost about 8 us more per call, over a quarter of ``observe``'s time).

The lidar tests each nearby box only against the beams inside its bounding circle's angular span
before the exact ray-vs-box (slab) test, so a pair costs a handful of beams rather than 72.
"""
from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

TWO_PI = 2.0 * math.pi


class ObsField(NamedTuple):
    """One feature of the 91-float observation: where it sits, what it measures, how it is scaled to [0, 1]."""

    name: str
    start: int  #: first index
    stop: int  #: one past the last index
    unit: str  #: unit before scaling
    scaling: str  #: how the value is mapped into [0, 1]
    meaning: str


#: the observation's layout (MetaDrive's LidarStateObservation, docs/design.md section 4.3): ``observe`` writes
#: through the index constants below, the docs' table and tests/test_observation.py read this table
OBS_FIELDS: tuple[ObsField, ...] = (
    ObsField("left_edge", 0, 1, "m", "/ 18, clipped", "distance from the vehicle centre to the road's left edge"),
    ObsField("right_edge", 1, 2, "m", "/ 18, clipped", "distance to the road's right edge"),
    ObsField("heading", 2, 3, "-", "/ 2 + 0.5", "sin(heading - route tangent); 0.5 = aligned"),
    ObsField("speed", 3, 4, "km/h", "(v + 1) / (80 + 1)", "speed"),
    ObsField("steering", 4, 5, "fraction of full lock", "(x + 1) / 2", "current steering"),
    ObsField("last_steer", 5, 6, "[-1, 1]", "(a + 1) / 2", "steering action just applied"),
    ObsField("last_throttle", 6, 7, "[-1, 1]", "(a + 1) / 2", "throttle/brake action just applied"),
    ObsField("yaw_rate", 7, 8, "rad/s", "/ 10, clipped", "abs(heading change) / 0.1 s"),
    ObsField("lateral", 8, 9, "m", "(x * 2 / 4.5 + 1) / 2, clipped",
             "lateral offset from the centre of the lane the car is in (left positive)"),
    ObsField("checkpoint1", 9, 14, "m, deg", "offsets (x / 50 + 1) / 2 (vector capped at 50 m); radius / 67; "
             "direction (d + 1) / 2; angle (x / 135 + 1) / 2",
             "end of the current route segment: forward, lateral offset, bend radius, direction, angle"),
    ObsField("checkpoint2", 14, 19, "m, deg", "as checkpoint1", "the same five for the end of the next segment"),
    ObsField("lidar", 19, 91, "m", "hit distance / 40; 1 = nothing hit",
             "72 beams every 5 deg clockwise from the heading, range 40 m, vehicles only"),
)
OBS_INDEX: dict[str, int] = {f.name: f.start for f in OBS_FIELDS}
# the kernel's indices, read from the table (numba compiles module-level ints in as constants)
O_LEFT_EDGE, O_RIGHT_EDGE, O_HEADING, O_SPEED = (OBS_INDEX[k] for k in ("left_edge", "right_edge", "heading", "speed"))
O_STEERING, O_LAST_STEER, O_LAST_THROTTLE, O_YAW_RATE, O_LATERAL = (
    OBS_INDEX[k] for k in ("steering", "last_steer", "last_throttle", "yaw_rate", "lateral"))
O_CHECKPOINT1, O_CHECKPOINT2, O_LIDAR = (OBS_INDEX[k] for k in ("checkpoint1", "checkpoint2", "lidar"))


class Vehicles(NamedTuple):
    """Every vehicle slot of the scene as flat arrays indexed by slot (the env's own arrays, not copies)."""

    x: np.ndarray  #: [V] centre x (m)
    y: np.ndarray  #: [V] centre y (m)
    h: np.ndarray  #: [V] heading (rad)
    v: np.ndarray  #: [V] speed (m/s)
    prev_h: np.ndarray  #: [V] heading before this step's move
    steer: np.ndarray  #: [V] current steering, fraction of full lock
    last_action: np.ndarray  #: [V, 2] the action just applied
    route: np.ndarray  #: [V] route index
    hint: np.ndarray  #: [V] the route vertex the last projection found (where the next one starts)
    present: np.ndarray  #: [V] bool: a box the lidar sees / a collision counts with
    hl: np.ndarray  #: [V] half length (m)
    hw: np.ndarray  #: [V] half width (m)


class RouteGeometry(NamedTuple):
    """The scenario's packed route polylines, segments and drivable raster (``sim.geometry.Geometry``'s arrays)."""

    pts: np.ndarray  #: [P, 2] route vertices
    cum: np.ndarray  #: [P] arc length from the route's start
    route_start: np.ndarray  #: [R] first vertex of each route
    route_end: np.ndarray  #: [R] last vertex (inclusive)
    route_length: np.ndarray  #: [R] length (m)
    d_left: np.ndarray  #: [P] reference line to the left road edge (m)
    d_right: np.ndarray  #: [P] reference line to the right road edge (m)
    seg_of_vertex: np.ndarray  #: [P] segment (within its route) of the piece starting at the vertex
    nseg: np.ndarray  #: [R] segments per route
    seg_bits: np.ndarray  #: [R, S] region bits of each segment
    seg_end_xy: np.ndarray  #: [R, S, 2] segment ends (the checkpoints)
    seg_bend: np.ndarray  #: [R, S, 3] radius, direction, angle of each segment
    raster: np.ndarray  #: [H, W] region bits of the drivable raster
    ox: float  #: world x of raster cell (0, 0)'s lower-left corner
    oy: float  #: world y of it
    cell: float  #: raster cell size (m)
    lane_width: float  #: lane width (m)


def route_geometry(geo) -> RouteGeometry:
    """The kernels' view of a ``sim.geometry.Geometry``."""
    return RouteGeometry(geo.pts, geo.cum, geo.route_start, geo.route_end, geo.route_length, geo.d_left, geo.d_right,
                         geo.seg_of_vertex, geo.nseg, geo.seg_bits, geo.seg_end_xy, geo.seg_bend, geo.raster,
                         geo.origin[0], geo.origin[1], geo.cell, geo.lane_width)


class ObsConstants(NamedTuple):
    """The observation's scales and the lidar's settings (docs/design.md section 4.3)."""

    max_speed: float  #: m/s, the speed feature's full scale
    dt: float  #: step length (s), for the yaw rate
    edge_norm: float  #: m, the road-edge distances' scale
    navi_dist: float  #: m, the checkpoint vectors' cap and scale
    bend_norm: float  #: m, the bend radius' scale
    n_beams: int  #: lidar beams
    lidar_range: float  #: m


@njit(cache=True)
def project_on_routes(px, py, route, hint, pts, cum, route_start, route_end, back, fwd):
    """Project points on their routes' polylines, searching near the previous vertex `hint`.

    Returns arc length s, signed lateral offset (left positive), the vertex index of the piece and
    the piece's unit tangent. The windowed search keeps U-turns and full circles from jumping to a
    far part of the route that passes nearby.
    """
    n = px.shape[0]
    s = np.empty(n)
    lat = np.empty(n)
    vidx = np.empty(n, np.int64)
    tx = np.empty(n)
    ty = np.empty(n)
    for i in range(n):
        r = route[i]
        a = max(route_start[r], hint[i] - back)
        b = min(route_end[r] - 1, hint[i] + fwd)
        best = 1e300
        bk = a
        bt = 0.0
        for k in range(a, b + 1):
            x0 = pts[k, 0]
            y0 = pts[k, 1]
            dx = pts[k + 1, 0] - x0
            dy = pts[k + 1, 1] - y0
            l2 = dx * dx + dy * dy
            t = 0.0
            if l2 > 1e-12:
                t = ((px[i] - x0) * dx + (py[i] - y0) * dy) / l2
                t = min(max(t, 0.0), 1.0)
            qx = x0 + t * dx - px[i]
            qy = y0 + t * dy - py[i]
            d2 = qx * qx + qy * qy
            if d2 < best - 1e-12:
                best = d2
                bk = k
                bt = t
        dx = pts[bk + 1, 0] - pts[bk, 0]
        dy = pts[bk + 1, 1] - pts[bk, 1]
        ln = math.sqrt(dx * dx + dy * dy)
        if ln < 1e-9:
            ln = 1e-9
        ux = dx / ln
        uy = dy / ln
        s[i] = cum[bk] + bt * (cum[bk + 1] - cum[bk])
        qx = pts[bk, 0] + bt * dx
        qy = pts[bk, 1] + bt * dy
        lat[i] = ux * (py[i] - qy) - uy * (px[i] - qx)
        vidx[i] = bk
        tx[i] = ux
        ty[i] = uy
    return s, lat, vidx, tx, ty


@njit(cache=True)
def _ray_box(ox, oy, dx, dy, hl, hw):
    """Entry distance of a ray (in the box frame, unit direction) into the box, or -1 if it misses."""
    tmin = -1e300
    tmax = 1e300
    if abs(dx) < 1e-12:
        if ox < -hl or ox > hl:
            return -1.0
    else:
        t1 = (-hl - ox) / dx
        t2 = (hl - ox) / dx
        if t1 > t2:
            t1, t2 = t2, t1
        tmin = max(tmin, t1)
        tmax = min(tmax, t2)
    if abs(dy) < 1e-12:
        if oy < -hw or oy > hw:
            return -1.0
    else:
        t1 = (-hw - oy) / dy
        t2 = (hw - oy) / dy
        if t1 > t2:
            t1, t2 = t2, t1
        tmin = max(tmin, t1)
        tmax = min(tmax, t2)
    if tmax < max(tmin, 0.0):
        return -1.0
    return max(tmin, 0.0)


@njit(cache=True)
def lidar(egos, x, y, h, hl, hw, present, n_beams, max_range):
    """[len(egos), n_beams] hit distance / max_range (1 = nothing hit); beams clockwise from heading.

    Hits other vehicles only (present agents and wrecks), as MetaDrive's MARL lidar. Each nearby box
    is culled to the beams inside its bounding circle's angular span before the exact slab test.
    """
    out = np.ones((egos.shape[0], n_beams))
    dth = TWO_PI / n_beams
    n = x.shape[0]
    cos_h = np.cos(h)
    sin_h = np.sin(h)
    beam_c = np.cos(-np.arange(n_beams) * dth)
    beam_s = np.sin(-np.arange(n_beams) * dth)
    for row in range(egos.shape[0]):
        e = egos[row]
        ex = x[e]
        ey = y[e]
        eh = h[e]
        ce = cos_h[e]
        se = sin_h[e]
        for j in range(n):
            if j == e or not present[j]:
                continue
            dx = x[j] - ex
            dy = y[j] - ey
            diag = math.sqrt(hl[j] * hl[j] + hw[j] * hw[j])
            dist = math.sqrt(dx * dx + dy * dy)
            if dist - diag > max_range:
                continue
            cj = cos_h[j]
            sj = sin_h[j]
            # the ego in box j's frame
            ox = -(dx * cj + dy * sj)
            oy = -(-dx * sj + dy * cj)
            if dist <= diag:
                m0 = 0
                m1 = n_beams - 1
            else:
                phi_c = math.atan2(dy, dx)
                half = math.asin(diag / dist)
                # beam k points at eh - k*dth; keep those within phi_c +- half
                m0 = int(math.ceil((eh - phi_c - half) / dth))
                m1 = int(math.floor((eh - phi_c + half) / dth))
            for m in range(m0, m1 + 1):
                k = ((m % n_beams) + n_beams) % n_beams
                # beam direction: heading rotated by -k*dth, then into box j's frame
                wdx = ce * beam_c[k] - se * beam_s[k]
                wdy = se * beam_c[k] + ce * beam_s[k]
                bdx = wdx * cj + wdy * sj
                bdy = -wdx * sj + wdy * cj
                t = _ray_box(ox, oy, bdx, bdy, hl[j], hw[j])
                if t >= 0.0:
                    v = t / max_range
                    if v < out[row, k]:
                        out[row, k] = v
    return out


@njit(cache=True)
def _sat_overlap(xi, yi, hi_, hli, hwi, xj, yj, hj, hlj, hwj):
    ci = math.cos(hi_)
    si = math.sin(hi_)
    cj = math.cos(hj)
    sj = math.sin(hj)
    dx = xj - xi
    dy = yj - yi
    axes = ((ci, si), (-si, ci), (cj, sj), (-sj, cj))
    for ax, ay in axes:
        ri = hli * abs(ci * ax + si * ay) + hwi * abs(-si * ax + ci * ay)
        rj = hlj * abs(cj * ax + sj * ay) + hwj * abs(-sj * ax + cj * ay)
        if abs(dx * ax + dy * ay) > ri + rj:
            return False
    return True


@njit(cache=True)
def box_collisions(x, y, h, hl, hw, present):
    """Per vehicle: does its oriented box overlap any other present vehicle's (separating axes)?"""
    n = x.shape[0]
    hit = np.zeros(n, np.bool_)
    for i in range(n):
        if not present[i]:
            continue
        di = hl[i] * hl[i] + hw[i] * hw[i]
        for j in range(i + 1, n):
            if not present[j]:
                continue
            dx = x[j] - x[i]
            dy = y[j] - y[i]
            r = math.sqrt(di) + math.sqrt(hl[j] * hl[j] + hw[j] * hw[j])
            if dx * dx + dy * dy > r * r:
                continue
            if _sat_overlap(x[i], y[i], h[i], hl[i], hw[i], x[j], y[j], h[j], hl[j], hw[j]):
                hit[i] = True
                hit[j] = True
    return hit


@njit(cache=True)
def box_free(bx, by, bh, bhl, bhw, x, y, h, hl, hw, present):
    """Is the box (centre, heading, half sizes) clear of every present vehicle?"""
    for j in range(x.shape[0]):
        if present[j] and _sat_overlap(bx, by, bh, bhl, bhw, x[j], y[j], h[j], hl[j], hw[j]):
            return False
    return True


@njit(cache=True)
def off_road(x, y, h, hl, hw, route, vidx, seg_of_vertex, seg_bits, nseg, raster, ox, oy, cell):
    """Per agent: is any footprint corner outside the drivable area of its direction of travel?

    A corner is on the road when its raster cell shares a region bit with the route segments
    around the agent (the previous, current and next one).
    """
    n = x.shape[0]
    out = np.zeros(n, np.bool_)
    hgt, wid = raster.shape
    for i in range(n):
        r = route[i]
        sg = seg_of_vertex[vidx[i]]
        allowed = seg_bits[r, sg] | seg_bits[r, max(sg - 1, 0)] | seg_bits[r, min(sg + 1, nseg[r] - 1)]
        c = math.cos(h[i])
        s = math.sin(h[i])
        for corner in range(4):
            a = 1.0 if corner < 2 else -1.0
            b = 1.0 if corner % 2 == 0 else -1.0
            px = x[i] + a * hl[i] * c - b * hw[i] * s
            py = y[i] + a * hl[i] * s + b * hw[i] * c
            cx = int(math.floor((px - ox) / cell))
            cy = int(math.floor((py - oy) / cell))
            if cx < 0 or cy < 0 or cx >= wid or cy >= hgt or (raster[cy, cx] & allowed) == 0:
                out[i] = True
    return out


@njit(cache=True)
def _observe(idx, x, y, h, v, prev_h, steer, last_action, route, hint, present, hl, hw,
            pts, cum, route_start, route_end, d_left, d_right, seg_of_vertex, nseg, seg_end_xy, seg_bend,
            max_speed, dt, edge_norm, navi_dist, bend_norm, n_beams, lidar_range, lane_width):
    """:func:`observe`'s compiled body, on the flat arrays (numba dispatches plain array arguments fastest).

    Feature 8 is the lateral offset from the centre of the lane the car is in (MetaDrive's ``ego.lane``):
    the lanes beside the route's lane are counted from the edge distances (``lane_width`` each), and the
    car's lane is the nearest of them."""
    n = idx.shape[0]
    obs = np.zeros((n, O_LIDAR + n_beams), np.float32)
    state = np.zeros((n, 10), np.float32)
    if n == 0:
        return obs, state
    px = x[idx]
    py = y[idx]
    s, lat, vidx, tx, ty = project_on_routes(px, py, route[idx], hint[idx], pts, cum, route_start, route_end, 3, 30)
    kmh_max = max_speed * 3.6
    for row in range(n):
        i = idx[row]
        k = vidx[row]
        seglen = max(cum[k + 1] - cum[k], 1e-9)
        f = min(max((s[row] - cum[k]) / seglen, 0.0), 1.0)
        dl = d_left[k] * (1 - f) + d_left[k + 1] * f
        dr = d_right[k] * (1 - f) + d_right[k + 1] * f
        ch = math.cos(h[i])
        sh = math.sin(h[i])
        obs[row, O_LEFT_EDGE] = min(max((dl - lat[row]) / edge_norm, 0.0), 1.0)
        obs[row, O_RIGHT_EDGE] = min(max((dr + lat[row]) / edge_norm, 0.0), 1.0)
        obs[row, O_HEADING] = min(max((ch * -ty[row] + sh * tx[row]) / 2 + 0.5, 0.0), 1.0)
        obs[row, O_SPEED] = min(max((v[i] * 3.6 + 1) / (kmh_max + 1), 0.0), 1.0)
        obs[row, O_STEERING] = min(max((steer[i] + 1) / 2, 0.0), 1.0)
        obs[row, O_LAST_STEER] = (last_action[i, 0] + 1) / 2
        obs[row, O_LAST_THROTTLE] = (last_action[i, 1] + 1) / 2
        dh = abs((h[i] - prev_h[i] + math.pi) % (2 * math.pi) - math.pi)
        obs[row, O_YAW_RATE] = min(dh / dt / 10.0, 1.0)
        lanes_left = math.floor(dl / lane_width)
        lanes_right = math.floor(dr / lane_width)
        in_lane = min(max(round(lat[row] / lane_width), -lanes_right), lanes_left)
        lat_lane = lat[row] - in_lane * lane_width
        obs[row, O_LATERAL] = min(max((lat_lane * 2 / 4.5 + 1) / 2, 0.0), 1.0)
        r = route[i]
        sg = seg_of_vertex[k]
        for c in range(2):
            sgc = min(sg + c, nseg[r] - 1)
            vx = seg_end_xy[r, sgc, 0] - x[i]
            vy = seg_end_xy[r, sgc, 1] - y[i]
            state[row, 6 + 2 * c] = vx
            state[row, 7 + 2 * c] = vy
            norm = math.sqrt(vx * vx + vy * vy)
            if norm > navi_dist:
                vx *= navi_dist / norm
                vy *= navi_dist / norm
            col = O_CHECKPOINT1 + (O_CHECKPOINT2 - O_CHECKPOINT1) * c
            obs[row, col] = ((vx * ch + vy * sh) / navi_dist + 1) / 2
            obs[row, col + 1] = ((-vx * sh + vy * ch) / navi_dist + 1) / 2
            obs[row, col + 2] = min(max(seg_bend[r, sgc, 0] / bend_norm, 0.0), 1.0)
            obs[row, col + 3] = (seg_bend[r, sgc, 1] + 1) / 2
            obs[row, col + 4] = min(max((seg_bend[r, sgc, 2] / 135 + 1) / 2, 0.0), 1.0)
        state[row, 0] = x[i]
        state[row, 1] = y[i]
        state[row, 2] = ch
        state[row, 3] = sh
        state[row, 4] = v[i] * ch
        state[row, 5] = v[i] * sh
    obs[:, O_LIDAR:] = lidar(idx, x, y, h, hl, hw, present, n_beams, lidar_range)
    return obs, state


def observe(idx: np.ndarray, vehicles: Vehicles, geometry: RouteGeometry, constants: ObsConstants
            ) -> tuple[np.ndarray, np.ndarray]:
    """[n, 91] observations and [n, 10] world-frame states of the vehicles in slots ``idx`` (docs/design.md
    sections 4.3-4.4) in one pass.

    Feature 8 is the lateral offset from the centre of the lane the car is in (MetaDrive's ``ego.lane``):
    the lanes beside the route's lane are counted from the edge distances (``lane_width`` each), and the
    car's lane is the nearest of them."""
    v, g, c = vehicles, geometry, constants
    return _observe(idx, v.x, v.y, v.h, v.v, v.prev_h, v.steer, v.last_action, v.route, v.hint, v.present, v.hl, v.hw,
                    g.pts, g.cum, g.route_start, g.route_end, g.d_left, g.d_right, g.seg_of_vertex, g.nseg,
                    g.seg_end_xy, g.seg_bend, c.max_speed, c.dt, c.edge_norm, c.navi_dist, c.bend_norm, c.n_beams,
                    c.lidar_range, g.lane_width)


@njit(cache=True)
def boxes_free(bx, by, bh, bhl, bhw, x, y, h, hl, hw, present):
    """For each box (centre, heading, half sizes): is it clear of every present vehicle?"""
    out = np.ones(bx.shape[0], np.bool_)
    for k in range(bx.shape[0]):
        out[k] = box_free(bx[k], by[k], bh[k], bhl, bhw, x, y, h, hl, hw, present)
    return out


@njit(cache=True)
def _assess(idx, x, y, h, hl, hw, present, route, hint, pts, cum, route_start, route_end, route_length,
           seg_of_vertex, seg_bits, nseg, raster, ox, oy, cell, success_distance):
    """:func:`assess`'s compiled body, on the flat arrays."""
    s, lat, vidx, tx, ty = project_on_routes(x[idx], y[idx], route[idx], hint[idx], pts, cum, route_start,
                                             route_end, 3, 30)
    hit = box_collisions(x, y, h, hl, hw, present)[idx]
    off = off_road(x[idx], y[idx], h[idx], hl[idx], hw[idx], route[idx], vidx, seg_of_vertex, seg_bits, nseg,
                   raster, ox, oy, cell)
    succ = np.zeros(idx.shape[0], np.bool_)
    for row in range(idx.shape[0]):
        succ[row] = (s[row] >= route_length[route[idx[row]]] - success_distance) and not off[row]
    return s, vidx, hit, off, succ


def assess(idx: np.ndarray, vehicles: Vehicles, geometry: RouteGeometry, success_distance: float
           ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """After the move: progress along the route, box collisions, off-road and arrival of the agents idx.

    Returns (s, vidx, hit, off, success); success requires being on the road.
    """
    v, g = vehicles, geometry
    return _assess(idx, v.x, v.y, v.h, v.hl, v.hw, v.present, v.route, v.hint, g.pts, g.cum, g.route_start,
                   g.route_end, g.route_length, g.seg_of_vertex, g.seg_bits, g.nseg, g.raster, g.ox, g.oy, g.cell,
                   success_distance)


@njit(cache=True)
def points_ahead(x, y, h, route, s, distances, pts, cum, route_start, route_end):
    """[n, k, 2] route points at arc length s + d (d in distances) in each vehicle's frame.

    Past the route's end the last piece is extended straight on. ``distances`` must be increasing: the
    walk along the route goes forward from one point to the next and never back.
    """
    n = x.shape[0]
    k = distances.shape[0]
    out = np.empty((n, k, 2))
    for i in range(n):
        r = route[i]
        a = route_start[r]
        b = route_end[r]
        c = math.cos(h[i])
        sn = math.sin(h[i])
        v = a
        for j in range(k):
            target = s[i] + distances[j]
            while v < b - 1 and cum[v + 1] < target:
                v += 1
            seg = max(cum[v + 1] - cum[v], 1e-9)
            f = (target - cum[v]) / seg
            if v < b - 1:
                f = min(max(f, 0.0), 1.0)
            px = pts[v, 0] + f * (pts[v + 1, 0] - pts[v, 0])
            py = pts[v, 1] + f * (pts[v + 1, 1] - pts[v, 1])
            dx = px - x[i]
            dy = py - y[i]
            out[i, j, 0] = dx * c + dy * sn
            out[i, j, 1] = -dx * sn + dy * c
    return out
