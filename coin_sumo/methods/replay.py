"""Joint-frame replay buffer for the TD3 family (ITD3, TraCo, COIN and its variants).

Why this layout: COIN's centralised critic needs, for every sampled ego transition, the states and
actions of ALL other agents at that step and the next (s_-i, a_-i, s'_-i, and o'_-i to compute the
target next actions a'_-i). Copying those per agent would cost about 4.6 GB per 1M agent
transitions (docs/design.md section 5.5). Instead each env step's joint frame is stored ONCE, as N
consecutive rows of flat preallocated per-agent arrays, plus one entry in a per-frame table
(offset, count, global reward). A sampled agent transition is a row; its frame's other rows are
gathered at sample time, padded to the batch's largest frame with a mask.

The ring is counted in agent transitions (rows). A frame never wraps around the end: if it does not
fit, the tail rows are dropped and writing restarts at row 0. Writing over any row of an old frame
invalidates that whole frame (so a sampled row always has its complete frame).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from coin_sumo.methods.base import ACT_DIM, OBS_DIM, STATE_DIM, JointFrame


@dataclass
class ReplayBatch:
    """A batch of B sampled (frame, agent) transitions, as torch tensors on one device.

    Ego fields are [B, ...]; ``others_*`` are [B, M, ...] with M = (largest frame in the batch) - 1
    (at least 1), ordered as in the frame with the ego removed; ``others_mask`` [B, M] is True where
    a real agent sits. ``others_next_obs`` is None unless requested (it is the largest field).
    """

    obs: torch.Tensor  #: [B, obs_dim]
    states: torch.Tensor  #: [B, state_dim]
    actions: torch.Tensor  #: [B, act_dim]
    rewards: torch.Tensor  #: [B] individual reward
    global_rewards: torch.Tensor  #: [B] the frame's global reward
    terminated: torch.Tensor  #: [B] float 0/1 (the TD target's done flag)
    truncated: torch.Tensor  #: [B] float 0/1 (bootstrapped; kept for analysis)
    next_obs: torch.Tensor  #: [B, obs_dim]
    next_states: torch.Tensor  #: [B, state_dim]
    others_states: torch.Tensor | None = None  #: [B, M, state_dim]
    others_actions: torch.Tensor | None = None  #: [B, M, act_dim]
    others_next_states: torch.Tensor | None = None  #: [B, M, state_dim]
    others_next_obs: torch.Tensor | None = None  #: [B, M, obs_dim] (only if requested)
    others_terminated: torch.Tensor | None = None  #: [B, M] float 0/1
    others_rewards: torch.Tensor | None = None  #: [B, M] individual rewards of the others
    others_mask: torch.Tensor | None = None  #: [B, M] bool, True = a real other agent
    rows: np.ndarray | None = None  #: [B] buffer rows of the egos (numpy, for bookkeeping)
    others_rows: np.ndarray | None = None  #: [B, M] buffer rows of the others, -1 = padding

    @property
    def batch_size(self) -> int:
        return int(self.obs.shape[0])


class JointReplay:
    """Fixed-capacity ring of joint frames; capacity counted in agent transitions.

    :param capacity: number of agent transitions (rows) kept.
    :param obs_dim, state_dim, act_dim: sizes of one agent's observation, state and action.
    :param obs_dtype: storage dtype of observations (float32, or float16 to halve the dominant cost;
        observations are in [0, 1]).
    :param seed: seed of the buffer's own sampling RNG (used when ``sample`` gets no ``rng``).
    """

    def __init__(self, capacity: int, obs_dim: int = OBS_DIM, state_dim: int = STATE_DIM,
                 act_dim: int = ACT_DIM, obs_dtype: Any = np.float32, seed: int = 0) -> None:
        if capacity < 1:
            raise ValueError("capacity must be >= 1")
        self.capacity = int(capacity)
        self.obs_dim, self.state_dim, self.act_dim = int(obs_dim), int(state_dim), int(act_dim)
        self.obs_dtype = np.dtype(obs_dtype)
        c = self.capacity
        # per-agent rows
        self.obs = np.zeros((c, obs_dim), self.obs_dtype)
        self.next_obs = np.zeros((c, obs_dim), self.obs_dtype)
        self.states = np.zeros((c, state_dim), np.float32)
        self.next_states = np.zeros((c, state_dim), np.float32)
        self.actions = np.zeros((c, act_dim), np.float32)
        self.rewards = np.zeros(c, np.float32)
        self.terminated = np.zeros(c, np.bool_)
        self.truncated = np.zeros(c, np.bool_)
        self.row_frame = np.full(c, -1, np.int32)  # frame slot of each row, -1 = empty/invalid
        # per-frame table (a frame has >= 1 row, so at most `capacity` frames are ever live)
        self.frame_offset = np.zeros(c, np.int32)
        self.frame_count = np.zeros(c, np.int32)
        self.frame_global_reward = np.zeros(c, np.float32)
        self.rng = np.random.default_rng(seed)
        self.write_row = 0  # next row to write
        self.high = 0  # rows [0, high) have ever been written
        self.frames_added = 0  # total frames ever added (frame slot = frames_added % capacity)
        self.transitions_added = 0  # total agent transitions ever added
        self.num_valid = 0  # live agent transitions

    # ---- sizes ----------------------------------------------------------------------------
    def __len__(self) -> int:
        return self.num_valid

    def nbytes(self) -> int:
        """Bytes held by all preallocated arrays."""
        return sum(getattr(self, n).nbytes for n in self._array_names())

    def bytes_per_agent_transition(self) -> float:
        """Storage per agent transition (all arrays / capacity): the <= 1000 B budget of docs/design.md section 9."""
        return self.nbytes() / self.capacity

    @staticmethod
    def _array_names() -> tuple[str, ...]:
        return ("obs", "next_obs", "states", "next_states", "actions", "rewards", "terminated",
                "truncated", "row_frame", "frame_offset", "frame_count", "frame_global_reward")

    # ---- writing --------------------------------------------------------------------------
    def _invalidate_frames(self, slots: np.ndarray) -> None:
        for s in np.unique(slots):
            if s < 0:
                continue
            n = int(self.frame_count[s])
            if n == 0:
                continue
            off = int(self.frame_offset[s])
            self.row_frame[off:off + n] = -1
            self.num_valid -= n
            self.frame_count[s] = 0

    def add(self, frame: JointFrame) -> None:
        """Store one joint frame (all its agents); frames with no agents are ignored."""
        n = len(frame.ids)
        if n == 0:
            return
        if n > self.capacity:
            raise ValueError(f"a frame of {n} agents does not fit a replay of capacity {self.capacity}")
        p = self.write_row
        if p + n > self.capacity:  # does not fit at the end: drop the tail, restart at row 0
            self._invalidate_frames(self.row_frame[p:self.high])
            p = 0
        self._invalidate_frames(self.row_frame[p:p + n])
        slot = self.frames_added % self.capacity
        self._invalidate_frames(np.array([slot]))  # the slot's previous frame, if still live
        sl = slice(p, p + n)
        self.obs[sl] = frame.obs
        self.next_obs[sl] = frame.next_obs
        self.states[sl] = frame.states
        self.next_states[sl] = frame.next_states
        self.actions[sl] = frame.actions
        self.rewards[sl] = frame.rewards
        self.terminated[sl] = frame.terminated
        self.truncated[sl] = frame.truncated
        self.row_frame[sl] = slot
        self.frame_offset[slot] = p
        self.frame_count[slot] = n
        self.frame_global_reward[slot] = frame.global_reward
        self.write_row = p + n
        self.high = max(self.high, p + n)
        self.frames_added += 1
        self.transitions_added += n
        self.num_valid += n

    # ---- sampling -------------------------------------------------------------------------
    def sample_rows(self, batch_size: int, rng: np.random.Generator | None = None) -> np.ndarray:
        """Uniform sample (with replacement) of ``batch_size`` live rows."""
        if self.num_valid == 0:
            raise ValueError("cannot sample from an empty replay buffer")
        rng = self.rng if rng is None else rng
        out = np.empty(0, np.int64)
        while out.size < batch_size:  # rejection of the few invalid rows (tail gaps); cheap
            cand = rng.integers(0, self.high, size=2 * (batch_size - out.size) + 8)
            out = np.concatenate([out, cand[self.row_frame[cand] >= 0]])
        return out[:batch_size]

    def others_rows(self, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """For ego rows [B]: the rows of the other agents of each ego's frame, [B, M] padded with -1, and the mask."""
        slots = self.row_frame[rows]
        off = self.frame_offset[slots].astype(np.int64)
        cnt = self.frame_count[slots].astype(np.int64)
        ego_pos = rows - off
        m = max(int(cnt.max()) - 1, 1)
        j = np.arange(m)[None, :]
        k = j + (j >= ego_pos[:, None])  # skip the ego's position in its frame
        mask = k < cnt[:, None]
        orows = np.where(mask, off[:, None] + k, -1)
        return orows, mask

    def gather(self, rows: np.ndarray, device: str | torch.device = "cpu", others: bool = True,
               others_next_obs: bool = False) -> ReplayBatch:
        """Build a :class:`ReplayBatch` for given ego rows."""
        dev = torch.device(device)

        def t(x: np.ndarray) -> torch.Tensor:
            x = np.ascontiguousarray(x)
            if x.dtype == np.bool_:
                x = x.astype(np.float32)
            elif x.dtype != np.float32 and x.dtype.kind == "f":
                x = x.astype(np.float32)
            return torch.from_numpy(x).to(dev, non_blocking=True)

        slots = self.row_frame[rows]
        batch = ReplayBatch(
            obs=t(self.obs[rows]), states=t(self.states[rows]), actions=t(self.actions[rows]),
            rewards=t(self.rewards[rows]), global_rewards=t(self.frame_global_reward[slots]),
            terminated=t(self.terminated[rows]), truncated=t(self.truncated[rows]),
            next_obs=t(self.next_obs[rows]), next_states=t(self.next_states[rows]), rows=rows,
        )
        if others:
            orows, mask = self.others_rows(rows)
            safe = np.where(mask, orows, 0)  # padded entries read row 0, then get masked to zero
            mf = mask[..., None]
            batch.others_states = t(np.where(mf, self.states[safe], 0.0).astype(np.float32))
            batch.others_actions = t(np.where(mf, self.actions[safe], 0.0).astype(np.float32))
            batch.others_next_states = t(np.where(mf, self.next_states[safe], 0.0).astype(np.float32))
            batch.others_terminated = t(self.terminated[safe] & mask)
            batch.others_rewards = t(np.where(mask, self.rewards[safe], 0.0).astype(np.float32))
            if others_next_obs:
                batch.others_next_obs = t(np.where(mf, self.next_obs[safe], 0).astype(np.float32))
            batch.others_mask = torch.from_numpy(mask).to(dev)
            batch.others_rows = orows
        return batch

    def sample(self, batch_size: int, device: str | torch.device = "cpu", others: bool = True,
               others_next_obs: bool = False, rng: np.random.Generator | None = None) -> ReplayBatch:
        """Sample ``batch_size`` agent transitions with (optionally) their frame's other agents."""
        return self.gather(self.sample_rows(batch_size, rng), device, others, others_next_obs)

    # ---- persistence ----------------------------------------------------------------------
    def state_dict(self) -> dict[str, Any]:
        """Arrays as tensors (only the written rows) + counters: loadable with weights_only=True."""
        h = self.high
        out: dict[str, Any] = {n: torch.from_numpy(getattr(self, n)[:h].copy()) for n in self._array_names()}
        out.update(capacity=self.capacity, write_row=self.write_row, high=h, frames_added=self.frames_added,
                   transitions_added=self.transitions_added, num_valid=self.num_valid,
                   rng=self.rng.bit_generator.state)
        return out

    def load_state_dict(self, state: dict[str, Any]) -> None:
        if int(state["capacity"]) != self.capacity:
            raise ValueError(f"replay capacity mismatch: checkpoint {state['capacity']} vs {self.capacity}")
        h = int(state["high"])
        for n in self._array_names():
            arr = getattr(self, n)
            arr[:] = 0 if n != "row_frame" else -1
            arr[:h] = state[n].numpy()
        self.write_row, self.high = int(state["write_row"]), h
        self.frames_added, self.transitions_added = int(state["frames_added"]), int(state["transitions_added"])
        self.num_valid = int(state["num_valid"])
        self.rng.bit_generator.state = state["rng"]


def frame_from_arrays(ids: list[str], obs: np.ndarray, states: np.ndarray, actions: np.ndarray,
                      rewards: np.ndarray, next_obs: np.ndarray, next_states: np.ndarray,
                      terminated: np.ndarray | None = None, truncated: np.ndarray | None = None,
                      global_reward: float | None = None) -> JointFrame:
    """Convenience constructor (tests, benchmarks): fills dones with False and global reward with the mean."""
    n = len(ids)
    return JointFrame(
        ids=list(ids), obs=np.asarray(obs, np.float32), states=np.asarray(states, np.float32),
        actions=np.asarray(actions, np.float32), rewards=np.asarray(rewards, np.float32),
        global_reward=float(np.mean(rewards)) if global_reward is None else float(global_reward),
        terminated=np.zeros(n, bool) if terminated is None else np.asarray(terminated, bool),
        truncated=np.zeros(n, bool) if truncated is None else np.asarray(truncated, bool),
        next_obs=np.asarray(next_obs, np.float32), next_states=np.asarray(next_states, np.float32),
    )


__all__ = ["JointReplay", "ReplayBatch", "frame_from_arrays"]
