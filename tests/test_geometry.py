"""The geometry read from each network (sim/geometry.py), checked by properties that hold by construction:
arc lengths are the polyline's, routes are packed end to end, segments end where they say, the road-edge
distances of a normal lane add up to its edge's width, and every reference line lies on its own region."""
from __future__ import annotations

import numpy as np
import pytest
import sumolib

from coin_sumo.scenarios import BENCHMARK_SCENARIOS, get_scenario
from coin_sumo.sim.geometry import load_geometry


@pytest.mark.parametrize("scenario", BENCHMARK_SCENARIOS)
def test_route_polylines_segments_and_raster_agree(scenario):
    spec = get_scenario(scenario)
    g = load_geometry(spec)
    net = sumolib.net.readNet(str(spec.net_file))
    width = {e.getID(): e.getLaneNumber() * e.getLane(0).getWidth() for e in net.getEdges()}
    assert g.route_start[0] == 0 and g.route_end[-1] == len(g.pts) - 1
    np.testing.assert_array_equal(g.route_start[1:], g.route_end[:-1] + 1)  # packed end to end
    for r in range(len(g.route_start)):
        a, b = g.route_start[r], g.route_end[r] + 1
        pts, cum = g.pts[a:b], g.cum[a:b]
        assert cum[0] == 0.0 and cum[-1] == pytest.approx(g.route_length[r])
        np.testing.assert_allclose(np.diff(cum), np.linalg.norm(np.diff(pts, axis=0), axis=1), atol=1e-9)
        k = g.nseg[r]
        ends = g.seg_end_s[r, :k]
        assert (np.diff(ends) > 0).all() and ends[-1] == pytest.approx(g.route_length[r])
        for s_end, xy in zip(ends, g.seg_end_xy[r, :k]):
            i = int(np.argmin(np.abs(cum - s_end)))
            np.testing.assert_allclose(pts[i], xy)  # a segment ends on one of the route's vertices
        seg = g.seg_of_vertex[a:b]
        assert (np.diff(seg) >= 0).all() and seg.min() == 0 and seg.max() <= k - 1
        edge_seg = {2 * j: e for j, e in enumerate(g.route_edges[r])}
        lane_of = {ln.rsplit("_", 1)[0]: int(ln.rsplit("_", 1)[1]) for ln in g.route_lanes[r] if not ln.startswith(":")}  # pieces alternate edge, junction, edge, ...
        mid = ((0.5 * (pts[:-1] + pts[1:]) - g.origin) / g.cell).astype(int)  # the middle of each piece
        checked = 0
        for v in range(len(pts)):
            if seg[v] in edge_seg:  # a vertex that starts a piece of a normal edge: that lane's edge distances
                e = edge_seg[seg[v]]
                assert g.d_left[a + v] + g.d_right[a + v] == pytest.approx(width[e])
                assert g.d_right[a + v] == pytest.approx((lane_of[e] + 0.5) * g.lane_width)  # lanes to its right
                checked += 1
            if v == len(pts) - 1:
                break
            # the piece starting at vertex v lies on its segment's region (the reference line is on the road)
            assert int(g.raster[mid[v, 1], mid[v, 0]]) & int(g.seg_bits[r, seg[v]]), (scenario, r, v)
        assert checked >= len(g.route_edges[r])  # every normal edge of the route had a vertex checked


def test_spawn_slots_lie_on_their_lane():
    spec = get_scenario("intersection")
    g = load_geometry(spec)
    net = sumolib.net.readNet(str(spec.net_file))
    for sl in g.spawn_lanes:
        shape = net.getEdge(sl.edge).getLane(sl.lane).getShape()
        for xy in sl.slot_xy:
            assert sumolib.geomhelper.distancePointToPolygon(tuple(xy), shape) < 1e-6
        np.testing.assert_allclose(np.linalg.norm(sl.slot_normal, axis=1), 1.0)
