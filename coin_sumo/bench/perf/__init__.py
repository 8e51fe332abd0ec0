"""`coin-bench perf`: what the env and the methods cost on this machine, measured in one run.

- :mod:`.env`: the env's agent-steps per second beside raw libsumo making the same calls;
- :mod:`.coin_update`: one whole COIN update and its parts (``python -m coin_sumo.bench.perf.coin_update``);
- :mod:`.td3_updates`: one update of every TD3-family method and its replay bytes;
- :mod:`.training`: training env steps per second of every method on each scenario;
- :mod:`.frames`: the synthetic joint frames the update timings (and the tests) feed the methods.

Where a method has a ``precision`` setting, its costs are measured in fp32 and in bf16 in the same
run, alternately (fp32, bf16, fp32, bf16, ...; each figure the least of its rounds' medians, so the
figure least disturbed by other load is compared), with the bf16/fp32 ratios. The training rates
also go into a calibration file, from which ``coin-bench run --dry-run`` estimates a run's cost
(:mod:`coin_sumo.bench.cost`). Benchmarks, never timed tests; the figures live in docs/performance.md.
"""
from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

from coin_sumo.bench.perf.env import env_perf, format_env_rows
from coin_sumo.atomic import atomic_write_json

PRECISIONS: tuple[str, ...] = ("fp32", "bf16")


def write_json(data: dict[str, Any], path: Path) -> None:
    """The figures as JSON, written atomically."""
    atomic_write_json(Path(path), data)


def alternate(measure: Callable[[str], dict[str, Any]], precisions: tuple[str, ...] = PRECISIONS,
              rounds: int = 2) -> dict[str, dict[str, Any]]:
    """``measure(precision)`` for each precision in turn, ``rounds`` times; per precision the first round's
    result with every millisecond figure (a key containing ``_ms``) replaced by its least over the rounds."""
    runs: dict[str, list[dict[str, Any]]] = {p: [] for p in precisions}
    for _ in range(rounds):
        for p in precisions:
            runs[p].append(measure(p))
    return {p: _least_ms(rs) for p, rs in runs.items()}


def _least_ms(results: list[Any]) -> Any:
    """Merge results of one measurement: ms figures take their least value, nested dicts recursively."""
    first = results[0]
    if not isinstance(first, dict):
        return first
    out: dict[str, Any] = {}
    for k, v in first.items():
        vals = [r.get(k, v) for r in results if isinstance(r, dict)]
        if isinstance(v, dict):
            out[k] = _least_ms(vals)
        elif "_ms" in k and isinstance(v, float):
            out[k] = min(vals)
        else:
            out[k] = v
    return out


def ratios(a: dict[str, Any], b: dict[str, Any]) -> dict[str, float]:
    """``b[k] / a[k]`` for every millisecond figure (a key containing ``_ms``, the fastest-run ``*_min`` ones
    aside) present in both: the bf16/fp32 ratios when a is fp32."""
    return {k: b[k] / a[k] for k, v in a.items() if "_ms" in k and not k.endswith("_min")
            and isinstance(v, float) and isinstance(b.get(k), float) and v > 0}


def methods_perf(print_fn: Callable[[str], None] = print, train_steps: int = 200, ppo_steps: int = 1600,
                 scenarios: tuple[str, ...] | list[str] | None = None, device: str = "cpu", rounds: int = 2,
                 coin_repeats: int = 10, batch_size: int = 256, n_agents: int = 40,
                 methods: list[str] | None = None, coin_widths: tuple[str, ...] = ("paper", "narrow"),
                 coin_config: dict[str, Any] | None = None, train_config: dict[str, Any] | None = None,
                 ppo_config: dict[str, Any] | None = None) -> dict[str, Any]:
    """Method costs, in both precisions where a method has the setting: the machine's bf16 capability,
    COIN's whole update and its parts at each of ``coin_widths`` (batch ``batch_size``, N = ``n_agents``),
    one update of every TD3-family method (1 thread) with its replay bytes, and training env steps per
    second of every method (default: all registered TD3-family ones and the PPO family) on each scenario: the
    TD3 family in both precisions and, for the COIN family, at each of ``coin_widths`` (a row's name is then
    ``method@widths``); the PPO family in fp32. Updates and training run at one thread, as the benchmark's
    jobs do. ``coin_config``, ``train_config`` and ``ppo_config`` override configs (tests use small networks).
    """
    import torch

    from coin_sumo.bench.perf.td3_updates import td3_family_names
    from coin_sumo.bench.perf.training import PPO_METHODS, SCENARIOS
    from coin_sumo.methods.registry import get_method
    from coin_sumo.precision import bf16_capability
    from coin_sumo.threads import set_threads

    scen = tuple(scenarios or SCENARIOS)
    off = [n for n in methods if not get_method(n).on_policy] if methods else td3_family_names()
    ppo = [n for n in methods if get_method(n).on_policy] if methods else list(PPO_METHODS)
    cap = bf16_capability(device)
    print_fn(f"bf16 on {device}: {'a bf16 matrix engine' if cap['matrix_engine'] else 'no bf16 matrix engine'} "
             f"({cap['found']}); measured in fp32 and bf16, alternately, {rounds} rounds, least of the rounds")
    out: dict[str, Any] = {"bf16_capability": cap, "precisions": list(PRECISIONS), "rounds": rounds,
                           "train_env_steps": train_steps, "ppo_env_steps": ppo_steps, "coin_update": {}}
    for widths in (coin_widths if "coin" in off else ()):
        out["coin_update"][widths] = _coin_updates(print_fn, widths, batch_size, n_agents, coin_repeats, device,
                                                   rounds, coin_config)
    threads = torch.get_num_threads()
    set_threads(1)  # the jobs' setting (bench/jobs.py): torch and numba at one thread
    try:
        if off:
            out["td3_family_update"] = _td3_updates(print_fn, off, batch_size, n_agents, device, rounds)
            out["td3_family_training_env_steps_per_s"] = _td3_training(print_fn, off, scen, train_steps, device,
                                                                       coin_widths, train_config)
        from coin_sumo.bench.perf.training import (
            format_ppo_perf,
            ppo_training_steps_per_second,
        )

        if ppo:
            ppo_rates = ppo_training_steps_per_second(ppo, scen, ppo_steps, device, **(ppo_config or {}))
            print_fn(format_ppo_perf(ppo_rates))
            out["ppo_family_training_env_steps_per_s"] = ppo_rates
    finally:
        set_threads(threads)
    return out


def training_rates(print_fn: Callable[[str], None] = print, methods: list[str] | None = None,
                   scenarios: tuple[str, ...] | list[str] | None = None, train_steps: int = 200, ppo_steps: int = 1600,
                   device: str = "cpu", coin_widths: tuple[str, ...] = ("paper", "narrow")) -> dict[str, Any]:
    """Only the training rates of :func:`methods_perf` (what a run-cost calibration needs), at one thread."""
    from coin_sumo.bench.perf.td3_updates import td3_family_names
    from coin_sumo.bench.perf.training import (
        PPO_METHODS,
        SCENARIOS,
        format_ppo_perf,
        ppo_training_steps_per_second,
    )
    from coin_sumo.methods.registry import get_method
    from coin_sumo.threads import set_threads

    scen = tuple(scenarios or SCENARIOS)
    off = [n for n in methods if not get_method(n).on_policy] if methods else td3_family_names()
    ppo = [n for n in methods if get_method(n).on_policy] if methods else list(PPO_METHODS)
    set_threads(1)
    out: dict[str, Any] = {"train_env_steps": train_steps, "ppo_env_steps": ppo_steps}
    if off:
        out["td3_family_training_env_steps_per_s"] = _td3_training(print_fn, off, scen, train_steps, device,
                                                                   coin_widths, None)
    if ppo:
        out["ppo_family_training_env_steps_per_s"] = ppo_training_steps_per_second(ppo, scen, ppo_steps, device)
        print_fn(format_ppo_perf(out["ppo_family_training_env_steps_per_s"]))
    return out


def _coin_updates(print_fn: Callable[[str], None], widths: str, batch_size: int, n_agents: int, repeats: int,
                  device: str, rounds: int, config: dict[str, Any] | None) -> dict[str, Any]:
    """COIN's update at one width preset in both precisions (torch's threads as they are), with the ratios."""
    from coin_sumo.bench.perf.coin_update import coin_update_timing, format_timing

    by_p = alternate(lambda p: coin_update_timing(batch_size, n_agents, threads=None, repeats=repeats, device=device,
                                                  config={**(config or {}), "widths": widths, "precision": p}),
                     rounds=rounds)
    by_p["bf16_over_fp32"] = ratios(by_p["fp32"], by_p["bf16"])
    for p in PRECISIONS:
        print_fn(format_timing(by_p[p]))
    print_fn(format_ratios(f"COIN update at the {widths} widths", by_p["bf16_over_fp32"]))
    return by_p


def _td3_updates(print_fn: Callable[[str], None], names: list[str], batch_size: int, n_agents: int, device: str,
                 rounds: int) -> dict[str, Any]:
    """One update of each TD3-family method in both precisions, with the bf16/fp32 ratio of the mean."""
    from coin_sumo.bench.perf.td3_updates import (
        format_update_times,
        td3_family_update_times,
    )

    td3 = alternate(lambda p: td3_family_update_times(names, batch_size, n_agents, device=device, precision=p),
                    rounds=rounds)
    fp32 = td3["fp32"]["methods"]
    td3["bf16_over_fp32"] = {n: r["mean_ms"] / fp32[n]["mean_ms"] for n, r in td3["bf16"]["methods"].items()
                             if "mean_ms" in r and "mean_ms" in fp32.get(n, {})}
    for p in PRECISIONS:
        print_fn(format_update_times(td3[p]))
    print_fn(format_ratios("TD3-family update, mean over the delay cycle", td3["bf16_over_fp32"]))
    return td3


def _td3_training(print_fn: Callable[[str], None], names: list[str], scenarios: tuple[str, ...], steps: int,
                  device: str, coin_widths: tuple[str, ...], config: dict[str, Any] | None) -> dict[str, Any]:
    """Training env steps/s of each TD3-family method, method by method in fp32 then bf16."""
    import dataclasses

    from coin_sumo.bench.perf.training import (
        format_training_rates,
        training_steps_per_second,
    )
    from coin_sumo.methods.registry import get_method

    rates: dict[str, dict[str, Any]] = {p: {} for p in PRECISIONS}
    for name in names:
        has_widths = "widths" in {f.name for f in dataclasses.fields(get_method(name).Config)}
        for widths in (coin_widths if has_widths else (None,)):
            over = {**(config or {}), **({"widths": widths} if widths else {})}
            for p in PRECISIONS:
                r = training_steps_per_second([name], scenarios, steps, device, precision=p, **over)
                rates[p][f"{name}@{widths}" if widths else name] = r[name]
    for p in PRECISIONS:
        print_fn(format_training_rates(rates[p], f"TD3-family training env steps/s, {p} requested "
                                       "(env + act + observe + updates, paper configs):"))
    return rates


def format_ratios(title: str, r: dict[str, float]) -> str:
    """``title: bf16/fp32 key 0.42, ...`` (below 1: bf16 is faster)."""
    return f"{title}: bf16/fp32 " + ", ".join(f"{k} {v:.2f}" for k, v in r.items())


__all__ = ["PRECISIONS", "alternate", "env_perf", "format_env_rows", "format_ratios", "methods_perf", "ratios",
           "training_rates", "write_json"]
