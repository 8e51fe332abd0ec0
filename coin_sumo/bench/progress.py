"""What `coin-bench run` says while it runs: elapsed time, ETA, jobs done/failed, what each worker is doing.

Two sides. A job (its own process) records its phase in ``<job>/progress.json`` with :class:`JobReporter`:
starting, compiling (numba compiling a kernel on first use: seen through numba's compile events), training
n/N env steps, testing k/K episodes, latents. The run's parent process reads those files and draws
:class:`RunProgress`:

* on a terminal, one status line redrawn in place, fitted to the terminal's width so it never wraps, with a
  line per finished or failed job printed above it;
* in a log (stderr not a terminal: CI, nohup, a pipe), one line per job event (started; done, with its
  time; failed, with its one-line reason and whether it is retried) and a heartbeat line with every
  worker's phase when nothing else was printed for :data:`HEARTBEAT_S` seconds.

The ETA (:func:`eta_seconds`) starts from the plan's per-job estimates (the calibration behind
``--dry-run``, :func:`coin_sumo.bench.cost.job_cost`) and is corrected as jobs finish: every estimate still
to run is scaled by the measured/estimated time ratio of the finished ones, and the remaining work is laid
out on the workers as the executors take it. The standard library draws it; docs/running.md says why.
"""
from __future__ import annotations

import json
import os
import shutil
import sys
import time
from collections.abc import Callable, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import IO, Any, Iterator

from coin_sumo.atomic import atomic_write_json

PROGRESS_NAME = "progress.json"  #: the job's phase file in its folder
HEARTBEAT_S = 180.0  #: in a log, a status line after this many seconds without any other line
REDRAW_S = 0.5  #: on a terminal, the status line is redrawn at most this often
POLL_S = 2.0  #: in a log, the jobs' progress files are read at most this often


# ---- the job's side ------------------------------------------------------------------------------------------
class JobReporter:
    """Writes what a job is doing to ``<job_dir>/progress.json`` (atomically, so a reader never sees half).

    The file holds ``phase`` (starting, compiling, training, testing, latents), ``env_steps``/``total`` (the
    training env steps done and planned), ``compiled`` (numba kernels compiled so far) and, while testing,
    ``episodes``/``episodes_total``.
    """

    def __init__(self, job_dir: str | Path, train_env_steps: int):
        self.path = Path(job_dir) / PROGRESS_NAME
        steps = 0
        try:  # a resumed job: the steps its earlier attempt reached, until training says where it resumed
            steps = int(json.loads(self.path.read_text()).get("env_steps", 0))
        except (OSError, ValueError, TypeError, AttributeError):
            pass
        self.state: dict[str, Any] = {"phase": "starting", "env_steps": steps, "total": int(train_env_steps)}
        self._compiles = 0
        self._before = "starting"
        self._write()

    def _write(self, quiet: bool = False) -> None:
        try:
            atomic_write_json(self.path, self.state)
        except OSError:
            if not quiet:  # a full disk fails the job here as anywhere else
                raise

    def training(self, env_steps: int) -> None:
        self.state.update(phase="training", env_steps=int(env_steps))
        for key in ("episodes", "episodes_total"):
            self.state.pop(key, None)
        self._write()

    def testing(self, episodes: int, of: int) -> None:
        self.state.update(phase="testing", episodes=int(episodes), episodes_total=int(of))
        self._write()

    def latents(self) -> None:
        self.state.update(phase="latents")
        self._write()

    @contextmanager
    def watch_compiles(self) -> Iterator[None]:
        """While inside, a numba compile (a kernel's first use without a cached build) shows as "compiling",
        with the count of kernels compiled so far. Compiles come in bursts while a job starts (the env's and
        the method's kernels on their first calls): from the first one the job stays "compiling" until
        training reports; a compile later in a phase (a kernel first used at the first update) gives that
        phase back when it ends."""
        try:
            from numba.core import event
        except ImportError:  # numba is a dependency; without its event API the phase is just not shown
            yield
            return
        reporter = self

        class _Compiles(event.Listener):
            def on_start(self, ev: Any) -> None:
                reporter._compiles += 1
                if reporter._compiles == 1:  # the outermost compile: nested ones are part of it
                    before = reporter.state.get("phase", "starting")
                    reporter._before = "compiling" if before == "starting" else before
                    reporter.state.update(phase="compiling", compiled=reporter.state.get("compiled", 0) + 1)
                    reporter._write(quiet=True)  # never fail a compile over a status file

            def on_end(self, ev: Any) -> None:
                reporter._compiles = max(reporter._compiles - 1, 0)
                if reporter._compiles == 0 and reporter._before != "compiling":
                    reporter.state["phase"] = reporter._before
                    reporter._write(quiet=True)

        listener = _Compiles()
        event.register("numba:compile", listener)
        try:
            yield
        finally:
            event.unregister("numba:compile", listener)


def read_phase(job_dir: str | Path, since: float | None = None) -> dict[str, Any] | None:
    """A job's progress.json, or None when there is none or it is older than ``since`` (a file left by an
    earlier attempt of the job, before this one has written its own)."""
    path = Path(job_dir) / PROGRESS_NAME
    try:
        if since is not None and path.stat().st_mtime < since - 1.0:
            return None
        p = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    return p if isinstance(p, dict) else None


def phase_text(p: dict[str, Any] | None, short: bool = False) -> str:
    """A worker's doing in words: "starting", "compiling numba", "train 1,200/5,000", "test 3/7"."""
    if not p:
        return "starting"
    phase = p.get("phase", "training" if "env_steps" in p else "starting")  # a job that reports env steps only
    if phase == "training":
        n, total = p.get("env_steps", 0), p.get("total", 0)
        if short:
            return f"train {100 * n / total:.0f}%" if total else f"train {n}"
        return f"train {n:,}/{total:,}"
    if phase == "testing":
        return f"test {p.get('episodes', 0)}/{p.get('episodes_total', '?')}"
    if phase == "compiling":
        n = p.get("compiled")
        return "compiling" if short else "compiling numba" + (f" ({n} kernel{'s' if n != 1 else ''})" if n else "")
    return str(phase)


# ---- the ETA -------------------------------------------------------------------------------------------------
def eta_seconds(pending: Sequence[float | None], running: Sequence[tuple[float | None, float]],
                finished: Sequence[tuple[float | None, float, float | None]], slots: int) -> float | None:
    """Seconds until the last job ends; None when some job has no estimate and none has finished yet.

    :param pending: the plan's training estimate (s) of each job not started yet, in the order they start.
    :param running: (estimate, seconds it has run) of each running job.
    :param finished: (estimate, measured seconds, of which training) of each job finished in this run; the
        training part None when the job did not say (then all of it counts as training).
    :param slots: jobs that run at once (the workers).

    A job's time is modelled as ``ratio * estimate + overhead``: ``ratio`` is the finished jobs' measured
    training time over their estimates (1 before any finishes), ``overhead`` their mean time outside training
    (start-up, numba compiling, testing; 0 before any finishes). A job without an estimate counts as the
    mean measured time of the finished jobs. A running job has its modelled time less what it has run left
    (at least 0); the pending jobs then go, in order, to the worker free first, and the ETA is when the last
    worker is free.
    """
    rows = [(e, total, total if train is None else min(train, total)) for e, total, train in finished]
    with_estimate = [(e, train) for e, _, train in rows if e]
    ratio = sum(t for _, t in with_estimate) / sum(e for e, _ in with_estimate) if with_estimate else 1.0
    overhead = sum(total - train for _, total, train in rows) / len(rows) if rows else 0.0
    mean = sum(total for _, total, _ in rows) / len(rows) if rows else None

    def modelled(e: float | None) -> float | None:
        return e * ratio + overhead if e is not None else mean

    slots = max(int(slots), 1)
    # more running than slots (Ray is handed every job at once): the longest-running ones hold the slots
    ordered = sorted(running, key=lambda r: -r[1])
    queue = [e for e, _ in ordered[slots:]] + list(pending)
    free = []
    for e, ran in ordered[:slots]:
        s = modelled(e)
        if s is None:
            return None
        free.append(max(s - ran, 0.0))
    free += [0.0] * (slots - len(free))
    for e in queue:
        s = modelled(e)
        if s is None:
            return None
        i = free.index(min(free))
        free[i] += s
    return max(free) if (running or queue) else 0.0


def plan_estimates(jobs: list[dict[str, Any]], calibration: str | Path | None = None,
                   device: str = "auto") -> tuple[dict[str, float | None], str]:
    """Each job's estimated training seconds from the calibration (None where it has no rate), less the part
    a resumed job has done (its progress.json); and a note on where they come from ('' if no calibration)."""
    from coin_sumo.bench import cost
    from coin_sumo.methods.registry import get_method

    try:
        cal, path = cost.load_calibration(calibration)
        classes = {m: get_method(m) for m in {j["method"] for j in jobs}}
    except Exception:  # noqa: BLE001 - an unreadable calibration costs the ETA, never the run
        return {j["id"]: None for j in jobs}, ""
    out: dict[str, float | None] = {}
    for j in jobs:
        try:
            s = cost.job_cost(j, classes[j["method"]], cal, device)["cpu_s"]
        except Exception:  # noqa: BLE001 - a method the cost model cannot read: no estimate for its jobs
            s = None
        p = read_phase(j["job_dir"])
        total = max(int(j["train_env_steps"]), 1)
        if s is not None and p and isinstance(p.get("env_steps"), int):
            s *= max(0.0, 1.0 - p["env_steps"] / total)
        out[j["id"]] = s
    return out, f"{path}: {cal.get('cpu', '?')}"


# ---- the run's side ------------------------------------------------------------------------------------------
def hms(seconds: float | None) -> str:
    """0:04:07, 12:00:00, 3d 04:00:00; '?' for None."""
    if seconds is None:
        return "?"
    s = int(round(max(seconds, 0.0)))
    d, s = divmod(s, 86400)
    h, s = divmod(s, 3600)
    m, s = divmod(s, 60)
    return (f"{d}d {h:02d}:{m:02d}:{s:02d}" if d else f"{h}:{m:02d}:{s:02d}")


def short_id(job_id: str) -> str:
    """coin-sparse-graph__intersection__seed3 -> coin-spars/inter/3 (the status line's compact names)."""
    parts = job_id.split("__")
    if len(parts) != 3:
        return job_id[:16]
    method, scenario, seed = parts
    return f"{method[:10]}/{scenario[:5]}/{seed.removeprefix('seed')}"


def fit(head: tuple[str, str], workers: Sequence[tuple[str, str, str, str]], width: int) -> str:
    """The status line at most ``width`` characters: the first of these that fits, from most to least said.

    ``head``: (full, short) counts and times; ``workers``: (job id, short id, phase, short phase) each. Full
    head and names; short names; short head and phases; as many workers as fit and "+k more"; the short
    head cut to the width.
    """
    width = max(width, 10)

    def line(h: str, items: list[str], more: int = 0) -> str:
        tail = "; ".join(items) + (f"; +{more} more" if more and items else (f"+{more} more" if more else ""))
        return h + (" | " + tail if tail else "")

    candidates = [line(head[0], [f"{w[0]} {w[2]}" for w in workers]),
                  line(head[0], [f"{w[1]} {w[2]}" for w in workers]),
                  line(head[1], [f"{w[1]} {w[3]}" for w in workers]),
                  line(head[1], [w[3] for w in workers])]
    for c in candidates:
        if len(c) <= width:
            return c
    for k in range(len(workers) - 1, -1, -1):
        c = line(head[1], [w[3] for w in workers[:k]], len(workers) - k)
        if len(c) <= width:
            return c
    return head[1][: width - 3] + "..." if len(head[1]) > width else head[1]


def terminal_width(stream: IO[str]) -> int:
    """Columns of the terminal ``stream`` writes to: ``COLUMNS`` if set, else that terminal's own width (stderr's,
    which :func:`shutil.get_terminal_size` would not ask when stdout is redirected), else shutil's answer."""
    try:
        cols = int(os.environ.get("COLUMNS", ""))
        if cols > 0:
            return cols
    except ValueError:
        pass
    try:
        return os.get_terminal_size(stream.fileno()).columns
    except (AttributeError, OSError, ValueError):
        return shutil.get_terminal_size((80, 24)).columns


class RunProgress:
    """The parent's view of a run: counts, times, the ETA and each running job's phase, drawn on ``stream``.

    :param jobs: every job of the run (plan order); ``estimates`` maps their ids to the plan's seconds
        and ``note`` says where those come from (:func:`plan_estimates`).
    :param done_before: jobs finished by an earlier command (skipped now).
    :param slots: jobs that run at once (the workers).
    :param queued: the executor is handed every job at once and starts them itself (Ray): a job's measured
        time is then the one it reports, not the time since it was handed over.
    :param clock: the time source (seconds).
    """

    def __init__(self, jobs: list[dict[str, Any]], estimates: dict[str, float | None], note: str = "",
                 done_before: int = 0, slots: int = 1, stream: IO[str] | None = None, queued: bool = False,
                 clock: Callable[[], float] = time.time):
        self.stream = stream if stream is not None else sys.stderr
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.clock = clock
        self.t0 = clock()
        self.total = len(jobs)
        self.estimates = dict(estimates)
        self.note = note
        self.specs = {j["id"]: j for j in jobs}
        self.done = done_before
        self.failed = 0
        self.slots = max(int(slots), 1)
        self.queued = queued
        self.pending: list[str] = []  #: ids not started yet, in order (set by :meth:`plan`)
        self.running: dict[str, float] = {}  #: id -> when it started
        self.finished: list[tuple[float | None, float, float | None]] = []
        self.phases: dict[str, dict[str, Any] | None] = {}
        self.last_line = self.t0  # the last line printed (the heartbeat's clock)
        self.last_draw = 0.0
        self.last_poll = 0.0
        self.drawn = False  # a status line is on the terminal's current line

    # -- events ------------------------------------------------------------------------------------------------
    def plan(self, todo: Sequence[str], done: int | None = None) -> None:
        """The jobs this command runs, in order (``done``: how many are finished already); prints what the
        plan's estimate says (one line)."""
        self.pending = list(todo)
        if done is not None:
            self.done = done
        if not todo:
            return
        note = self.note
        known = [self.estimates.get(j) for j in todo]
        missing = sum(e is None for e in known)
        if not note:
            text = "plan estimate: no calibration; the ETA follows once a job finishes"
        elif missing == len(todo):
            text = "plan estimate: no calibrated rate for these jobs; the ETA follows once a job finishes"
        else:
            eta = eta_seconds([e or 0.0 for e in known], [], [], self.slots)
            text = (f"plan estimate: {'at least ' if missing else ''}{hms(eta)} on {self.slots} workers (training "
                    f"only, from {note}" + (f"; {missing} of {len(todo)} jobs have no calibrated rate" if missing
                                            else "") + "); the ETA is corrected as jobs finish")
        self._event(text, stamp=False)

    def started(self, spec: dict[str, Any], attempt: int = 1) -> None:
        jid = spec["id"]
        if jid in self.pending:
            self.pending.remove(jid)
        self.running[jid] = self.clock()
        self.phases[jid] = None
        if not self.tty:
            self._event(f"started {jid}" + (f" (attempt {attempt})" if attempt > 1 else "")
                        + f"; {len(self.running)} running, {self.done}/{self.total} done")

    def ended(self, spec: dict[str, Any], result: dict[str, Any], retry: bool, attempt: int = 1,
              max_attempts: int = 2, note: str = "") -> None:
        """A job's event: done, or failed (``retry``: it goes back to the queue)."""
        jid = spec["id"]
        t_start = self.running.pop(jid, self.clock())
        self.phases.pop(jid, None)
        took = self.clock() - t_start
        if self.queued and isinstance(result.get("wall_s"), (int, float)):
            took = float(result["wall_s"])
        if result.get("state") == "done":
            self.done += 1
            train = result.get("train_wall_s")
            self.finished.append((self.estimates.get(jid), took, float(train) if isinstance(train, (int, float))
                                  else None))
            self._event(f"done    {jid} in {hms(took)}; {self.done}/{self.total} done, {self.failed} failed; "
                        f"ETA {self._eta_text()}")
            return
        if retry:
            self.pending.append(jid)
            what = f"retrying (attempt {attempt} of {max_attempts})"
        else:
            self.failed += 1
            what = f"not retried (attempt {attempt} of {max_attempts}{', ' + note if note else ''})"
        self._event(f"failed  {jid} after {hms(took)}, {what}: {result.get('error') or 'no reason given'}")

    def interrupted(self) -> None:
        """The running jobs were stopped (a full disk, Ctrl-C): they are no longer anyone's doing."""
        self.running.clear()
        self.phases.clear()

    def tick(self, force: bool = False) -> None:
        """Called while jobs run: redraw the status line (a terminal) or print a heartbeat when due (a log)."""
        now = self.clock()
        if self.tty:
            if force or now - self.last_draw >= REDRAW_S:
                self._poll()
                self._draw(now)
        elif force or now - self.last_line >= HEARTBEAT_S:
            self._poll()
            self._event("running: " + self.status(10_000))

    def end(self) -> None:
        """The last status line stays on the terminal (a log has its events; the command prints the total)."""
        if self.tty:
            self._draw(self.clock())
            self.stream.write("\n")
            self.drawn = False
            self.stream.flush()

    # -- what is shown -----------------------------------------------------------------------------------------
    def eta(self, floor: bool = False) -> float | None:
        """Seconds to go (:func:`eta_seconds`); ``floor``: the jobs without an estimate count as 0 s, for a
        lower bound while none has finished."""
        now = self.clock()
        est = (lambda j: self.estimates.get(j) or 0.0) if floor else self.estimates.get
        running = [(est(j), now - t) for j, t in self.running.items()]
        return eta_seconds([est(j) for j in self.pending], running, self.finished, self.slots)

    def _eta_text(self) -> str:
        eta = self.eta()
        if eta is None and any(self.estimates.get(j) for j in [*self.pending, *self.running]):
            return f">={hms(self.eta(floor=True))} (plan)"  # some jobs not calibrated: at least this
        text = hms(eta)
        return text + (" (plan)" if not self.finished and text != "?" else "")

    def status(self, width: int) -> str:
        """The status line fitted to ``width`` characters."""
        elapsed = hms(self.clock() - self.t0)
        eta = self._eta_text()
        head = (f"{self.done}/{self.total} done, {self.failed} failed | {elapsed} elapsed | ETA {eta}",
                f"{self.done}/{self.total} {self.failed}F {elapsed} ETA " + ("~" + eta[:-7] if eta.endswith(" (plan)")
                                                                            else eta))
        workers = [(j, short_id(j), phase_text(self.phases.get(j)), phase_text(self.phases.get(j), short=True))
                   for j in self.running]
        return fit(head, workers, width)

    def _poll(self) -> None:
        for jid, t in self.running.items():
            spec = self.specs.get(jid)
            if spec is not None:
                self.phases[jid] = read_phase(spec["job_dir"], since=t)

    def _draw(self, now: float) -> None:
        width = terminal_width(self.stream) - 1  # the last column: some terminals wrap on writing it
        line = self.status(width)
        self.stream.write("\r" + line + " " * (width - len(line)))
        self.stream.flush()
        self.drawn = True
        self.last_draw = now

    def _event(self, text: str, stamp: bool = True) -> None:
        """A line that stays: in a log as it is, on a terminal over the status line (fitted), which is redrawn."""
        line = (f"[{hms(self.clock() - self.t0)}] " if stamp else "") + text
        if self.tty:
            width = terminal_width(self.stream) - 1
            if len(line) > width:
                line = line[: width - 3] + "..."
            self.stream.write("\r" + line + " " * (width - len(line)) + "\n")
            self.drawn = False
            self._draw(self.clock())
        else:
            self.stream.write(line + "\n")
            self.stream.flush()
        self.last_line = self.clock()


__all__ = ["HEARTBEAT_S", "PROGRESS_NAME", "JobReporter", "RunProgress", "eta_seconds", "fit", "hms",
           "phase_text", "plan_estimates", "read_phase", "short_id"]
