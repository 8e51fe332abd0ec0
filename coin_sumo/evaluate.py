"""The test protocol: run a trained policy deterministically on fixed test seeds.

Test episode (k, j) = the policy of train seed k on test seed j, for every method alike: this is
what pairs episodes across methods for the paired t-tests (docs/design.md section 6). Actions are the
deterministic policy (no exploration noise). The result is plain data (lists and dicts of python
scalars) that the results store writes: one row of the six metrics per episode, the trajectories
(per agent id: (step, x, y) per step) and the collision points (x, y from the agent's state on its
collision step).
"""
from __future__ import annotations

import csv
import json
import os
import time
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

import numpy as np

from coin_sumo.methods.base import Method
from coin_sumo.train import METRIC_KEYS, agent_states, stack_rows

COUNT_KEYS = ("agents", "successes", "collisions", "off_roads", "timeouts")


def run_episode(method: Method, env: Any, seed: int, record_trajectories: bool = True,
                max_steps: int | None = None) -> dict[str, Any]:
    """One deterministic test episode on ``env`` reset with ``seed``; returns metrics, trajectories, collisions."""
    obs_d, info_d = env.reset(seed=int(seed))
    traj: dict[str, list[tuple[int, float, float]]] = {}
    collisions: list[dict[str, Any]] = []
    outcomes: dict[str, str] = {}
    seen: set[str] = set(env.agents)
    if record_trajectories:
        for a in env.agents:
            s = info_d[a]["state"]
            traj[a] = [(0, float(s[0]), float(s[1]))]
    t = 0
    t0 = time.perf_counter()
    while env.agents and (max_steps is None or t < max_steps):
        ids = list(env.agents)
        obs = stack_rows(obs_d, ids, "observation")
        states = agent_states(info_d, ids)
        actions = method.act(obs, ids, states, deterministic=True)
        obs_d, _, _, _, info_d = env.step({a: actions[i] for i, a in enumerate(ids)})
        t += 1
        for a, info in info_d.items():
            seen.add(a)
            s = info.get("state")
            if record_trajectories and s is not None:
                traj.setdefault(a, []).append((t, float(s[0]), float(s[1])))
            oc = info.get("outcome")
            if oc is not None:
                outcomes[a] = oc
                if oc == "collision" and s is not None:
                    collisions.append({"agent": a, "step": t, "x": float(s[0]), "y": float(s[1])})
    metrics = env.episode_metrics() if hasattr(env, "episode_metrics") else {}
    row: dict[str, Any] = {"seed": int(seed), "steps": t, "agents_seen": len(seen),
                           "wall_s": round(time.perf_counter() - t0, 3)}
    for k in METRIC_KEYS:
        row[k] = _py(metrics.get(k, float("nan")))
    for k, v in metrics.items():  # counts and anything else the env reports
        if k not in row:
            row[k] = _py(v)
    return {"row": row, "trajectories": traj, "collisions": collisions, "outcomes": outcomes}


def _py(v: Any) -> Any:
    if isinstance(v, np.generic):
        return v.item()
    return v


def evaluate(method: Method, scenario: str, test_seeds: Iterable[int], num_agents: int | None = None,
             env_overrides: dict[str, Any] | None = None, record_trajectories: bool = True,
             env_fn: Callable[[], Any] | None = None) -> dict[str, Any]:
    """Run ``method`` deterministically on each test seed; one episode per seed.

    :return: ``{"episodes": [row, ...], "trajectories": {seed: {agent: [(step, x, y), ...]}},
        "collisions": [{"seed", "agent", "step", "x", "y"}, ...], "scenario", "method", "num_agents"}``.
        Each row has method, scenario, seed, initial_agents (the episode's initial agent count),
        agents_seen, steps, the six metrics and the env's counts (num_agents = agents counted, ...).
    """
    if env_fn is not None:
        env = env_fn()
    else:
        from coin_sumo import make_env

        env = make_env(scenario, num_agents=num_agents, **(env_overrides or {}))
    rows: list[dict[str, Any]] = []
    trajectories: dict[int, dict[str, list[tuple[int, float, float]]]] = {}
    collisions: list[dict[str, Any]] = []
    try:
        for seed in test_seeds:
            ep = run_episode(method, env, int(seed), record_trajectories)
            initial = num_agents if num_agents is not None else getattr(env, "num_agents_initial", None)
            row = {"method": method.name, "scenario": scenario, "initial_agents": initial, **ep["row"]}
            rows.append(row)
            if record_trajectories:
                trajectories[int(seed)] = ep["trajectories"]
            collisions += [{"seed": int(seed), **c} for c in ep["collisions"]]
    finally:
        env.close()
    return {"method": method.name, "scenario": scenario, "num_agents": num_agents, "episodes": rows,
            "trajectories": trajectories, "collisions": collisions}


def write_evaluation(result: dict[str, Any], out_dir: str | Path) -> dict[str, str]:
    """Write ``test_episodes.csv``, ``collisions.csv`` and ``trajectories.json`` atomically (single-job CLI)."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = {}
    rows = result["episodes"]
    cols: list[str] = []
    for r in rows:
        cols += [k for k in r if k not in cols]
    _atomic_csv(out / "test_episodes.csv", cols, rows)
    paths["episodes"] = str(out / "test_episodes.csv")
    _atomic_csv(out / "collisions.csv", ["seed", "agent", "step", "x", "y"], result["collisions"])
    paths["collisions"] = str(out / "collisions.csv")
    if result.get("trajectories"):
        _atomic(out / "trajectories.json",
                lambda fh: fh.write(json.dumps({str(k): v for k, v in result["trajectories"].items()})))
        paths["trajectories"] = str(out / "trajectories.json")
    return paths


def _atomic(path: Path, write: Callable[[Any], Any]) -> None:
    """Write through a temporary file + os.replace; a failed write (a full disk) removes the temporary
    file and raises an OSError naming ``path``."""
    tmp = path.with_name(f".{path.name}.tmp")
    try:
        with open(tmp, "w", newline="") as fh:
            write(fh)
        os.replace(tmp, path)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        raise OSError(exc.errno, exc.strerror, str(path)) from None


def _atomic_csv(path: Path, cols: list[str], rows: list[dict[str, Any]]) -> None:
    def write(fh: Any) -> None:
        w = csv.DictWriter(fh, fieldnames=cols, extrasaction="ignore")
        w.writeheader()
        w.writerows(rows)

    _atomic(path, write)


__all__ = ["COUNT_KEYS", "evaluate", "run_episode", "write_evaluation"]
