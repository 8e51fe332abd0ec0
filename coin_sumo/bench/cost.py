"""What a run will cost, before it runs: CPU hours and wall time from measured training rates.

``coin-bench perf`` measures each method's training env steps per second of process CPU time (env +
act + observe + updates, one process, the jobs' one thread: what a job gets from a core of its own,
and hardly changed by other load on a shared machine) per scenario and precision, and writes them
with the CPU they came from to a *calibration file* (:func:`calibration_from_perf`, :func:`write_calibration`).
``coin-bench run --dry-run`` reads it (or the built-in default, ``calibration_default.json``, measured
on this project's 2-core machine) and estimates every job's training time: ``train_env_steps / rate``
for the job's method, scenario, precision and (COIN family) width preset. Jobs are then laid out on
the executor's workers in plan order, each taking the next free worker, as the executors do.

What the estimate leaves out, and says so: the test episodes (no updates; their env step count is
printed), start-up, and checkpoints. A method or setting with no calibrated rate is named and left
out of the totals rather than guessed.
"""
from __future__ import annotations

import dataclasses
import json
import os
import platform
import time
from pathlib import Path
from typing import Any

DEFAULT_CALIBRATION = Path(__file__).with_name("calibration_default.json")
#: the calibration file ``coin-bench perf`` writes and ``coin-bench run --dry-run`` reads, when present
USER_CALIBRATION = Path("results") / "calibration.json"
FORMAT = "coin-bench calibration 1"


class CalibrationError(ValueError):
    """A calibration file that cannot be read or does not hold rates (one line, naming the file)."""


def cpu_model() -> str:
    """The CPU's model name (``/proc/cpuinfo``; else the platform's processor string)."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name") and ":" in line:
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine() or "unknown CPU"


def calibration_from_perf(methods: dict[str, Any], device: str = "cpu") -> dict[str, Any]:
    """The calibration of one ``methods_perf`` result: one row per method x scenario x precision (x widths)."""
    rows = []
    for key in ("td3_family_training_env_steps_per_s", "ppo_family_training_env_steps_per_s"):
        by_precision = methods.get(key, {})
        if key.startswith("ppo"):
            by_precision = {"fp32": by_precision}
        for requested, table in by_precision.items():
            for name, row in table.items():
                name, widths = name.split("@", 1) if "@" in name else (name, None)
                for scenario, rate in row.get("per_cpu_s", row).items():
                    if scenario in ("precision", "error", "per_cpu_s") or not isinstance(rate, float) or not rate > 0:
                        continue
                    rows.append({"method": name, "scenario": scenario, "precision": row.get("precision", requested),
                                 "widths": widths, "env_steps_per_s": round(rate, 3)})
    return {"format": FORMAT, "cpu": cpu_model(), "cpu_count": os.cpu_count(), "device": device,
            "torch_threads": 1, "measured": time.strftime("%Y-%m-%d %H:%M"),
            "load_average_1min": round(os.getloadavg()[0], 2) if hasattr(os, "getloadavg") else None,
            "env_steps_per_measurement": {"td3_family": methods.get("train_env_steps"),
                                          "ppo_family": methods.get("ppo_env_steps")}, "rates": rows}


def write_calibration(cal: dict[str, Any], path: Path) -> None:
    from coin_sumo.atomic import atomic_write_text

    atomic_write_text(Path(path), json.dumps(cal, indent=1) + "\n")


def load_calibration(path: Path | str | None = None) -> tuple[dict[str, Any], Path]:
    """The calibration at ``path`` (None: ``results/calibration.json`` if present, else the built-in one).

    :raises CalibrationError: one line naming the file and what is wrong with it.
    """
    p = Path(path) if path is not None else (USER_CALIBRATION if USER_CALIBRATION.is_file() else DEFAULT_CALIBRATION)
    try:
        cal = json.loads(p.read_text())
    except OSError as exc:
        raise CalibrationError(f"calibration file {p}: cannot read it ({exc.strerror or exc})") from None
    except ValueError as exc:
        raise CalibrationError(f"calibration file {p} is not valid JSON ({exc}); rerun `coin-bench perf "
                               "--only methods` to write a new one") from None
    if not isinstance(cal, dict) or cal.get("format") != FORMAT or not isinstance(cal.get("rates"), list):
        raise CalibrationError(f"calibration file {p} is not a coin-bench calibration (needs format {FORMAT!r} "
                               "and a list of rates)")
    for i, r in enumerate(cal["rates"]):
        ok = (isinstance(r, dict) and all(isinstance(r.get(k), str) for k in ("method", "scenario", "precision"))
              and isinstance(r.get("env_steps_per_s"), (int, float)) and r["env_steps_per_s"] > 0)
        if not ok:
            raise CalibrationError(f"calibration file {p}: rate {i} is not {{method, scenario, precision, "
                                   f"env_steps_per_s > 0}}: {r!r}")
    return cal, p


def job_value(method_cls: type, method_config: dict[str, Any], name: str, missing: Any = None) -> Any:
    """A Config field's value in a job of this method: the run's method_config where the Config has the field
    (as the job builds it: ``jobs.build_method``), else the Config's default; ``missing`` where it has no such field."""
    if name not in {f.name for f in dataclasses.fields(method_cls.Config)}:
        return missing
    return method_config.get(name, getattr(method_cls.Config(), name))


def job_setting(method_cls: type, method_config: dict[str, Any], device: str) -> tuple[str, str | None]:
    """(precision, widths) a job of this method will run at (:func:`job_value`); precision resolved for
    ``device`` ("auto" on this machine)."""
    from coin_sumo.precision import resolve_precision

    precision = job_value(method_cls, method_config, "precision")
    dev = _job_device(device)
    precision = resolve_precision(precision, dev) if precision is not None else "fp32"
    return precision, job_value(method_cls, method_config, "widths")


def _job_device(device: str) -> str:
    """The device a job of ``--device`` uses on this machine ("auto": CUDA where torch sees a GPU)."""
    if device == "auto":
        import torch

        return "cuda" if torch.cuda.is_available() else "cpu"
    return device


def _update_ms(cal: dict[str, Any], method: str, precision: str, widths: str | None) -> float | None:
    """CPU ms of one critic step (its share of the delayed actor step included) from the calibration's
    ``updates`` rows, measured by :func:`measure_update_costs`; None where the calibration has none."""
    for r in cal.get("updates", []):
        if (r.get("method"), r.get("precision"), r.get("widths")) == (method, precision, widths):
            return float(r["update_cpu_ms"])
    return None


def extra_updates_per_env_step(method_cls: type, method_config: dict[str, Any], agents: int) -> float:
    """Critic steps per env step beyond the one the calibrated rates include (the TD3 family's defaults:
    one step per env step); 0 for a method without an update schedule (the PPO family).

    ``per_agent`` (Algorithm 1) takes ``gradient_steps`` per agent of the frame: ``agents`` is the scenario's
    agent count, an upper estimate (early, crash-heavy episodes have fewer alive)."""
    schedule = job_value(method_cls, method_config, "update_schedule")
    if schedule is None:
        return 0.0
    steps = int(job_value(method_cls, method_config, "gradient_steps", missing=1))
    every = max(int(job_value(method_cls, method_config, "update_every", missing=1)), 1)
    per_call = steps * (agents if schedule == "per_agent" else 1)
    return max(per_call / every - 1.0, 0.0)


def _rate(cal: dict[str, Any], method: str, scenario: str, precision: str, widths: str | None) -> float | None:
    for r in cal["rates"]:
        if (r["method"], r["scenario"], r["precision"], r.get("widths")) == (method, scenario, precision, widths):
            return float(r["env_steps_per_s"])
    return None


def job_cost(job: dict[str, Any], method_cls: type, cal: dict[str, Any], device: str = "auto") -> dict[str, Any]:
    """One job's training estimate: its precision and widths, the calibrated rate (None if none), the critic
    steps beyond one per env step, their CPU ms (None if needed and not calibrated) and ``cpu_s`` (None when
    either is missing): ``train_env_steps * (1 / rate + extra * update_ms / 1000)``."""
    precision, widths = job_setting(method_cls, job["method_config"], device)
    rate = _rate(cal, job["method"], job["scenario"], precision, widths)
    extra = extra_updates_per_env_step(method_cls, job["method_config"], _agents(job))
    update_ms = _update_ms(cal, job["method"], precision, widths) if extra > 0 else 0.0
    cpu_s = (job["train_env_steps"] * (1.0 / rate + extra * update_ms / 1000.0)
             if rate is not None and update_ms is not None else None)
    return {"precision": precision, "widths": widths, "rate": rate, "extra": extra, "update_ms": update_ms,
            "cpu_s": cpu_s}


def estimate(jobs: list[dict[str, Any]], classes: dict[str, type], cal: dict[str, Any], executor: str = "local",
             workers: int = 1, device: str = "auto") -> dict[str, Any]:
    """Per method and in total: jobs, training env steps, CPU hours; the wall time on ``workers`` workers.

    Each job runs on one core at the calibrated rate (the jobs' one thread). ``local``: at most
    ``min(workers, cores)`` jobs at once (more workers than cores share them); ``ray``: ``workers`` cores of
    the calibration's CPU speed.
    """
    per: dict[str, dict[str, Any]] = {}
    durations: list[float] = []
    missing: list[str] = []
    for j in jobs:
        m = per.setdefault(j["method"], {"jobs": 0, "env_steps": 0, "cpu_s": 0.0, "missing": [],
                                         "updates_per_env_step": 1.0})
        c = job_cost(j, classes[j["method"]], cal, device)
        precision, widths, rate, extra = c["precision"], c["widths"], c["rate"], c["extra"]
        m["precision"], m["widths"] = precision, widths
        m["jobs"] += 1
        m["env_steps"] += j["train_env_steps"]
        if extra > 0:
            m["updates_per_env_step"] = max(m["updates_per_env_step"], 1.0 + extra)
        if c["cpu_s"] is None:
            what = (f"{j['method']} on {j['scenario']} ({precision}" + (f", {widths} widths" if widths else "")
                    + (", no update cost calibrated" if rate is not None else "") + ")")
            if what not in m["missing"]:
                m["missing"].append(what)
                missing.append(what)
            continue
        seconds = c["cpu_s"]
        m["cpu_s"] += seconds
        durations.append(seconds)
    cores = os.cpu_count() or 1
    slots = min(workers, cores) if executor == "local" else workers
    return {"methods": per, "cpu_hours": sum(m["cpu_s"] for m in per.values()) / 3600,
            "wall_hours": makespan(durations, slots) / 3600, "slots": slots, "workers": workers,
            "executor": executor, "missing": missing, "longest_job_hours": max(durations, default=0.0) / 3600,
            "test_env_steps": sum(_test_steps(j) for j in jobs)}


#: resident memory of a job process beside its networks and replay: Python, torch, libsumo and one simulation
#: (max RSS of a short itd3 job with a 2,000-transition replay on the bottleneck, this project's machine)
PROCESS_BYTES = 530 * 2**20
#: trajectories.json bytes per agent per test episode step (measured on the bottleneck)
TRAJECTORY_BYTES_PER_AGENT_STEP = 66
#: train_log.csv bytes per row (one row per training episode)
LOG_ROW_BYTES = 160
#: a method is built with at most this replay capacity to weigh it (the bytes per transition do not change)
_PROBE_CAPACITY = 1000


def _nbytes(x: Any) -> int:
    """Bytes of the tensors and arrays in a (nested) state dict."""
    import numpy as np
    import torch

    if isinstance(x, torch.Tensor):
        return x.numel() * x.element_size()
    if isinstance(x, np.ndarray):
        return int(x.nbytes)
    if isinstance(x, dict):
        return sum(_nbytes(v) for v in x.values())
    if isinstance(x, (list, tuple)):
        return sum(_nbytes(v) for v in x)
    return 0


def method_footprint(method_cls: type, method_config: dict[str, Any]) -> dict[str, Any]:
    """Bytes of one job's method at the run's config: ``state`` (networks, target networks, optimiser moments:
    a checkpoint without its replay), ``replay`` (the full replay: a long job fills it) and whether the
    checkpoints hold the replay. The method is built on the CPU with a small replay and weighed."""
    from coin_sumo.methods.registry import make_method

    fields = {f.name for f in dataclasses.fields(method_cls.Config)}
    over = {k: v for k, v in method_config.items() if k in fields}
    capacity = int(over.get("buffer_size", getattr(method_cls.Config(), "buffer_size", 0) or 0))
    if "buffer_size" in fields:
        over["buffer_size"] = max(1, min(capacity, _PROBE_CAPACITY))
    keeps_replay = bool(over.pop("checkpoint_replay", getattr(method_cls.Config(), "checkpoint_replay", False)))
    m = make_method(method_cls, device="cpu", seed=0, **over)
    per_row = m.replay_bytes_per_agent_transition() if hasattr(m, "replay_bytes_per_agent_transition") else 0.0
    return {"state": _nbytes(m.state_dict()), "replay": int(per_row * capacity), "checkpoint_replay": keeps_replay}


def job_footprint(job: dict[str, Any], method: dict[str, Any]) -> dict[str, float]:
    """Memory and disk of one job, from its method's footprint: memory = process + state + replay; disk =
    checkpoint (state, and the replay where the checkpoints keep it) + log + trajectories of its test episodes."""
    checkpoint = method["state"] + (method["replay"] if method["checkpoint_replay"] else 0)
    horizon = int(job.get("train_env", {}).get("horizon", 1000))
    log = LOG_ROW_BYTES * max(1, job["train_env_steps"] // max(horizon, 1))
    test_steps = len(job["test_seeds"]) * int(job.get("test_env", {}).get("horizon", 1000))
    trajectories = TRAJECTORY_BYTES_PER_AGENT_STEP * _agents(job) * test_steps
    return {"memory": PROCESS_BYTES + method["state"] + method["replay"], "checkpoint": checkpoint,
            "disk": checkpoint + log + trajectories, "trajectories": trajectories}


def footprint(jobs: list[dict[str, Any]], classes: dict[str, type], workers: int) -> dict[str, Any]:
    """The largest job's memory and disk, the store's disk, and the checkpoint storage's peak (the running
    jobs' checkpoints: a finished job's is deleted) and the memory of ``workers`` jobs at once."""
    methods: dict[str, dict[str, Any]] = {}
    per_job = []
    for j in jobs:
        if j["method"] not in methods:
            methods[j["method"]] = method_footprint(classes[j["method"]], j["method_config"])
        per_job.append(job_footprint(j, methods[j["method"]]))
    at_once = min(max(workers, 1), len(per_job))
    largest = max(per_job, key=lambda f: f["memory"], default=None)
    return {"largest": largest, "store": sum(f["disk"] for f in per_job),
            "storage_peak": sum(sorted((f["checkpoint"] for f in per_job), reverse=True)[:at_once]),
            "memory_at_once": sum(sorted((f["memory"] for f in per_job), reverse=True)[:at_once]),
            "at_once": at_once, "keeps_replay": sorted(m for m, f in methods.items() if f["checkpoint_replay"])}


def human_bytes(n: float) -> str:
    """Bytes in the unit a person sizes a disk or a node in."""
    for unit, size in (("TB", 2**40), ("GB", 2**30), ("MB", 2**20)):
        if n >= size:
            return f"{n / size:,.1f} {unit}"
    return f"{n / 2**10:,.0f} kB" if n >= 2**10 else f"{int(n)} B"


def format_footprint(fp: dict[str, Any], executor: str, workers: int) -> list[str]:
    """The dry run's memory and disk lines."""
    big = fp["largest"]
    if big is None:
        return []
    lines = [f"    per job (the largest): memory about {human_bytes(big['memory'])} (a {human_bytes(PROCESS_BYTES)} "
             f"process with its networks and full replay), disk about {human_bytes(big['disk'])} (checkpoint "
             f"{human_bytes(big['checkpoint'])}, test trajectories {human_bytes(big['trajectories'])})",
             f"    store: about {human_bytes(fp['store'])} on the driver's disk; {fp['at_once']} jobs at once need "
             f"about {human_bytes(fp['memory_at_once'])} of memory"
             + (" on the nodes" if executor == "ray" else "")]
    if executor == "ray":
        lines.append(f"    checkpoint storage (--storage): about {human_bytes(fp['storage_peak'])} at most (the "
                     "running jobs' checkpoints; a finished job's is deleted)"
                     + (f"; {', '.join(fp['keeps_replay'])} keep the replay in theirs" if fp["keeps_replay"] else ""))
    return lines


def gpu_line(cal: dict[str, Any], device: str) -> str:
    """What a GPU per worker changes, where the calibration measured one; else that none was measured."""
    measured = str(cal.get("device", "cpu"))
    if measured.startswith("cuda"):
        return (f"    GPU: rates measured on {cal.get('gpu', measured)}; the estimate above assumes a GPU per worker "
                "(the env stays on the CPU)")
    return ("    GPU: no GPU measured (the rates are CPU rates); --device cuda moves the TD3 family's updates and "
            "replay sampling to the card, the env stays on the CPU" + (", so the estimate for this run's CUDA jobs "
            "is a CPU one" if _job_device(device).startswith("cuda") else ""))


def _agents(job: dict[str, Any]) -> int:
    """The agents of a job's training frames: the scenario's initial agent count (a built-in or a user's scenario)."""
    from coin_sumo.scenarios import get_scenario

    try:
        return int(get_scenario(job["scenario"]).default_agents)
    except (KeyError, ValueError, AttributeError):
        return 1


def dry_run_cost(jobs: list[dict[str, Any]], methods: list[str], calibration: str | Path | None = None,
                 executor: str = "local", workers: int = 1, device: str = "auto") -> str:
    """The lines ``coin-bench run --dry-run`` prints about cost (a note where no calibration exists at all)."""
    from coin_sumo.methods.registry import get_method

    if calibration is None and not USER_CALIBRATION.is_file() and not DEFAULT_CALIBRATION.is_file():
        return "  estimated cost: no calibration file; `coin-bench perf --only methods` writes one"
    cal, path = load_calibration(calibration)
    classes = {m: get_method(m) for m in methods}
    est = estimate(jobs, classes, cal, executor, workers, device)
    lines = [format_estimate(est, cal, path), *format_footprint(footprint(jobs, classes, est["slots"]), executor,
                                                                 workers), gpu_line(cal, device)]
    if _job_device(device).startswith("cuda") and str(cal.get("device", "cpu")) == "cpu":
        lines.append("    note: the jobs will run on CUDA but the calibration was measured on a CPU")
    return "\n".join(lines)


def human_hours(hours: float) -> str:
    """A duration in the unit a person plans in: minutes, hours, days or years."""
    if hours < 1:
        return f"{hours * 60:.0f} min"
    if hours < 48:
        return f"{hours:.1f} h"
    if hours < 24 * 730:
        return f"{hours / 24:,.1f} days"
    return f"{hours / (24 * 365):,.1f} years"


def makespan(durations: list[float], slots: int) -> float:
    """Wall time of jobs taken in order, each by the next free one of ``slots`` workers."""
    free = [0.0] * max(1, slots)
    for d in durations:
        i = free.index(min(free))
        free[i] += d
    return max(free)


def _test_steps(job: dict[str, Any]) -> int:
    """Env steps of a job's test episodes (at most the test env's horizon each)."""
    horizon = int(job.get("test_env", {}).get("horizon", 1000))
    n = len(job["test_seeds"]) + len(job["sweep_counts"]) * len(job["sweep_test_seeds"])
    return n * horizon


def format_estimate(est: dict[str, Any], cal: dict[str, Any], path: Path) -> str:
    """The dry run's cost lines: one per method, then the total with the executor's assumption."""
    lines = [f"  estimated cost (training only, from {path}: {cal.get('cpu', '?')}, "
             f"{cal.get('torch_threads', 1)} thread per job, measured {cal.get('measured', '?')}):"]
    for name, m in est["methods"].items():
        setting = m["precision"] + (f", {m['widths']} widths" if m["widths"] else "")
        if m.get("updates_per_env_step", 1.0) > 1.0:
            setting += f", up to {m['updates_per_env_step']:g} critic steps per env step"
        line = (f"    {name:<18} {m['jobs']:>3} jobs, {m['env_steps']:,} env steps ({setting}): "
                f"{m['cpu_s'] / 3600:,.2f} CPU hours")
        if m["missing"]:
            line += "; not estimated (no calibrated rate): " + ", ".join(m["missing"])
        lines.append(line)
    if est["executor"] == "local":
        how = (f"local executor, {est['workers']} workers on {est['slots']} of this machine's "
               f"{os.cpu_count()} cores, one job per core at the calibrated speed")
    else:
        how = (f"ray executor, {est['workers']} workers, assumed one core each at the calibrated CPU's speed "
               "(the cluster's own CPUs may be faster or slower)")
    lines.append(f"    total: {est['cpu_hours']:,.2f} CPU hours ({human_hours(est['cpu_hours'])} of one core); wall time "
                 f"about {human_hours(est['wall_hours'])} ({how})"
                 + (" (excluding the settings not estimated)" if est["missing"] else ""))
    if est.get("longest_job_hours"):
        lines.append(f"    longest single job: {human_hours(est['longest_job_hours'])}: no number of workers makes the "
                     "run shorter than that")
    lines.append(f"    not included: {est['test_env_steps']:,} env steps of test episodes (no updates), start-up, "
                 "checkpoints")
    if any(m.get("updates_per_env_step", 1.0) > 1.0 for m in est["methods"].values()):
        lines.append("    critic steps beyond one per env step are costed at the calibration's CPU time per update"
                     + (f" ({cal['updates_cpu']}, measured {cal.get('updates_measured', '?')})" if cal.get("updates_cpu")
                        else "") + ", at the scenario's full agent count (an upper estimate: early episodes "
                     "have fewer cars alive)")
    return "\n".join(lines)


def measure_update_costs(methods: list[str], agents: int = 20, repeats: int = 25,
                         coin_widths: tuple[str, ...] = ("paper", "narrow"),
                         precisions: tuple[str, ...] = ("fp32",)) -> list[dict[str, Any]]:
    """CPU ms (process time, the jobs' one thread) of one critic step of each TD3-family method at its default
    batch, on synthetic frames of ``agents`` agents, averaged over whole policy-delay cycles (the delayed actor
    step's share included): the cost of every critic step the per-agent schedule adds."""
    import torch

    from coin_sumo.bench.perf.frames import BENCH_FRAMES, synthetic_frames
    from coin_sumo.bench.perf.td3_updates import make_with
    from coin_sumo.methods.registry import get_method

    torch.set_num_threads(1)
    rows = []
    for name in methods:
        cls = get_method(name)
        fields = {f.name for f in dataclasses.fields(cls.Config)}
        if "update_schedule" not in fields:
            continue
        for widths in coin_widths if "widths" in fields else (None,):
            for precision in precisions:
                over = {"precision": precision, **({"widths": widths} if widths else {})}
                m = make_with(name, "cpu", 0, learning_starts=0, warmup_transitions=0, **over)
                for f in synthetic_frames(100, agents, 0, **BENCH_FRAMES):
                    m.observe(f)
                delay = int(getattr(m.config, "policy_delay", 1) or 1)
                n = delay * max(1, repeats // delay)
                for _ in range(delay):
                    m.update()
                t0 = time.process_time()
                for _ in range(n):
                    m.update()
                ms = (time.process_time() - t0) / n * 1e3
                rows.append({"method": name, "precision": precision, "widths": widths, "agents": agents,
                             "update_cpu_ms": round(ms, 2)})
    return rows


def main(argv: list[str] | None = None) -> None:
    """``python -m coin_sumo.bench.cost --out FILE [--methods a,b] [--train-steps 200]``: measure only the
    training rates (not the update timings of ``coin-bench perf``) and write a calibration from them."""
    import argparse

    from coin_sumo.bench.perf import training_rates

    p = argparse.ArgumentParser(description="measure training rates and write a run-cost calibration")
    p.add_argument("--out", default=str(USER_CALIBRATION))
    p.add_argument("--methods", help="comma list (default every TD3-family method and the PPO family)")
    p.add_argument("--scenarios", help="comma list (default the three benchmark scenarios)")
    p.add_argument("--train-steps", type=int, default=200, help="env steps per TD3-family measurement")
    p.add_argument("--ppo-steps", type=int, default=1600, help="env steps per PPO-family measurement")
    p.add_argument("--coin-widths", default="paper,narrow", help="the COIN family's width presets to measure")
    args = p.parse_args(argv)
    res = training_rates(print, args.methods.split(",") if args.methods else None,
                         args.scenarios.split(",") if args.scenarios else None, args.train_steps, args.ppo_steps,
                         coin_widths=tuple(args.coin_widths.split(",")))
    cal = calibration_from_perf(res)
    cal["updates"] = measure_update_costs(sorted({r["method"] for r in cal["rates"]}),
                                          coin_widths=tuple(args.coin_widths.split(",")))
    cal["updates_cpu"], cal["updates_measured"] = cal["cpu"], time.strftime("%Y-%m-%d %H:%M")
    write_calibration(cal, Path(args.out))
    print(f"wrote the run-cost calibration ({len(cal['rates'])} rates, {cal['cpu']}) to {args.out}")


__all__ = [
    "DEFAULT_CALIBRATION",
    "USER_CALIBRATION",
    "CalibrationError",
    "calibration_from_perf",
    "cpu_model",
    "estimate",
    "footprint",
    "format_estimate",
    "format_footprint",
    "gpu_line",
    "human_bytes",
    "human_hours",
    "job_footprint",
    "job_cost",
    "job_setting",
    "job_value",
    "load_calibration",
    "makespan",
    "measure_update_costs",
    "method_footprint",
    "write_calibration",
]


if __name__ == "__main__":  # python -m coin_sumo.bench.cost
    main()
