"""`coin-bench run`'s progress: the ETA against hand-computed values, the status line fitted to a real
terminal's width, the log's heartbeat, and a job's phases (a real numba compile included).

The event lines of a real run are checked in tests/test_run.py, on its tiny reference run.
"""
from __future__ import annotations

import fcntl
import io
import json
import os
import re
import select
import struct
import termios
import threading

import numpy as np
import pytest

from coin_sumo.bench.progress import (HEARTBEAT_S, JobReporter, RunProgress, eta_seconds, fit, hms, phase_text,
                                      read_phase)


# ---- the ETA ---------------------------------------------------------------------------------------------------
def test_eta_before_any_job_finishes_lays_the_estimates_out_on_the_workers():
    # 2 workers: 10 and 20 start at once, 30 goes to the worker free at 10 -> 40
    assert eta_seconds([10, 20, 30], [], [], slots=2) == pytest.approx(40)
    assert eta_seconds([10, 20, 30], [], [], slots=1) == pytest.approx(60)
    assert eta_seconds([], [], [(5, 6, None)], slots=2) == 0  # nothing left
    assert eta_seconds([10, None], [], [], slots=2) is None  # no estimate and nothing measured yet


def test_eta_scales_by_the_finished_jobs_and_adds_their_overhead():
    # one job finished: estimated 100 s, took 160 s of which 140 s training -> ratio 1.4, overhead 20 s, so a job
    # estimated at e is modelled as 1.4 e + 20. Running: estimated 100 s (160 s modelled), has run 30 s -> 130 s
    # left on worker 1; worker 2 free. Pending 200 (300 s) -> worker 2 (300); 50 (90 s) -> worker 1 (220);
    # 100 (160 s) -> worker 1 (380). The last worker is free after 380 s.
    assert eta_seconds([200, 50, 100], [(100, 30)], [(100, 160, 140)], slots=2) == pytest.approx(380)
    # a job without a training time counts wholly as training: ratio 1.6, no overhead -> 160 - 30 = 130 left
    assert eta_seconds([], [(100, 30)], [(100, 160, None)], slots=2) == pytest.approx(130)
    # a job past its modelled time has 0 left, not a negative time
    assert eta_seconds([], [(100, 500)], [(100, 160, 140)], slots=1) == 0
    # no estimate: the mean measured time of the finished jobs ((40 + 60) / 2 = 50), twice on one worker
    assert eta_seconds([None, None], [], [(None, 40, None), (None, 60, None)], slots=1) == pytest.approx(100)


def test_eta_with_more_jobs_handed_over_than_workers_counts_the_longest_running_as_running():
    # Ray has every job at once: of three "running" jobs on 2 workers, the two that have run longest hold
    # the workers (50 - 40 = 10 and 50 - 30 = 20 left); the third starts when the first is free: 10 + 50 = 60
    assert eta_seconds([], [(50, 30), (50, 0), (50, 40)], [], slots=2) == pytest.approx(60)


def test_hms():
    assert [hms(s) for s in (0, 59.6, 3725, 90061, None)] == ["0:00:00", "0:01:00", "1:02:05", "1d 01:01:01", "?"]


# ---- the status line on a real terminal ------------------------------------------------------------------------
def _jobs(tmp_path, n):
    jobs = [{"id": f"coin-sparse-graph__intersection__seed{k}", "job_dir": str(tmp_path / f"j{k}"),
             "train_env_steps": 5000} for k in range(n)]
    for j in jobs:
        os.makedirs(j["job_dir"])
    return jobs


class _Drain(threading.Thread):
    """Reads the terminal's other end while the test writes (a full pty buffer would block the writer)."""

    def __init__(self, fd: int):
        super().__init__(daemon=True)
        self.fd, self.out, self.stop = fd, b"", False

    def run(self) -> None:
        while True:
            if select.select([self.fd], [], [], 0.2)[0]:
                try:
                    self.out += os.read(self.fd, 65536)
                except OSError:
                    return
            elif self.stop:  # asked to stop and nothing more came for 0.2 s
                return

    def text(self) -> str:
        self.stop = True
        self.join()
        return self.out.decode()


@pytest.mark.parametrize("how", ["COLUMNS", "terminal size"])
def test_status_line_fits_a_narrow_terminal_and_never_wraps(tmp_path, monkeypatch, how):
    master, slave = os.openpty()
    if how == "COLUMNS":
        monkeypatch.setenv("COLUMNS", "60")
    else:  # the terminal's own width, as stty would set it
        monkeypatch.delenv("COLUMNS", raising=False)
        fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 24, 60, 0, 0))
    stream = os.fdopen(slave, "w")
    drain = _Drain(master)
    drain.start()
    now = [1000.0]
    jobs = _jobs(tmp_path, 4)
    prog = RunProgress(jobs, {j["id"]: 600.0 for j in jobs}, "a calibration", slots=3, stream=stream,
                       clock=lambda: now[0])
    assert prog.tty
    prog.plan([j["id"] for j in jobs])
    for j in jobs[:3]:
        prog.started(j)
    reporters = [JobReporter(j["job_dir"], 5000) for j in jobs[:3]]
    reporters[0].training(1200)
    reporters[1].testing(3, 7)
    now[0] += 75
    prog.tick()
    prog.ended(jobs[0], {"state": "failed", "error": "FloatingPointError: loss is NaN " + "x" * 80}, retry=True)
    prog.started(jobs[3])
    now[0] += 1
    prog.tick()
    prog.end()
    text = drain.text()
    stream.close()
    os.close(master)
    pieces = [p for p in re.split(r"[\r\n]", text) if p]
    assert pieces and max(len(p) for p in pieces) <= 59, max(pieces, key=len)  # the last column left free
    assert any("ETA" in p for p in pieces) and any("failed" in p for p in pieces)
    assert any("test 3/7" in p or "train 24%" in p for p in pieces)  # workers' doings, in their short form


def test_the_full_line_says_each_workers_phase_and_shorter_lines_say_less():
    head = ("3/42 done, 1 failed | 0:12:03 elapsed | ETA 1:20:00", "3/42 1F 0:12:03 ETA 1:20:00")
    workers = [("coin__bottleneck__seed0", "coin/bottl/0", "train 1,200/5,000", "train 24%"),
               ("itd3__bottleneck__seed0", "itd3/bottl/0", "compiling numba (3 kernels)", "compiling")]
    wide = fit(head, workers, 200)
    assert wide == ("3/42 done, 1 failed | 0:12:03 elapsed | ETA 1:20:00 | coin__bottleneck__seed0 train 1,200/5,000; "
                    "itd3__bottleneck__seed0 compiling numba (3 kernels)")
    assert fit(head, workers, 60) == "3/42 1F 0:12:03 ETA 1:20:00 | train 24%; compiling"
    assert fit(head, workers, 49) == "3/42 1F 0:12:03 ETA 1:20:00 | train 24%; +1 more"
    assert fit(head, workers, 45) == "3/42 1F 0:12:03 ETA 1:20:00 | +2 more"
    assert fit(head, workers, 20) == "3/42 1F 0:12:03 E..."
    for width in range(10, 130):
        assert len(fit(head, workers, width)) <= width


# ---- the log's heartbeat ---------------------------------------------------------------------------------------
def test_a_log_gets_event_lines_and_a_heartbeat_only_after_a_quiet_spell(tmp_path):
    log = io.StringIO()  # not a terminal: a CI log
    now = [0.0]
    jobs = _jobs(tmp_path, 2)
    prog = RunProgress(jobs, {j["id"]: 100.0 for j in jobs}, "cal", slots=1, stream=log, clock=lambda: now[0])
    prog.plan([j["id"] for j in jobs])
    now[0] = 1.0
    prog.started(jobs[0])
    JobReporter(jobs[0]["job_dir"], 5000).training(2500)
    for t in np.arange(2.0, HEARTBEAT_S, 0.05):  # the executor's ticks: nothing printed in a quiet spell
        now[0] = float(t)
        prog.tick()
    assert len(log.getvalue().splitlines()) == 2  # the plan, the start
    now[0] = HEARTBEAT_S + 2
    prog.tick()
    prog.tick()
    lines = log.getvalue().splitlines()
    assert len(lines) == 3 and lines[2].startswith("[0:03:02] running: 0/2 done")
    assert "coin-sparse-graph__intersection__seed0 train 2,500/5,000" in lines[2]
    assert "ETA 0:01:40 (plan)" in lines[2]  # the first is past its 100 s (0 left), the second's 100 s to go
    now[0] = 300.0
    prog.ended(jobs[0], {"state": "done", "train_wall_s": 250.0}, retry=False)
    # measured 299 s, 250 s of it training: ratio 2.5, overhead 49 s -> the second job: 2.5 * 100 + 49 = 299 s
    assert log.getvalue().splitlines()[-1] == ("[0:05:00] done    coin-sparse-graph__intersection__seed0 in "
                                                "0:04:59; 1/2 done, 0 failed; ETA 0:04:59")


def test_jobs_without_a_calibrated_rate_give_a_lower_bound_until_one_finishes(tmp_path):
    log = io.StringIO()
    now = [0.0]
    jobs = _jobs(tmp_path, 3)
    estimates = {jobs[0]["id"]: 100.0, jobs[1]["id"]: None, jobs[2]["id"]: 50.0}  # a plugin with no rate
    prog = RunProgress(jobs, estimates, "cal", slots=2, stream=log, clock=lambda: now[0])
    prog.plan([j["id"] for j in jobs])
    # at least: 100 and 0 on the two workers, 50 after the 0 -> 100
    assert log.getvalue().startswith("plan estimate: at least 0:01:40 on 2 workers (training only, from cal; "
                                     "1 of 3 jobs have no calibrated rate)")
    assert "ETA >=0:01:40 (plan)" in prog.status(200)
    prog.started(jobs[0])
    prog.started(jobs[1])
    now[0] = 40.0
    prog.ended(jobs[1], {"state": "done"}, retry=False)  # measured 40 s, no estimate: no ratio, no overhead
    # the first has 100 - 40 = 60 left, the third (50 s) starts now on the free worker: ETA 60
    assert log.getvalue().splitlines()[-1].endswith("1/3 done, 0 failed; ETA 0:01:00")


# ---- what a job reports -----------------------------------------------------------------------------------------
def test_a_job_reports_its_phases_and_a_real_numba_compile(tmp_path):
    from numba import njit

    rep = JobReporter(tmp_path, 5000)
    assert read_phase(tmp_path)["phase"] == "starting"

    @njit(cache=False)
    def first(x):  # a kernel never compiled before: its first call compiles it
        return x * 2 + 1

    @njit(cache=False)
    def second(x):
        return x - 3

    with rep.watch_compiles():
        assert first(20) == 41
        p = read_phase(tmp_path)
        assert (p["phase"], p["compiled"]) == ("compiling", 1)  # while starting, it stays "compiling"
        assert phase_text(p) == "compiling numba (1 kernel)"
        rep.training(1200)
        assert second(5) == 2  # a compile while training gives training back when it ends
        p = read_phase(tmp_path)
        assert (p["phase"], p["env_steps"], p["compiled"]) == ("training", 1200, 2)
        assert phase_text(p) == "train 1,200/5,000"
        rep.testing(3, 7)
        assert phase_text(read_phase(tmp_path)) == "test 3/7"
    assert JobReporter(tmp_path, 5000).state["env_steps"] == 1200  # a new attempt starts where the last one was
    assert read_phase(tmp_path, since=os.path.getmtime(tmp_path / "progress.json") + 10) is None  # stale: ignored
    assert json.loads((tmp_path / "progress.json").read_text())["total"] == 5000
