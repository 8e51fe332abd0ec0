"""The env's numba kernels called directly on hand-built geometry: ray against box, the lidar, separating-axis
box overlaps, free boxes, off-road on a hand-drawn raster, projection onto a polyline and route points ahead.

Every expected value is worked out by hand in the test (slab distances, corner cells, foot points). The same
tests run the compiled kernels (the suite) and the plain Python ones (``NUMBA_DISABLE_JIT=1``, the mutation
pass of docs/mutation.md).
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from coin_sumo.env import kernels as K

HL, HW = 2.0, 1.0  # the boxes' half length and half width in these tests
D5 = math.radians(5.0)


def _f(*v):
    return np.asarray(v, np.float64)


# ---- _ray_box: the ray in the box's frame, a 4 m x 2 m box centred at the origin ----------------------------
@pytest.mark.parametrize("o, deg, want", [
    ((-5.0, -1.5), 30.0, 3.0 / math.cos(math.radians(30))),  # through the left face x = -2 (3 m across in x)
    ((0.5, 4.0), -100.0, 3.0 / math.sin(math.radians(80))),  # down through the top face y = 1
    ((5.0, 0.3), 180.0, 3.0),  # along -x (dy = 0): the right face x = 2
    ((1.5, -6.0), 90.0, 5.0),  # along +y (dx = 0): the bottom face y = -1
    ((2.0, -6.0), 90.0, 5.0),  # dx = 0 exactly on the line x = hl: grazing counts
    ((-2.0, -6.0), 90.0, 5.0),  # and on x = -hl
    ((-6.0, 1.0), 0.0, 4.0),  # dy = 0 on the line y = hw
    ((-6.0, -1.0), 0.0, 4.0),  # and on y = -hw
    ((0.5, 0.2), 37.0, 0.0),  # starting inside: distance 0
    ((1.8, 0.2), 0.0, 0.0),  # inside, 0.2 m before the exit
    ((2.0, 0.0), 0.0, 0.0),  # on the face x = hl, leaving: the boundary is part of the box, distance 0
    ((-5.0, 0.5), 30.0, -1.0),  # passes above: x slab entered at 3.46 after the y slab is left at 1
    ((-5.0, 0.0), 180.0, -1.0),  # the box is behind the ray
    ((2.5, -6.0), 90.0, -1.0),  # dx = 0 beside the box
    ((-2.5, -6.0), 90.0, -1.0),
    ((-6.0, 1.5), 0.0, -1.0),  # dy = 0 beside it
    ((-6.0, -1.5), 0.0, -1.0),
    ((3.0, 3.0), 45.0, -1.0),  # pointing away diagonally
    ((4.0, 3.0), -135.0, math.sqrt(2.0) * 2.0),  # towards the corner (2, 1): both slabs entered at 2 sqrt 2
])
def test_ray_box_is_the_slab_entry_distance(o, deg, want):
    d = math.radians(deg)
    dx, dy = math.cos(d), math.sin(d)
    if deg in (90.0, 180.0, 0.0):  # exact axis directions, so the parallel branch is taken
        dx, dy = {90.0: (0.0, 1.0), 180.0: (-1.0, 0.0), 0.0: (1.0, 0.0)}[deg]
    got = K._ray_box(o[0], o[1], dx, dy, HL, HW)
    assert got == pytest.approx(want, abs=1e-9)


# ---- lidar: 72 beams clockwise from the heading, beam k at heading - 5k degrees, 40 m --------------------
def _lidar(xs, ys, hs, present=None, egos=(0,), n_beams=72, max_range=40.0, hl=None, hw=None):
    n = len(xs)
    present = np.ones(n, np.bool_) if present is None else np.asarray(present, np.bool_)
    hl = np.full(n, HL) if hl is None else _f(*hl)
    hw = np.full(n, HW) if hw is None else _f(*hw)
    return K.lidar(np.asarray(egos, np.int64), _f(*xs), _f(*ys), _f(*hs), hl, hw, present, n_beams, max_range)


def test_lidar_a_car_10_m_ahead_lights_three_beams_at_its_rear_face():
    """Rear face at x = 8: beam 0 at 8 m, beams 1 and 71 (-5 and +5 deg) at 8 / cos 5 (8 tan 5 = 0.7 < hw); beam 2
    at -10 deg crosses x = 8 at y = -1.41, beside the face, and meets y = -1 at x = 5.7, before the box."""
    out = _lidar([0.0, 10.0], [0.0, 0.0], [0.0, 0.0])[0]
    want = np.ones(72)
    want[0] = 8.0 / 40
    want[1] = want[71] = 8.0 / math.cos(D5) / 40
    np.testing.assert_allclose(out, want, atol=1e-12)


def test_lidar_turns_with_the_ego_and_reads_the_others_box_in_its_own_frame():
    """The ego heading north; the other 10 m north, heading east (its side, y = 10 - hw, faces the ego): beam 0 at
    9 m, beams 1 and 71 at 9 / cos 5; beams 2 and 70 (9 tan 10 = 1.59 < hl) at 9 / cos 10; beam 3 (9 tan 15 =
    2.41 > hl) misses."""
    out = _lidar([0.0, 0.0], [0.0, 10.0], [math.pi / 2, 0.0])[0]
    want = np.ones(72)
    want[0] = 9.0 / 40
    want[1] = want[71] = 9.0 / math.cos(D5) / 40
    want[2] = want[70] = 9.0 / math.cos(2 * D5) / 40
    np.testing.assert_allclose(out, want, atol=1e-12)


def test_lidar_beams_wrap_around_and_go_clockwise():
    """A car 10 m to the left (bearing +90 deg) lights beam 54 (heading - 270 deg) at its side y = 9; one 10 m to
    the right lights beam 18, one behind beam 36 at its front face x = -8; one 10 m ahead and 10 m left (bearing
    45 deg, heading 45 deg: its rear face 2 m before its centre) beam 63 at sqrt(200) - 2."""
    np.testing.assert_allclose(_lidar([0.0, 0.0], [0.0, 10.0], [0.0, 0.0])[0][[53, 54, 55, 18]],
                               [9 / math.cos(D5) / 40, 9 / 40, 9 / math.cos(D5) / 40, 1.0], atol=1e-12)
    np.testing.assert_allclose(_lidar([0.0, 0.0], [0.0, -10.0], [0.0, 0.0])[0][[17, 18, 19, 54]],
                               [9 / math.cos(D5) / 40, 9 / 40, 9 / math.cos(D5) / 40, 1.0], atol=1e-12)
    back = _lidar([0.0, -10.0], [0.0, 0.0], [0.0, 0.0])[0]
    assert back[36] == pytest.approx(8 / 40) and back[0] == 1.0
    diag = _lidar([0.0, 10.0], [0.0, 10.0], [0.0, math.pi / 4])[0]
    assert diag[63] == pytest.approx((math.sqrt(200.0) - 2.0) / 40) and diag[9] == 1.0


def test_lidar_culls_on_the_whole_bounding_circle_of_a_wide_box():
    """A 4 m x 3 m box (hl 2, hw 1.5, bounding radius 2.5) 10 m away at bearing -2 deg, its 4 m side square to the
    ego, 8.5 m away: a beam delta off the bearing hits it at 8.5 / cos delta while 8.5 |tan delta| <= 2, so beams 70
    (delta 12) to 3 (delta -13, 1.96 m off the centre line): beam 3 lies outside the span asin(sqrt 5 / 10) = 12.9
    deg of a circle without the box's width, inside asin(2.5 / 10) = 14.5 deg."""
    b = math.radians(-2.0)
    out = _lidar([0.0, 10 * math.cos(b)], [0.0, 10 * math.sin(b)], [0.0, b + math.pi / 2],
                 hl=[HL, 2.0], hw=[HW, 1.5])[0]
    want = np.ones(72)
    for k in (70, 71, 0, 1, 2, 3):
        delta = math.radians(-5.0 * k) - b
        delta = (delta + math.pi) % (2 * math.pi) - math.pi
        want[k] = 8.5 / math.cos(delta) / 40
    np.testing.assert_allclose(out, want, atol=1e-12)


def test_lidar_with_8_beams_spaces_them_45_degrees():
    """n_beams = 8: beam 1 at heading - 45 deg sees a car at bearing -45 deg, sqrt(200) away, its near corner
    region: a box at (10, -10) heading -45 deg shows the ray its rear face 2 m before its centre."""
    out = _lidar([0.0, 10.0], [0.0, -10.0], [0.0, -math.pi / 4], n_beams=8)[0]
    want = np.ones(8)
    want[1] = (math.sqrt(200.0) - 2.0) / 40
    np.testing.assert_allclose(out, want, atol=1e-12)


def test_lidar_range_absent_cars_several_egos_and_an_overlapping_box():
    # the rear face at 39 m is in range, at 40.5 m it is not (a hit beyond the range reads 1)
    assert _lidar([0.0, 41.0], [0.0, 0.0], [0.0, 0.0])[0][0] == pytest.approx(39 / 40)
    assert np.all(_lidar([0.0, 42.5], [0.0, 0.0], [0.0, 0.0])[0] == 1.0)
    assert np.all(_lidar([0.0, 45.0], [0.0, 0.0], [0.0, 0.0])[0] == 1.0)  # culled by its bounding circle
    # max_range is the scale: 8 m of 20
    assert _lidar([0.0, 10.0], [0.0, 0.0], [0.0, 0.0], max_range=20.0)[0][0] == pytest.approx(8 / 20)
    # a car not present is not seen; the ego never sees itself
    assert np.all(_lidar([0.0, 10.0], [0.0, 0.0], [0.0, 0.0], present=[True, False])[0] == 1.0)
    assert np.all(_lidar([0.0], [0.0], [0.0])[0] == 1.0)
    # two egos, one row each: the second, 10 m ahead, sees the first's front face 8 m behind; the nearer of two
    # cars on a beam is read
    out = _lidar([0.0, 10.0, 20.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0], egos=(0, 1))
    assert out.shape == (2, 72)
    assert out[0, 0] == pytest.approx(8 / 40) and out[0, 36] == 1.0
    assert out[1, 36] == pytest.approx(8 / 40) and out[1, 0] == pytest.approx(8 / 40)
    far_first = _lidar([0.0, 20.0, 10.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0])[0]
    assert far_first[0] == pytest.approx(8 / 40)
    # a car out of range before a near one: the near one is still seen
    assert _lidar([0.0, 45.0, 10.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0])[0][0] == pytest.approx(8 / 40)
    # a box over the ego's centre (closer than its bounding radius) reads 0 on every beam
    assert np.all(_lidar([0.0, 1.0], [0.0, 0.0], [0.0, 0.3])[0] == 0.0)


# ---- separating axes: box_collisions, box_free, boxes_free ------------------------------------------------
def _collide(xs, ys, hs, present=None, hl=None, hw=None):
    n = len(xs)
    present = np.ones(n, np.bool_) if present is None else np.asarray(present, np.bool_)
    hl = np.full(n, HL) if hl is None else _f(*hl)
    hw = np.full(n, HW) if hw is None else _f(*hw)
    return list(K.box_collisions(_f(*xs), _f(*ys), _f(*hs), hl, hw, present))


def test_axis_aligned_boxes_touch_at_the_sum_of_their_half_sizes():
    assert _collide([0.0, 3.9], [0.0, 0.0], [0.0, 0.0]) == [True, True]
    assert _collide([0.0, 4.1], [0.0, 0.0], [0.0, 0.0]) == [False, False]
    assert _collide([0.0, -4.1], [0.0, 0.0], [0.0, 0.0]) == [False, False]
    assert _collide([0.0, 0.0], [0.0, 1.9], [0.0, 0.0]) == [True, True]
    assert _collide([0.0, 0.0], [0.0, 2.1], [0.0, 0.0]) == [False, False]
    assert _collide([0.0, 0.0], [0.0, -2.1], [0.0, 0.0]) == [False, False]
    # heading pi/2: the second box's length lies along y, so 2.9 m north overlaps (1 + 2 = 3), 3.1 m does not
    assert _collide([0.0, 0.0], [0.0, 2.9], [0.0, math.pi / 2]) == [True, True]
    assert _collide([0.0, 0.0], [0.0, 3.1], [0.0, math.pi / 2]) == [False, False]
    assert _collide([0.0, 0.0], [0.0, 3.1], [math.pi / 2, 0.0]) == [False, False]
    # half sizes per box: a 1 x 0.5 box 2.9 m east of a 2 x 1 one overlaps (2 + 1 = 3), the pair swapped as well
    assert _collide([0.0, 2.9], [0.0, 0.0], [0.0, 0.0], hl=[2.0, 1.0], hw=[1.0, 0.5]) == [True, True]
    assert _collide([0.0, 3.1], [0.0, 0.0], [0.0, 0.0], hl=[2.0, 1.0], hw=[1.0, 0.5]) == [False, False]
    assert _collide([0.0, 3.1], [0.0, 0.0], [0.0, 0.0], hl=[1.0, 2.0], hw=[0.5, 1.0]) == [False, False]
    assert _collide([0.0, 0.0], [0.0, 1.4], [0.0, 0.0], hl=[2.0, 1.0], hw=[1.0, 0.5]) == [True, True]
    assert _collide([0.0, 0.0], [0.0, 1.6], [0.0, 0.0], hl=[2.0, 1.0], hw=[1.0, 0.5]) == [False, False]


@pytest.mark.parametrize("rotated_first", [True, False])
@pytest.mark.parametrize("deg", [30.0, 45.0, 60.0])
@pytest.mark.parametrize("gap, hit", [(0.2, False), (-0.2, True)])
def test_a_rotated_box_touches_only_when_the_bodies_meet(deg, rotated_first, gap, hit):
    """A axis-aligned at the origin; B at -deg with its long side ``gap`` from A's corner C = (hl, hw): B's centre is
    C + (hw + gap) n, n = (sin th, cos th) its lateral axis. Only B's lateral axis separates them (their bounding
    boxes overlap), so a test that tries A's axes alone reports a hit."""
    th = math.radians(deg)
    bx, by = HL + (HW + gap) * math.sin(th), HW + (HW + gap) * math.cos(th)
    pose = [(0.0, 0.0, 0.0), (bx, by, -th)]
    if not rotated_first:
        pose.reverse()
    xs, ys, hs = zip(*pose)
    assert _collide(xs, ys, hs) == [hit, hit]
    # box_free asks the same of one box against the scene, in either role
    present = np.ones(1, np.bool_)
    free = K.box_free(xs[0], ys[0], hs[0], HL, HW, _f(xs[1]), _f(ys[1]), _f(hs[1]), _f(HL), _f(HW), present)
    assert bool(free) == (not hit)


def test_boxes_exactly_touching_collide():
    """4 m apart along x (2 + 2), 2 m along y (1 + 1): the faces meet, and the closed boxes share them."""
    assert _collide([0.0, 4.0], [0.0, 0.0], [0.0, 0.0]) == [True, True]
    assert _collide([0.0, 0.0], [0.0, 2.0], [0.0, 0.0]) == [True, True]


def _inside(p, centre, heading, hl, hw):
    """Is point p inside the box (centre, heading, half sizes)? By its coordinates in the box's frame."""
    dx, dy = p[0] - centre[0], p[1] - centre[1]
    c, s = math.cos(heading), math.sin(heading)
    return abs(dx * c + dy * s) <= hl and abs(-dx * s + dy * c) <= hw


@pytest.mark.parametrize("wide_first", [True, False])
def test_the_bounding_circle_cull_uses_each_boxs_own_size(wide_first):
    """A 4 x 3 box (radius 2.5) and a 4 x 2 one (radius sqrt 5) corner to corner, 4.58 m apart: they share the
    point (1.95, 1.45), and 4.58 < 2.5 + sqrt 5 = 4.74, while two radii of sqrt 5 (4.47) would cull the pair."""
    wide, narrow = ((0.0, 0.0), 2.0, 1.5), ((3.9, 2.4), 2.0, 1.0)
    assert _inside((1.95, 1.45), wide[0], 0.0, wide[1], wide[2])
    assert _inside((1.95, 1.45), narrow[0], 0.0, narrow[1], narrow[2])
    pair = (wide, narrow) if wide_first else (narrow, wide)
    got = _collide([b[0][0] for b in pair], [b[0][1] for b in pair], [0.0, 0.0], hl=[b[1] for b in pair],
                   hw=[b[2] for b in pair])
    assert got == [True, True]


@pytest.mark.parametrize("along", ["x", "y"])
def test_tips_of_two_diagonal_boxes_overlap_at_nearly_the_sum_of_their_radii(along):
    """Two 4 x 2 boxes turned so that their diagonals lie on one axis, 4.4 m apart along it (0.01 m aside): their
    tips pass each other by 0.07 m (a common point on the axis, checked by hand), inside the sum of the radii,
    2 sqrt 5 = 4.47 m, so no cull may drop the pair on the distance along one axis."""
    th = math.atan2(HW, HL)  # the diagonal's angle to the box's length
    if along == "x":
        h, c1, p = -th, (4.4, 0.01), (2.2, 0.005)
    else:
        h, c1, p = math.pi / 2 - th, (0.01, 4.4), (0.005, 2.2)
    assert _inside(p, (0.0, 0.0), h, HL, HW) and _inside(p, c1, h, HL, HW)
    assert _collide([0.0, c1[0]], [0.0, c1[1]], [h, h]) == [True, True]


def test_a_cross_overlaps_with_no_corner_inside_the_other():
    """Two 4 x 2 boxes crossed at right angles at the same centre (no corner of either inside the other) overlap, as
    they do 2.5 m apart along the first's length; 3.1 m apart (2 + 1 < 3.1) they do not."""
    assert _collide([0.0, 0.0], [0.0, 0.0], [0.0, math.pi / 2]) == [True, True]
    assert _collide([0.0, 2.5], [0.0, 0.0], [0.0, math.pi / 2]) == [True, True]
    assert _collide([0.0, 3.1], [0.0, 0.0], [0.0, math.pi / 2]) == [False, False]


def test_collisions_mark_both_boxes_of_each_touching_pair_and_skip_absent_ones():
    xs, ys, hs = [0.0, 3.9, 20.0, 23.9, 50.0], [0.0] * 5, [0.0] * 5
    assert _collide(xs, ys, hs) == [True, True, True, True, False]
    assert _collide(xs, ys, hs, present=[True, False, True, True, True]) == [False, False, True, True, False]
    assert _collide(xs, ys, hs, present=[False, True, True, False, True]) == [False, False, False, False, False]
    # a far or absent box before a touching one in the scan does not hide it
    assert _collide([0.0, 50.0, 3.9], [0.0] * 3, [0.0] * 3) == [True, False, True]
    assert _collide([0.0, 1.0, 3.9], [0.0] * 3, [0.0] * 3, present=[True, False, True]) == [True, False, True]
    # a chain: the middle box touches both neighbours, the ends do not touch each other
    assert _collide([0.0, 3.9, 7.8], [0.0] * 3, [0.0] * 3) == [True, True, True]


def test_box_free_and_boxes_free_test_every_present_vehicle():
    x, y, h = _f(0.0, 10.0), _f(0.0, 0.0), _f(0.0, 0.0)
    hl, hw = _f(HL, HL), _f(HW, HW)
    both, first = np.ones(2, np.bool_), np.array([True, False])
    assert K.box_free(5.0, 5.0, 0.0, HL, HW, x, y, h, hl, hw, both)
    assert not K.box_free(6.5, 0.0, 0.0, HL, HW, x, y, h, hl, hw, both)  # touches the second (4 - 3.5 m)
    assert K.box_free(6.5, 0.0, 0.0, HL, HW, x, y, h, hl, hw, first)  # which is not there
    assert not K.box_free(-3.5, 0.0, 0.0, HL, HW, x, y, h, hl, hw, first)  # touches the first
    # the box's own half sizes count: a 1 x 0.5 box at 3.1 m is clear of a 2 x 1 one, a 2 x 1 box is not
    assert K.box_free(3.1, 0.0, 0.0, 1.0, 0.5, x, y, h, hl, hw, both)
    assert not K.box_free(3.1, 0.0, 0.0, HL, HW, x, y, h, hl, hw, both)
    assert not K.box_free(0.0, 1.6, 0.0, 1.0, 1.0, x, y, h, hl, hw, both)  # hw 1: 1 + 1 > 1.6
    assert K.box_free(0.0, 1.6, 0.0, 1.0, 0.5, x, y, h, hl, hw, both)
    # the box's heading counts: turned 90 deg at 3.1 m its half length lies along y
    assert K.box_free(3.1, 0.0, math.pi / 2, HL, HW, x, y, h, hl, hw, both)
    assert not K.box_free(0.0, 2.9, math.pi / 2, HL, HW, x, y, h, hl, hw, both)
    got = K.boxes_free(_f(5.0, 6.5, -3.5, 3.1), _f(5.0, 0.0, 0.0, 0.0), _f(0.0, 0.0, 0.0, math.pi / 2), HL, HW,
                       x, y, h, hl, hw, both)
    assert got.dtype == np.bool_ and list(got) == [True, False, False, True]
    assert list(K.boxes_free(_f(), _f(), _f(), HL, HW, x, y, h, hl, hw, both)) == []


# ---- off_road on a hand-drawn raster ----------------------------------------------------------------------
# 1 m cells from (0, 0); rows y in [0, 7) are road: bit 1 for x in [0, 10), bit 2 in [10, 20), bit 4 in [20, 30);
# the 12 rows x 30 columns raster is not square, so a swapped index shows. Route 0 has three segments with those
# bits; each agent's vertex picks its segment (vertex k starts segment k).
RASTER = np.zeros((12, 30), np.int64)
RASTER[0:7, 0:10], RASTER[0:7, 10:20], RASTER[0:7, 20:30] = 1, 2, 4
RASTER[5:7, 8:10] = 0  # a notch: x in [8, 10), y in [5, 7) is not road
SEG_BITS = np.array([[1, 2, 4], [8, 8, 8]], np.int64)  # route 1 (never on this raster) has bit 8 only
SEG_OF_VERTEX = np.array([0, 1, 2, 2, 0, 1, 2], np.int64)
NSEG = np.array([3, 3], np.int64)


def _off(poses, vidx, route=None, ox=0.0, oy=0.0, cell=1.0, hl=HL, hw=HW):
    n = len(poses)
    x, y, h = (_f(*c) for c in zip(*poses))
    route = np.zeros(n, np.int64) if route is None else np.asarray(route, np.int64)
    return list(K.off_road(x, y, h, np.full(n, hl), np.full(n, hw), route, np.asarray(vidx, np.int64),
                           SEG_OF_VERTEX, SEG_BITS, NSEG, RASTER, ox, oy, cell))


def test_off_road_reads_each_corner_against_the_segments_around_the_agent():
    """Corners of a 4 x 2 car at (5, 3.5): (3..7, 2.5..4.5), all in bit-1 cells."""
    assert _off([(5.0, 3.5, 0.0)], [0]) == [False]
    assert _off([(5.0, 6.5, 0.0)], [0]) == [True]  # the left corners at y = 7.5: row 7 is not road
    assert _off([(5.0, 0.5, 0.0)], [0]) == [True]  # y = -0.5: below the raster
    assert _off([(5.0, 1.5, 0.0)], [0]) == [False]  # y = 0.5 .. 2.5
    # the segments around: vertex 1 (segment 1) allows bits 1, 2 and 4; segment 0 allows 1 and 2; segment 2, 2 and 4
    assert _off([(25.0, 3.5, 0.0)], [0]) == [True]
    assert _off([(25.0, 3.5, 0.0)], [1]) == [False]
    assert _off([(25.0, 3.5, 0.0)], [2]) == [False]
    assert _off([(15.0, 3.5, 0.0)], [0]) == [False]
    assert _off([(15.0, 3.5, 0.0)], [3]) == [False]  # vertex 3 is in segment 2 too
    assert _off([(5.0, 3.5, 0.0)], [2]) == [True]  # segment 2 does not allow bit 1
    assert _off([(5.0, 3.5, 0.0)], [5]) == [False]  # vertex 5: segment 1
    assert _off([(5.0, 3.5, 0.0)], [0], route=[1]) == [True]  # route 1's bit 8 is nowhere on the raster
    # a car across two segments' cells, its vertex in the first: both bits allowed
    assert _off([(10.0, 3.5, 0.0)], [0]) == [False]
    assert _off([(20.0, 3.5, 0.0)], [0]) == [True]  # bit 4's cells are two segments on
    # only the rear-left corner (9, 5.5) in the notch: off
    assert _off([(11.0, 4.5, 0.0)], [0]) == [True]
    # column -1 is outside the raster, even where the last column (bit 4) would be allowed
    assert _off([(1.5, 3.5, 0.0)], [1]) == [True]


def test_off_road_turns_the_footprint_with_the_heading():
    """At x = 1.5 the car's rear corners are at x = -0.5 (outside the raster) heading east, inside heading north
    (x = 0.5 .. 2.5, y = 1.5 .. 5.5); at y = 5.5 heading north its front corners are at y = 7.5 (off), heading east
    at y = 4.5 .. 6.5 (on)."""
    assert _off([(1.5, 3.5, 0.0)], [0]) == [True]
    assert _off([(1.5, 3.5, math.pi / 2)], [0]) == [False]
    assert _off([(5.0, 5.5, math.pi / 2)], [0]) == [True]
    assert _off([(5.0, 5.5, 0.0)], [0]) == [False]
    assert _off([(28.5, 3.5, 0.0)], [2]) == [True]  # x = 30.5: column 30, past the raster's 30 columns
    assert _off([(28.5, 3.5, math.pi / 2)], [2]) == [False]
    assert _off([(5.0, 10.0, 0.0)], [0]) == [True]  # rows 9..11 exist but are not road
    assert _off([(5.0, 12.5, 0.0)], [0]) == [True]  # y = 11.5 .. 13.5: past the raster's 12 rows
    # a car 1 m wide (hw 0.5) heading north at x = 0.75: its corners at x = 0.25 and 1.25, on
    assert _off([(0.75, 3.5, math.pi / 2)], [0], hw=0.5) == [False]
    assert _off([(0.25, 3.5, math.pi / 2)], [0], hw=0.5) == [True]


def test_off_road_at_45_degrees_finds_the_corner_over_the_edge():
    """Heading 45 deg at (5, 4): the corners are (5, 4) + (a hl c - b hw s, a hl s + b hw c), c = s = 1/sqrt 2:
    (5.71, 6.12), (7.12, 4.71), (2.88, 3.29), (4.29, 1.88), all below y = 7: on. At (5, 5) the first is at y = 7.12:
    off. Mirrored (heading -45 deg) at (5, 2.5): (7.12, 1.79), (5.71, 0.38), (4.29, 4.62), (2.88, 3.21): on; at
    (5, 1.5) the second is at y = -0.62: off."""
    assert _off([(5.0, 4.0, math.pi / 4)], [0]) == [False]
    assert _off([(5.0, 5.0, math.pi / 4)], [0]) == [True]
    assert _off([(5.0, 2.5, -math.pi / 4)], [0]) == [False]
    assert _off([(5.0, 1.5, -math.pi / 4)], [0]) == [True]
    # beside the notch, at (6.5, 3.5): the corners (7.21, 5.62), (8.62, 4.21), (4.38, 2.79), (5.79, 1.38) miss it;
    # a corner at (+2.12, +2.12), (8.62, 5.62), would be in it
    assert _off([(6.5, 3.5, math.pi / 4)], [0]) == [False]
    assert _off([(7.0, 4.5, math.pi / 4)], [0]) == [True]  # (7.71, 6.62) is road, (9.12, 5.21) is in the notch


def test_off_road_uses_the_rasters_origin_and_cell_size_and_answers_per_agent():
    # the raster moved to start at (100, 50): the same car at (105, 53.5) is on, at (5, 3.5) off the raster
    assert _off([(105.0, 53.5, 0.0), (5.0, 3.5, 0.0)], [0, 0], ox=100.0, oy=50.0) == [False, True]
    # 2 m cells: the road is y in [0, 14), bit 1 for x in [0, 20): a car at (12, 11) is on; with 1 m cells, off
    assert _off([(12.0, 11.0, 0.0)], [0], cell=2.0) == [False]
    assert _off([(12.0, 11.0, 0.0)], [0], cell=1.0) == [True]
    assert _off([(5.0, 3.5, 0.0), (5.0, 6.5, 0.0), (15.0, 3.5, 0.0)], [0, 0, 1]) == [False, True, False]


# ---- project_on_routes and points_ahead on hand-made polylines -----------------------------------------------
# route 0: (0, 0) -> (10, 0) -> (10, 10), an L turning left; route 1: a U-turn (0, 100) -> (50, 100) -> (50, 104)
# -> (0, 104), packed after it
PTS = np.array([[0, 0], [10, 0], [10, 10], [0, 100], [50, 100], [50, 104], [0, 104]], np.float64)
CUM = np.array([0, 10, 20, 0, 50, 54, 104], np.float64)
R_START, R_END = np.array([0, 3], np.int64), np.array([2, 6], np.int64)


def _project(px, py, route, hint, back=3, fwd=30):
    s, lat, vidx, tx, ty = K.project_on_routes(_f(*px), _f(*py), np.asarray(route, np.int64),
                                               np.asarray(hint, np.int64), PTS, CUM, R_START, R_END, back, fwd)
    return [tuple(float(v) for v in row) for row in zip(s, lat, vidx, tx, ty)]


def test_projection_on_an_l_gives_arc_length_signed_offset_piece_and_tangent():
    got = _project([4.0, 12.0, 8.0, -3.0, 9.0], [2.0, 5.0, -1.0, 1.0, 13.0], [0] * 5, [0] * 5)
    want = [(4.0, 2.0, 0, 1.0, 0.0),  # 2 m left of the first piece
            (15.0, -2.0, 1, 0.0, 1.0),  # 2 m right of the second (heading north, +x is right)
            (8.0, -1.0, 0, 1.0, 0.0),
            (0.0, 1.0, 0, 1.0, 0.0),  # before the start: the foot is clipped to the first vertex
            (20.0, 1.0, 1, 0.0, 1.0)]  # past the end: clipped to the last vertex, 1 m left of the last piece
    for g, w in zip(got, want):
        assert g == pytest.approx(w, abs=1e-12)


def test_projection_searches_only_the_window_around_the_hint():
    """On the U-turn, (5, 103) is 3 m from the outbound leg and 1 m from the way back: with the hint on the way
    back (vertex 5) and a window of one vertex each way, it projects there (s = 54 + 45, 1 m to the left of a car
    heading west); with the hint at the start and no look-ahead past the first leg, onto the outbound leg."""
    assert _project([5.0], [103.0], [1], [5], back=1, fwd=1)[0] == pytest.approx((99.0, 1.0, 5, -1.0, 0.0))
    assert _project([5.0], [103.0], [1], [3], back=0, fwd=0)[0] == pytest.approx((5.0, 3.0, 3, 1.0, 0.0))
    assert _project([5.0], [103.0], [1], [3], back=0, fwd=2)[0] == pytest.approx((99.0, 1.0, 5, -1.0, 0.0))
    # hint 5, back 0: the window is the last piece alone; back 2 reaches the outbound leg again
    assert _project([5.0], [100.5], [1], [5], back=0, fwd=5)[0] == pytest.approx((99.0, 3.5, 5, -1.0, 0.0))
    assert _project([5.0], [100.5], [1], [5], back=2, fwd=5)[0] == pytest.approx((5.0, 0.5, 3, 1.0, 0.0))
    # the window never leaves the route: route 0's last vertex (10, 10) and route 1's first (0, 100) are not joined
    assert _project([4.0], [60.0], [0], [0])[0] == pytest.approx((20.0, 6.0, 1, 0.0, 1.0))
    assert _project([-1.0], [99.0], [1], [3])[0] == pytest.approx((0.0, -1.0, 3, 1.0, 0.0))


def test_projection_of_each_point_on_its_own_route_and_a_tie_keeps_the_first_piece():
    got = _project([4.0, 5.0], [2.0, 103.0], [0, 1], [0, 5], back=1, fwd=1)
    assert got[0] == pytest.approx((4.0, 2.0, 0, 1.0, 0.0)) and got[1] == pytest.approx((99.0, 1.0, 5, -1.0, 0.0))
    # (13, -3) is sqrt 18 from the corner (10, 0) of both pieces: the first piece is kept
    assert _project([13.0], [-3.0], [0], [0])[0] == pytest.approx((10.0, -3.0, 0, 1.0, 0.0))


def test_projection_near_a_corner_takes_the_nearer_piece_even_when_only_slightly_nearer():
    """(10.5, 0.6) is 0.5 m from the second piece and sqrt 0.61 m from the first's end: the second (s = 10.6, 0.5 m
    right of a car heading north). (51, 102) projects on the U-turn's short piece at (50, 102): s = 52, 1 m right."""
    assert _project([10.5], [0.6], [0], [0])[0] == pytest.approx((10.6, -0.5, 1, 0.0, 1.0))
    assert _project([51.0], [102.0], [1], [4])[0] == pytest.approx((52.0, -1.0, 4, 0.0, 1.0))


def test_projection_on_a_diagonal_and_on_pieces_shorter_than_a_metre():
    """(0, 0) -> (3, 4) -> (6, 0): (1, 3) has its foot (1.8, 2.4) on the first piece (t = 0.6, s = 3), 1 m to the
    left; on 0.6 m pieces (0, 0) -> (0.6, 0) -> (0.6, 0.6), (0.2, 0.1) is at s = 0.2, 0.1 m left."""
    pts = np.array([[0, 0], [3, 4], [6, 0], [0, 0], [0.6, 0], [0.6, 0.6]], np.float64)
    cum = np.array([0, 5, 10, 0, 0.6, 1.2], np.float64)
    s, lat, vidx, tx, ty = K.project_on_routes(_f(1.0, 0.2), _f(3.0, 0.1), np.array([0, 1]), np.array([0, 3]),
                                               pts, cum, np.array([0, 3]), np.array([2, 5]), 3, 30)
    np.testing.assert_allclose(s, [3.0, 0.2], atol=1e-12)
    np.testing.assert_allclose(lat, [1.0, 0.1], atol=1e-12)
    assert list(vidx) == [0, 3]
    np.testing.assert_allclose(tx, [0.6, 1.0], atol=1e-12)
    np.testing.assert_allclose(ty, [0.8, 0.0], atol=1e-12)
    ahead = K.points_ahead(_f(0.0), _f(0.0), _f(0.0), np.array([1]), _f(0.0), _f(0.3, 0.9), pts, cum,
                           np.array([0, 3]), np.array([2, 5]))
    np.testing.assert_allclose(ahead[0], [[0.3, 0.0], [0.6, 0.3]], atol=1e-12)


def test_projection_skips_a_zero_length_piece():
    pts = np.array([[0, 0], [0, 0], [10, 0]], np.float64)
    cum = np.array([0, 0, 10], np.float64)
    s, lat, vidx, tx, ty = K.project_on_routes(_f(5.0, -2.0), _f(1.0, 0.0), np.zeros(2, np.int64),
                                               np.zeros(2, np.int64), pts, cum, np.array([0]), np.array([2]), 3, 30)
    assert list(s) == pytest.approx([5.0, 0.0]) and list(lat) == pytest.approx([1.0, 0.0])
    assert list(vidx) == [1, 0] and list(tx) == pytest.approx([1.0, 0.0]) and list(ty) == pytest.approx([0.0, 0.0])


def test_points_ahead_walks_the_route_and_extends_its_last_piece():
    """From (2, 1) heading east at s = 2 on the L: d = 3 is (5, 0), ego frame (3, -1); d = 12 is (10, 4): (8, 3);
    d = 26, past the end (s = 20), goes on straight to (10, 18): (8, 17); d = -5 stops at the start (0, 0): (-2,
    -1). Heading north the ego frame turns: (x, y) = (dy, -dx). The distances are walked in increasing order."""
    d = _f(-5.0, 3.0, 12.0, 26.0)
    east = K.points_ahead(_f(2.0), _f(1.0), _f(0.0), np.zeros(1, np.int64), _f(2.0), d, PTS, CUM, R_START, R_END)
    np.testing.assert_allclose(east[0], [[-2, -1], [3, -1], [8, 3], [8, 17]], atol=1e-12)
    north = K.points_ahead(_f(2.0), _f(1.0), _f(math.pi / 2), np.zeros(1, np.int64), _f(2.0), d, PTS, CUM, R_START,
                           R_END)
    np.testing.assert_allclose(north[0], [[-1, 2], [-1, -3], [3, -8], [17, -8]], atol=1e-12)
    # two vehicles on two routes: the second on the U-turn at s = 52 (on the short piece), d = 0 and 30:
    # (50, 102) and, 28 m along the way back, (22, 104), seen from (49, 102) heading north
    both = K.points_ahead(_f(2.0, 49.0), _f(1.0, 102.0), _f(0.0, math.pi / 2), np.array([0, 1], np.int64),
                          _f(2.0, 52.0), _f(0.0, 30.0), PTS, CUM, R_START, R_END)
    assert both.shape == (2, 2, 2)
    np.testing.assert_allclose(both[0], [[0, -1], [8, 21]], atol=1e-12)  # (2, 0) and (10, 22) from (2, 1)
    np.testing.assert_allclose(both[1], [[0, -1], [2, 27]], atol=1e-12)


# ---- observe and assess on a hand-made road --------------------------------------------------------------------
# route 0 runs north along x = 0: pieces (0, 0)-(0, 20), a 0.5 m piece to (0, 20.5) over which the left edge widens
# from 5.25 to 7.25 m, then to (0, 40); three 3.5 m lanes, the route in the middle one; segment 0 is the first piece
# (its end's bend: radius 100, direction 1, angle 180, all beyond their scales), segment 1 the rest. Route 1 runs
# north along x = 100 in 59 pieces of 1 m; its segments change at y = 7 and y = 41, so the piece a car is projected
# on shows in its next checkpoint.
def _road():
    pts = np.array([[0, 0], [0, 20], [0, 20.5], [0, 40]] + [[100, j] for j in range(60)], np.float64)
    cum = np.array([0, 20, 20.5, 40] + list(range(60)), np.float64)
    d_left = np.array([5.25, 5.25, 7.25, 7.25] + [1.75] * 60)
    d_right = np.array([5.25] * 4 + [1.75] * 60)
    seg_of_vertex = np.array([0, 1, 1, 1] + [0 if j <= 6 else 1 if j <= 40 else 2 for j in range(60)], np.int64)
    seg_end_xy = np.array([[[0, 20], [0, 40], [0, 0]], [[100, 7], [100, 41], [100, 59]]], np.float64)
    seg_bend = np.zeros((2, 3, 3))
    seg_bend[0, 0] = (100.0, 1.0, 180.0)
    raster = np.ones((80, 200), np.int64)  # everything is road for route 0's segment bits and route 1's
    return K.RouteGeometry(pts, cum, np.array([0, 4], np.int64), np.array([3, 63], np.int64), _f(40.0, 59.0),
                           d_left, d_right, seg_of_vertex, np.array([2, 3], np.int64),
                           np.array([[1, 1, 0], [1, 1, 1]], np.int64), seg_end_xy, seg_bend, raster,
                           -50.0, -10.0, 1.0, 3.5)


H_A = math.pi / 2 + 0.3
#: name: x, y, heading, previous heading, speed (m/s), steering, last action, route, hint
SCENE = {
    "A": (0.0, 20.25, H_A, H_A - 0.05, 30.0, 1.5, (0.2, -0.6), 0, 0),  # on the short piece, turned 0.3 rad left
    "B": (0.0, 10.0, 3.0, -3.0, 5.0, -0.5, (0.0, 0.0), 0, 0),  # heading 3 rad, after -3 rad: 0.28 rad across +-pi
    "C": (0.0, 30.0, math.pi / 2, math.pi / 2 - 2.0, 0.0, 0.0, (0.0, 0.0), 0, 0),  # turned 2 rad in a step
    "D": (-20.0, 10.0, math.pi / 2, math.pi / 2, 0.0, 0.0, (0.0, 0.0), 0, 0),  # 20 m left of the route
    "E": (20.0, 10.0, math.pi / 2, math.pi / 2, 0.0, 0.0, (0.0, 0.0), 0, 0),  # 20 m right
    "F": (100.0, 6.5, math.pi / 2, math.pi / 2, 0.0, 0.0, (0.0, 0.0), 1, 14),  # hint: route 1's vertex 10
    "G": (100.0, 45.5, math.pi / 2, math.pi / 2, 0.0, 0.0, (0.0, 0.0), 1, 14),
    "H": (0.0, 20.5, math.pi / 2, math.pi / 2, 0.0, 0.0, (0.0, 0.0), 0, 0),  # at the short piece's end (absent)
}


def _vehicles():
    cols = list(zip(*SCENE.values()))
    n = len(SCENE)
    present = np.array([name != "H" for name in SCENE])
    return K.Vehicles(_f(*cols[0]), _f(*cols[1]), _f(*cols[2]), _f(*cols[4]), _f(*cols[3]), _f(*cols[5]),
                      np.array(cols[6], np.float64), np.array(cols[7], np.int64), np.array(cols[8], np.int64),
                      present, np.full(n, HL), np.full(n, HW))


def _cp(v, h, bend=(0.0, 0.5, 0.5)):
    """A checkpoint's five floats: the world vector v (capped at 50 m) in the frame of heading h, then the bend's
    (a straight end: radius 0, direction 0, angle 0)."""
    v = np.asarray(v, float) * min(1.0, 50.0 / max(np.hypot(*v), 1e-12))
    fwd, lat = v[0] * math.cos(h) + v[1] * math.sin(h), -v[0] * math.sin(h) + v[1] * math.cos(h)
    return [(fwd / 50 + 1) / 2, (lat / 50 + 1) / 2, *bend]


def test_observe_on_the_hand_made_road():
    """Each of the first 19 floats by hand: edges (d - lat) / 18 and (d + lat) / 18 with the left edge interpolated
    along the short piece (6.25 m halfway), sin(h - route direction), speed and steering clipped at 1, the yaw rate
    of the wrapped heading change, the lateral offset from the nearest lane that exists (two lanes at most away
    from the route's lane, clipped beyond them), and the checkpoints of the segment the car is on and the next one
    (the last segment's end twice); the search window 3 vertices back, 30 on from the hint."""
    geo = _road()
    consts = K.ObsConstants(80 / 3.6, 0.1, 18.0, 50.0, 67.0, 72, 40.0)
    rows = ["A", "B", "C", "D", "E", "F", "G"]
    idx = np.array([list(SCENE).index(r) for r in rows], np.int64)
    obs, state = K.observe(idx, _vehicles(), geo, consts)
    assert obs.dtype == np.float32 and state.dtype == np.float32 and obs.shape == (7, 91) and state.shape == (7, 10)
    far = (1.0, 1.0, 1.0)  # radius 100 / 67, direction (1 + 1) / 2, angle (180 / 135 + 1) / 2: each clipped at 1
    want = {
        "A": [6.25 / 18, 5.25 / 18, math.sin(0.3) / 2 + 0.5, 1.0, 1.0, 0.6, 0.2, 0.05, 0.5,
              *_cp((0, 19.75), H_A), *_cp((0, 19.75), H_A)],
        "B": [5.25 / 18, 5.25 / 18, -math.cos(3.0) / 2 + 0.5, 19 / 81, 0.25, 0.5, 0.5, (2 * math.pi - 6) / 0.1 / 10,
              0.5, *_cp((0, 10), 3.0, far), *_cp((0, 30), 3.0)],
        "C": [7.25 / 18, 5.25 / 18, 0.5, 1 / 81, 0.5, 0.5, 0.5, 1.0, 0.5, *_cp((0, 10), math.pi / 2),
              *_cp((0, 10), math.pi / 2)],
        # 20 m left: the lane one to the left is the last, 16.5 m from its centre: clipped at 1
        "D": [0.0, 1.0, 0.5, 1 / 81, 0.5, 0.5, 0.5, 0.0, 1.0, *_cp((20, 10), math.pi / 2, far),
              *_cp((20, 30), math.pi / 2)],
        "E": [1.0, 0.0, 0.5, 1 / 81, 0.5, 0.5, 0.5, 0.0, 0.0, *_cp((-20, 10), math.pi / 2, far),
              *_cp((-20, 30), math.pi / 2)],
        # the window starts at vertex 7 (10 - 3): projected on (100, 7), segment 1, whose end is (100, 41)
        "F": [1.75 / 18, 1.75 / 18, 0.5, 1 / 81, 0.5, 0.5, 0.5, 0.0, 0.5,
              *_cp((0, 34.5), math.pi / 2), *_cp((0, 52.5), math.pi / 2)],
        # it ends with the piece from vertex 40 (10 + 30): projected on (100, 41), still segment 1
        "G": [1.75 / 18, 1.75 / 18, 0.5, 1 / 81, 0.5, 0.5, 0.5, 0.0, 0.5,
              *_cp((0, -4.5), math.pi / 2), *_cp((0, 13.5), math.pi / 2)],
    }
    for r, row in zip(rows, obs):
        np.testing.assert_allclose(row[:19], want[r], atol=2e-7, err_msg=r)
    x, y, h, v = (np.array([SCENE[r][k] for r in rows]) for k in (0, 1, 2, 4))
    np.testing.assert_allclose(state[:, :6], np.stack([x, y, np.cos(h), np.sin(h), v * np.cos(h), v * np.sin(h)], 1),
                               atol=1e-5)
    np.testing.assert_allclose(state[rows.index("F"), 6:], [0, 34.5, 0, 52.5], atol=1e-5)  # not capped


def test_assess_on_the_hand_made_road():
    """Progress and piece of each car (the same window as observe), no collision, nobody off the all-road raster, and
    success from the success line on: with 19.5 m, route 0's line is s = 20.5, where H stands exactly."""
    s, vidx, hit, off, succ = K.assess(np.arange(len(SCENE), dtype=np.int64), _vehicles(), _road(), 19.5)
    np.testing.assert_allclose(s, [20.25, 10, 30, 10, 10, 7, 41, 20.5], atol=1e-12)
    assert list(vidx) == [1, 0, 2, 0, 0, 11, 44, 1]
    assert not hit.any() and not off.any()
    assert list(succ) == [False, False, True, False, False, False, True, True]


def test_the_mutation_pass_copy_of_this_file_is_the_same_program():
    """tools/mutation.py hands mutmut kernels.py with each ``@njit(cache=True)`` moved to the file's end as
    ``name = njit(cache=True)(name)``: the same functions, statement for statement, none decorated, each wrapped."""
    import ast
    import importlib.util
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    spec = importlib.util.spec_from_file_location("mutation_tool", root / "tools" / "mutation.py")
    tool = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = tool  # its dataclass looks its module up there
    try:
        spec.loader.exec_module(tool)
    finally:
        del sys.modules[spec.name]
    src = (root / "coin_sumo" / "env" / "kernels.py").read_text()
    before, after = ast.parse(src), ast.parse(tool.unjit(src))
    jitted = [f.name for f in before.body if isinstance(f, ast.FunctionDef) and f.decorator_list]
    assert len(jitted) == 11 and "lidar" in jitted and "_sat_overlap" in jitted
    funcs = {f.name: f for f in after.body if isinstance(f, ast.FunctionDef)}
    for f in before.body:
        if isinstance(f, ast.FunctionDef):
            assert not funcs[f.name].decorator_list
            assert ast.dump(ast.Module(f.body, [])) == ast.dump(ast.Module(funcs[f.name].body, []))
    tail = [ast.unparse(s) for s in after.body[-len(jitted):]]
    assert tail == [f"{n} = njit(cache=True)({n})" for n in jitted]
    assert ast.dump(ast.Module(before.body[:5], [])) == ast.dump(ast.Module(after.body[:5], []))
