"""`coin-bench run`: the benchmark protocol over methods x scenarios x train seeds, resumable.

The run is planned from a profile (plain TOML), written to `results/<name>/run.toml`, and executed job
by job by an executor (local process pool or Ray). The manifest records each job's state; running
the same command again skips finished jobs and continues interrupted ones from their checkpoints.
A job that fails is retried once, then marked failed; the run goes on and ends non-zero. The command's
arguments and handler are in ``coin_sumo/cli.py``.
"""
from __future__ import annotations

import argparse
import errno
import shutil
import sys
import time
from pathlib import Path
from typing import Any

from coin_sumo.atomic import atomic_write_json
from coin_sumo.bench import config as cfgmod
from coin_sumo.bench.jobs import plan_jobs
from coin_sumo.bench.store import ResultsStore, StoreError, oserror_line

MAX_ATTEMPTS = 2  # a failed job is retried once
#: errors a retry on the same machine cannot cure: a full disk or quota (retried only once there is room)
FULL_DISK = (errno.ENOSPC, errno.EDQUOT)
MIN_FREE = 64 * 2**20  #: bytes free that count as room for a retry (or twice the job folder's size if more)


class RunError(RuntimeError):
    pass


def resolve(args: argparse.Namespace) -> dict[str, Any]:
    """The resolved config of a run: profile + choices + overrides, validated against the registry."""
    from coin_sumo.methods.base import ABLATION_GROUPS
    from coin_sumo.methods.registry import get_method, load_plugin
    for p in args.plugin or []:
        if not Path(p).is_file():
            raise RunError(f"--plugin {p}: no such file")
    plugins = [str(Path(p).resolve()) for p in (args.plugin or [])]
    plugin_names = [load_plugin(p).name for p in plugins]
    methods: list[str] = []
    if args.all_methods:
        methods += methods_in_groups(("table1",))
    if args.ablations:
        methods += ["coin", *methods_in_groups(ABLATION_GROUPS)]  # COIN: the reference row of each table
    if args.methods is not None:
        methods += _name_list(args.methods, "--methods")
    if not methods:
        methods = list(plugin_names)
    if not methods:
        raise RunError("choose methods: --all-methods, --ablations or --methods a,b,...")
    methods = list(dict.fromkeys(methods))  # --all-methods and --ablations share coin
    classes = {m: get_method(m) for m in methods}  # an unknown name lists the registered ones
    scenarios, scenario_files = _scenario_choice(args.scenarios)
    if args.workers < 1:
        raise RunError(f"--workers must be at least 1, got {args.workers}")
    if args.executor == "local":  # a Ray cluster's GPUs are checked once it is reached (execute)
        cfgmod.check_device(args.device)
    profile = cfgmod.load_profile(args.profile)
    if args.train_seeds is not None:
        profile["protocol"]["train_seeds"] = _int_list(args.train_seeds, "--train-seeds",
                                                       cfgmod.UPPER["protocol", "train_seeds"])
    if args.test_seeds is not None:
        profile["protocol"]["test_seeds"] = _int_list(args.test_seeds, "--test-seeds",
                                                      cfgmod.UPPER["protocol", "test_seeds"])
    profile = cfgmod.apply_overrides(profile, args.set or [])
    resolved = {"profile": args.profile, "methods": methods, "scenarios": scenarios, "device": args.device,
                "plugins": plugins}
    if scenario_files:  # only runs on scenario files hold these sections: other stores stay as they were
        resolved["scenario_files"] = {name: path for name, (path, _) in scenario_files.items()}
        resolved["scenario_digests"] = {name: digest for name, (_, digest) in scenario_files.items()}
    for section in cfgmod.SCHEMA:
        resolved[section] = profile.get(section, {})
    explicit = {key.split(".", 1)[1] for key in cfgmod.parse_kv(args.set, "--set", dotted=True)
                if key.startswith("method_config.")}
    cfgmod.check_method_config(resolved["method_config"], classes, _registered(), explicit)
    cfgmod.check_sweep_capacity(resolved)
    return resolved


def _scenario_choice(text: str | None) -> tuple[list[str], dict[str, tuple[str, str]]]:
    """--scenarios: built-in names and scenario files (.toml) -> the run's scenario names, and for each
    scenario file its name -> (absolute path, digest of what the runs depend on: a changed file or network
    makes a resumed run refuse the store, naming the scenario). Each file's network is traced here, so a
    route that cannot be followed lane by lane stops the run before any job starts."""
    import hashlib

    from coin_sumo.scenarios import BENCHMARK_SCENARIOS, get_scenario
    from coin_sumo.sim.geometry import NetworkFileError

    names = _name_list(text, "--scenarios") if text is not None else list(BENCHMARK_SCENARIOS)
    out: list[str] = []
    files: dict[str, tuple[str, str]] = {}
    for s in names:
        spec = get_scenario(s)
        if spec.name in out:
            raise RunError(f"--scenarios names scenario {spec.name!r} twice ({s!r}): give each once")
        out.append(spec.name)
        if spec.source is None:
            continue
        try:
            cfgmod.scenario_capacity(spec.name)
        except NetworkFileError as exc:
            raise RunError(f"--scenarios {s}: {exc}") from None
        fields = (spec.spawn_edges, spec.routes, spec.spawn_lanes, spec.slot_offsets, spec.default_agents, spec.horizon)
        digest = hashlib.sha256(repr(fields).encode() + spec.net_file.read_bytes()).hexdigest()[:16]
        files[spec.name] = (str(spec.source), digest)
    return out, files


def methods_in_groups(groups: tuple[str, ...]) -> list[str]:
    """The registered methods whose ``table_group`` is one of ``groups`` (--all-methods, --ablations).

    COIN first (the method under study: every comparison is against it, and its jobs are the longest,
    so a pool starts them first), then by group in ``TABLE_GROUPS`` order and ``table_rank``."""
    from coin_sumo.methods.base import TABLE_GROUPS, method_info

    info = {name: method_info(cls) for name, cls in _registered().items()}
    return sorted((n for n, i in info.items() if i["table_group"] in groups),
                  key=lambda n: (n != "coin", TABLE_GROUPS.index(info[n]["table_group"]), info[n]["table_rank"], n))


def method_table(plugins: list[str]) -> dict[str, Any]:
    """Display name, table group and rank of every registered method (the run's plugins loaded): the
    store's methods.json, from which the report labels and places rows without importing any method."""
    from coin_sumo.methods.base import TABLE_GROUPS, method_info
    from coin_sumo.methods.registry import load_plugin

    for p in plugins:
        load_plugin(p)
    return {"table_groups": list(TABLE_GROUPS),
            "methods": {name: method_info(cls) for name, cls in sorted(_registered().items())}}


def _registered() -> dict[str, type]:
    """Every registered method class (entry points and loaded plugins), for the method_config key check."""
    from coin_sumo.methods.registry import get_method, registered_names

    out = {}
    for name in registered_names():
        try:
            out[name] = get_method(name)
        except Exception:  # noqa: BLE001 - a broken third-party entry point must not block a run of others
            continue
    return out


def _name_list(text: str, flag: str) -> list[str]:
    """A comma list of names: empty entries and the list being empty are refused, and so are repeats."""
    names = [x.strip() for x in text.split(",")]
    if not any(names):
        raise RunError(f"{flag} is empty: give at least one name")
    if "" in names:
        raise RunError(f"{flag} {text!r} has an empty entry")
    seen: set[str] = set()
    for n in names:
        if n in seen:
            raise RunError(f"{flag} names {n} twice ({text!r}): give each once")
        seen.add(n)
    return names


def _int_list(text: str, flag: str, max_len: tuple[int, str] | None = None) -> list[int]:
    """0,1,2 or a range 0-7; empty lists, empty ranges (3-1), repeats and negative seeds are refused, and so
    are more than ``max_len[0]`` values (``max_len[1]``: why), before a long range is built."""
    t = text.strip()
    try:
        if "-" in t and "," not in t and not t.startswith("-"):
            a, b = t.split("-")
            lo, hi = int(a), int(b)
            if hi < lo:
                raise RunError(f"{flag} {text!r} is an empty range: write low-high with low <= high")
            if max_len is not None and hi - lo + 1 > max_len[0]:
                raise RunError(f"{flag} {text!r} holds {hi - lo + 1} seeds, more than {max_len[0]} ({max_len[1]})")
            values = list(range(lo, hi + 1))
        else:
            parts = [x.strip() for x in t.split(",")]
            if not any(parts):
                raise RunError(f"{flag} is empty: give seeds like 0,1,2 or 0-7")
            if "" in parts:
                raise RunError(f"{flag} {text!r} has an empty entry")
            values = [int(x) for x in parts]
    except ValueError:
        raise RunError(f"{flag} takes integers like 0,1,2 or 0-7, got {text!r}") from None
    cfgmod.check_int_list(values, flag, 0, cfgmod.MAX_SEED, max_len=max_len)
    return values


def describe(resolved: dict[str, Any], jobs: list[dict[str, Any]]) -> str:
    proto = resolved["protocol"]
    n_test = len(proto["test_seeds"])
    sweep = sum(len(j["sweep_counts"]) * len(j["sweep_test_seeds"]) for j in jobs)
    steps = sum(j["train_env_steps"] for j in jobs)
    lines = [f"{len(jobs)} jobs = {len(resolved['methods'])} methods x {len(resolved['scenarios'])} scenarios x "
             f"{len(proto['train_seeds'])} train seeds (profile {resolved['profile']})",
             f"  training: {proto['train_env_steps']:,} env steps per job, {steps:,} in all",
             f"  testing:  {n_test} test seeds per job = {n_test * len(proto['train_seeds'])} test episodes per "
             f"method and scenario, {n_test * len(jobs)} in all; generalisation sweep: {sweep} episodes",
             "  methods:  " + ", ".join(resolved["methods"]),
             "  scenarios: " + ", ".join(resolved["scenarios"])]
    return "\n".join(lines)


def execute(resolved: dict[str, Any], root: Path, executor_name: str = "local", workers: int = 1,
            ray_address: str | None = None, quiet: bool = False, storage: str | None = None,
            calibration: str | Path | None = None) -> dict[str, Any]:
    """Run (or resume) the jobs of `resolved` in the store at `root`; return the final manifest.

    ``storage`` (Ray only): the checkpoint storage, a path or fsspec URL every node reaches (see
    ``coin_sumo.bench.remote``). Progress goes to stderr (bench/progress.py); its ETA starts from
    ``calibration``'s estimates (default: the dry run's calibration)."""
    from coin_sumo.bench.executors import LocalExecutor, RayExecutor

    root = Path(root).resolve()
    run_storage = _checkpoint_storage(storage, executor_name, resolved, root)
    # the executor first: a missing Ray cluster is reported before anything is written
    executor = (RayExecutor(workers, ray_address, run_storage) if executor_name == "ray"
                else LocalExecutor(workers))
    if executor_name == "ray" and ray_address and run_storage is None and not quiet:  # said once it is reached
        print("coin-bench: warning: no --storage: each job's checkpoints stay on its node, so a job whose node "
              "is lost starts again from zero", file=sys.stderr)
    device = str(resolved.get("device", "auto"))
    if executor_name == "ray" and device.startswith("cuda") and getattr(executor, "gpus", 0) < 1:
        raise RunError(f"--device {device}: the Ray cluster at {ray_address or 'local'} has no GPU; "
                       "use --device cpu or auto")
    jobs = plan_jobs(resolved, root)
    store = ResultsStore(root)
    resumed = store.open(resolved, jobs)
    try:
        atomic_write_json(root / "methods.json", method_table(list(resolved.get("plugins", []))))
        progress = None
        if not quiet:
            from coin_sumo.bench.progress import RunProgress, plan_estimates

            estimates, note = plan_estimates(jobs, calibration, device)
            progress = RunProgress(jobs, estimates, note, slots=workers, queued=executor_name == "ray")
        return _execute(store, jobs, executor, resumed, root, progress)
    except OSError as exc:  # the parent's own writes (manifest) on a full disk: one line, resumable
        executor.stop()
        raise StoreError(oserror_line(exc) + "; the store is resumable: run the same command again once "
                         "there is space") from None
    finally:
        store.close()


def _checkpoint_storage(storage: str | None, executor_name: str, resolved: dict[str, Any], root: Path) -> str | None:
    """The run's folder in the checkpoint storage, checked writable; None without --storage (a Ray cluster's
    retried job then trains from zero, which execute says once the cluster is reached)."""
    from coin_sumo.bench.remote import StorageError, check_storage, run_storage

    if storage is None:
        return None
    if executor_name != "ray":
        raise RunError("--storage is for --executor ray (the local executor keeps checkpoints in the store)")
    url = run_storage(storage, resolved, root)
    try:
        check_storage(url)
    except StorageError as exc:
        raise RunError(str(exc)) from None
    return url


def _free_bytes(root: Path) -> int:
    try:
        return shutil.disk_usage(root).free
    except OSError:
        return 0


def _free_text(root: Path) -> str:
    free = _free_bytes(root)
    return f"{free / 2**20:.1f} MB" if free < 2**30 else f"{free / 2**30:.1f} GB"


def _room_for(spec: dict[str, Any], root: Path) -> bool:
    """Whether the store's disk has room to retry a job that failed on a full disk: MIN_FREE, or twice
    what the job folder already holds (its checkpoint and logs are written again) if that is more."""
    used = 0
    try:
        used = sum(p.stat().st_size for p in Path(spec["job_dir"]).rglob("*") if p.is_file())
    except OSError:
        pass
    return _free_bytes(root) >= max(MIN_FREE, 2 * used)


def _stop_on_full_disk(entry: dict[str, Any], result: dict[str, Any], running: dict[str, Any], executor: Any,
                       store: ResultsStore, manifest: dict[str, Any], root: Path) -> str:
    """A job failed on a disk that is still full: retrying it would train it again to fail the same way, and
    so would every job not started yet. Stop the run (running jobs interrupted, the rest left pending) and
    return the line that says why; the store resumes once there is space."""
    entry.update(state="failed", error=result.get("error") + " (not retried: the disk is still full)")
    executor.stop()
    states = manifest["jobs"]
    for jid in running:
        states[jid]["state"] = "interrupted"
    running.clear()
    store.write_manifest(manifest)
    left = sum(1 for e in states.values() if e["state"] in ("pending", "interrupted"))
    return (f"the disk is full ({_free_text(root)} free at {root}): stopped with {left} jobs not run; "
            "finished jobs are kept, and the same command resumes once there is space")


def _take_files(store: ResultsStore, spec: dict[str, Any], result: dict[str, Any]) -> None:
    """Write the files a job sent back (a Ray job) into the store; a job that says done but whose
    result.json is not in the store counts as failed."""
    files = result.pop("files", None)
    if files is not None:
        store.write_job_files(spec["id"], files)
    if result.get("state") == "done" and not store.job_done(spec["id"]):
        result.update(state="failed", error="the job reported done but its result.json is not in the store")


def _execute(store: ResultsStore, jobs: list[dict[str, Any]], executor: Any, resumed: bool, root: Path,
             progress: Any = None) -> dict[str, Any]:
    """The job loop of execute: manifest states, retries, progress (None: quiet). A job that failed on a full
    disk stops the run (manifest["stopped"] says why; it is not written to the store)."""
    manifest = store.read_manifest()
    manifest.pop("stopped", None)
    states = manifest.setdefault("jobs", {})
    todo = []
    for spec in jobs:
        entry = states.setdefault(spec["id"], {"state": "pending", "attempts": 0})
        if store.job_done(spec["id"]):
            entry["state"] = "done"
        else:
            if entry["state"] in ("running", "done"):
                entry["state"] = "interrupted"
            entry["attempts"] = 0  # a new command gives every unfinished job its two attempts
            todo.append(spec)
    store.write_manifest(manifest)
    if progress is not None:
        skipped = len(jobs) - len(todo)
        print(f"{'resuming' if resumed else 'starting'} {root}: {len(todo)} jobs to run"
              + (f", {skipped} finished jobs skipped" if skipped else ""), file=sys.stderr)
        progress.plan([spec["id"] for spec in todo], done=len(jobs) - len(todo))
    running: dict[str, dict[str, Any]] = {}
    queue = list(todo)
    try:
        while queue:
            def started(spec: dict[str, Any]) -> None:
                states[spec["id"]].update(state="running", attempts=states[spec["id"]]["attempts"] + 1,
                                          started=time.strftime("%Y-%m-%dT%H:%M:%S"))
                running[spec["id"]] = spec
                store.write_manifest(manifest)
                if progress is not None:
                    progress.started(spec, states[spec["id"]]["attempts"])

            retry = []
            events = executor.run(queue, on_start=started, on_tick=None if progress is None else progress.tick)
            for spec, result in events:
                entry = states[spec["id"]]
                running.pop(spec["id"], None)
                _take_files(store, spec, result)
                if result.get("state") == "done":
                    entry.update(state="done", error=None, wall_s=result.get("wall_s"),
                                 finished=time.strftime("%Y-%m-%dT%H:%M:%S"))
                    if progress is not None:
                        progress.ended(spec, result, retry=False)
                elif result.get("errno") in FULL_DISK and not _room_for(spec, root):
                    manifest["stopped"] = _stop_on_full_disk(entry, result, running, executor, store, manifest, root)
                    if progress is not None:
                        progress.ended(spec, result, False, entry["attempts"], MAX_ATTEMPTS, "the disk is still full")
                        progress.interrupted()
                    break
                elif entry["attempts"] < MAX_ATTEMPTS:
                    entry.update(state="pending", error=result.get("error"))
                    retry.append(spec)
                    if progress is not None:
                        progress.ended(spec, result, True, entry["attempts"], MAX_ATTEMPTS)
                else:
                    entry.update(state="failed", error=result.get("error"))
                    if progress is not None:
                        progress.ended(spec, result, False, entry["attempts"], MAX_ATTEMPTS)
                store.write_manifest(manifest)
            queue = [] if "stopped" in manifest else retry
    except (KeyboardInterrupt, OSError) as exc:  # Ctrl-C, or the parent's own write failed (a full disk)
        executor.stop()
        for jid in running:
            states[jid]["state"] = "interrupted"
        try:
            store.write_manifest(manifest)
        except OSError:
            if not isinstance(exc, OSError):
                raise
        if progress is not None:
            progress.interrupted()
            progress.end()
        raise
    if progress is not None:
        progress.end()
    return manifest
