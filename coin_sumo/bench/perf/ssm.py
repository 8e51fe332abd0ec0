"""What SUMO's SSM device (``make_env(..., ssm=True)``) costs the env, measured in one run.

Per scenario at its default agent count, the env runs the same random actions from the same seed
with ``ssm`` off and on, alternately (off, on, off, on: each figure the least of its rounds, so the
one least disturbed by other load is compared); the off run's libsumo calls are replayed with bare
libsumo (the mirror-only figure of ``coin-bench perf``'s env rows). The horizon is unbounded so the
per-step figure is the device's own work; what an episode end costs with ssm on (SUMO closed so it
writes the SSM file, the file read, SUMO started again instead of reloaded) is timed separately.
Run as ``python -m coin_sumo.bench.perf.ssm [--steps 1000] [--scenarios intersection,...]``.
"""
from __future__ import annotations

import os
import time
from typing import Any

import numpy as np

import coin_sumo
from coin_sumo.bench.cost import cpu_model
from coin_sumo.bench.perf.env import random_policy, timed_run
from coin_sumo.scenarios import BENCHMARK_SCENARIOS
from coin_sumo.sim.sumo import replay_raw


def _random_steps(env, steps: int, seed: int) -> float:
    """Seconds of ``steps`` env steps with the env perf's seeded random actions, from a reset."""
    return timed_run(env, steps, seed, random_policy(seed))[0]


def _episode_end_ms(scenario: str, ssm: bool, repeats: int, seed: int) -> float:
    """ms from a short episode's last step to the next reset's return (ssm: SUMO closes, the file is read,
    SUMO starts again; off: the reset reloads SUMO), the least over ``repeats``."""
    env = coin_sumo.make_env(scenario, ssm=ssm, horizon=1, max_agent_steps=1, allow_respawn=False)
    best = float("inf")
    try:
        env.reset(seed=seed)
        for _ in range(repeats):
            acts = {a: np.zeros(2) for a in env.agents}
            t0 = time.perf_counter()
            env.step(acts)  # every agent times out: the episode ends here
            env.episode_metrics()
            env.reset(seed=seed)
            best = min(best, time.perf_counter() - t0)
    finally:
        env.close()
    return 1e3 * best


def ssm_perf(scenarios=BENCHMARK_SCENARIOS, steps: int = 1000, seed: int = 0, rounds: int = 2) -> list[dict[str, Any]]:
    """Per scenario: env ms per step with ssm off and on (same seed and actions), their ratio, raw libsumo
    replaying the off run's calls, and the extra cost of an episode end with ssm on."""
    rows = []
    for scenario in scenarios:
        times: dict[bool, list[float]] = {False: [], True: []}
        for k in range(rounds + 1):  # the extra last run (off, untimed) records the calls raw libsumo replays
            for ssm in (False, True) if k < rounds else (False,):
                env = coin_sumo.make_env(scenario, horizon=10**6, ssm=ssm)  # dense traffic the whole run
                try:
                    _random_steps(env, 50, seed)  # warm-up: numba compilation, caches
                    if k == rounds:
                        env.sim.trace = []
                        _random_steps(env, steps, seed)
                        trace = env.sim.trace
                    else:
                        times[ssm].append(_random_steps(env, steps, seed))
                    net_file, routes, agents = env.sim.net_file, env.sim.routes, env.n_init
                finally:
                    env.close()
        t_raw, raw_steps = replay_raw(net_file, routes, trace, seed)
        off, on = min(times[False]), min(times[True])
        end_off, end_on = _episode_end_ms(scenario, False, 5, seed), _episode_end_ms(scenario, True, 5, seed)
        rows.append({"scenario": scenario, "agents": agents, "env_steps": steps,
                     "env_ms_per_step_ssm_off": 1e3 * off / steps, "env_ms_per_step_ssm_on": 1e3 * on / steps,
                     "ssm_on_over_off": on / off, "raw_libsumo_ms_per_step": 1e3 * t_raw / raw_steps,
                     "episode_end_ms_ssm_off": end_off, "episode_end_ms_ssm_on": end_on})
    return rows


def format_ssm_rows(rows: list[dict[str, Any]]) -> str:
    head = (f"{'scenario':<13}{'agents':>7}{'off ms/step':>13}{'on ms/step':>12}{'on/off':>8}{'raw ms/step':>13}"
            f"{'ep-end off ms':>15}{'ep-end on ms':>14}")
    lines = [head, "-" * len(head)]
    for r in rows:
        lines.append(f"{r['scenario']:<13}{r['agents']:>7}{r['env_ms_per_step_ssm_off']:>13.3f}"
                     f"{r['env_ms_per_step_ssm_on']:>12.3f}{r['ssm_on_over_off']:>8.2f}"
                     f"{r['raw_libsumo_ms_per_step']:>13.3f}{r['episode_end_ms_ssm_off']:>15.1f}"
                     f"{r['episode_end_ms_ssm_on']:>14.1f}")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    """``python -m coin_sumo.bench.perf.ssm [--steps N] [--scenarios a,b] [--rounds R]``."""
    import argparse

    p = argparse.ArgumentParser(description="env ms per step with SUMO's SSM device off and on")
    p.add_argument("--steps", type=int, default=1000)
    p.add_argument("--rounds", type=int, default=2)
    p.add_argument("--scenarios", default=",".join(BENCHMARK_SCENARIOS))
    args = p.parse_args(argv)
    rows = ssm_perf(tuple(s for s in args.scenarios.split(",") if s), args.steps, rounds=args.rounds)
    print(f"SSM device cost ({cpu_model()}, {os.cpu_count()} cores, load average {os.getloadavg()[0]:.1f})")
    print(format_ssm_rows(rows))


if __name__ == "__main__":  # python -m coin_sumo.bench.perf.ssm
    main()


__all__ = ["format_ssm_rows", "ssm_perf"]
