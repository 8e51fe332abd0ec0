"""The joint-frame replay buffer: frames stored once, agents indexed into them, a ring in agent transitions."""
from __future__ import annotations

import io

import numpy as np
import pytest
import torch

from coin_sumo.methods.base import JointFrame
from coin_sumo.methods.replay import JointReplay, frame_from_arrays

torch.set_num_threads(1)


def tagged_frame(t: int, n: int) -> JointFrame:
    """Frame t with n agents; every per-agent value encodes (t, i) so a gather can be checked exactly."""
    i = np.arange(n, dtype=np.float32)
    states = np.zeros((n, 10), np.float32)
    states[:, 0], states[:, 1] = t, i
    obs = np.zeros((n, 91), np.float32)
    obs[:, 0], obs[:, 1] = t / 1000.0, i / 100.0
    nobs = obs.copy()
    nobs[:, 2] = 0.5
    actions = np.stack([np.full(n, t / 1000.0), i / 100.0], 1).astype(np.float32)
    nstates = states.copy()
    nstates[:, 2] = 1.0
    return frame_from_arrays([f"a{t}_{k}" for k in range(n)], obs, states, actions, rewards=t + i / 100.0,
                             next_obs=nobs, next_states=nstates, terminated=i == 0, global_reward=-t)


def fill(buf: JointReplay, n_frames: int, seed: int = 0) -> dict[int, int]:
    rng = np.random.default_rng(seed)
    sizes = {}
    for t in range(n_frames):
        n = int(rng.integers(1, 9))
        sizes[t] = n
        buf.add(tagged_frame(t, n))
    return sizes


def test_budget_one_gb_per_million_agent_transitions():
    buf = JointReplay(1_000_000)  # preallocated lazily by numpy: cheap to construct
    assert buf.bytes_per_agent_transition() <= 1000
    # rows: obs + next obs 2*91*4, states + next 2*10*4, actions 8, reward 4, dones 2, row->frame 4;
    # frame table 12 per frame slot; nothing per other agent
    assert buf.bytes_per_agent_transition() == 2 * 364 + 80 + 8 + 4 + 2 + 4 + 12
    half = JointReplay(1000, obs_dtype=np.float16)
    assert half.bytes_per_agent_transition() == buf.bytes_per_agent_transition() - 364


def test_sample_gathers_exactly_the_other_agents_of_the_same_frame():
    buf = JointReplay(5000)
    sizes = fill(buf, 200)
    b = buf.sample(512, others=True, others_next_obs=True, rng=np.random.default_rng(1))
    t = b.states[:, 0].numpy().astype(int)
    i = b.states[:, 1].numpy().astype(int)
    m = b.others_mask.numpy()
    assert b.others_states.shape[1] == max(max(sizes.values()) - 1, 1)
    for r in range(b.batch_size):
        n = sizes[t[r]]
        assert m[r].sum() == n - 1
        other_t = b.others_states[r, m[r], 0].numpy()
        other_i = b.others_states[r, m[r], 1].numpy().astype(int)
        assert (other_t == t[r]).all()  # same frame
        assert sorted(other_i) == sorted(set(range(n)) - {i[r]})  # every other agent, ego excluded
        np.testing.assert_allclose(b.others_actions[r, m[r], 1].numpy(), other_i / 100.0, atol=1e-6)
        assert (b.others_next_states[r, m[r], 2] == 1.0).all()
        np.testing.assert_allclose(b.others_next_obs[r, m[r], 1].numpy(), other_i / 100.0, atol=1e-6)
        assert (b.others_states[r, ~m[r]] == 0).all() and (b.others_actions[r, ~m[r]] == 0).all()
    # ego fields are one agent's own transition
    np.testing.assert_allclose(b.rewards.numpy(), t + i / 100.0, rtol=1e-6)
    np.testing.assert_array_equal(b.global_rewards.numpy(), -t)
    np.testing.assert_array_equal(b.terminated.numpy(), (i == 0).astype(np.float32))
    np.testing.assert_allclose(b.obs[:, 0].numpy(), t / 1000.0, rtol=1e-6)
    assert (b.next_obs[:, 2] == 0.5).all()


def test_ring_overwrites_the_oldest_frames_and_keeps_frames_whole():
    cap = 64
    buf = JointReplay(cap)
    sizes = fill(buf, 300, seed=2)
    assert len(buf) <= cap
    live = sorted({int(buf.states[r, 0]) for r in range(cap) if buf.row_frame[r] >= 0})
    # the live frames are the most recent ones, consecutive, ending with the last frame added
    assert live[-1] == 299 and live == list(range(live[0], 300))
    assert len(buf) == sum(sizes[t] for t in live)
    assert len(buf) >= cap - 2 * 8  # at most a tail gap and one partly overwritten frame are lost
    b = buf.sample(400, rng=np.random.default_rng(0))
    t = b.states[:, 0].numpy().astype(int)
    assert set(t) <= set(live)
    for r in range(b.batch_size):
        assert int(b.others_mask[r].sum()) == sizes[t[r]] - 1  # complete frame
    assert buf.transitions_added == sum(sizes.values())


def test_state_dict_round_trip_weights_only():
    buf = JointReplay(100, seed=3)
    fill(buf, 60)
    f = io.BytesIO()
    torch.save(buf.state_dict(), f)
    f.seek(0)
    other = JointReplay(100, seed=99)
    other.load_state_dict(torch.load(f, weights_only=True))
    a, b = buf.sample(50), other.sample(50)
    np.testing.assert_array_equal(a.rows, b.rows)
    assert torch.equal(a.others_states, b.others_states)
    with pytest.raises(ValueError, match="capacity"):
        JointReplay(10).load_state_dict(buf.state_dict())


def test_edge_cases():
    buf = JointReplay(4)
    with pytest.raises(ValueError, match="empty"):
        buf.sample(2)
    buf.add(tagged_frame(0, 0))  # a step nobody acted in is not stored
    assert len(buf) == 0
    with pytest.raises(ValueError, match="does not fit"):
        buf.add(tagged_frame(0, 5))
    buf.add(tagged_frame(1, 1))  # a lone agent: others padded with one masked slot
    b = buf.sample(3)
    assert b.others_states.shape == (3, 1, 10) and not b.others_mask.any()


def test_state_normalisation_and_neighbour_matrix():
    from coin_sumo.methods.nets import neighbour_matrix, normalise_state

    s = np.array([[100, -50, 1, 0, 22.2, -11.1, 50, 25, -50, 0]], np.float32)
    np.testing.assert_allclose(normalise_state(s), [[1, -0.5, 1, 0, 1, -0.5, 1, 0.5, -1, 0]], rtol=1e-6)
    torch.testing.assert_close(normalise_state(torch.from_numpy(s)), torch.from_numpy(normalise_state(s)))
    pos = np.zeros((3, 10), np.float32)
    pos[1, 0], pos[2, 1] = 39.0, 41.0
    nm = neighbour_matrix(pos, 40.0)
    assert nm.tolist() == [[False, True, False], [True, False, False], [False, False, False]]
