"""The one training loop every method runs under.

The loop owns the environment: it steps it through :class:`coin_sumo.rollout.Rollout` (which turns
each step into a :class:`~coin_sumo.methods.base.JointFrame`: the agents that acted, with THEIR OWN
next obs/states; an agent that spawns during a step only enters the next frame, and a respawned
vehicle is a new id), hands the frame to the method, calls ``method.update()`` whenever
``method.update_due(env_steps)``, logs one CSV row per episode (mean per-agent return and the six
metrics), and writes checkpoints atomically at episode ends. Run it again with the same ``out_dir``
and it resumes from the last checkpoint. The same code path runs on CPU and CUDA (the method owns
its device). ``coin-bench train`` (in ``cli.py``) is this loop followed by ``evaluate``.
"""
from __future__ import annotations

import csv
import dataclasses
import io
import math
import os
import random
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch

from coin_sumo.atomic import atomic_torch_save, atomic_write_text
from coin_sumo.methods.base import Method
from coin_sumo.rollout import METRIC_KEYS, Rollout, method_act

LOG_NAME = "train_log.csv"
CHECKPOINT_NAME = "checkpoint.pt"
CHECKPOINT_FORMAT = 1
LOG_COLUMNS = ("episode", "env_steps", "episode_steps", "episode_seed", "agents", "mean_return",
               *METRIC_KEYS, "complete", "updates", "critic_loss", "actor_loss", "wall_s", "device")
#: columns a log written before a column was added may lack: filled with "" when a resume rewrites the log
OPTIONAL_COLUMNS = ("device",)


class CheckpointMismatchError(ValueError):
    """A checkpoint was written by another method or on another scenario."""


class CheckpointLoadError(ValueError):
    """A checkpoint file that does not load (truncated, random bytes, not a coin-bench checkpoint)."""


def _torch_load(path: str | Path, map_location: str | torch.device = "cpu") -> dict[str, Any]:
    """torch.load(weights_only=True), its failures turned into one CheckpointLoadError line.

    torch's own message advises retrying with weights_only=False, which would run arbitrary code
    from the file: that advice is never passed on.
    """
    try:
        ckpt = torch.load(path, map_location=map_location, weights_only=True)
    except FileNotFoundError:
        raise CheckpointLoadError(f"checkpoint {path} does not exist") from None
    except Exception as exc:  # noqa: BLE001 - unpickling, zip and tensor errors all mean "does not load"
        raise CheckpointLoadError(f"checkpoint {path} does not load ({type(exc).__name__}): "
                                  "truncated, corrupt or not a coin-bench checkpoint") from None
    if not isinstance(ckpt, dict) or not {"method", "method_state"} <= set(ckpt):
        raise CheckpointLoadError(f"checkpoint {path} is not a coin-bench checkpoint (no method / method_state)")
    return ckpt


def episode_seed(train_seed: int, episode: int) -> int:
    """The reset seed of training episode ``episode``: a deterministic hash of (train seed, episode)."""
    return int(np.random.SeedSequence([int(train_seed), int(episode), 0xC011]).generate_state(1)[0])


# ---- checkpoints -------------------------------------------------------------------------------
def _rng_state() -> dict[str, Any]:
    np_state = np.random.get_state(legacy=False)
    return {
        "python": random.getstate(),
        "numpy": {"bit_generator": np_state["bit_generator"],
                  "key": torch.from_numpy(np.asarray(np_state["state"]["key"], np.int64)),
                  "pos": int(np_state["state"]["pos"]), "has_gauss": int(np_state["has_gauss"]),
                  "gauss": float(np_state["gauss"])},
        "torch": torch.get_rng_state(),
        "cuda": torch.cuda.get_rng_state_all() if torch.cuda.is_available() else [],
    }


def _set_rng_state(s: dict[str, Any]) -> None:
    random.setstate(s["python"])
    n = s["numpy"]
    np.random.set_state({"bit_generator": n["bit_generator"], "has_gauss": n["has_gauss"], "gauss": n["gauss"],
                         "state": {"key": n["key"].numpy().astype(np.uint32), "pos": n["pos"]}})
    torch.set_rng_state(s["torch"])
    if s.get("cuda") and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(s["cuda"])


def save_checkpoint(path: Path, method: Method, scenario: str, env_steps: int, episode: int,
                    extra: dict[str, Any] | None = None) -> None:
    """Checkpoint = method name, scenario, method.state_dict(), env step, next episode index, RNG states."""
    atomic_torch_save({
        "format": CHECKPOINT_FORMAT, "method": method.name, "scenario": scenario,
        "env_steps": int(env_steps), "episode": int(episode), "method_state": method.state_dict(),
        "config": dataclasses.asdict(method.config) if dataclasses.is_dataclass(method.config) else {},
        "rng": _rng_state(), **(extra or {}),
    }, path)


def load_checkpoint(path: str | Path, method: Method | None = None, scenario: str | None = None,
                    map_location: str | torch.device = "cpu") -> dict[str, Any]:
    """Load a checkpoint (weights_only=True); refuse one from another method or scenario; load it into ``method``."""
    ckpt = _torch_load(path, map_location)
    if method is not None and ckpt.get("method") != method.name:
        raise CheckpointMismatchError(
            f"checkpoint {path} was written by method '{ckpt.get('method')}', not '{method.name}'; "
            "use another output folder or the matching method")
    if scenario is not None and ckpt.get("scenario") != scenario:
        raise CheckpointMismatchError(
            f"checkpoint {path} was written on scenario '{ckpt.get('scenario')}', not '{scenario}'; "
            "use another output folder or the matching scenario")
    if method is not None:
        method.load_state_dict(ckpt["method_state"])
    return ckpt


def load_trained(path: str | Path, device: str = "auto") -> Method:
    """Rebuild the method a checkpoint was written by (registered name + saved config) and load its state.

    A method from a plugin file must be loaded (``load_plugin``) before this is called.
    """
    from coin_sumo.methods.base import config_from_dict
    from coin_sumo.methods.registry import get_method

    ckpt = _torch_load(path)
    cls = get_method(ckpt["method"])
    config = config_from_dict(cls.Config, ckpt.get("config") or {})
    from coin_sumo.methods.base import ACT_DIM, OBS_DIM, STATE_DIM

    method = cls(OBS_DIM, STATE_DIM, ACT_DIM, config, device, 0)
    method.load_state_dict(ckpt["method_state"])
    return method


# ---- the CSV log -------------------------------------------------------------------------------
def _fmt(v: Any) -> str:
    if v is None:
        return ""
    if isinstance(v, float):
        return "" if math.isnan(v) else f"{v:.6g}"
    return str(v)


def _truncate_log(log_path: Path, keep_before_episode: int) -> None:
    """On resume: drop rows of episodes the checkpoint does not include (they will be re-run)."""
    if not log_path.exists():
        return
    with open(log_path, newline="", errors="replace") as fh:
        rows = list(csv.DictReader(fh))
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=LOG_COLUMNS, extrasaction="ignore")
    w.writeheader()
    for r in rows:  # a row cut short (a kill or a full disk mid-append) is dropped, not kept
        for c in OPTIONAL_COLUMNS:
            if c not in r:
                r[c] = ""
        if None in r or any(r.get(c) is None for c in LOG_COLUMNS):
            continue
        try:
            if int(r["episode"]) < keep_before_episode:
                w.writerow(r)
        except ValueError:
            continue
    atomic_write_text(log_path, buf.getvalue())  # a full disk: the log stays as it was


def read_log(out_dir: str | Path) -> list[dict[str, str]]:
    """The rows of ``train_log.csv`` as dicts of strings."""
    with open(Path(out_dir) / LOG_NAME, newline="") as fh:
        return list(csv.DictReader(fh))


# ---- the loop ----------------------------------------------------------------------------------
def _seed_and_resume(method: Method, scenario: str, seed: int, log_path: Path, ckpt_path: Path,
                     resume: bool) -> tuple[int, int, int]:
    """Seed python/numpy/torch; load ``ckpt_path`` when resuming; leave a log holding only the kept rows.

    :return: (env steps, next episode, updates) to go on from: zeros for a fresh run. A checkpoint
        that does not load is moved aside (rerunning would fail alike) and the job trains from scratch.
    """
    random.seed(seed)
    np.random.seed(seed % 2**32)
    torch.manual_seed(seed)
    ckpt = None
    if resume and ckpt_path.exists():
        try:
            ckpt = load_checkpoint(ckpt_path, method, scenario)
        except CheckpointLoadError as exc:  # nothing was loaded into the method: it is still freshly built
            aside = ckpt_path.with_name(ckpt_path.name + ".corrupt")
            os.replace(ckpt_path, aside)
            print(f"coin-bench: warning: {exc}; moved to {aside}, training this job from scratch",
                  file=sys.stderr, flush=True)
    start = (0, 0, 0)
    if ckpt is not None:  # the log's update count goes on from the checkpoint's
        start = (int(ckpt["env_steps"]), int(ckpt["episode"]), int(ckpt.get("updates", 0)))
        _set_rng_state(ckpt["rng"])
        _truncate_log(log_path, start[1])
    elif log_path.exists():
        log_path.unlink()  # a fresh run: no stale rows
    if not log_path.exists():
        with open(log_path, "w", newline="") as fh:
            csv.DictWriter(fh, fieldnames=LOG_COLUMNS).writeheader()
    return start


def _log_row(ep: Rollout, episode: int, env_steps: int, updates: int, stats: dict[str, float],
             wall_s: float, device: str) -> dict[str, Any]:
    """The ``train_log.csv`` row of a finished (or budget-cut) training episode; ``device`` is where the
    method's networks ran for it (a job resumed on another node may change it mid-log)."""
    metrics = ep.metrics()
    return {"episode": episode, "env_steps": env_steps, "episode_steps": ep.steps, "episode_seed": ep.seed,
            "agents": len(ep.returns), "mean_return": ep.mean_return(),
            **{k: metrics.get(k, float("nan")) for k in METRIC_KEYS}, "complete": int(ep.complete),
            "updates": updates, "critic_loss": stats.get("critic_loss"), "actor_loss": stats.get("actor_loss"),
            "wall_s": round(wall_s, 3), "device": device}


def train(method: Method | str, scenario: str, total_env_steps: int, seed: int, out_dir: str | Path,
          num_agents: int | None = None, env_overrides: dict[str, Any] | None = None,
          log_every: int = 1, checkpoint_every: int = 50_000, resume: bool = True,
          env_fn: Callable[[], Any] | None = None, progress: Callable[[dict[str, Any]], None] | None = None,
          max_wall_s: float | None = None, on_checkpoint: Callable[[Path], None] | None = None) -> dict[str, Any]:
    """Train ``method`` on ``scenario`` for ``total_env_steps`` env steps; write log + checkpoints to ``out_dir``.

    :param method: a constructed Method (its seed/device are its own), or a registered name (built with
        ``seed`` and its default config on ``device="auto"``).
    :param scenario: scenario name passed to ``coin_sumo.make_env``.
    :param total_env_steps: stop after this many env steps in total (a resumed run counts its past steps).
    :param seed: train seed; episode k resets with ``episode_seed(seed, k)``; also seeds python/numpy/torch.
    :param out_dir: folder for ``train_log.csv`` and ``checkpoint.pt``.
    :param num_agents: initial agent count (None = the scenario's default).
    :param env_overrides: extra keyword arguments for ``make_env`` (``horizon``, ``max_agent_steps``, ...).
    :param log_every: write a CSV row every this many episodes (the last one is always written).
    :param checkpoint_every: checkpoint at the first episode end after this many env steps since the last
        one (and always when training stops).
    :param resume: continue from ``out_dir/checkpoint.pt`` if present.
    :param env_fn: build the env with this instead of ``make_env`` (tests use hand-written envs).
    :param progress: called with each logged row.
    :param max_wall_s: stop (with a checkpoint) after this many seconds of wall time.
    :param on_checkpoint: called with ``out_dir`` after each checkpoint is written, the log holding every row
        the checkpoint includes (a Ray job copies both to its run's storage there).
    :return: dict with env_steps, resumed_from_env_steps (the checkpoint's, 0 for a fresh run), episodes,
        updates (the job's, across resumes), log and checkpoint paths, wall_s (this call's).
    """
    if isinstance(method, str):
        from coin_sumo.methods.registry import make_method

        method = make_method(method, seed=seed)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    log_path, ckpt_path = out / LOG_NAME, out / CHECKPOINT_NAME
    if int(total_env_steps) < 1:
        raise ValueError(f"total_env_steps must be at least 1, got {total_env_steps}")
    env_steps, episode, updates = _seed_and_resume(method, scenario, seed, log_path, ckpt_path, resume)
    if env_fn is None:
        from coin_sumo import make_env

        env_fn = lambda: make_env(scenario, num_agents=num_agents, seed=seed, **(env_overrides or {}))  # noqa: E731
    env = env_fn()
    t0 = time.perf_counter()
    last_ckpt_step = resumed_from = env_steps
    stats: dict[str, float] = {}
    stopped_early = False
    act = method_act(method, deterministic=False)
    device = str(method.device)  # where the networks run, written in every log row
    try:
        while env_steps < total_env_steps and not stopped_early:
            ep = Rollout(env, act, episode_seed(seed, episode), episode=episode)
            for step in ep:
                method.observe(step.frame)
                env_steps += 1
                if method.update_due(env_steps):
                    stats = method.update()
                    updates += 1
                stopped_early = max_wall_s is not None and time.perf_counter() - t0 > max_wall_s
                if env_steps >= total_env_steps or stopped_early:
                    break
            method.end_episode()
            row = _log_row(ep, episode, env_steps, updates, stats, time.perf_counter() - t0, device)
            episode += 1
            done = env_steps >= total_env_steps or stopped_early
            if (episode % max(log_every, 1) == 0) or done:
                with open(log_path, "a", newline="") as fh:
                    csv.writer(fh).writerow([_fmt(row[c]) for c in LOG_COLUMNS])
                if progress is not None:
                    progress(row)
            if done or env_steps - last_ckpt_step >= checkpoint_every:
                save_checkpoint(ckpt_path, method, scenario, env_steps, episode, extra={"updates": updates})
                last_ckpt_step = env_steps
                if on_checkpoint is not None:
                    on_checkpoint(out)
    finally:
        env.close()
    return {"env_steps": env_steps, "resumed_from_env_steps": resumed_from, "episodes": episode, "updates": updates,
            "log": str(log_path), "checkpoint": str(ckpt_path), "wall_s": time.perf_counter() - t0,
            "last_stats": stats}


__all__ = ["CHECKPOINT_NAME", "LOG_COLUMNS", "LOG_NAME", "CheckpointLoadError", "CheckpointMismatchError",
           "episode_seed", "load_checkpoint", "load_trained", "read_log", "save_checkpoint", "train"]
