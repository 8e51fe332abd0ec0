"""Benchmarks of the TD3 family for ``coin-bench perf`` (benchmarks, not timed tests).

- :func:`td3_family_update_times`: one update per method at batch 256 (N agents per frame), split
  into critic-only updates and updates that also carry the delayed actor step, plus the replay's
  bytes per agent transition.
- :func:`training_steps_per_second`: env steps per second of the whole training loop (env + act +
  observe + one update per env step) per method and scenario.
"""
from __future__ import annotations

import statistics
import tempfile
import time
from typing import Any

import numpy as np
import torch

from coin_sumo.methods.base import ACT_DIM, OBS_DIM, STATE_DIM, JointFrame, Method


def synthetic_frames(n_frames: int, num_agents: int, seed: int = 0, spread_m: float = 60.0) -> list[JointFrame]:
    """Frames of ``num_agents`` agents spread over a +-spread_m square (so some, not all, are within 40 m)."""
    rng = np.random.default_rng(seed)
    frames = []
    for t in range(n_frames):
        n = num_agents
        st = np.zeros((n, STATE_DIM), np.float32)
        st[:, :2] = rng.uniform(-spread_m, spread_m, (n, 2))
        h = rng.uniform(-np.pi, np.pi, n)
        st[:, 2], st[:, 3] = np.cos(h), np.sin(h)
        st[:, 4:6] = np.stack([np.cos(h), np.sin(h)], 1) * rng.uniform(0, 15, (n, 1))
        st[:, 6:] = rng.normal(0, 20, (n, 4))
        nst = st.copy()
        nst[:, :2] += st[:, 4:6] * 0.1
        frames.append(JointFrame(
            ids=[f"p{t}_{i}" for i in range(n)], obs=rng.uniform(0, 1, (n, OBS_DIM)).astype(np.float32),
            states=st, actions=rng.uniform(-1, 1, (n, ACT_DIM)).astype(np.float32),
            rewards=rng.normal(0, 1, n).astype(np.float32), global_reward=float(rng.normal()),
            terminated=rng.uniform(size=n) < 0.02, truncated=np.zeros(n, bool),
            next_obs=rng.uniform(0, 1, (n, OBS_DIM)).astype(np.float32), next_states=nst))
    return frames


def _make(name: str, device: str, seed: int, **overrides: Any) -> Method:
    """Build a method with the overrides its Config has (others are skipped: not every method has them)."""
    import dataclasses

    from coin_sumo.methods.registry import get_method, make_method

    fields = {f.name for f in dataclasses.fields(get_method(name).Config)}
    return make_method(name, device=device, seed=seed, **{k: v for k, v in overrides.items() if k in fields})


def _td3_family_names() -> list[str]:
    from coin_sumo.methods.registry import get_method, list_methods

    names = []
    for name, summary in list_methods():
        if summary.startswith("BROKEN"):
            continue
        cls = get_method(name)
        if not cls.on_policy and hasattr(cls.Config(), "policy_delay"):
            names.append(name)
    return names


def time_updates(method: Method, repeats: int = 20) -> dict[str, float]:
    """Time ``repeats`` consecutive ``update()`` calls (after 2 warm-up calls); ms."""
    for _ in range(2):
        method.update()
    delay = int(getattr(method.config, "policy_delay", 1) or 1)
    critic_only, with_actor, all_ = [], [], []
    for _ in range(repeats):
        t0 = time.perf_counter()
        stats = method.update()
        if method.device.type == "cuda":
            torch.cuda.synchronize()
        dt = (time.perf_counter() - t0) * 1e3
        all_.append(dt)
        # TD3Core carries the latest actor step's stats on every update, so "actor_loss" in stats says nothing
        # about this call: a TD3Core-like method's update counter does (a plugin without one falls back on it)
        n = getattr(method, "n_updates", None)
        actor_due = (n % delay == 0) if isinstance(n, int) else "actor_loss" in stats
        (with_actor if actor_due and delay > 1 else critic_only).append(dt)
    out = {"mean_ms": statistics.fmean(all_), "median_ms": statistics.median(all_), "repeats": repeats,
           "critic_only_calls": len(critic_only), "with_actor_calls": len(with_actor)}
    if critic_only:
        out["critic_only_ms"] = statistics.median(critic_only)
    if with_actor:
        out["with_actor_ms"] = statistics.median(with_actor)
    return out


def td3_family_update_times(methods: list[str] | None = None, batch_size: int = 256, num_agents: int = 40,
                            repeats: int = 20, device: str = "cpu", n_frames: int = 200,
                            seed: int = 0) -> dict[str, Any]:
    """One update's time per TD3-family method (paper defaults, batch ``batch_size``, ``num_agents`` per frame).

    :return: ``{"device", "batch_size", "num_agents", "torch_threads", "methods": {name: {"mean_ms",
        "median_ms", "critic_only_ms", "with_actor_ms", "replay_bytes_per_agent_transition",
        "replay_bytes_per_1m_transitions_gb"}}}``; a method that fails gets ``{"error": "..."}``.
    """
    frames = synthetic_frames(n_frames, num_agents, seed)
    res: dict[str, Any] = {"device": device, "batch_size": batch_size, "num_agents": num_agents,
                           "torch_threads": torch.get_num_threads(), "methods": {}}
    for name in methods or _td3_family_names():
        try:
            m = _make(name, device, seed, batch_size=batch_size, buffer_size=max(n_frames * num_agents, 10_000),
                      learning_starts=batch_size)
            for f in frames:
                m.observe(f)
            row = time_updates(m, repeats)
            if hasattr(m, "replay_bytes_per_agent_transition"):
                b = float(m.replay_bytes_per_agent_transition())
                row["replay_bytes_per_agent_transition"] = b
                row["replay_bytes_per_1m_transitions_gb"] = b * 1e6 / 1e9
            res["methods"][name] = row
        except Exception as exc:  # noqa: BLE001 - one broken method must not hide the others' numbers
            res["methods"][name] = {"error": f"{type(exc).__name__}: {exc}"}
    return res


def training_steps_per_second(methods: list[str] | None = None, scenarios: tuple[str, ...] = (
        "intersection", "roundabout", "bottleneck"), steps: int = 200, device: str = "cpu",
        seed: int = 0) -> dict[str, dict[str, float]]:
    """Env steps per second of the training loop (one update per env step after a short warm-up).

    Uses the paper's default networks and batch; learning starts after ``batch_size`` transitions so
    that almost every timed step includes an update. Episodes are cut at ``steps`` env steps.
    """
    from coin_sumo.train import train

    out: dict[str, dict[str, float]] = {}
    for name in methods or _td3_family_names():
        out[name] = {}
        for scenario in scenarios:
            m = _make(name, device, seed, buffer_size=100_000, learning_starts=256, warmup_transitions=256)
            with tempfile.TemporaryDirectory() as d:
                t0 = time.perf_counter()
                res = train(m, scenario, steps, seed, d, checkpoint_every=10**9)
                out[name][scenario] = res["env_steps"] / (time.perf_counter() - t0)
    return out


def format_update_times(res: dict[str, Any]) -> str:
    """Human-readable lines for ``coin-bench perf``."""
    lines = [f"TD3-family update at batch {res['batch_size']}, N = {res['num_agents']} "
             f"({res['device']}, {res['torch_threads']} torch threads):"]
    for name, r in res["methods"].items():
        if "error" in r:
            lines.append(f"  {name:<20} ERROR {r['error']}")
            continue
        parts = [f"mean {r['mean_ms']:7.1f} ms"]
        if "critic_only_ms" in r:
            parts.append(f"critic-only {r['critic_only_ms']:7.1f} ms")
        if "with_actor_ms" in r:
            parts.append(f"with actor {r['with_actor_ms']:7.1f} ms")
        if "replay_bytes_per_agent_transition" in r:
            parts.append(f"replay {r['replay_bytes_per_agent_transition']:.0f} B/agent transition "
                         f"({r['replay_bytes_per_1m_transitions_gb']:.2f} GB per 1M)")
        lines.append(f"  {name:<20} " + ", ".join(parts))
    return "\n".join(lines)


__all__ = ["format_update_times", "synthetic_frames", "td3_family_update_times", "time_updates",
           "training_steps_per_second"]
