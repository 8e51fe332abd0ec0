"""The one synthetic joint-frame generator: benchmarks fill replays with it, tests feed methods with it.

The networks' cost does not depend on the values, only on the shapes, so benchmarks can time updates
on constructed frames; unit tests need a reproducible stream of plausible frames. Both use
:func:`synthetic_frames` (states in the world frame, SI units: positions in a square, unit heading,
velocities, extents; observations uniform in [0, 1] as the env's scaled ones are).
"""
from __future__ import annotations

from collections.abc import Iterator

import numpy as np

from coin_sumo.methods.base import ACT_DIM, OBS_DIM, STATE_DIM, JointFrame, Method


def synthetic_frames(n_frames: int, n_agents: int, seed: int = 0, *, min_agents: int | None = None,
                     spread_m: float = 30.0, speed_sd: float = 5.0, terminate_p: float = 0.1) -> Iterator[JointFrame]:
    """``n_frames`` frames of ``min_agents..n_agents`` agents each (a count drawn per frame; ``min_agents``
    = None means exactly ``n_agents``) spread over a +-``spread_m`` m square, velocity components
    N(0, ``speed_sd``) m/s, each row terminated with probability ``terminate_p``.

    One ``numpy`` generator seeded with ``seed`` draws everything in a fixed order, so a seed gives the
    same stream whatever the caller does with the frames.
    """
    rng = np.random.default_rng(seed)
    lo = n_agents if min_agents is None else min_agents
    for t in range(n_frames):
        n = int(rng.integers(lo, n_agents + 1))
        states = np.zeros((n, STATE_DIM), np.float32)
        states[:, :2] = rng.uniform(-spread_m, spread_m, (n, 2))
        h = rng.uniform(-np.pi, np.pi, n)
        states[:, 2], states[:, 3] = np.cos(h), np.sin(h)
        states[:, 4:6] = rng.normal(0, speed_sd, (n, 2))
        states[:, 6:] = rng.normal(0, 20, (n, 4))
        nstates = states.copy()
        nstates[:, :2] += states[:, 4:6] * 0.1  # one 0.1 s step of the velocity
        yield JointFrame(
            ids=[f"f{t}_{i}" for i in range(n)], obs=rng.uniform(0, 1, (n, OBS_DIM)).astype(np.float32),
            states=states, actions=rng.uniform(-1, 1, (n, ACT_DIM)).astype(np.float32),
            rewards=rng.normal(0, 1, n).astype(np.float32), global_reward=float(rng.normal()),
            terminated=rng.uniform(size=n) < terminate_p, truncated=np.zeros(n, bool),
            next_obs=rng.uniform(0, 1, (n, OBS_DIM)).astype(np.float32), next_states=nstates)


def feed_synthetic_frames(method: Method, n_frames: int, n_agents: int, seed: int = 0, **kw: float | int | None) -> None:
    """``method.observe`` every frame of ``synthetic_frames(n_frames, n_agents, seed, **kw)``."""
    for frame in synthetic_frames(n_frames, n_agents, seed, **kw):
        method.observe(frame)


#: the benchmarks' setting: every frame holds the full agent count, spread so that some but not all
#: pairs are within the 40 m neighbourhood, few rows ending
BENCH_FRAMES = {"spread_m": 60.0, "speed_sd": 6.0, "terminate_p": 0.02}

__all__ = ["BENCH_FRAMES", "feed_synthetic_frames", "synthetic_frames"]
