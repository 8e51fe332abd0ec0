"""The TD3 family's update schedule: one update per env step, or Algorithm 1's inner loop (one mini-batch
and update per agent of the step), counted against the frames the training loop actually handed over."""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
import torch

sys.path.insert(0, str(Path(__file__).parent))
from method_harness import ToyRespawnEnv, feed_random_frames  # noqa: E402

from coin_sumo.methods.registry import make_method  # noqa: E402
from coin_sumo.train import train  # noqa: E402

torch.set_num_threads(1)
SMALL = dict(hidden=16, batch_size=8, buffer_size=5000, warmup_transitions=0, learning_starts=8, policy_delay=3)


class CountingITD3:
    """Wraps an ITD3 to record, from the outside, the agent count of every observed frame and the critic
    steps of every update call."""

    def __init__(self, **cfg):
        self.m = make_method("itd3", device="cpu", seed=0, **{**SMALL, **cfg})
        self.frame_sizes: list[int] = []
        self.calls: list[tuple[int, int]] = []  # (agents of the last frame, critic steps taken)

    def __getattr__(self, name):
        return getattr(self.m, name)

    def observe(self, frame):
        self.frame_sizes.append(len(frame))
        self.m.observe(frame)

    def update(self):
        before = self.m.n_updates
        stats = self.m.update()
        self.calls.append((self.frame_sizes[-1], self.m.n_updates - before))
        return stats


@pytest.mark.parametrize("schedule,gradient_steps", [("per_env_step", 1), ("per_env_step", 2), ("per_agent", 1),
                                                      ("per_agent", 2)])
def test_gradient_steps_per_update_call(schedule, gradient_steps):
    m = make_method("itd3", device="cpu", seed=0, update_schedule=schedule, gradient_steps=gradient_steps, **SMALL)
    feed_random_frames(m, 30, n_agents=7, seed=1)
    for n in (1, 4, 7):  # the last frame has n agents
        m.observe(_frame(n))
        before = m.n_updates
        stats = m.update()
        expect = gradient_steps * (n if schedule == "per_agent" else 1)
        assert m.n_updates - before == expect == stats["gradient_steps"]


def _frame(n: int):
    from coin_sumo.methods.replay import frame_from_arrays

    rng = np.random.default_rng(n)
    return frame_from_arrays([f"x{n}_{i}" for i in range(n)], rng.uniform(0, 1, (n, 91)), rng.normal(0, 10, (n, 10)),
                             rng.uniform(-1, 1, (n, 2)), rng.normal(size=n), rng.uniform(0, 1, (n, 91)),
                             rng.normal(0, 10, (n, 10)))


def test_per_agent_schedule_in_the_training_loop_follows_each_frames_agent_count(tmp_path):
    """Under the training loop with agents appearing and leaving (the toy respawn env), every update call takes
    one critic step per agent of the frame just observed; per env step, one."""
    counts = {}
    for schedule in ("per_agent", "per_env_step"):
        w = CountingITD3(update_schedule=schedule)
        train(w, "toy", 60, 0, tmp_path / schedule, env_fn=lambda: ToyRespawnEnv(), checkpoint_every=10**9)
        assert w.calls and len(set(n for n, _ in w.calls)) > 1  # the agent count did change
        for n, steps in w.calls:
            assert steps == (n if schedule == "per_agent" else 1)
        counts[schedule] = w.m.n_updates
        assert w.m.n_updates == sum(s for _, s in w.calls)
    assert counts["per_agent"] > 2 * counts["per_env_step"]


def test_unknown_schedule_is_refused():
    with pytest.raises(ValueError, match="update_schedule"):
        make_method("itd3", device="cpu", update_schedule="per_agent_step")
