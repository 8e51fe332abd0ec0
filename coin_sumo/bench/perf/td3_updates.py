"""One update of every TD3-family method, timed for ``coin-bench perf`` (benchmarks, not timed tests).

:func:`td3_family_update_times` times updates at batch 256 (N agents per synthetic frame), split into
critic-only updates and updates that also carry the delayed actor step, with the replay's bytes per
agent transition.
"""
from __future__ import annotations

import dataclasses
import statistics
import time
from typing import Any

import torch

from coin_sumo.bench.perf.frames import BENCH_FRAMES, synthetic_frames
from coin_sumo.methods.base import Method


def make_with(name: str, device: str, seed: int, **overrides: Any) -> Method:
    """Build a method with the overrides its Config has (others are skipped: not every method has them)."""
    from coin_sumo.methods.registry import get_method, make_method

    fields = {f.name for f in dataclasses.fields(get_method(name).Config)}
    return make_method(name, device=device, seed=seed, **{k: v for k, v in overrides.items() if k in fields})


def precision_of(m: Any) -> str:
    """The precision a method's updates run in: its resolved setting, "fp32" where it has none."""
    p = getattr(m, "precision", None) or getattr(getattr(m, "config", None), "precision", None) or "fp32"
    return str(p)


def td3_family_names() -> list[str]:
    """The registered off-policy methods with a policy delay (ITD3, COIN and its variants, TraCo, plugins)."""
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
                            seed: int = 0, precision: str | None = None) -> dict[str, Any]:
    """One update's time per TD3-family method (paper defaults, batch ``batch_size``, ``num_agents`` per frame).

    :param precision: "fp32" | "bf16" | "auto" for the methods whose Config has ``precision`` (None = their default).
    :return: ``{"device", "batch_size", "num_agents", "torch_threads", "methods": {name: {"precision", "mean_ms",
        "median_ms", "critic_only_ms", "with_actor_ms", "replay_bytes_per_agent_transition",
        "replay_bytes_per_1m_transitions_gb"}}}``; a method that fails gets ``{"error": "..."}``.
    """
    frames = list(synthetic_frames(n_frames, num_agents, seed, **BENCH_FRAMES))
    res: dict[str, Any] = {"device": device, "batch_size": batch_size, "num_agents": num_agents,
                           "torch_threads": torch.get_num_threads(), "methods": {}}
    for name in methods if methods is not None else td3_family_names():
        try:
            m = make_with(name, device, seed, batch_size=batch_size, buffer_size=max(n_frames * num_agents, 10_000),
                          learning_starts=batch_size, **({"precision": precision} if precision else {}))
            for f in frames:
                m.observe(f)
            row: dict[str, Any] = {"precision": precision_of(m), **time_updates(m, repeats)}
            if hasattr(m, "replay_bytes_per_agent_transition"):
                b = float(m.replay_bytes_per_agent_transition())
                row["replay_bytes_per_agent_transition"] = b
                row["replay_bytes_per_1m_transitions_gb"] = b * 1e6 / 1e9
            res["methods"][name] = row
        except Exception as exc:  # noqa: BLE001 - one broken method must not hide the others' numbers
            res["methods"][name] = {"error": f"{type(exc).__name__}: {exc}"}
    return res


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
        lines.append(f"  {name:<20} {r.get('precision', 'fp32'):<5} " + ", ".join(parts))
    return "\n".join(lines)


__all__ = ["format_update_times", "make_with", "precision_of", "td3_family_names", "td3_family_update_times", "time_updates"]
