"""Scenario geometry read once from the `.net.xml` with sumolib.

Two things come out of it, both as flat numpy arrays so the env's kernels can use them without
Python loops:
- route polylines: the centre line of each route's reference lanes, internal (junction) lanes
  included, with cumulative arc length, the distance to the left and right road edge at each vertex,
  and the route's segments (one per normal edge and one per junction passage);
- the drivable area: a raster whose cells hold a bitmask of the regions (normal edges, junctions)
  that cover them. An agent's footprint corner is on the road when the cell's bits intersect the
  bits of the route segments around the agent, so the opposite carriageway (the centre line) and
  anything outside the road edge are off-road (docs/design.md section 4.6).
"""
from __future__ import annotations

import functools
import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from coin_sumo.scenarios import ScenarioSpec

RASTER_CELL = 0.1  # m
# adjacent lanes overlap by this much so no cell on a shared boundary is left out (m)
LANE_OVERLAP = 0.01
# raster origin offset so cell centres never fall exactly on lane boundaries (m)
ORIGIN_JITTER = 0.0123
SLOT_OFFSETS = (4.0, 12.0, 20.0, 28.0, 36.0, 44.0)  # m from the spawn lane's start (MetaDrive)
#: an internal lane shorter than this is a joint (a node that only joins two edges), not a junction passage
JOINT_LENGTH = 0.5  # m; netconvert gives a joint's internal lane 0.1 m
#: the farthest a footprint corner is from the vehicle's centre along the route (4.51 x 1.85 m: 2.44 m)
CORNER_REACH = 3.0
MAX_RASTER_CELLS = 100_000_000  # 400 MB of uint32: a 1 km x 1 km route area


class NetworkFileError(RuntimeError):
    """The network file is missing, unreadable, or lacks what the scenario needs."""


@dataclass
class SpawnLane:
    edge: str
    lane: int
    #: slot centre positions [6, 2] and headings [6] (radians, math convention)
    slot_xy: np.ndarray
    slot_heading: np.ndarray
    #: lateral unit normal (to the left) at each slot [6, 2]
    slot_normal: np.ndarray
    #: indices of the routes an agent spawned here may take
    routes: list[int]


@dataclass
class Geometry:
    scenario: str
    lane_width: float
    # packed route polylines
    pts: np.ndarray  # [P, 2] float64
    cum: np.ndarray  # [P] arc length from the route start
    d_left: np.ndarray  # [P] distance from the reference line to the left road edge
    d_right: np.ndarray  # [P]
    seg_of_vertex: np.ndarray  # [P] int32 segment index (within its route) of the piece starting here
    route_start: np.ndarray  # [R] int64 first vertex
    route_end: np.ndarray  # [R] int64 last vertex (inclusive)
    route_length: np.ndarray  # [R]
    route_edges: list[tuple[str, ...]]
    route_lanes: list[list[str]]  # lane ids (normal and internal) of the reference path
    # segments per route, padded to S
    nseg: np.ndarray  # [R]
    seg_bits: np.ndarray  # [R, S] uint32 region bits
    seg_end_s: np.ndarray  # [R, S]
    seg_end_xy: np.ndarray  # [R, S, 2]
    seg_bend: np.ndarray  # [R, S, 3] radius, direction (+1 left / -1 right / 0), angle (deg)
    # drivable raster
    raster: np.ndarray  # [H, W] uint32 region bits
    origin: np.ndarray  # [2] world xy of cell (0, 0)'s lower-left corner
    cell: float
    region_names: list[str]
    spawn_lanes: list[SpawnLane]
    # drawing
    lane_polygons: list[np.ndarray]
    junction_polygons: list[np.ndarray]
    bounds: tuple[float, float, float, float]


def _offset_polygon(shape: list[tuple[float, float]], width: float) -> np.ndarray:
    """Polygon of a lane: its centre polyline offset by +-width/2 along the vertex normals."""
    p = np.asarray(shape, dtype=np.float64)
    if len(p) < 2:
        raise NetworkFileError("a lane shape has fewer than 2 points")
    seg = np.diff(p, axis=0)
    seg /= np.maximum(np.linalg.norm(seg, axis=1, keepdims=True), 1e-9)
    tang = np.empty_like(p)
    tang[0], tang[-1] = seg[0], seg[-1]
    if len(p) > 2:
        mid = seg[:-1] + seg[1:]
        tang[1:-1] = mid / np.maximum(np.linalg.norm(mid, axis=1, keepdims=True), 1e-9)
    normal = np.stack([-tang[:, 1], tang[:, 0]], axis=1)
    # miter length so the offset edges stay parallel to the segments at bends
    if len(p) > 2:
        cosang = np.clip(np.einsum("ij,ij->i", seg[:-1], tang[1:-1]), 0.3, 1.0)
        scale = np.ones(len(p))
        scale[1:-1] = 1.0 / cosang
    else:
        scale = np.ones(len(p))
    off = normal * ((width / 2 + LANE_OVERLAP) * scale)[:, None]
    return np.concatenate([p + off, (p - off)[::-1]], axis=0)


def _disc(centre: tuple[float, float], radius: float, n: int = 24) -> np.ndarray:
    """A polygon of the disc around a joint: it covers the wedge that two lanes meeting at an angle leave
    open on the outside of the bend, where a junction would otherwise have its own shape."""
    t = np.linspace(0.0, 2 * math.pi, n, endpoint=False)
    return np.stack([centre[0] + radius * np.cos(t), centre[1] + radius * np.sin(t)], axis=1)


def _lane_gap(a, b) -> np.ndarray | None:
    """The strip between two adjacent lanes whose centre lines lie further apart than half their widths
    summed (some imported networks); None where they touch, as in every network netconvert builds from
    plain widths, or where their shapes have different vertices."""
    pa, pb = np.asarray(a.getShape(), float)[:, :2], np.asarray(b.getShape(), float)[:, :2]
    if pa.shape != pb.shape:
        return None
    gap = float(np.linalg.norm(pa - pb, axis=1).min()) - (a.getWidth() + b.getWidth()) / 2
    return _offset_polygon((pa + pb) / 2, gap + 2 * LANE_OVERLAP) if gap > LANE_OVERLAP else None


def _fill_slivers(raster: np.ndarray, min_neighbours: int = 6) -> np.ndarray:
    """Road cells for the empty cells that road surrounds: at least ``min_neighbours`` of their 8 neighbours.

    Where a lane's end and a junction's outline do not quite meet (imported networks), the raster keeps
    slivers one or two cells wide that a corner can fall into mid-road; such a cell takes the regions of
    its neighbours. A cell outside a straight road edge has 3 road neighbours, one outside a right-angled
    corner 5, so road edges stay where they are; the built-in networks have no sliver and keep their raster."""
    pad = np.pad(raster, 1)
    h, w = raster.shape
    shifts = [pad[1 + dy:1 + dy + h, 1 + dx:1 + dx + w] for dy in (-1, 0, 1) for dx in (-1, 0, 1) if dy or dx]
    count = sum((sh != 0).astype(np.int8) for sh in shifts)
    fill = (raster == 0) & (count >= min_neighbours)
    if fill.any():
        where = np.nonzero(fill)
        raster = raster.copy()
        raster[where] = np.bitwise_or.reduce(np.stack([sh[where] for sh in shifts]), axis=0)
    return raster


def _rasterize(polys: list[tuple[np.ndarray, int]], bounds, cell: float):
    from matplotlib.path import Path as MplPath

    x0, y0, x1, y1 = bounds
    w = int(math.ceil((x1 - x0) / cell))
    h = int(math.ceil((y1 - y0) / cell))
    raster = np.zeros((h, w), dtype=np.uint32)
    for poly, bit in polys:
        lo = np.floor((poly.min(axis=0) - (x0, y0)) / cell).astype(int) - 1
        hi = np.ceil((poly.max(axis=0) - (x0, y0)) / cell).astype(int) + 1
        lo = np.maximum(lo, 0)
        hi = np.minimum(hi, (w, h))
        xs = x0 + (np.arange(lo[0], hi[0]) + 0.5) * cell
        ys = y0 + (np.arange(lo[1], hi[1]) + 0.5) * cell
        gx, gy = np.meshgrid(xs, ys)
        inside = MplPath(poly).contains_points(np.stack([gx.ravel(), gy.ravel()], axis=1))
        inside = inside.reshape(gx.shape)
        raster[lo[1]:hi[1], lo[0]:hi[0]][inside] |= np.uint32(1 << bit)
    return raster


def _bend(points: np.ndarray, before: np.ndarray | None = None,
          after: np.ndarray | None = None) -> tuple[float, float, float]:
    """Bend radius, direction and angle (deg) of a polyline piece; zeros when it is straight.

    The angle is the heading change from the piece's first to its last chord; with ``before``/``after``
    (the vertex ahead of the piece and the one after it) it runs from the direction of the lane that
    enters to that of the lane that leaves, which is what a junction's turn is: its own first and last
    chords are already turned by half a chord each, so a 90 deg turn would read 62-74 deg.
    """
    d = np.diff(points, axis=0)
    length = float(np.linalg.norm(d, axis=1).sum())  # the piece's own length
    chords = [points[0] - before] if before is not None else []
    chords += list(d)
    chords += [after - points[-1]] if after is not None else []
    c = np.asarray(chords, dtype=np.float64).reshape(-1, 2)
    c = c[np.linalg.norm(c, axis=1) > 1e-6]
    if len(c) < 2:
        return 0.0, 0.0, 0.0
    ang = np.unwrap(np.arctan2(c[:, 1], c[:, 0]))
    turn = ang[-1] - ang[0]
    if abs(turn) < math.radians(5):
        return 0.0, 0.0, 0.0
    return length / abs(turn), float(np.sign(turn)), math.degrees(abs(turn))


def _check_file(net_file: Path) -> None:
    if not net_file.exists():
        raise NetworkFileError(f"network file not found: {net_file} (run `coin-bench networks build`)")
    try:
        root = ET.parse(net_file).getroot()
    except ET.ParseError as exc:
        raise NetworkFileError(f"network file {net_file} is not valid XML: {exc}") from None
    if root.tag != "net":
        raise NetworkFileError(f"network file {net_file} is not a SUMO network (root <{root.tag}>)")


@functools.lru_cache(maxsize=8)
def _load_cached(scenario: str, net_file: str, mtime: float, source_mtime: float = 0.0) -> Geometry:
    from coin_sumo.scenarios import get_scenario

    return _build(get_scenario(scenario), Path(net_file))


def load_geometry(spec: ScenarioSpec, net_file: Path | None = None) -> Geometry:
    """Geometry of `spec`'s network (cached per process; rebuilt when the network or scenario file changes).

    A scenario file's spec is cached under the file's path, not its name: two files may share a name."""
    net_file = Path(net_file or spec.net_file)
    _check_file(net_file)
    if spec.source is not None:
        return _load_cached(str(spec.source), str(net_file), net_file.stat().st_mtime, spec.source.stat().st_mtime)
    return _load_cached(spec.name, str(net_file), net_file.stat().st_mtime)


def _build(spec: ScenarioSpec, net_file: Path) -> Geometry:
    """Read the network, trace every (spawn lane, route) reference path, pack them, rasterise the road."""
    net = _read_net(net_file)

    def edge(eid: str):
        if not net.hasEdge(eid):
            raise NetworkFileError(f"network {net_file} lacks edge {eid!r} needed by scenario {spec.name}")
        return net.getEdge(eid)

    region_names, region_of = _regions(net, net_file, spec)
    lane_width = edge(spec.spawn_edges[0]).getLane(0).getWidth()
    routes: list[_RoutePath] = []
    spawn_lanes: list[SpawnLane] = []
    for spawn_edge in spec.spawn_edges:
        e0 = edge(spawn_edge)
        lane_ids = range(e0.getLaneNumber()) if spec.spawn_lanes is None else spec.spawn_lanes[spawn_edge]
        for lane_idx in lane_ids:
            lane_routes = []
            for route in spec.routes[spawn_edge]:
                _, pieces = _lane_path(net, [edge(eid) for eid in route], lane_idx, net_file)
                lane_routes.append(len(routes))
                routes.append(_route_path(tuple(route), pieces, region_of))
            spawn_lanes.append(_spawn_lane(e0.getLane(lane_idx), lane_routes, spec.slot_offsets or SLOT_OFFSETS))
    lengths = [len(r.pts) for r in routes]
    route_start = np.concatenate([[0], np.cumsum(lengths)[:-1]]).astype(np.int64)
    nseg, seg_bits, seg_end_s, seg_end_xy, seg_bend = _pack_segments(routes)
    polys, lane_polygons, junction_polygons = _region_polygons(net, region_of)
    all_pts = np.concatenate([p for p, _ in polys])
    margin = 5.0
    bounds = (float(all_pts[:, 0].min() - margin + ORIGIN_JITTER), float(all_pts[:, 1].min() - margin + ORIGIN_JITTER),
              float(all_pts[:, 0].max() + margin), float(all_pts[:, 1].max() + margin))
    cells = math.ceil((bounds[2] - bounds[0]) / RASTER_CELL) * math.ceil((bounds[3] - bounds[1]) / RASTER_CELL)
    if cells > MAX_RASTER_CELLS:
        raise NetworkFileError(f"network {net_file}: the routes of scenario {spec.name} span "
                               f"{bounds[2] - bounds[0]:.0f} x {bounds[3] - bounds[1]:.0f} m, more than the "
                               f"drivable raster holds ({MAX_RASTER_CELLS:,} cells of {RASTER_CELL} m); "
                               "use shorter routes")
    raster = _fill_slivers(_rasterize(polys, bounds, RASTER_CELL))

    return Geometry(
        scenario=spec.name, lane_width=lane_width,
        pts=np.concatenate([r.pts for r in routes]), cum=np.concatenate([r.cum for r in routes]),
        d_left=np.concatenate([r.d_left for r in routes]), d_right=np.concatenate([r.d_right for r in routes]),
        seg_of_vertex=np.concatenate([r.seg_of_vertex for r in routes]),
        route_start=route_start, route_end=route_start + np.asarray(lengths, dtype=np.int64) - 1,
        route_length=np.asarray([r.cum[-1] for r in routes]), route_edges=[r.edges for r in routes],
        route_lanes=[r.lanes for r in routes],
        nseg=nseg, seg_bits=seg_bits, seg_end_s=seg_end_s, seg_end_xy=seg_end_xy, seg_bend=seg_bend,
        raster=raster, origin=np.asarray(bounds[:2]), cell=RASTER_CELL, region_names=region_names,
        spawn_lanes=spawn_lanes, lane_polygons=lane_polygons, junction_polygons=junction_polygons, bounds=bounds,
    )


def _read_net(net_file: Path):
    import sumolib

    try:
        return sumolib.net.readNet(str(net_file), withInternal=True)
    except Exception as exc:  # sumolib raises assorted errors on corrupted files
        raise NetworkFileError(f"could not read network {net_file}: {exc}") from None


def _regions(net, net_file: Path, spec: ScenarioSpec) -> tuple[list[str], dict[str, int]]:
    """The raster's regions: every normal edge a route uses, then every junction (":" + node id) a route
    passes, in the network's order. Only a route's own regions ever count as road for an agent on it, so
    the rest of a large network (a user's own) is left out of the raster; the built-in networks' routes
    use all of theirs."""
    used_edges = {eid for routes in spec.routes.values() for r in routes for eid in r}
    used_nodes = {net.getEdge(eid).getToNode().getID() for routes in spec.routes.values() for r in routes
                  for eid in r[:-1] if net.hasEdge(eid)}
    region_names: list[str] = []
    region_of: dict[str, int] = {}
    for e in net.getEdges(withInternal=False):
        if e.getID() in used_edges:
            region_of[e.getID()] = len(region_names)
            region_names.append(e.getID())
    for n in net.getNodes():
        if n.getType() not in ("dead_end",) and n.getID() in used_nodes:
            region_of[":" + n.getID()] = len(region_names)
            region_names.append(":" + n.getID())
    if len(region_names) > 32:
        raise NetworkFileError(f"network {net_file}: the routes of scenario {spec.name} use {len(region_names)} "
                               "edges and junctions; at most 32 are supported (use fewer or shorter routes)")
    return region_names, region_of


@dataclass
class _RoutePath:
    """One route from one spawn lane: its reference polyline with per-vertex data, and its segments."""

    edges: tuple[str, ...]  #: the route's normal edges
    lanes: list[str]  #: lane ids (normal and internal) of the reference path
    pts: np.ndarray  #: [P, 2] vertices
    cum: np.ndarray  #: [P] arc length from the route start
    d_left: np.ndarray  #: [P] distance to the left road edge
    d_right: np.ndarray  #: [P] distance to the right road edge
    seg_of_vertex: np.ndarray  #: [P] int32 segment of the piece starting at each vertex
    seg_bits: list[int]  #: per segment: its region's bit
    seg_end_s: list[float]  #: per segment: arc length of its last vertex
    seg_end_xy: list[np.ndarray]  #: per segment: its last vertex
    seg_bend: list[tuple[float, float, float]]  #: per segment: radius, direction, angle (see _bend)


class _Polyline:
    """The vertices of a reference path being traced, with the per-vertex edge distances and segment."""

    def __init__(self) -> None:
        self.pts: list[tuple[float, float]] = []
        self.dl: list[float] = []
        self.dr: list[float] = []
        self.seg: list[int] = []

    def add(self, p: tuple[float, float], dl: float, dr: float, seg_id: int) -> None:
        self.pts.append(p)
        self.dl.append(dl)
        self.dr.append(dr)
        self.seg.append(seg_id)

    def add_edge_lane(self, ln, seg_id: int) -> None:
        """A normal lane's vertices; its road edges are whole lanes to the left and right of it."""
        n_l, k, w = ln.getEdge().getLaneNumber(), ln.getIndex(), ln.getWidth()
        for p in ln.getShape():
            if self.pts and math.dist(p, self.pts[-1]) < 1e-6:
                self.seg[-1] = seg_id  # the junction's last vertex starts this edge's first piece
                continue
            self.add(p, (n_l - k - 0.5) * w, (k + 0.5) * w, seg_id)

    def add_junction(self, internal: list, nxt, seg_id: int) -> None:
        """A junction passage's internal lanes; edge distances interpolated to those of the next lane ``nxt``."""
        shape: list[tuple[float, float]] = []
        for ln in internal:
            for p in ln.getShape():
                if (shape and math.dist(p, shape[-1]) < 1e-6) or (not shape and self.pts
                                                                  and math.dist(p, self.pts[-1]) < 1e-6):
                    continue
                shape.append(p)
        n_n, k_n, w_n = nxt.getEdge().getLaneNumber(), nxt.getIndex(), nxt.getWidth()
        dl_end, dr_end = (n_n - k_n - 0.5) * w_n, (k_n + 0.5) * w_n
        dl0, dr0 = self.dl[-1], self.dr[-1]
        if self.seg:
            self.seg[-1] = seg_id  # the piece from the edge's last vertex lies in the junction
        arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(np.asarray([self.pts[-1], *shape]), axis=0),
                                                              axis=1))])
        total = max(arc[-1], 1e-9)
        for p, a in zip(shape, arc[1:]):
            f = a / total
            self.add(p, dl0 + f * (dl_end - dl0), dr0 + f * (dr_end - dr0), seg_id)


def _route_path(route: tuple[str, ...], pieces: list, region_of: dict[str, int]) -> _RoutePath:
    """Trace the reference path of ``pieces`` (from _lane_path): vertices, edge distances, segments, bends."""
    line = _Polyline()
    seg_bits, seg_pts_idx = [], []
    for kind, region, lane_objs in pieces:
        seg_id = len(seg_bits)
        seg_bits.append(1 << region_of[region])
        start_idx = max(len(line.pts) - 1, 0)
        if kind == "edge":
            line.add_edge_lane(lane_objs[0], seg_id)
        else:
            line.add_junction(lane_objs, pieces[len(seg_bits)][2][0], seg_id)  # then the normal lane after it
        seg_pts_idx.append((start_idx, len(line.pts) - 1))
    p_arr = np.asarray(line.pts, dtype=np.float64)
    c_arr = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(p_arr, axis=0), axis=1))])
    kinds = [kind for kind, _, _ in pieces]
    seg_bend = [_bend(p_arr[a:b + 1]) if kind == "edge" else  # a junction: between the lanes it joins
                _bend(p_arr[a:b + 1], p_arr[a - 1] if a > 0 else None, p_arr[b + 1] if b + 1 < len(p_arr) else None)
                for (a, b), kind in zip(seg_pts_idx, kinds, strict=True)]
    seg_end_s = [c_arr[b] for _, b in seg_pts_idx]
    return _RoutePath(route, [ln.getID() for _, _, lns in pieces for ln in lns], p_arr, c_arr, np.asarray(line.dl),
                      np.asarray(line.dr), np.asarray(line.seg, dtype=np.int32), _reach_bits(seg_bits, seg_end_s),
                      seg_end_s, [p_arr[b] for _, b in seg_pts_idx], seg_bend)


def _reach_bits(seg_bits: list[int], seg_end_s: list[float]) -> list[int]:
    """Each segment's bits with those of the segments beyond its neighbours that lie within CORNER_REACH of it.

    The off-road check allows a corner the regions of the centre's segment and its two neighbours; where a
    segment is shorter than a corner's reach (a joint of 0.1 m between two edges of a user's network), the
    corner can be two segments on. The built-in networks have no segment that short: their bits stay."""
    starts = [0.0, *seg_end_s[:-1]]
    out = list(seg_bits)
    for i in range(len(seg_bits)):
        for j in range(len(seg_bits)):
            if abs(j - i) >= 2 and max(starts[j] - seg_end_s[i], starts[i] - seg_end_s[j]) < CORNER_REACH:
                out[i] |= seg_bits[j]
    return out


def _pack_segments(routes: list[_RoutePath]) -> tuple[np.ndarray, ...]:
    """Per-route segment lists padded to the longest: nseg [R], bits [R, S], end s [R, S], end xy, bend."""
    n_routes = len(routes)
    s_max = max(len(r.seg_bits) for r in routes)
    nseg = np.array([len(r.seg_bits) for r in routes], dtype=np.int64)
    seg_bits = np.zeros((n_routes, s_max), dtype=np.uint32)
    seg_end_s = np.zeros((n_routes, s_max))
    seg_end_xy = np.zeros((n_routes, s_max, 2))
    seg_bend = np.zeros((n_routes, s_max, 3))
    for i, r in enumerate(routes):
        k = nseg[i]
        seg_bits[i, :k] = r.seg_bits
        seg_end_s[i, :k] = r.seg_end_s
        seg_end_xy[i, :k] = r.seg_end_xy
        seg_bend[i, :k] = r.seg_bend
    return nseg, seg_bits, seg_end_s, seg_end_xy, seg_bend


def _region_polygons(net, region_of: dict[str, int]) -> tuple[list[tuple[np.ndarray, int]], list, list]:
    """Every lane's outline and every junction's shape with its region (for the raster), plus the drawing's."""
    polys: list[tuple[np.ndarray, int]] = []
    lane_polygons, junction_polygons = [], []
    for e in net.getEdges(withInternal=True):
        if e.getFunction() == "internal":
            region = ":" + e.getID()[1:].rsplit("_", 1)[0]  # ":C_12" -> junction "C"
        else:
            region = e.getID()
        if region not in region_of:
            continue
        for ln in e.getLanes():
            poly = _offset_polygon(ln.getShape(), ln.getWidth())
            polys.append((poly, region_of[region]))
            if e.getFunction() != "internal":
                lane_polygons.append(poly)
            elif ln.getLength() < JOINT_LENGTH:  # a node that only joins two edges at a bend (no junction area)
                polys.append((_disc(ln.getShape()[0], ln.getWidth() / 2 + LANE_OVERLAP), region_of[region]))
        if e.getFunction() != "internal":  # a strip between lanes drawn further apart than their widths
            polys += [(gap, region_of[region]) for a, b in zip(e.getLanes(), e.getLanes()[1:])
                      if (gap := _lane_gap(a, b)) is not None]
    for n in net.getNodes():
        key = ":" + n.getID()
        shape = n.getShape()
        if key in region_of and shape and len(shape) >= 3:
            poly = np.asarray(shape, dtype=np.float64)
            polys.append((poly, region_of[key]))
            junction_polygons.append(poly)
    return polys, lane_polygons, junction_polygons


def _lane_path(net, edges, lane_idx: int, net_file: Path):
    """Reference lanes of a route: [(kind, region, [lanes])] alternating edges and junction passages.

    On the first edge the lane nearest to `lane_idx` that connects onward is used (the intersection's
    U-turn leaves from the outer lane only); later lanes follow the connections, preferring the
    connection whose target lane index is nearest to `lane_idx`.
    """
    pieces = []
    first = edges[0]
    if len(edges) == 1:
        cur = first.getLane(min(lane_idx, first.getLaneNumber() - 1))
        return [cur], [("edge", first.getID(), [cur])]
    ok = _feasible_lanes(edges)
    candidates = [ln for ln in first.getLanes() if ln.getID() in ok[0]]
    if not candidates:
        raise NetworkFileError(f"network {net_file}: no lane of {first.getID()} leads along the route "
                               f"{[e.getID() for e in edges]} (its connections must follow the route lane by lane)")
    cur = min(candidates, key=lambda ln: (abs(ln.getIndex() - lane_idx), ln.getIndex()))
    lanes = [cur]
    for k, nxt_edge in enumerate(edges[1:], start=1):
        pieces.append(("edge", cur.getEdge().getID(), [cur]))
        conns = [c for c in cur.getOutgoing() if c.getTo() == nxt_edge and c.getToLane().getID() in ok[k]]
        conn = min(conns, key=lambda c: (abs(c.getToLane().getIndex() - lane_idx), c.getToLane().getIndex()))
        internal = []
        via = conn.getViaLaneID()
        if not via:
            raise NetworkFileError(f"network {net_file}: the connection {cur.getID()} -> {conn.getToLane().getID()} "
                                   "has no internal lane (built with netconvert --no-internal-links?); rebuild "
                                   "the network with internal links")
        while via:
            vl = net.getLane(via)
            internal.append(vl)
            out = vl.getOutgoing()
            via = out[0].getViaLaneID() if out and out[0].getViaLaneID() else ""
        node = cur.getEdge().getToNode().getID()
        pieces.append(("junction", ":" + node, internal))
        lanes += internal
        cur = conn.getToLane()
        lanes.append(cur)
    pieces.append(("edge", cur.getEdge().getID(), [cur]))
    return lanes, pieces


def _feasible_lanes(edges) -> list[set[str]]:
    """Per route edge, the ids of its lanes from which connections lead lane by lane to the route's end
    (computed backward), so a route that turns twice picks the lanes that make both turns."""
    ok: list[set[str]] = [set() for _ in edges]
    ok[-1] = {ln.getID() for ln in edges[-1].getLanes()}
    for k in range(len(edges) - 2, -1, -1):
        ok[k] = {ln.getID() for ln in edges[k].getLanes()
                 if any(c.getTo() == edges[k + 1] and c.getToLane().getID() in ok[k + 1] for c in ln.getOutgoing())}
    return ok


def _spawn_lane(lane, routes: list[int], offsets: tuple[float, ...] = SLOT_OFFSETS) -> SpawnLane:
    from sumolib import geomhelper

    shape = lane.getShape()
    xy, hd, nm = [], [], []
    for s in offsets:
        x, y = geomhelper.positionAtShapeOffset(shape, s)
        x2, y2 = geomhelper.positionAtShapeOffset(shape, s + 0.5)
        h = math.atan2(y2 - y, x2 - x)
        xy.append((x, y))
        hd.append(h)
        nm.append((-math.sin(h), math.cos(h)))
    return SpawnLane(lane.getEdge().getID(), lane.getIndex(), np.asarray(xy), np.asarray(hd), np.asarray(nm), routes)
