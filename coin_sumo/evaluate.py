"""The test protocol: run a trained policy deterministically on fixed test seeds, and write what it gives.

Test episode (k, j) = the policy of train seed k on test seed j, for every method alike: this is
what pairs episodes across methods for the paired t-tests (docs/design.md section 6). Actions are the
deterministic policy (no exploration noise), stepped through :class:`coin_sumo.rollout.Rollout`. The
result is plain data (lists and dicts of python scalars): one row of the six metrics per episode, the
trajectories (per agent id: (step, x, y) per step) and the collision points (x, y from the agent's
state on its collision step).

This module is also the one writer of the store's test files, with one schema for the job
(``bench/jobs.py``) and ``coin-bench train --test-seeds``: ``test_episodes.csv`` and ``sweep.csv``
(:data:`EPISODE_COLUMNS`), ``collisions.csv`` (:data:`COLLISION_COLUMNS`) and ``trajectories.json``.
"""
from __future__ import annotations

import csv
import io
import time
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from coin_sumo.atomic import atomic_write_json, atomic_write_text
from coin_sumo.methods.base import Method
from coin_sumo.rollout import METRIC_KEYS, Rollout, method_act

COUNT_KEYS = ("agents", "successes", "collisions", "off_roads", "timeouts")
#: the env's counts that follow the six metrics in a row (``env.episode_metrics()``, docs/design.md section 4.7)
ENV_COUNT_KEYS = ("num_finished", "num_success", "num_collision", "num_off_road", "num_timeout", "env_steps")
#: the columns of test_episodes.csv and sweep.csv, in order; ``seed`` is the env seed the episode was reset
#: with (a job's paired seed of (train_seed, test_seed); in ``coin-bench train``, the test seed itself).
#: Keys an env reports beyond these follow them, in the order they first appear.
EPISODE_COLUMNS = ("method", "scenario", "train_seed", "test_seed", "initial_agents", "seed", "steps", "agents_seen",
                   "wall_s", *METRIC_KEYS, *ENV_COUNT_KEYS)
#: the columns of collisions.csv (one row per collision) and off_roads.csv (one per car that left the road); the
#: header alone when there is none
COLLISION_COLUMNS = ("test_seed", "seed", "agent", "step", "x", "y")


def run_episode(method: Method, env: Any, seed: int, record_trajectories: bool = True,
                max_steps: int | None = None) -> dict[str, Any]:
    """One deterministic test episode on ``env`` reset with ``seed``; returns metrics, trajectories, collisions."""
    ep = Rollout(env, method_act(method, deterministic=True), int(seed), max_steps=max_steps)
    traj: dict[str, list[tuple[int, float, float]]] = {}
    collisions: list[dict[str, Any]] = []
    off_roads: list[dict[str, Any]] = []  # where cars left the road (the report marks them beside the collisions)
    outcomes: dict[str, str] = {}
    seen: set[str] = set(env.agents)
    if record_trajectories:
        for a in env.agents:
            s = ep.reset_infos[a]["state"]
            traj[a] = [(0, float(s[0]), float(s[1]))]
    t0 = time.perf_counter()
    for step in ep:
        t = step.t + 1
        for a, info in step.infos.items():
            seen.add(a)
            s = info.get("state")
            if record_trajectories and s is not None:
                traj.setdefault(a, []).append((t, float(s[0]), float(s[1])))
            oc = info.get("outcome")
            if oc is not None:
                outcomes[a] = oc
                if oc == "collision" and s is not None:
                    collisions.append({"agent": a, "step": t, "x": float(s[0]), "y": float(s[1])})
                elif oc == "off_road" and s is not None:
                    off_roads.append({"agent": a, "step": t, "x": float(s[0]), "y": float(s[1])})
    metrics = ep.metrics()
    row: dict[str, Any] = {"seed": int(seed), "steps": ep.steps, "agents_seen": len(seen),
                           "wall_s": round(time.perf_counter() - t0, 3)}
    for k in METRIC_KEYS:
        row[k] = _py(metrics.get(k, float("nan")))
    for k, v in metrics.items():  # counts and anything else the env reports
        if k not in row:
            row[k] = _py(v)
    return {"row": row, "trajectories": traj, "collisions": collisions, "off_roads": off_roads, "outcomes": outcomes}


def _py(v: Any) -> Any:
    if isinstance(v, np.generic):
        return v.item()
    return v


def evaluate(method: Method, scenario: str, test_seeds: Iterable[int], num_agents: int | None = None,
             env_overrides: dict[str, Any] | None = None, record_trajectories: bool = True,
             env_fn: Callable[[], Any] | None = None,
             progress: Callable[[int], None] | None = None) -> dict[str, Any]:
    """Run ``method`` deterministically on each env seed in ``test_seeds``; one episode per seed.

    ``progress`` is called with the number of episodes done after each one (the run's status line).

    :return: ``{"episodes": [row, ...], "trajectories": {seed: {agent: [(step, x, y), ...]}},
        "collisions": [{"seed", "agent", "step", "x", "y"}, ...], "off_roads": [the same, where cars left the
        road], "scenario", "method", "num_agents"}``.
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
    off_roads: list[dict[str, Any]] = []
    try:
        for seed in test_seeds:
            ep = run_episode(method, env, int(seed), record_trajectories)
            initial = num_agents if num_agents is not None else getattr(env, "num_agents_initial", None)
            row = {"method": method.name, "scenario": scenario, "initial_agents": initial, **ep["row"]}
            rows.append(row)
            if record_trajectories:
                trajectories[int(seed)] = ep["trajectories"]
            collisions += [{"seed": int(seed), **c} for c in ep["collisions"]]
            off_roads += [{"seed": int(seed), **c} for c in ep["off_roads"]]
            if progress is not None:
                progress(len(rows))
    finally:
        env.close()
    return {"method": method.name, "scenario": scenario, "num_agents": num_agents, "episodes": rows,
            "trajectories": trajectories, "collisions": collisions, "off_roads": off_roads}


# ---- the store's test files: one schema, one writer ---------------------------------------------------------
def episode_rows(result: dict[str, Any], train_seed: int, test_seeds: Sequence[int] | None = None) -> list[dict]:
    """The rows of ``evaluate``'s episodes keyed for the store: train seed, test seed, then the episode's row.

    :param test_seeds: the test seed of each episode, in order (None: each episode's env seed is its test seed).
    """
    rows = result["episodes"]
    tests = [r["seed"] for r in rows] if test_seeds is None else list(test_seeds)
    if len(tests) != len(rows):
        raise ValueError(f"{len(rows)} episodes but {len(tests)} test seeds")
    return [{"method": r["method"], "scenario": r["scenario"], "train_seed": int(train_seed), "test_seed": int(j),
             **{k: v for k, v in r.items() if k not in ("method", "scenario")}} for r, j in zip(rows, tests)]


def _csv_text(columns: Sequence[str], rows: list[dict[str, Any]]) -> str:
    cols = list(columns)
    for r in rows:  # keys an env reports beyond the schema follow it
        cols += [k for k in r if k not in cols]
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=cols, extrasaction="ignore", lineterminator="\n")
    w.writeheader()
    w.writerows(rows)
    return buf.getvalue()


def write_episodes(path: str | Path, rows: list[dict[str, Any]]) -> None:
    """``test_episodes.csv`` or ``sweep.csv``: the rows of :func:`episode_rows` in :data:`EPISODE_COLUMNS`."""
    atomic_write_text(path, _csv_text(EPISODE_COLUMNS, rows))


def write_evaluation(result: dict[str, Any], out_dir: str | Path, train_seed: int,
                     test_seeds: Sequence[int] | None = None) -> dict[str, str]:
    """Write ``test_episodes.csv``, ``collisions.csv``, ``off_roads.csv`` (where cars left the road; the same columns)
    and ``trajectories.json`` of ``evaluate``'s result, atomically.

    :param train_seed: the seed the policy was trained with.
    :param test_seeds: the test seed of each episode (None: the env seeds themselves, as in ``coin-bench train``).
    :return: file kind -> path written.
    """
    out = Path(out_dir)
    rows = episode_rows(result, train_seed, test_seeds)
    test_of = {r["seed"]: r["test_seed"] for r in rows}
    paths = {"episodes": str(out / "test_episodes.csv"), "collisions": str(out / "collisions.csv")}
    write_episodes(out / "test_episodes.csv", rows)
    collisions = [{"test_seed": test_of[c["seed"]], **c} for c in result["collisions"]]
    atomic_write_text(out / "collisions.csv", _csv_text(COLLISION_COLUMNS, collisions))
    off_roads = [{"test_seed": test_of[c["seed"]], **c} for c in result.get("off_roads", [])]
    atomic_write_text(out / "off_roads.csv", _csv_text(COLLISION_COLUMNS, off_roads))
    paths["off_roads"] = str(out / "off_roads.csv")
    if result.get("trajectories"):
        atomic_write_json(out / "trajectories.json", {str(test_of[s]): t for s, t in result["trajectories"].items()})
        paths["trajectories"] = str(out / "trajectories.json")
    return paths


__all__ = ["COLLISION_COLUMNS", "COUNT_KEYS", "ENV_COUNT_KEYS", "EPISODE_COLUMNS", "episode_rows", "evaluate",
           "run_episode", "write_episodes", "write_evaluation"]
