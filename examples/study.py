"""The learning study: train one method on the bottleneck to an env-step budget, keep the policy at every
milestone, then test each kept policy deterministically on the benchmark's test seeds.

    taskset -c 0 python examples/study.py --method ippo                  # 0..50k env steps, tests at 0/10k/../50k
    taskset -c 0 python examples/study.py --method itd3 --minutes 60     # the same, then on to one hour of training
    python examples/study.py --method scripted                           # the scripted driver's reference row

Settings are the benchmark's: the ``paper`` profile's ``[method_config]`` keys where the method has them
(the TD3 family's ``update_schedule``, Algorithm 1's ``"per_agent"`` there, and ``checkpoint_replay``; the
learning study's TD3-family runs pass ``--set update_schedule='"per_env_step"'``), else the method's defaults; the profile's train and test env
(1000-step horizon); 20 agents; train seed 0; test seeds 0-4 (the quick profile's, the first 5 of the
paper's), each run on the job's paired env seed, so every method meets the same five scenario instances.

Writes, under OUT/METHOD/ (small files, committed):

- ``train_log.csv``: the train loop's log (one row per episode: env steps, updates, return, the six
  metrics) plus ``wall_total_s``, the training wall time summed over resumed pieces;
- ``test_episodes.csv``: one row per (checkpoint, test seed): ``checkpoint_env_steps`` then the store's
  test-episode columns; checkpoint 0 is the untrained policy (the same network before any update);
- ``summary.json``: the settings used, each training piece's env steps/s with the load average at its
  start and end (the machine is shared: a rate under load is not the quiet rate), and the test means.

The policies themselves go to OUT/METHOD/ckpt/ (git-ignored): ``env0010000.pt`` ... and the train loop's
``checkpoint.pt``. Killed at any point, the same command goes on: training resumes from ``checkpoint.pt``
(the train loop's resume: exact for the PPO family apart from the open rollout, which is on-policy data;
the TD3 family's replay is only in the checkpoint with ``--set checkpoint_replay=true``), and testing
skips the checkpoints already in ``test_episodes.csv``.
"""
from __future__ import annotations

import argparse
import csv
import dataclasses
import json
import os
import platform
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch

from coin_sumo import make_env
from coin_sumo.atomic import atomic_torch_save, atomic_write_json, atomic_write_text
from coin_sumo.bench.config import ConfigError, load_profile, parse_kv
from coin_sumo.bench.jobs import build_method, paired_env_seed
from coin_sumo.evaluate import EPISODE_COLUMNS, episode_rows, evaluate
from coin_sumo.scenarios import get_scenario
from coin_sumo.train import CHECKPOINT_NAME, LOG_NAME, load_trained, train

SCRIPTED = "scripted"
TEST_COLUMNS = ("checkpoint_env_steps", *EPISODE_COLUMNS)


# ---- the policies at the milestones ----------------------------------------------------------------------
class Snapshots:
    """Saves the method's state right after env step m and the update due at m, for each milestone m.

    The train loop calls ``method.update_due(n)`` after env step n, then ``update()`` if due; the next
    env step begins with ``method.observe``. Saving there (and once more when training returns) keeps
    the policy of exactly m env steps without cutting the run into pieces (a cut would end an episode
    and drop a PPO rollout at every milestone).
    """

    def __init__(self, method: Any, scenario: str, milestones: list[int], folder: Path):
        self.method, self.scenario, self.folder = method, scenario, folder
        self.todo = {m for m in milestones if not snapshot_path(folder, m).exists()}
        self.pending: int | None = None
        self._update_due, self._observe = method.update_due, method.observe
        method.update_due, method.observe = self.update_due, self.observe  # instance attributes shadow the class's

    def update_due(self, env_steps: int) -> bool:
        if env_steps in self.todo:
            self.pending = env_steps
        return self._update_due(env_steps)

    def observe(self, frame: Any) -> None:
        self.flush()
        self._observe(frame)

    def flush(self) -> None:
        if self.pending is not None:
            save_snapshot(self.method, self.scenario, self.pending, self.folder)
            self.todo.discard(self.pending)
            self.pending = None


def snapshot_path(folder: Path, env_steps: int) -> Path:
    return folder / f"env{env_steps:07d}.pt"


def save_snapshot(method: Any, scenario: str, env_steps: int, folder: Path) -> None:
    """The fields ``train.load_trained`` reads: method name, config, state (without a replay buffer: testing
    needs none, and with ``checkpoint_replay`` it would make each file up to a gigabyte)."""
    state = {k: v for k, v in method.state_dict().items() if k != "replay"}
    atomic_torch_save({"format": 1, "method": method.name, "scenario": scenario, "env_steps": int(env_steps),
                       "config": dataclasses.asdict(method.config), "method_state": state},
                      snapshot_path(folder, env_steps))


def snapshot_steps(folder: Path) -> list[int]:
    return sorted(int(p.stem[3:]) for p in folder.glob("env*.pt"))


# ---- training ------------------------------------------------------------------------------------------
def train_log_with_total_wall(ckpt_dir: Path, out_dir: Path) -> list[dict[str, str]]:
    """Copy the train loop's log to OUT with ``wall_total_s``: its ``wall_s`` restarts at each resumed piece."""
    with open(ckpt_dir / LOG_NAME, newline="") as fh:
        rows = list(csv.DictReader(fh))
    offset, prev = 0.0, 0.0
    for r in rows:
        w = float(r["wall_s"])
        if w < prev:  # a new piece began
            offset += prev
        prev = w
        r["wall_total_s"] = f"{offset + w:.3f}"
    if rows:
        buf = [",".join(rows[0])] + [",".join(r[c] for c in rows[0]) for r in rows]
        atomic_write_text(out_dir / LOG_NAME, "\n".join(buf) + "\n")
    return rows


def train_piece(method: Any, args: argparse.Namespace, env: dict[str, Any], total: int, ckpt_dir: Path,
                max_wall_s: float | None, pieces: list[dict[str, Any]]) -> dict[str, Any]:
    """One call of the train loop (it resumes from ckpt/checkpoint.pt), with its rate and the load around it."""
    load0 = os.getloadavg()
    res = train(method, args.scenario, total, args.seed, ckpt_dir, num_agents=args.agents, env_overrides=env,
                checkpoint_every=args.checkpoint_every, max_wall_s=max_wall_s)
    load1 = os.getloadavg()
    steps = res["env_steps"] - res["resumed_from_env_steps"]
    if steps == 0:  # nothing left to train (a rerun of a finished run)
        return res
    pieces.append({"from_env_steps": res["resumed_from_env_steps"], "to_env_steps": res["env_steps"],
                   "updates": res["updates"], "wall_s": round(res["wall_s"], 1),
                   "env_steps_per_s": round(steps / max(res["wall_s"], 1e-9), 2),
                   "load_avg_start": [round(x, 2) for x in load0], "load_avg_end": [round(x, 2) for x in load1],
                   "ended": time.strftime("%Y-%m-%d %H:%M:%S")})
    return res


# ---- testing ---------------------------------------------------------------------------------------------
class ScriptedPolicy:
    """The scripted driver behind the Method interface ``evaluate`` uses (it reads the env it drives)."""

    name = SCRIPTED

    def __init__(self, env: Any):
        from coin_sumo.scripted import ScriptedDriver

        self.env, self.driver = env, ScriptedDriver()

    def act(self, obs: np.ndarray, ids: list[str], states: Any = None, deterministic: bool = True) -> np.ndarray:
        acts = self.driver.act(self.env, dict(zip(ids, obs)))
        return np.stack([acts[a] for a in ids]) if ids else np.zeros((0, 2), np.float32)


def tested_steps(path: Path) -> set[int]:
    if not path.exists():
        return set()
    with open(path, newline="") as fh:
        return {int(r["checkpoint_env_steps"]) for r in csv.DictReader(fh)}


def append_tests(path: Path, rows: list[dict[str, Any]]) -> None:
    """Add one checkpoint's rows to test_episodes.csv (rewritten whole, atomically)."""
    old: list[dict[str, Any]] = []
    if path.exists():
        with open(path, newline="") as fh:
            old = list(csv.DictReader(fh))
    cols = list(TEST_COLUMNS) + [k for r in rows for k in r if k not in TEST_COLUMNS]
    cols = list(dict.fromkeys(cols))
    both = sorted(old + rows, key=lambda r: int(r["checkpoint_env_steps"]))  # stable: test seeds keep their order
    lines = [",".join(cols)] + [",".join(str(r.get(c, "")) for c in cols) for r in both]
    atomic_write_text(path, "\n".join(lines) + "\n")


def test_policy(policy: Any, env_steps: int, args: argparse.Namespace, env: dict[str, Any],
                test_seeds: list[int], env_fn: Any = None) -> list[dict[str, Any]]:
    seeds = [paired_env_seed(args.seed, j) for j in test_seeds]
    ev = evaluate(policy, args.scenario, seeds, num_agents=args.agents, env_overrides=env,
                  record_trajectories=False, env_fn=env_fn)
    rows = [{"checkpoint_env_steps": env_steps, **r} for r in episode_rows(ev, args.seed, test_seeds)]
    succ = np.mean([r["success_rate"] for r in rows])
    print(f"{args.method} @ {env_steps} env steps: test success {succ:.1f}% on seeds {test_seeds}", flush=True)
    return rows


def test_kept(args: argparse.Namespace, ckpt_dir: Path, tests_csv: Path, env: dict[str, Any], wanted: Any) -> None:
    """Test every kept policy that ``wanted(env_steps)`` and that test_episodes.csv does not hold yet."""
    for steps in snapshot_steps(ckpt_dir):
        if wanted(steps) and steps not in tested_steps(tests_csv):  # re-read: another process may test too
            policy = load_trained(snapshot_path(ckpt_dir, steps), device="cpu")
            append_tests(tests_csv, test_policy(policy, steps, args, env, args.test_seed_list))


def test_means(path: Path) -> dict[str, dict[str, float]]:
    import pandas as pd

    if not path.exists():
        return {}
    df = pd.read_csv(path)
    keys = ["success_rate", "collision_rate", "off_road_rate", "mean_return"]
    g = df.groupby("checkpoint_env_steps")[[k for k in keys if k in df]].mean()
    return {str(int(k)): {c: round(float(v), 2) for c, v in row.items()} for k, row in g.iterrows()}


# ---- main ----------------------------------------------------------------------------------------------
def cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--method", required=True, help="a registered method, or 'scripted' for the scripted driver")
    p.add_argument("--scenario", default="bottleneck")
    p.add_argument("--agents", type=int, default=None, help="initial agents (default: the scenario's, 20 here)")
    p.add_argument("--env-steps", type=int, default=50_000, help="training budget in env steps")
    p.add_argument("--every", type=int, default=10_000, help="keep and test the policy every this many env steps")
    p.add_argument("--minutes", type=float, default=None,
                   help="after the budget, go on training until this much training wall time in all, then test")
    p.add_argument("--seed", type=int, default=0, help="train seed")
    p.add_argument("--test-seeds", default="0,1,2,3,4", help="test seeds j (env seed = the job's paired seed)")
    p.add_argument("--profile", default="paper", help="profile whose method_config and train/test env are used")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="method config override")
    p.add_argument("--horizon", type=int, default=None, help="override the profile's env horizon (short tests)")
    p.add_argument("--checkpoint-every", type=int, default=5_000, help="the train loop's resume checkpoints")
    p.add_argument("--test-only", action="store_true",
                   help="only test the kept policies not yet tested (e.g. on the other core while training goes on)")
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--out", default="results/study-bottleneck")
    p.add_argument("--ckpt-dir", default=None, help="policies (default OUT/METHOD/ckpt, git-ignored)")
    args = p.parse_args(argv)
    for name in ("env_steps", "every", "checkpoint_every", "threads"):
        if getattr(args, name) < 1:
            p.error(f"--{name.replace('_', '-')} must be at least 1")
    try:
        args.test_seed_list = [int(s) for s in args.test_seeds.split(",") if s.strip()]
    except ValueError:
        p.error(f"--test-seeds must be comma-separated integers, got {args.test_seeds!r}")
    if not args.test_seed_list:
        p.error("--test-seeds is empty")
    return args


def run_dirs(args: argparse.Namespace) -> tuple[Path, Path]:
    """(OUT/METHOD, where its policies and the train log go): the run's small files, and its large ones."""
    out = Path(args.out) / args.method
    return out, (Path(args.ckpt_dir) / args.method if args.ckpt_dir else out / "ckpt")


def main(argv: list[str] | None = None) -> None:
    args = parse_args(argv)
    from coin_sumo.threads import set_threads

    set_threads(args.threads)
    try:
        get_scenario(args.scenario)
        profile = load_profile(args.profile)
        overrides = parse_kv(args.set, "--set")
    except (ConfigError, KeyError, ValueError) as exc:
        sys.exit(f"study: {exc}")
    env_train, env_test = dict(profile.get("train_env", {})), dict(profile.get("test_env", {}))
    if args.horizon is not None:
        env_train.update(horizon=args.horizon, max_agent_steps=args.horizon)
        env_test.update(horizon=args.horizon, max_agent_steps=args.horizon)
    out, ckpt_dir = run_dirs(args)
    ckpt_dir.mkdir(parents=True, exist_ok=True)
    tests_csv = out / "test_episodes.csv"
    summary_path = out / "summary.json"
    summary: dict[str, Any] = json.loads(summary_path.read_text()) if summary_path.exists() else {}
    summary.update({
        "method": args.method, "scenario": args.scenario, "agents": args.agents or get_scenario(args.scenario).default_agents,
        "train_seed": args.seed, "test_seeds": args.test_seed_list,
        "test_env_seeds": [paired_env_seed(args.seed, j) for j in args.test_seed_list],
        "profile": args.profile, "train_env": env_train, "test_env": env_test,
        "cpu": cpu_model(), "torch_threads": torch.get_num_threads(), "torch": torch.__version__,
        "note": "env steps/s were measured on a shared machine: see each piece's load average; not the quiet rate",
    })
    summary.setdefault("pieces", [])
    summary.setdefault("load_avg_first_start", [round(x, 2) for x in os.getloadavg()])

    if args.method == SCRIPTED:
        if 0 not in tested_steps(tests_csv):
            env = make_env(args.scenario, num_agents=args.agents, **env_test)
            append_tests(tests_csv, test_policy(ScriptedPolicy(env), 0, args, env_test, args.test_seed_list,
                                                env_fn=lambda: env))
    elif args.test_only:
        test_kept(args, ckpt_dir, tests_csv, env_test, lambda steps: True)
    else:
        spec = {"method": args.method, "train_seed": args.seed, "device": "cpu",
                "method_config": {**profile.get("method_config", {}), **overrides}}
        try:
            from coin_sumo.methods.registry import get_method

            unknown = sorted(set(overrides) - {f.name for f in dataclasses.fields(get_method(args.method).Config)})
            if unknown:
                sys.exit(f"study: --set {', '.join(unknown)}: not a field of {args.method}'s Config")
            method, used = build_method(spec)
        except Exception as exc:  # noqa: BLE001 - an unknown method or a bad override: one line
            sys.exit(f"study: {type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}")
        cfg = dataclasses.asdict(method.config)
        summary.update({"method_config_used": used, "method_config_full": cfg, "precision": cfg.get("precision", "fp32"),
                        "widths": {k: v for k, v in cfg.items()
                                   if "hidden" in k or k.endswith("_dim") or k in ("widths", "d_model", "d_z", "heads")}})
        if not (ckpt_dir / CHECKPOINT_NAME).exists() and not snapshot_path(ckpt_dir, 0).exists():
            save_snapshot(method, args.scenario, 0, ckpt_dir)  # the untrained policy
        milestones = list(range(args.every, args.env_steps + 1, args.every))
        if args.env_steps not in milestones:
            milestones.append(args.env_steps)
        summary["milestones"] = milestones
        snaps = Snapshots(method, args.scenario, milestones, ckpt_dir)
        res = train_piece(method, args, env_train, args.env_steps, ckpt_dir, None, summary["pieces"])
        snaps.flush()
        log = train_log_with_total_wall(ckpt_dir, out)
        at_budget = next(r for r in log if int(r["env_steps"]) >= args.env_steps)
        wall = float(at_budget["wall_total_s"])
        summary["env_steps_per_s_to_budget"] = round(args.env_steps / max(wall, 1e-9), 2)
        summary["train_wall_s_to_budget"] = round(wall, 1)
        wall = float(log[-1]["wall_total_s"])
        if args.minutes is not None and wall < args.minutes * 60:
            atomic_write_json(summary_path, summary)  # the budget's figures, before the long extension
            res = train_piece(method, args, env_train, 10**12, ckpt_dir, args.minutes * 60 - wall, summary["pieces"])
            log = train_log_with_total_wall(ckpt_dir, out)
        if args.minutes is not None:
            save_snapshot(method, args.scenario, res["env_steps"], ckpt_dir)
            summary["minutes"] = {"minutes": args.minutes, "env_steps": res["env_steps"],
                                  "train_wall_s": float(log[-1]["wall_total_s"])}
        summary.update({"env_steps": res["env_steps"], "updates": res["updates"], "episodes": res["episodes"]})
        atomic_write_json(summary_path, summary)
        test_kept(args, ckpt_dir, tests_csv, env_test,
                  lambda steps: steps in milestones or steps == 0 or steps == res["env_steps"])
    if args.test_only and summary_path.exists():  # the training process may have written it meanwhile
        summary = json.loads(summary_path.read_text())
    summary["load_avg_last_end"] = [round(x, 2) for x in os.getloadavg()]
    summary["tests"] = test_means(tests_csv)
    atomic_write_json(summary_path, summary)
    print(json.dumps(summary["tests"]))


if __name__ == "__main__":
    main()
