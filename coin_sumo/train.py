"""The one training loop every method runs under.

The loop owns the environment: it steps it with its changing set of agents, turns each step into a
:class:`~coin_sumo.methods.base.JointFrame` (the agents that acted, with THEIR OWN next obs/states:
an agent that spawns during a step only enters the next frame, and a respawned vehicle is a new id),
hands the frame to the method, calls ``method.update()`` whenever ``method.update_due(env_steps)``,
logs one CSV row per episode (mean per-agent return and the six metrics), and writes checkpoints
atomically at episode ends. Run it again with the same ``out_dir`` and it resumes from the last
checkpoint. The same code path runs on CPU and CUDA (the method owns its device).
"""
from __future__ import annotations

import csv
import dataclasses
import io
import math
import os
import random
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch

from coin_sumo.methods.base import JointFrame, Method

LOG_NAME = "train_log.csv"
CHECKPOINT_NAME = "checkpoint.pt"
CHECKPOINT_FORMAT = 1
METRIC_KEYS = ("success_rate", "collision_rate", "off_road_rate", "safety", "efficiency", "avg_travel_steps")
LOG_COLUMNS = ("episode", "env_steps", "episode_steps", "episode_seed", "agents", "mean_return",
               *METRIC_KEYS, "complete", "updates", "critic_loss", "actor_loss", "wall_s")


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


# ---- frames ------------------------------------------------------------------------------------
def stack_rows(d: dict[str, Any], ids: list[str], what: str, width: int | None = None) -> np.ndarray:
    """Stack d[a] for a in ids (float32), naming the first missing id if any."""
    try:
        rows = [d[a] for a in ids]
    except KeyError as exc:
        raise RuntimeError(f"env step returned no {what} for agent {exc.args[0]!r} that acted") from None
    if not rows:
        return np.zeros((0, width or 0), np.float32)
    return np.asarray(np.stack(rows), np.float32)


def agent_states(infos: dict[str, dict], ids: list[str], state_dim: int = 10) -> np.ndarray:
    """The agents' 10-float world-frame states from ``infos[a]["state"]``."""
    try:
        return stack_rows({a: infos[a]["state"] for a in ids}, ids, "state", state_dim)
    except KeyError as exc:
        raise RuntimeError(f"env info of agent {exc.args[0]!r} has no 'state'") from None


def build_frame(ids: list[str], obs: np.ndarray, states: np.ndarray, actions: np.ndarray,
                step_out: tuple[dict, dict, dict, dict, dict], step: int = 0, episode: int = 0) -> JointFrame:
    """The JointFrame of one env step: rows = ``ids`` (the agents that acted), next values looked up BY ID.

    ``step_out`` is env.step's (obs, rewards, terminated, truncated, infos). Agents in those dicts
    that did not act (spawned this step) are ignored here: they enter the next frame.
    """
    nobs_d, rew_d, term_d, trunc_d, info_d = step_out
    next_obs = stack_rows(nobs_d, ids, "observation", obs.shape[1] if obs.ndim == 2 else 0)
    next_states = agent_states(info_d, ids, states.shape[1] if states.ndim == 2 else 10)
    rewards = np.array([rew_d[a] for a in ids], np.float32)
    terminated = np.array([bool(term_d[a]) for a in ids], bool)
    truncated = np.array([bool(trunc_d[a]) for a in ids], bool)
    g = [info_d[a].get("global_reward") for a in ids]
    global_reward = float(g[0]) if g and g[0] is not None else float(rewards.mean()) if len(ids) else 0.0
    outcomes = [info_d[a].get("outcome") for a in ids]
    frame = JointFrame(ids=list(ids), obs=obs, states=states, actions=np.asarray(actions, np.float32),
                       rewards=rewards, global_reward=global_reward, terminated=terminated,
                       truncated=truncated, next_obs=next_obs, next_states=next_states, step=step,
                       episode=episode, outcomes=outcomes)
    frame.check()
    return frame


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


def atomic_torch_save(obj: Any, path: Path) -> None:
    """Write via a temporary file and os.replace, so a crash never leaves a half-written checkpoint."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    writer = None
    try:
        with open(tmp, "wb") as fh:
            writer = _RecordingWriter(fh)
            torch.save(obj, writer)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except (OSError, RuntimeError) as exc:  # a full disk: no temporary file left behind, the path named
        tmp.unlink(missing_ok=True)
        # torch's zip writer turns a failed write into "RuntimeError: unexpected pos": report the OSError
        err = exc if isinstance(exc, OSError) else writer.error if writer is not None else None
        if err is not None:
            raise OSError(err.errno, err.strerror, str(path)) from None
        raise


class _RecordingWriter:
    """A file wrapper for torch.save that keeps the OSError of a failed write (ENOSPC) for the message."""

    def __init__(self, fh: Any):
        self.fh = fh
        self.error: OSError | None = None

    def write(self, data: bytes) -> int:
        try:
            return self.fh.write(data)
        except OSError as exc:
            self.error = exc
            raise

    def flush(self) -> None:
        try:
            self.fh.flush()
        except OSError as exc:
            self.error = exc
            raise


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
        if None in r or any(r.get(c) is None for c in LOG_COLUMNS):
            continue
        try:
            if int(r["episode"]) < keep_before_episode:
                w.writerow(r)
        except ValueError:
            continue
    tmp = log_path.with_suffix(".csv.tmp")
    try:
        tmp.write_text(buf.getvalue())
        os.replace(tmp, log_path)
    except OSError as exc:  # a full disk: the log stays as it was, no temporary file left
        tmp.unlink(missing_ok=True)
        raise OSError(exc.errno, exc.strerror, str(log_path)) from None


def read_log(out_dir: str | Path) -> list[dict[str, str]]:
    """The rows of ``train_log.csv`` as dicts of strings."""
    with open(Path(out_dir) / LOG_NAME, newline="") as fh:
        return list(csv.DictReader(fh))


# ---- the loop ----------------------------------------------------------------------------------
def train(method: Method | str, scenario: str, total_env_steps: int, seed: int, out_dir: str | Path,
          num_agents: int | None = None, env_overrides: dict[str, Any] | None = None,
          log_every: int = 1, checkpoint_every: int = 50_000, resume: bool = True,
          env_fn: Callable[[], Any] | None = None, progress: Callable[[dict[str, Any]], None] | None = None,
          max_wall_s: float | None = None) -> dict[str, Any]:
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
    :return: dict with env_steps, resumed_from_env_steps (the checkpoint's, 0 for a fresh run), episodes,
        updates (the job's, across resumes), log and checkpoint paths, wall_s (this call's).
    """
    if isinstance(method, str):
        from coin_sumo.methods.registry import make_method

        method = make_method(method, seed=seed)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    log_path, ckpt_path = out / LOG_NAME, out / CHECKPOINT_NAME
    random.seed(seed)
    np.random.seed(seed % 2**32)
    torch.manual_seed(seed)

    if int(total_env_steps) < 1:
        raise ValueError(f"total_env_steps must be at least 1, got {total_env_steps}")
    env_steps, episode, updates = 0, 0, 0
    ckpt = None
    if resume and ckpt_path.exists():
        try:
            ckpt = load_checkpoint(ckpt_path, method, scenario)
        except CheckpointLoadError as exc:  # move it aside and train from scratch: rerunning would fail alike
            aside = ckpt_path.with_name(ckpt_path.name + ".corrupt")
            os.replace(ckpt_path, aside)
            import sys

            print(f"coin-bench: warning: {exc}; moved to {aside}, training this job from scratch",
                  file=sys.stderr, flush=True)
            ckpt = None  # nothing was loaded into the method: it is still freshly built
    if ckpt is not None:
        env_steps, episode = int(ckpt["env_steps"]), int(ckpt["episode"])
        updates = int(ckpt.get("updates", 0))  # the log's update count goes on from the checkpoint's
        _set_rng_state(ckpt["rng"])
        _truncate_log(log_path, episode)
    elif log_path.exists():
        log_path.unlink()  # a fresh run: no stale rows
    if not log_path.exists():
        with open(log_path, "w", newline="") as fh:
            csv.DictWriter(fh, fieldnames=LOG_COLUMNS).writeheader()

    if env_fn is not None:
        env = env_fn()
    else:
        from coin_sumo import make_env

        env = make_env(scenario, num_agents=num_agents, seed=seed, **(env_overrides or {}))
    t0 = time.perf_counter()
    last_ckpt_step = resumed_from = env_steps
    last_stats: dict[str, float] = {}
    stopped_early = False
    try:
        while env_steps < total_env_steps and not stopped_early:
            ep_seed = episode_seed(seed, episode)
            obs_d, info_d = env.reset(seed=ep_seed)
            returns: dict[str, float] = {a: 0.0 for a in env.agents}
            t = 0
            while env.agents and env_steps < total_env_steps:
                ids = list(env.agents)
                obs = stack_rows(obs_d, ids, "observation")
                states = agent_states(info_d, ids)
                actions = method.act(obs, ids, states, deterministic=False)
                step_out = env.step({a: actions[i] for i, a in enumerate(ids)})
                frame = build_frame(ids, obs, states, actions, step_out, step=t, episode=episode)
                method.observe(frame)
                for a, r in zip(ids, frame.rewards.tolist(), strict=True):
                    returns[a] = returns.get(a, 0.0) + r
                env_steps += 1
                t += 1
                if method.update_due(env_steps):
                    last_stats = method.update()
                    updates += 1
                obs_d, info_d = step_out[0], step_out[4]
                for a in env.agents:  # spawned this step: acted for from the next step on
                    returns.setdefault(a, 0.0)
                if max_wall_s is not None and time.perf_counter() - t0 > max_wall_s:
                    stopped_early = True
                    break
            complete = not env.agents
            method.end_episode()
            metrics = env.episode_metrics() if hasattr(env, "episode_metrics") else {}
            row = {"episode": episode, "env_steps": env_steps, "episode_steps": t, "episode_seed": ep_seed,
                   "agents": len(returns), "mean_return": float(np.mean(list(returns.values()))) if returns else 0.0,
                   **{k: metrics.get(k, float("nan")) for k in METRIC_KEYS}, "complete": int(complete),
                   "updates": updates, "critic_loss": last_stats.get("critic_loss"),
                   "actor_loss": last_stats.get("actor_loss"), "wall_s": round(time.perf_counter() - t0, 3)}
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
    finally:
        env.close()
    return {"env_steps": env_steps, "resumed_from_env_steps": resumed_from, "episodes": episode, "updates": updates,
            "log": str(log_path),
            "checkpoint": str(ckpt_path), "wall_s": time.perf_counter() - t0, "last_stats": last_stats}


# ---- CLI ---------------------------------------------------------------------------------------
def _parse_kv(items: list[str] | None) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for it in items or []:
        if "=" not in it:
            raise ValueError(f"expected KEY=VALUE, got {it!r}")
        k, v = it.split("=", 1)
        try:
            out[k] = int(v)
        except ValueError:
            try:
                out[k] = float(v)
            except ValueError:
                out[k] = {"true": True, "false": False}.get(v.lower(), v)
    return out


def add_cli(subparsers: Any) -> None:
    """Add ``coin-bench train``: one job (method x scenario x seed): train, checkpoint, then evaluate."""
    p = subparsers.add_parser("train", help="train one method on one scenario and seed, then evaluate it")
    p.add_argument("--method", required=True, help="registered method name (see `coin-bench list`)")
    p.add_argument("--scenario", required=True, help="intersection | roundabout | bottleneck (or straight)")
    p.add_argument("--steps", type=int, default=100_000, help="total env steps")
    p.add_argument("--seed", type=int, default=0, help="train seed")
    p.add_argument("--out", required=True, help="output folder (resumes if it holds a checkpoint)")
    p.add_argument("--num-agents", type=int, default=None, help="initial agents (default: the scenario's)")
    p.add_argument("--device", default="auto", help="auto | cpu | cuda")
    p.add_argument("--plugin", action="append", default=[], help="load a method from this .py file")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="method config override")
    p.add_argument("--env", action="append", default=[], metavar="KEY=VALUE", help="make_env override")
    p.add_argument("--checkpoint-every", type=int, default=50_000, help="env steps between checkpoints")
    p.add_argument("--test-seeds", default="", help="comma-separated test seeds to evaluate on after training")
    p.add_argument("--no-trajectories", action="store_true", help="do not record test trajectories")
    p.add_argument("--torch-threads", type=int, default=1,
                   help="torch CPU threads (default 1: jobs run as parallel processes; more threads oversubscribe)")
    p.set_defaults(func=cli_train)


def cli_train(args: Any) -> int:
    import json

    from coin_sumo.evaluate import evaluate, write_evaluation
    from coin_sumo.methods.registry import load_plugin, make_method

    from coin_sumo.bench.config import MAX_SEED, check_device
    from coin_sumo.bench.run import _int_list
    from coin_sumo.env.env import check_env_args
    from coin_sumo.scenarios import get_scenario

    # every argument is checked before anything is built, trained or written
    if args.steps < 1:
        raise ValueError(f"--steps must be at least 1, got {args.steps} (an untrained checkpoint is no use)")
    if args.checkpoint_every < 1:
        raise ValueError(f"--checkpoint-every must be at least 1, got {args.checkpoint_every}")
    if not 0 <= args.seed <= MAX_SEED:
        raise ValueError(f"--seed {args.seed} is out of range (accepted: 0..{MAX_SEED})")
    get_scenario(args.scenario)
    check_device(args.device)
    seeds = _int_list(args.test_seeds, "--test-seeds") if args.test_seeds.strip() else []
    env_over = _parse_kv(args.env)
    check_env_args(args.scenario, args.num_agents, env_over)
    if args.torch_threads and args.torch_threads > 0:
        from coin_sumo.threads import set_threads

        set_threads(args.torch_threads)
    for path in args.plugin:
        load_plugin(path)
    from coin_sumo.names import nearest
    from coin_sumo.methods.registry import get_method

    method_set = _parse_kv(args.set)
    fields = [f.name for f in dataclasses.fields(get_method(args.method).Config)]
    for key in method_set:
        if key not in fields:
            raise ValueError(f"--set {key}: {args.method}'s config has no such field{nearest(key, fields)}")
    method = make_method(args.method, device=args.device, seed=args.seed, **method_set)

    def show(row: dict[str, Any]) -> None:
        print(f"episode {row['episode']:>4}  steps {row['env_steps']:>8}  return {row['mean_return']:8.2f}  "
              f"success {row['success_rate']:6.2f}%  collision {row['collision_rate']:6.2f}%", flush=True)

    res = train(method, args.scenario, args.steps, args.seed, args.out, num_agents=args.num_agents,
                env_overrides=env_over, checkpoint_every=args.checkpoint_every, progress=show)
    print(json.dumps({k: v for k, v in res.items() if k != "last_stats"}))
    if seeds:
        ev = evaluate(method, args.scenario, seeds, num_agents=args.num_agents, env_overrides=env_over,
                      record_trajectories=not args.no_trajectories)
        write_evaluation(ev, args.out)
        for r in ev["episodes"]:
            print(json.dumps(r))
    return 0


__all__ = ["CHECKPOINT_NAME", "LOG_COLUMNS", "LOG_NAME", "CheckpointMismatchError", "add_cli", "build_frame",
           "cli_train", "episode_seed", "load_checkpoint", "load_trained", "read_log", "save_checkpoint", "train"]
