"""Training throughput of the PPO family for ``coin-bench perf`` (a benchmark, not a timed test).

:func:`ppo_training_steps_per_second` runs the real training loop (env + act + observe + the PPO
updates, CoPO's meta-gradient included) with each method's default config (CoPO's: an update every
1024 env steps over every agent transition in them) and reports env steps per second per scenario.
Choose ``steps`` as a multiple of the batch size so every started rollout is also trained on.
"""
from __future__ import annotations

import tempfile
import time
from typing import Any

PPO_METHODS: tuple[str, ...] = ("ippo", "cppo", "mfpo", "copo")
SCENARIOS: tuple[str, ...] = ("intersection", "roundabout", "bottleneck")


def ppo_training_steps_per_second(methods: tuple[str, ...] | list[str] = PPO_METHODS,
                                  scenarios: tuple[str, ...] | list[str] = SCENARIOS, steps: int = 2048,
                                  device: str = "cpu", seed: int = 0, num_agents: int | None = None,
                                  env_overrides: dict[str, Any] | None = None,
                                  **config_overrides: Any) -> dict[str, dict[str, float]]:
    """``{method: {scenario: training env steps per second}}`` over ``steps`` env steps of ``train()``.

    ``config_overrides`` go into every method's Config (e.g. ``batch_size=256`` for a quick look);
    a method that fails gets ``{scenario: nan}`` and the error under ``"error"`` in its row.
    """
    from coin_sumo.methods.registry import make_method
    from coin_sumo.train import train

    out: dict[str, dict[str, Any]] = {}
    for name in methods:
        out[name] = {}
        for scenario in scenarios:
            try:
                m = make_method(name, device=device, seed=seed, **config_overrides)
                with tempfile.TemporaryDirectory() as d:
                    t0 = time.perf_counter()
                    res = train(m, scenario, steps, seed, d, num_agents=num_agents, env_overrides=env_overrides,
                                checkpoint_every=10**9)
                    out[name][scenario] = res["env_steps"] / (time.perf_counter() - t0)
            except Exception as exc:  # noqa: BLE001 - one broken method must not hide the others' numbers
                out[name][scenario] = float("nan")
                out[name]["error"] = f"{type(exc).__name__}: {exc}"
    return out


def format_ppo_perf(res: dict[str, dict[str, Any]]) -> str:
    """Human-readable lines for ``coin-bench perf``."""
    lines = ["PPO-family training env steps/s (env + act + observe + updates, default configs):"]
    for name, row in res.items():
        cells = [f"{k} {v:7.1f}" for k, v in row.items() if k != "error"]
        lines.append(f"  {name:<6} " + ", ".join(cells) + (f"  ERROR {row['error']}" if "error" in row else ""))
    return "\n".join(lines)


__all__ = ["PPO_METHODS", "SCENARIOS", "format_ppo_perf", "ppo_training_steps_per_second"]
