"""A job is (method, scenario, train seed): train, checkpoint, evaluate, write. It runs in its own process.

`run_job(spec)` is what a worker process (local pool or Ray task) executes; `spec` is plain JSON data
so the same job can be shipped to any executor. Everything a job writes lives in its own folder and is
written atomically; `result.json` is written last and marks the job finished.
"""
from __future__ import annotations

import dataclasses
import os
import time
import traceback
from collections.abc import Callable
from pathlib import Path
from typing import Any

from coin_sumo.atomic import atomic_write_json, atomic_write_text
from coin_sumo.bench.store import oserror_line
from coin_sumo.threads import set_threads


def paired_env_seed(train_seed: int, test_seed: int) -> int:
    """Env seed of test episode (train seed k, test seed j): the same scenario instance for every method."""
    return 1_000_003 * (int(train_seed) + 1) + int(test_seed)


def plan_jobs(resolved: dict[str, Any], root: Path) -> list[dict[str, Any]]:
    """The job specs of a resolved run config, in a fixed order (method, scenario, seed)."""
    from coin_sumo.bench.config import mixed_env
    from coin_sumo.bench.store import job_id

    mixed = mixed_env(resolved)  # {} unless the profile's [mixed] section is enabled
    proto = resolved["protocol"]
    sweep = resolved.get("sweep", {})
    jobs = []
    for method in resolved["methods"]:
        for scenario in resolved["scenarios"]:
            for seed in proto["train_seeds"]:
                jid = job_id(method, scenario, seed)
                jobs.append({
                    "id": jid, "method": method, "scenario": scenario, "train_seed": int(seed),
                    "train_env_steps": int(proto["train_env_steps"]),
                    "checkpoint_every": int(proto.get("checkpoint_every", 50_000)),
                    "test_seeds": [int(s) for s in proto["test_seeds"]],
                    "train_env": {**resolved.get("train_env", {}), **mixed},
                    "test_env": {**resolved.get("test_env", {}), **mixed},
                    "sweep_counts": [int(c) for c in sweep.get(scenario, [])] if sweep.get("enabled") else [],
                    "sweep_test_seeds": [int(s) for s in sweep.get("test_seeds", [])],
                    "method_config": dict(resolved.get("method_config", {})),
                    "plugins": list(resolved.get("plugins", [])), "device": resolved.get("device", "auto"),
                    "job_dir": str(root / "jobs" / jid),
                })
                if scenario in resolved.get("scenario_files", {}):  # a user's scenario: the job reads it again
                    jobs[-1]["scenario_file"] = resolved["scenario_files"][scenario]
    seen: set[str] = set()
    for j in jobs:  # two workers in one job folder would write every row twice (one pass: linear)
        if j["id"] in seen:
            raise ValueError(f"job {j['id']} is planned twice: every method, scenario and train seed must be given once")
        seen.add(j["id"])
    return jobs


def build_method(spec: dict[str, Any]):
    """Instantiate the job's method; profile-wide config fields apply where the method has them."""
    from coin_sumo.methods.registry import get_method, load_plugin, make_method

    for path in spec.get("plugins", []):
        load_plugin(path)
    cls = get_method(spec["method"])
    fields = {f.name for f in dataclasses.fields(cls.Config)}
    overrides = {k: v for k, v in spec.get("method_config", {}).items() if k in fields}
    return make_method(cls, device=spec.get("device", "auto"), seed=spec["train_seed"], **overrides), overrides


def run_job(spec: dict[str, Any], out: Path | None = None, on_checkpoint: Callable[[Path], None] | None = None,
            record: dict[str, Any] | None = None) -> dict[str, Any]:
    """Train (resuming from the job folder's checkpoint), evaluate on the test seeds and the sweep, write.

    :param out: the folder written (default ``spec["job_dir"]``; a Ray job writes its node's scratch folder).
    :param on_checkpoint: passed to ``train``: called after each checkpoint.
    :param record: the spec ``config.json`` records (default ``spec``): a Ray job runs a copy whose scenario and
        plugin paths name its own copies of those files, and records the run's.
    """
    set_threads(int(os.environ.get("COIN_BENCH_THREADS", "1")))
    if spec.get("scenario_file"):  # a scenario file: known by its name here and in the processes it spawns
        from coin_sumo.scenarios import register_scenario_file

        register_scenario_file(spec["scenario_file"], spec["scenario"])
    out = Path(out if out is not None else spec["job_dir"])
    out.mkdir(parents=True, exist_ok=True)
    with JobLock(out):
        from coin_sumo.bench.progress import JobReporter

        status = JobReporter(out, spec["train_env_steps"])
        with status.watch_compiles():  # numba compiling a kernel on first use shows as "compiling"
            return _run_job(spec, out, status, on_checkpoint, record if record is not None else spec)


class JobLock:
    """An exclusive lock on a job folder: a second writer of the same job fails at once instead of
    appending its rows to the first one's files."""

    def __init__(self, job_dir: Path):
        self.path = Path(job_dir) / ".job.lock"
        self.fh = None

    def __enter__(self) -> JobLock:
        import fcntl

        self.fh = open(self.path, "w")
        try:
            fcntl.flock(self.fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            self.fh.close()
            raise RuntimeError(f"another process is writing job folder {self.path.parent}") from None
        return self

    def __exit__(self, *exc: Any) -> None:
        if self.fh is not None:
            self.fh.close()


def _run_job(spec: dict[str, Any], out: Path, status: Any, on_checkpoint: Callable[[Path], None] | None,
             record: dict[str, Any]) -> dict[str, Any]:
    """The job's work; ``status`` (a progress.JobReporter) tells the run's status line what it is doing."""
    import json

    from coin_sumo.evaluate import episode_rows, evaluate, write_episodes, write_evaluation
    from coin_sumo.train import train

    t0 = time.time()
    method, used_config = build_method(spec)
    atomic_write_json(out / "config.json", {**record, "method_config_used": used_config,
                                            "method_config_full": dataclasses.asdict(method.config)})

    def progress(row: dict[str, Any]) -> None:
        status.training(row["env_steps"])

    trained = train(method, spec["scenario"], spec["train_env_steps"], spec["train_seed"], out,
                    env_overrides=spec["train_env"], checkpoint_every=spec["checkpoint_every"], progress=progress,
                    on_checkpoint=on_checkpoint)
    progress({"env_steps": trained["env_steps"]})

    k = spec["train_seed"]
    seeds = [paired_env_seed(k, j) for j in spec["test_seeds"]]
    n_test = len(seeds) + len(spec["sweep_counts"]) * len(spec["sweep_test_seeds"])
    status.testing(0, n_test)
    result = evaluate(method, spec["scenario"], seeds, env_overrides=spec["test_env"], record_trajectories=True,
                      progress=lambda n: status.testing(n, n_test))
    write_evaluation(result, out, k, spec["test_seeds"])

    sweep_rows = []
    for count in spec["sweep_counts"]:
        before = len(seeds) + len(sweep_rows)
        sw = evaluate(method, spec["scenario"], [paired_env_seed(k, j) for j in spec["sweep_test_seeds"]],
                      num_agents=count, env_overrides=spec["test_env"], record_trajectories=False,
                      progress=lambda n, b=before: status.testing(b + n, n_test))
        sweep_rows += episode_rows(sw, k, spec["sweep_test_seeds"])
    if sweep_rows:
        write_episodes(out / "sweep.csv", sweep_rows)

    from coin_sumo.methods.base import Method

    if type(method).latents is not Method.latents:  # COIN-style z_ij for the report's t-SNE (one extra episode)
        from coin_sumo.bench.latents import LATENTS_NAME, collect_latents

        status.latents()
        try:
            collect_latents(method, spec["scenario"], seeds[0], out / LATENTS_NAME, env_overrides=spec["test_env"],
                            meta={"method": spec["method"], "train_seed": k, "test_seed": spec["test_seeds"][0]})
        except Exception:  # noqa: BLE001 - an analysis extra must not fail a trained job; the report notes it
            atomic_write_text(out / "latents_error.txt", traceback.format_exc())

    summary = {"state": "done", "env_steps": trained["env_steps"], "episodes_trained": trained["episodes"],
               "resumed_from_env_steps": trained["resumed_from_env_steps"],
               "test_episodes": len(result["episodes"]), "sweep_episodes": len(sweep_rows),
               "device": str(method.device),  # where the networks ran: "auto" resolved on the job's node
               "wall_s": round(time.time() - t0, 2), "train_wall_s": round(trained["wall_s"], 2)}
    atomic_write_text(out / "result.json", json.dumps(summary, indent=1))
    return summary


def run_job_captured(spec: dict[str, Any], out: Path | None = None, **kwargs: Any) -> dict[str, Any]:
    """run_job that never raises: failures come back as {"state": "failed", "error": one line}; the traceback
    goes to ``error.txt`` in the folder the job writes."""
    try:
        return run_job(spec, out, **kwargs)
    except BaseException as exc:  # noqa: BLE001 - everything a job can throw is reported the same way
        if isinstance(exc, KeyboardInterrupt):
            raise
        try:  # the traceback for whoever debugs it; on a full disk this may fail too, and that is fine
            where = Path(out if out is not None else spec["job_dir"])
            where.mkdir(parents=True, exist_ok=True)
            atomic_write_text(where / "error.txt", traceback.format_exc())
        except OSError:
            pass
        return failed_result(exc)


def failed_result(exc: BaseException) -> dict[str, Any]:
    """A failed job's result: {"state": "failed", "error": one line}, with ``errno`` for an OSError."""
    if isinstance(exc, OSError) and exc.strerror:  # a full disk, a lost folder: the path and the reason
        line = f"{type(exc).__name__}: {oserror_line(exc)}"
    else:
        line = f"{type(exc).__name__}: {str(exc).strip().splitlines()[0] if str(exc).strip() else ''}"
    failed: dict[str, Any] = {"state": "failed", "error": line}
    if isinstance(exc, OSError) and exc.errno is not None:
        failed["errno"] = exc.errno  # the caller's retry rule: a full disk is not cured by retrying
    return failed
