"""What mixed traffic costs per env step: the env with ``background=0`` and with ``background=N`` on each
scenario, the same seed and random actions, alternately (0, N, 0, N, ...; each figure the least of its
rounds), beside the write-only mirror's own cost (raw libsumo replaying the background=0 run's calls).

``python -m coin_sumo.bench.perf.mixed [--steps S] [--background N] [--rounds R]`` prints the rows.
"""
from __future__ import annotations

import argparse
import time
from typing import Any

import numpy as np

import coin_sumo
from coin_sumo.bench.perf.env import random_policy
from coin_sumo.env.background import BACKGROUND
from coin_sumo.scenarios import BENCHMARK_SCENARIOS
from coin_sumo.sim.sumo import replay_raw


def _timed_run(env, steps: int, seed: int, record: bool = False) -> tuple[float, float, float, list | None]:
    """(seconds, mean live agents, mean running background vehicles, the libsumo trace if asked) of
    ``steps`` env steps with random actions (batched, so the figure is the env's), resetting when an episode ends."""
    policy = random_policy(seed)
    if record:
        env.sim.trace = []
    env.reset(seed=seed)
    live = running = 0
    t0 = time.perf_counter()
    for _ in range(steps):
        acts = policy(env, None)
        live += len(acts)
        env.step(acts)
        running += int(np.count_nonzero(env.kind == BACKGROUND)) if env.config.background else 0
        if not env.agents:
            env.reset(seed=seed + 1)
    elapsed = time.perf_counter() - t0
    trace, env.sim.trace = env.sim.trace, None
    return elapsed, live / steps, running / steps, trace


def mixed_perf(scenarios=BENCHMARK_SCENARIOS, background: int = 10, steps: int = 1000, seed: int = 0,
               rounds: int = 2) -> list[dict[str, Any]]:
    """Per scenario: env ms per step with background 0 and N, their ratio and difference, and the raw
    libsumo mirror's ms per step of the background=0 run (the part of a step SUMO takes without traffic)."""
    rows = []
    for scenario in scenarios:
        best = {0: float("inf"), background: float("inf")}
        means: dict[int, tuple[float, float]] = {}
        trace = None
        for r in range(rounds):
            for n in (0, background):
                env = coin_sumo.make_env(scenario, horizon=10**6, background=n)
                _timed_run(env, 50, seed)  # warm-up: numba compilation, caches
                t, live, running, tr = _timed_run(env, steps, seed, record=(n == 0 and r == 0))
                net_file, routes = env.sim.net_file, env.sim.routes
                env.close()
                best[n] = min(best[n], t)
                means[n] = (live, running)
                trace = tr if tr is not None else trace
        t_raw, raw_steps = replay_raw(net_file, routes, trace, seed)
        ms0, msn = 1e3 * best[0] / steps, 1e3 * best[background] / steps
        rows.append({
            "scenario": scenario, "background": background, "env_steps": steps, "rounds": rounds,
            "mean_live_agents_0": means[0][0], "mean_live_agents_n": means[background][0],
            "mean_running_background": means[background][1],
            "env_ms_per_step_0": ms0, "env_ms_per_step_n": msn, "extra_ms_per_step": msn - ms0,
            "n_over_0": msn / ms0, "raw_libsumo_mirror_ms_per_step": 1e3 * t_raw / raw_steps,
        })
    return rows


def format_mixed_rows(rows: list[dict[str, Any]]) -> str:
    head = (f"{'scenario':<13}{'bg':>4}{'live(0)':>9}{'live(N)':>9}{'bg run':>8}{'ms/step 0':>11}"
            f"{'ms/step N':>11}{'N/0':>7}{'+ms':>8}{'mirror ms':>11}")
    lines = [head, "-" * len(head)]
    for r in rows:
        lines.append(f"{r['scenario']:<13}{r['background']:>4}{r['mean_live_agents_0']:>9.1f}"
                     f"{r['mean_live_agents_n']:>9.1f}{r['mean_running_background']:>8.1f}"
                     f"{r['env_ms_per_step_0']:>11.3f}{r['env_ms_per_step_n']:>11.3f}{r['n_over_0']:>7.2f}"
                     f"{r['extra_ms_per_step']:>8.3f}{r['raw_libsumo_mirror_ms_per_step']:>11.3f}")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m coin_sumo.bench.perf.mixed", description=__doc__.split("\n")[0])
    p.add_argument("--steps", type=int, default=1000)
    p.add_argument("--background", type=int, default=10)
    p.add_argument("--rounds", type=int, default=2)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--scenarios", nargs="*", default=list(BENCHMARK_SCENARIOS))
    a = p.parse_args(argv)
    if a.steps < 1 or a.background < 1 or a.rounds < 1:
        p.error("--steps, --background and --rounds must be at least 1")
    bad = [s for s in a.scenarios if s not in BENCHMARK_SCENARIOS + ("straight",)]
    if bad:
        p.error(f"unknown scenario {bad[0]!r}; valid: {', '.join(BENCHMARK_SCENARIOS)}, straight")
    print(format_mixed_rows(mixed_perf(a.scenarios, a.background, a.steps, a.seed, a.rounds)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())


__all__ = ["format_mixed_rows", "mixed_perf"]
