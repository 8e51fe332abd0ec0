"""Env throughput against raw libsumo, measured in one run (targets: docs/design.md section 9).

For each scenario at its default agent count the env runs with random actions and with the
scripted driver; the random run's libsumo commands are recorded and replayed with bare libsumo
calls, so the ratio compares the env against exactly the same moves.
"""
from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np

import coin_sumo
from coin_sumo.scenarios import BENCHMARK_SCENARIOS
from coin_sumo.scripted import ScriptedDriver
from coin_sumo.sim.sumo import replay_raw


def timed_run(env, steps: int, seed: int, policy) -> tuple[float, int, int]:
    """(seconds, env steps, agent steps) of `steps` env steps, resetting when an episode ends."""
    obs, _ = env.reset(seed=seed)
    agent_steps = 0
    t0 = time.perf_counter()
    for _ in range(steps):
        acts = policy(env, obs)
        agent_steps += len(acts)
        obs, *_ = env.step(acts)
        if not env.agents:
            obs, _ = env.reset(seed=seed + 1)
    return time.perf_counter() - t0, steps, agent_steps


def random_policy(seed: int) -> Callable[[Any, Any], dict[str, np.ndarray]]:
    """Seeded random actions for every live agent (steering x 0.1, pedal in [-1, 1]), drawn in one batch per
    step so that the figure is the env's cost, not the sampler's; the env options' perfs use the same one."""
    rng = np.random.default_rng(seed)

    def policy(env, obs):
        return dict(zip(env.agents, rng.uniform(-1, 1, (len(env.agents), 2)) * (0.1, 1.0)))

    return policy


def env_perf(scenarios=BENCHMARK_SCENARIOS, steps: int = 1000, seed: int = 0) -> list[dict[str, Any]]:
    """Per scenario: agent-steps/s with random actions, the scripted driver and every agent at rest, and the
    random run's ms per env step beside raw libsumo replaying the same recorded calls."""
    rows = []
    for scenario in scenarios:
        env = coin_sumo.make_env(scenario, horizon=10**6)  # keep traffic dense for the whole run
        rand = random_policy(seed)

        def still_policy(env, obs):  # nobody moves or ends: exactly `agents` live agents every step
            return dict(zip(env.agents, np.zeros((len(env.agents), 2))))

        driver = ScriptedDriver()
        timed_run(env, 50, seed, rand)  # warm-up: numba compilation, caches
        t_still, _, ag_still = timed_run(env, steps, seed, still_policy)
        t_rand, n, ag_rand = timed_run(env, steps, seed, rand)
        env.sim.trace = []
        timed_run(env, steps, seed, random_policy(seed))  # the same episode again, recorded
        trace, env.sim.trace = env.sim.trace, None
        t_script, _, ag_script = timed_run(env, steps, seed, driver.act)
        net_file, routes = env.sim.net_file, env.sim.routes
        env.close()
        t_raw, raw_steps = replay_raw(net_file, routes, trace, seed)
        rows.append({
            "scenario": env.spec_.name, "agents": env.n_init, "env_steps": n,  # a scenario file's name, not its path
            "mean_live_agents": ag_rand / n,
            "random_agent_steps_per_s": ag_rand / t_rand,
            "scripted_agent_steps_per_s": ag_script / t_script,
            "all_live_agent_steps_per_s": ag_still / t_still,
            "env_ms_per_step": 1e3 * t_rand / n,
            "raw_libsumo_ms_per_step": 1e3 * t_raw / raw_steps,
            "env_over_raw_libsumo": t_rand / t_raw * raw_steps / n,
        })
    return rows


def format_env_rows(rows: list[dict[str, Any]]) -> str:
    head = (f"{'scenario':<13}{'agents':>7}{'live':>7}{'random ag-st/s':>16}{'scripted ag-st/s':>18}"
            f"{'all-live ag-st/s':>18}"
            f"{'env ms/step':>13}{'raw ms/step':>13}{'env/raw':>9}")
    lines = [head, "-" * len(head)]
    for r in rows:
        lines.append(f"{r['scenario']:<13}{r['agents']:>7}{r['mean_live_agents']:>7.1f}"
                     f"{r['random_agent_steps_per_s']:>16,.0f}{r['scripted_agent_steps_per_s']:>18,.0f}"
                     f"{r['all_live_agent_steps_per_s']:>18,.0f}"
                     f"{r['env_ms_per_step']:>13.3f}{r['raw_libsumo_ms_per_step']:>13.3f}"
                     f"{r['env_over_raw_libsumo']:>9.2f}")
    return "\n".join(lines)


__all__ = ["env_perf", "format_env_rows"]
