"""Sample the process CPU time of every running learning-study training run, once a minute, beside it.

    python examples/cpu_sampler.py &            # until killed; each study run gets OUT/METHOD/cpu_time.csv
    python examples/cpu_sampler.py --once       # one sample of each run now

A study run (``examples/study.py``, not ``--test-only``) reports its wall time and load, but a run that goes
in pieces on a shared machine needs its CPU time to be set against its env steps: that is the CPU-time axis of
``examples/coin_vs_itd3.py``. Each sample appends one row to OUT/METHOD/cpu_time.csv:

- ``unix_time``; ``pid`` (one process per piece: a resumed run is a new pid, and the reader adds the pieces);
- ``process_cpu_s``: user + system CPU seconds of that process so far, from /proc (Linux);
- ``env_steps_logged``: env steps of the last finished episode in the run's train log (a piece's first
  sample can still show the log of a piece before it that ended before its first checkpoint);
- ``load_1min``: the machine's 1-minute load average, so a figure taken on a busy machine says so.

Sampling from outside keeps the training process untouched: no thread, no extra work in its loop.
"""
from __future__ import annotations

import argparse
import contextlib
import csv
import functools
import importlib.util
import io
import os
import time
from pathlib import Path

CLK_TCK = os.sysconf("SC_CLK_TCK")
COLUMNS = ["unix_time", "pid", "process_cpu_s", "env_steps_logged", "load_1min"]


@functools.cache
def _study():
    """examples/study.py as a module: its own parser and run folders say where a run's files are."""
    spec = importlib.util.spec_from_file_location("study", Path(__file__).with_name("study.py"))
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def study_runs(proc: Path = Path("/proc")) -> list[tuple[int, Path, Path]]:
    """(pid, OUT/METHOD, the run's train log) of every running study training process."""
    study, runs = _study(), []
    for entry in proc.iterdir():
        if not entry.name.isdigit():
            continue
        try:
            argv = [a.decode() for a in (entry / "cmdline").read_bytes().split(b"\0") if a]
            cwd = Path(os.readlink(entry / "cwd"))
        except OSError:  # gone, or not ours to read
            continue
        script = next((i for i, a in enumerate(argv) if a.endswith("examples/study.py")), None)
        if script is None:
            continue
        try:
            with contextlib.redirect_stderr(io.StringIO()):  # a command line study.py itself would refuse
                args = study.parse_args(argv[script + 1:])
        except SystemExit:
            continue
        if args.test_only:
            continue
        out, ckpt_dir = study.run_dirs(args)
        runs.append((int(entry.name), cwd / out, cwd / ckpt_dir / study.LOG_NAME))
    return runs


def process_cpu_s(pid: int, proc: Path = Path("/proc")) -> float:
    """User + system CPU seconds of a process (fields 14 and 15 of /proc/PID/stat, in clock ticks)."""
    fields = (proc / str(pid) / "stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / CLK_TCK


def env_steps_logged(log: Path) -> int:
    """Env steps of the log's last row (0 while the log has no finished episode)."""
    try:
        with open(log, newline="") as fh:
            rows = list(csv.DictReader(fh))
    except OSError:
        return 0
    return int(rows[-1]["env_steps"]) if rows else 0


def sample_once(proc: Path = Path("/proc"), pids: set[int] | None = None) -> list[Path]:
    """Append one row to each running study's cpu_time.csv (of those in ``pids`` if given); the files written."""
    written = []
    for pid, run_dir, log in study_runs(proc):
        if pids is not None and pid not in pids:
            continue
        try:
            row = [int(time.time()), pid, round(process_cpu_s(pid, proc), 1), env_steps_logged(log),
                   round(os.getloadavg()[0], 2)]
        except (OSError, ValueError, IndexError, KeyError):  # the process ended between the two reads
            continue
        out = run_dir / "cpu_time.csv"
        out.parent.mkdir(parents=True, exist_ok=True)
        new = not out.exists()
        with open(out, "a", newline="") as fh:
            w = csv.writer(fh)
            if new:
                w.writerow(COLUMNS)
            w.writerow(row)
        written.append(out)
    return written


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--every", type=float, default=60.0, help="seconds between samples")
    p.add_argument("--once", action="store_true", help="one sample of each running study, then exit")
    args = p.parse_args(argv)
    if args.every <= 0:
        raise SystemExit("cpu_sampler: --every must be positive")
    while True:
        sample_once()
        if args.once:
            return
        time.sleep(args.every)


if __name__ == "__main__":
    main()
