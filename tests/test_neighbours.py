"""The one "within radius" test (coin_sumo.methods.neighbours) and every method that uses it.

Each user is checked against a brute-force double loop over agents (math.dist, strict ``<``) and
against the code it replaced (copied here as it was), on random frames with padding.
"""
from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from baselines.ppo_common import nearest_neighbours, neighbour_mask
from baselines.traco import neighbour_mask as traco_mask
from coin_sumo.coin.networks import radius_adjacency
from coin_sumo.methods.neighbours import neighbour_matrix, squared_distances, within, within_radius
from coin_sumo.methods.nets import neighbour_matrix as nets_neighbour_matrix


def brute_force(pos: np.ndarray, radius: float) -> np.ndarray:
    """[N, N]: j != i and the Euclidean distance strictly below the radius, one pair at a time."""
    n = len(pos)
    out = np.zeros((n, n), bool)
    for i in range(n):
        for j in range(n):
            out[i, j] = i != j and math.dist(pos[i, :2], pos[j, :2]) < radius
    return out


def frame(rng: np.random.Generator, n: int, spread: float = 60.0) -> np.ndarray:
    """[n, 10] states whose x, y are spread over a square of side ``spread`` (other columns random)."""
    s = rng.normal(size=(n, 10)).astype(np.float32)
    s[:, :2] = rng.uniform(-spread / 2, spread / 2, size=(n, 2))
    return s


@pytest.mark.parametrize("n", [0, 1, 2, 17])
def test_neighbour_matrix_is_the_double_loop(n):
    rng = np.random.default_rng(n)
    for _ in range(5):
        s = frame(rng, n)
        for r in (5.0, 20.0, 40.0):
            np.testing.assert_array_equal(neighbour_matrix(s, r), brute_force(s.astype(np.float64), r))


def test_exactly_at_the_radius_is_outside_everywhere():
    """3-4-5 triangles on an integer grid: distances exactly 5 m, so every user says "not a neighbour"."""
    pos = np.zeros((4, 10), np.float32)
    pos[1, :2], pos[2, :2], pos[3, :2] = (3, 4), (-4, 3), (1, 1)  # 5, 5 from agent 0; agent 3 at sqrt(2)
    expect = brute_force(pos, 5.0)
    assert expect[0].tolist() == [False, False, False, True]
    assert neighbour_matrix(pos, 5.0).tolist() == expect.tolist()
    assert nets_neighbour_matrix(pos, 5.0).tolist() == expect.tolist()
    assert neighbour_mask(pos, 5.0).tolist() == expect.tolist()
    idx, valid = nearest_neighbours(pos, 5.0, 3)
    assert idx[0][valid[0]].tolist() == [3]
    t = torch.from_numpy(pos)
    tm = traco_mask(t, t[None].expand(4, -1, -1), torch.ones(4, 4, dtype=torch.bool), 5.0)
    assert tm[0].tolist() == [True, False, False, True]  # TraCo's mask keeps self (its caller masks it out)
    adj = radius_adjacency(t[None, :, :2], torch.ones(1, 4, dtype=torch.bool), 5.0)
    assert adj[0, 0].tolist() == [True, False, False, True]  # COIN's graph keeps the self loop
    # the one place that used <= before would have kept the 5 m pairs: the change is only at the tie
    old_coin = (t[:, None, :2] - t[None, :, :2]).pow(2).sum(-1) <= 25.0
    assert old_coin[0].tolist() == [True, True, True, True]


def test_numpy_and_torch_give_the_same_answer():
    rng = np.random.default_rng(3)
    a, b = rng.uniform(-50, 50, (2, 6, 9, 2)).astype(np.float32)
    got_np = within_radius(a, b, 30.0)
    got_t = within_radius(torch.from_numpy(a), torch.from_numpy(b), 30.0)
    assert got_np.shape == (6, 9, 9) and got_np.dtype == bool
    np.testing.assert_array_equal(got_t.numpy(), got_np)
    np.testing.assert_allclose(squared_distances(a, b)[2, 4, 7], ((a[2, 4] - b[2, 7]) ** 2).sum(), rtol=1e-6)
    assert bool(within(np.float64(899.999), 30.0)) and not bool(within(np.float64(900.0), 30.0))


# ---- each user still gets what it got before (the replaced code, copied as it was) ----------------
def old_nets(states, radius):
    p = np.asarray(states, np.float32)[:, :2]
    d2 = ((p[:, None, :] - p[None, :, :]) ** 2).sum(-1)
    out = d2 < radius * radius
    np.fill_diagonal(out, False)
    return out


def old_ppo_mask(positions, radius):
    p = np.asarray(positions, np.float64)[:, :2]
    d2 = ((p[:, None, :] - p[None, :, :]) ** 2).sum(-1)
    mask = d2 < radius * radius
    np.fill_diagonal(mask, False)
    return mask


def old_nearest(positions, radius, k):
    p = np.asarray(positions, np.float64)[:, :2]
    n = len(p)
    d = np.sqrt(((p[:, None, :] - p[None, :, :]) ** 2).sum(-1))
    d[np.arange(n), np.arange(n)] = np.inf
    d[d >= radius] = np.inf
    kk = min(k, max(n - 1, 0))
    idx = np.zeros((n, k), np.int64)
    valid = np.zeros((n, k), bool)
    if kk > 0:
        order = np.argsort(d, axis=1, kind="stable")[:, :kk]
        idx[:, :kk] = order
        valid[:, :kk] = np.isfinite(np.take_along_axis(d, order, 1))
    return idx, valid


def old_traco(ego, others, valid, radius):
    d2 = ((others[..., :2] - ego[:, None, :2]) ** 2).sum(-1)
    return valid & (d2 < radius * radius)


def old_coin(pos, mask, radius):
    d2 = (pos[:, :, None, :] - pos[:, None, :, :]).pow(2).sum(-1)
    return (d2 <= radius * radius) & mask[:, :, None] & mask[:, None, :]


@pytest.mark.parametrize("seed", range(4))
def test_every_user_gets_what_it_got_before(seed):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(2, 30))
    s = frame(rng, n, spread=100.0)
    for r in (10.0, 40.0):
        np.testing.assert_array_equal(nets_neighbour_matrix(s, r), old_nets(s, r))
        np.testing.assert_array_equal(neighbour_mask(s, r), old_ppo_mask(s, r))
        np.testing.assert_array_equal(neighbour_mask(s, r), brute_force(s.astype(np.float64), r))
        for k in (1, 4, n + 2):
            idx, valid = nearest_neighbours(s, r, k)
            oidx, ovalid = old_nearest(s, r, k)
            np.testing.assert_array_equal(valid, ovalid)
            np.testing.assert_array_equal(idx[valid], oidx[ovalid])
            bf = brute_force(s.astype(np.float64), r)
            assert (valid.sum(1) == np.minimum(bf.sum(1), k)).all()  # as many as there are, up to k
    # TraCo's training mask and COIN's graph: batches of padded frames
    b, m = 5, 12
    ego = torch.from_numpy(np.stack([frame(rng, 1, 100.0)[0] for _ in range(b)]))
    others = torch.from_numpy(np.stack([frame(rng, m, 100.0) for _ in range(b)]))
    valid = torch.from_numpy(rng.random((b, m)) < 0.7)
    for r in (10.0, 40.0):
        got = traco_mask(ego, others, valid, r)
        torch.testing.assert_close(got, old_traco(ego, others, valid, r))
        for i in range(b):
            pts = np.concatenate([ego[i:i + 1].numpy(), others[i].numpy()]).astype(np.float64)
            expect = brute_force(pts, r)[0, 1:] & valid[i].numpy()
            np.testing.assert_array_equal(got[i].numpy(), expect)
        pos = others[..., :2] * 0.5
        got_adj = radius_adjacency(pos, valid, r)
        torch.testing.assert_close(got_adj, old_coin(pos, valid, r))  # no pair at exactly r in random floats
        for i in range(b):
            bf = brute_force(pos[i].numpy().astype(np.float64), r) | np.eye(m, dtype=bool)
            vi = valid[i].numpy()
            np.testing.assert_array_equal(got_adj[i].numpy(), bf & vi[:, None] & vi[None, :])
