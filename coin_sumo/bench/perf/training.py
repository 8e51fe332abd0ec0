"""Training env steps per second of every method, for ``coin-bench perf`` and the run-cost calibration.

A training env step is everything a run pays for per step (the loop of ``train.train`` on the one
rollout, without its log and checkpoint files): the env, acting, observing and the
method's updates (one TD3-family update per env step once the replay holds a batch; the PPO family's
update every rollout, CoPO's meta-gradient included). The rate is measured on the real scenarios
with each method's default config (overrides aside), so a run's cost follows from it.
Benchmarks, never timed tests.
"""
from __future__ import annotations

import time
from typing import Any

from coin_sumo.bench.perf.td3_updates import make_with, precision_of, td3_family_names

PPO_METHODS: tuple[str, ...] = ("ippo", "cppo", "mfpo", "copo")
SCENARIOS: tuple[str, ...] = ("intersection", "roundabout", "bottleneck")
#: the TD3 family starts learning after one batch, so nearly every timed step carries an update
TD3_QUICK_START: dict[str, Any] = {"buffer_size": 100_000, "learning_starts": 256, "warmup_transitions": 256}


def train_rate(method: Any, scenario: str, steps: int, seed: int = 0, num_agents: int | None = None,
               env_overrides: dict[str, Any] | None = None, from_first_update: bool = False) -> tuple[float, float]:
    """Env steps per second of wall time, and per second of process CPU time, of ``steps`` training env
    steps of ``method`` on ``scenario`` (the CPU-time rate is what a one-thread job gets from a core of its
    own: other processes on a shared machine take wall time from it, hardly CPU time).

    The training loop's work without its files: each step of :class:`~coin_sumo.rollout.Rollout` (env +
    act) is observed and followed by ``method.update()`` whenever ``method.update_due`` says so, as
    ``train.train`` does; episodes restart with the next seed until ``steps`` env steps are done.
    ``from_first_update``: the clocks start at the first update, and ``steps`` are counted from there (the
    TD3 family's warm-up steps without updates would make it look cheaper than its long run is)."""
    import coin_sumo
    from coin_sumo.rollout import Rollout, method_act

    env = coin_sumo.make_env(scenario, num_agents=num_agents, **(env_overrides or {}))
    act, env_steps, episode = method_act(method, deterministic=False), 0, 0
    try:
        t0, c0, timed, total = time.perf_counter(), time.process_time(), not from_first_update, steps
        while env_steps < total:
            for step in Rollout(env, act, seed + episode, episode=episode, max_steps=total - env_steps):
                method.observe(step.frame)
                env_steps += 1
                if method.update_due(env_steps):
                    method.update()
                    if not timed:  # the clocks start now: `steps` more env steps, each with its update
                        t0, c0, timed, total = time.perf_counter(), time.process_time(), True, env_steps + steps
            episode += 1
        n = steps if from_first_update else env_steps
        return n / (time.perf_counter() - t0), n / max(time.process_time() - c0, 1e-9)
    finally:
        env.close()


def training_steps_per_second(methods: list[str] | tuple[str, ...] | None = None,
                              scenarios: tuple[str, ...] | list[str] = SCENARIOS, steps: int = 200,
                              device: str = "cpu", seed: int = 0, precision: str | None = None,
                              num_agents: int | None = None, env_overrides: dict[str, Any] | None = None,
                              **config_overrides: Any) -> dict[str, dict[str, Any]]:
    """``{method: {scenario: training env steps per second of wall time, "precision": ..., "per_cpu_s":
    {scenario: env steps per second of process CPU time}}}`` over ``steps`` env steps.

    :param methods: default: every TD3-family method (which start learning after one batch: ``TD3_QUICK_START``).
    :param precision: given to the methods whose Config has it (None = their default); the row records the
        precision each method really ran in ("fp32" for the methods without the setting).
    :param config_overrides: go into every method's Config where it has the field (e.g. ``batch_size=256``).
    A method that fails gets ``{scenario: nan}`` and the error under ``"error"`` in its row.
    """
    out: dict[str, dict[str, Any]] = {}
    for name in methods if methods is not None else td3_family_names():
        out[name] = {}
        for scenario in scenarios:
            try:
                over = {**TD3_QUICK_START, **config_overrides, **({"precision": precision} if precision else {})}
                m = make_with(name, device, seed, **over)
                out[name]["precision"] = precision_of(m)
                out[name][scenario], cpu = train_rate(m, scenario, steps, seed, num_agents, env_overrides,
                                                      from_first_update=True)
                out[name].setdefault("per_cpu_s", {})[scenario] = cpu
            except Exception as exc:  # noqa: BLE001 - one broken method must not hide the others' numbers
                out[name][scenario] = float("nan")
                out[name]["error"] = f"{type(exc).__name__}: {exc}"
    return out


def ppo_training_steps_per_second(methods: tuple[str, ...] | list[str] = PPO_METHODS,
                                  scenarios: tuple[str, ...] | list[str] = SCENARIOS, steps: int = 2048,
                                  device: str = "cpu", seed: int = 0, num_agents: int | None = None,
                                  env_overrides: dict[str, Any] | None = None,
                                  **config_overrides: Any) -> dict[str, dict[str, Any]]:
    """The PPO family's rates: choose ``steps`` as a multiple of the batch size so every started rollout is
    also trained on (CoPO's default: an update every 1024 env steps)."""
    from coin_sumo.methods.registry import make_method

    out: dict[str, dict[str, Any]] = {}
    for name in methods:
        out[name] = {}
        for scenario in scenarios:
            try:
                m = make_method(name, device=device, seed=seed, **config_overrides)
                out[name][scenario], cpu = train_rate(m, scenario, steps, seed, num_agents, env_overrides)
                out[name].setdefault("per_cpu_s", {})[scenario] = cpu
            except Exception as exc:  # noqa: BLE001 - one broken method must not hide the others' numbers
                out[name][scenario] = float("nan")
                out[name]["error"] = f"{type(exc).__name__}: {exc}"
    return out


def format_training_rates(res: dict[str, dict[str, Any]], title: str) -> str:
    """One line per method: its precision (where it has one), env steps per second of wall time per scenario,
    then per second of process CPU time, and any error."""
    lines = [title]
    for name, row in res.items():
        cells = [f"{k} {v:7.1f}" for k, v in row.items() if k not in ("error", "precision", "per_cpu_s")]
        cpu = row.get("per_cpu_s", {})
        prec = f"{row['precision']:<5} " if "precision" in row else ""
        lines.append(f"  {name:<18} {prec}" + ", ".join(cells)
                     + ("  | per CPU second: " + ", ".join(f"{k} {v:.1f}" for k, v in cpu.items()) if cpu else "")
                     + (f"  ERROR {row['error']}" if "error" in row else ""))
    return "\n".join(lines)


def format_ppo_perf(res: dict[str, dict[str, Any]]) -> str:
    """Human-readable lines for ``coin-bench perf``."""
    return format_training_rates(res, "PPO-family training env steps/s (env + act + observe + updates, default configs):")


__all__ = ["PPO_METHODS", "SCENARIOS", "TD3_QUICK_START", "format_ppo_perf", "format_training_rates",
           "ppo_training_steps_per_second", "train_rate", "training_steps_per_second"]
