"""The committed networks: rebuilt from their sources with netconvert, and measured with sumolib."""
from __future__ import annotations

import filecmp
import math

import numpy as np
import pytest
import sumolib

from coin_sumo.sim import netgen

SCENARIOS = ["intersection", "roundabout", "bottleneck", "straight"]


def _net(scenario):
    return sumolib.net.readNet(str(netgen.networks_dir() / scenario / f"{scenario}.net.xml"), withInternal=True)


def test_rebuild_equals_committed(tmp_path):
    netgen.build_all(out_root=tmp_path)
    for s in SCENARIOS:
        assert filecmp.cmp(tmp_path / s / f"{s}.net.xml", netgen.networks_dir() / s / f"{s}.net.xml", shallow=False), s


def test_sources_equal_generator(tmp_path):
    """The committed plain-XML sources are exactly what the generator writes."""
    for s in SCENARIOS:
        netgen.write_sources(s, tmp_path / s)
        for kind in ("nod", "edg", "con"):
            assert (tmp_path / s / f"{s}.{kind}.xml").read_text() == \
                (netgen.networks_dir() / s / f"{s}.{kind}.xml").read_text(), (s, kind)


@pytest.mark.parametrize("scenario", SCENARIOS)
def test_lane_width_and_no_unregulated(scenario):
    net = _net(scenario)
    for e in net.getEdges(withInternal=False):
        for lane in e.getLanes():
            assert lane.getWidth() == pytest.approx(3.5)
    assert all(n.getType() != "unregulated" for n in net.getNodes())


def test_intersection_geometry():
    net = _net("intersection")
    assert net.getNode("C").getType() == "priority"
    for arm in "NESW":
        for d in ("in", "out"):
            e = net.getEdge(f"{arm}_{d}")
            assert e.getLaneNumber() == 2
            assert e.getLength() == pytest.approx(60.0, abs=0.05)
    # through path across the junction, as MetaDrive's 2 x radius + 3 lane widths = 30.5 m
    lane = net.getEdge("W_in").getLane(0)
    via = [c for c in lane.getOutgoing() if c.getTo().getID() == "E_out"][0].getViaLaneID()
    assert net.getLane(via).getLength() == pytest.approx(30.5, abs=0.3)
    # U-turn connections exist (outer lanes)
    assert any(c.getTo().getID() == "W_out" for c in lane.getOutgoing())


def test_roundabout_geometry():
    net = _net("roundabout")
    assert len(net.getRoundabouts()) == 1
    ring = ["rE2rN", "rN2rW", "rW2rS", "rS2rE"]
    for eid in ring:
        e = net.getEdge(eid)
        assert e.getLaneNumber() == 2
        radii = {i: [math.hypot(x, y) for x, y in e.getLane(i).getShape()] for i in (0, 1)}
        assert np.allclose(radii[0], 40.5, atol=0.05)  # outer lane centre
        assert np.allclose(radii[1], 37.0, atol=0.05)  # inner lane centre: inner edge at 35.25 m
    for arm in "NESW":
        for d in ("in", "out"):
            e = net.getEdge(f"{arm}_{d}")
            assert e.getLaneNumber() == 2
            assert e.getLength() == pytest.approx(60.0, abs=0.1)


def test_bottleneck_geometry():
    net = _net("bottleneck")
    for d in ("EB", "WB"):
        entry, neck, exit_ = (net.getEdge(f"{d}_{p}") for p in ("in", "neck", "out"))
        assert (entry.getLaneNumber(), neck.getLaneNumber(), exit_.getLaneNumber()) == (4, 1, 4)
        assert entry.getLength() == pytest.approx(60.0)
        assert neck.getLength() == pytest.approx(20.0)
        assert exit_.getLength() == pytest.approx(60.0)
        # the tapers: every entry lane reaches the neck over 20 m of x, the neck fans out again over 20 m
        for lane in entry.getLanes():
            conn = [c for c in lane.getOutgoing() if c.getTo() == neck]
            assert len(conn) == 1
            shape = net.getLane(conn[0].getViaLaneID()).getShape()
            assert abs(shape[-1][0] - shape[0][0]) == pytest.approx(20.0)
        assert len(neck.getLane(0).getOutgoing()) == 4
    # each direction keeps to its own side of the centre line y = 0
    for lane in net.getEdge("EB_in").getLanes() + net.getEdge("EB_neck").getLanes():
        assert max(y for _, y in lane.getShape()) < 0
    for lane in net.getEdge("WB_in").getLanes() + net.getEdge("WB_neck").getLanes():
        assert min(y for _, y in lane.getShape()) > 0
