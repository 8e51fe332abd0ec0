"""`coin-bench run`: the protocol end to end on small runs, resume after SIGKILL, failures, pairing, Ray."""
from __future__ import annotations

import importlib.util
import json
import os
import re
import signal
import subprocess
import sys
import time

import pytest
import torch

from method_harness import COLLISION_HEADER, TEST_EPISODE_HEADER, csv_header, csv_rows
from netns import RAY_PATIENT_ENV, in_loopback_netns, netns_available
from store_compare import store_differences

from coin_sumo.bench.jobs import paired_env_seed
from coin_sumo.bench.progress import HEARTBEAT_S

needs_ray = pytest.mark.skipif(importlib.util.find_spec("ray") is None,
                               reason="Ray not installed (it comes with the [test] extra: pip install -e '.[test]')")
needs_netns = pytest.mark.skipif(not netns_available(), reason="Ray runs its nodes in a loopback-only network "
                                 "namespace (unshare -n), which this user may not create")

#: TINY: short training episodes (agents live <= 20 steps, none spawn after step 10), so the 150 training
#: steps hold several episodes and checkpoints are written mid-run, at episode ends
TINY = ["--profile", "smoke", "--set", "protocol.train_env_steps=150", "--set", "protocol.checkpoint_every=30",
        "--set", "protocol.train_seeds=[0]", "--set", "protocol.test_seeds=[0, 1]", "--set", "train_env.horizon=10",
        "--set", "train_env.max_agent_steps=20",
        "--set", "test_env.horizon=40", "--set", "sweep.test_seeds=[0]", "--set", "sweep.bottleneck=[8]",
        "--set", "method_config.learning_starts=64", "--set", "method_config.warmup_transitions=64"]

BROKEN_PLUGIN = '''
from baselines.itd3 import ITD3


class BrokenNaN(ITD3):
    """ITD3 whose update always fails, as a NaN loss would."""

    name = "broken-nan"
    summary = "fails on purpose"

    def update(self):
        raise FloatingPointError("loss is NaN")
'''


def cli(*args, timeout=900, env=None, netns=False):
    """The CLI in a subprocess; ``netns``: in a network namespace with only loopback (the Ray tests)."""
    cmd = [sys.executable, "-m", "coin_sumo.cli", *args]
    return subprocess.run(in_loopback_netns(cmd) if netns else cmd, capture_output=True, text=True,
                          timeout=timeout, env=env)


@pytest.fixture(scope="module")
def reference_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("ref") / "store"
    res = cli("run", "--methods", "itd3,traco", "--scenarios", "bottleneck", *TINY, "--out", str(out), "--workers", "2")
    assert res.returncode == 0, res.stderr
    (out.parent / "run.stderr").write_text(res.stderr)  # what a log (CI, nohup) got: test_a_log_gets_a_line_per_job_event
    return out


def test_run_writes_a_complete_store(reference_run):
    out = reference_run
    manifest = json.loads((out / "manifest.json").read_text())
    assert {j: e["state"] for j, e in manifest["jobs"].items()} == {
        "itd3__bottleneck__seed0": "done", "traco__bottleneck__seed0": "done"}
    assert "train_env_steps = 150" in (out / "run.toml").read_text()
    for jid in manifest["jobs"]:
        d = out / "jobs" / jid
        for name in ("config.json", "train_log.csv", "checkpoint.pt", "test_episodes.csv", "trajectories.json",
                     "collisions.csv", "sweep.csv", "result.json"):
            assert (d / name).exists(), (jid, name)
        assert csv_header(d / "test_episodes.csv") == csv_header(d / "sweep.csv") == TEST_EPISODE_HEADER
        assert csv_header(d / "collisions.csv") == COLLISION_HEADER
        rows = csv_rows(d / "test_episodes.csv")
        assert [(r["train_seed"], r["test_seed"]) for r in rows] == [("0", "0"), ("0", "1")]
        assert [int(r["seed"]) for r in rows] == [paired_env_seed(0, 0), paired_env_seed(0, 1)]
        assert all(0 <= float(r["success_rate"]) <= 100 for r in rows)
        sweep = csv_rows(d / "sweep.csv")
        assert [r["initial_agents"] for r in sweep] == ["8"]
    assert not list(out.rglob("*.tmp"))


#: the lines `coin-bench run` writes to a log: its start, the plan's estimate, then job events and heartbeats
LOG_LINE = re.compile(r"starting .*: \d+ jobs to run.*|plan estimate: .*"
                      r"|\[\d+:\d\d:\d\d\] (started |done    |failed  |running: ).*")


def test_a_log_gets_a_line_per_job_event(reference_run):
    lines = (reference_run.parent / "run.stderr").read_text().splitlines()
    assert "\r" not in "".join(lines)
    assert [x for x in lines if not LOG_LINE.fullmatch(x)] == []  # no redrawn status line, no other chatter
    assert lines[1].startswith("plan estimate: ") and "on 2 workers (training only, from " in lines[1]
    events = [x.split("] ", 1)[1] for x in lines if x.startswith("[") and "] running: " not in x]
    jobs = ("itd3__bottleneck__seed0", "traco__bottleneck__seed0")
    started = sorted(e.split()[1].rstrip(";") for e in events if e.startswith("started "))
    done = [e for e in events if e.startswith("done ")]
    assert started == sorted(jobs) and sorted(e.split()[1] for e in done) == sorted(jobs)  # one line each
    assert re.fullmatch(r"done    \S+ in \d+:\d\d:\d\d; 1/2 done, 0 failed; ETA \d+:\d\d:\d\d", done[0])
    assert re.fullmatch(r"done    \S+ in \d+:\d\d:\d\d; 2/2 done, 0 failed; ETA 0:00:00", done[1])
    assert len(events) == 4  # two starts, two ends
    assert len(set(lines)) == len(lines)  # no line repeated
    h, m, sec = map(int, lines[-1][1:].split("]")[0].split(":"))  # the run's length, as its own last stamp says
    heartbeats = [x for x in lines if "] running: " in x]
    assert len(heartbeats) <= (3600 * h + 60 * m + sec) / HEARTBEAT_S + 1  # sparse: not a status line per tick


def test_test_episodes_pair_across_methods(reference_run):
    """Episode (train seed k, test seed j) starts from the same spawn layout for every method."""
    starts = {}
    for method in ("itd3", "traco"):
        traj = json.loads((reference_run / "jobs" / f"{method}__bottleneck__seed0" / "trajectories.json").read_text())
        starts[method] = {j: sorted((round(p[0][1], 6), round(p[0][2], 6)) for p in t.values() if p[0][0] == 0)
                          for j, t in traj.items()}
    assert starts["itd3"] == starts["traco"]
    assert starts["itd3"]["0"] != starts["itd3"]["1"]  # and the test seeds differ
    assert paired_env_seed(0, 1) != paired_env_seed(1, 0)


def test_rerun_skips_finished_jobs(reference_run):
    before = (reference_run / "jobs" / "itd3__bottleneck__seed0" / "result.json").stat().st_mtime
    res = cli("run", "--methods", "itd3,traco", "--scenarios", "bottleneck", *TINY, "--out", str(reference_run))
    assert res.returncode == 0, res.stderr
    assert "2 finished jobs skipped" in res.stderr
    assert (reference_run / "jobs" / "itd3__bottleneck__seed0" / "result.json").stat().st_mtime == before


def test_changed_config_is_refused(reference_run):
    manifest = (reference_run / "manifest.json").read_text()
    res = cli("run", "--methods", "itd3,traco", "--scenarios", "bottleneck", *TINY,
              "--set", "protocol.train_env_steps=999", "--out", str(reference_run))
    assert res.returncode != 0
    assert "protocol.train_env_steps: 150 -> 999" in res.stderr and "Traceback" not in res.stderr
    assert (reference_run / "manifest.json").read_text() == manifest  # nothing lost


def test_sigkill_mid_run_then_resume_continues_and_gives_identical_results(reference_run, tmp_path):
    """SIGKILL after a mid-run checkpoint; the rerun resumes from it (does not redo its steps) and ends where the
    uninterrupted reference run ends.

    Resuming, not restarting: the log rows of the episodes before the checkpoint are the killed process's own
    (kept byte for byte, wall times included; a restart rewrites the log), the rows after it continue them (the
    update count goes on from the checkpoint's), and the job reports that it started from the checkpoint's env
    steps. Everything but wall times in the log, and every test episode of both jobs, equals the uninterrupted
    run's.
    """
    args = ["--methods", "itd3,traco", "--scenarios", "bottleneck", *TINY]
    jid = "itd3__bottleneck__seed0"
    ref_log = csv_rows(reference_run / "jobs" / jid / "train_log.csv", drop=())
    assert len(ref_log) >= 4  # several training episodes

    out = tmp_path / "killed"
    proc = subprocess.Popen([sys.executable, "-m", "coin_sumo.cli", "run", *args, "--out", str(out), "--workers", "1"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    ckpt_path = out / "jobs" / jid / "checkpoint.pt"
    deadline = time.time() + 600
    while not ckpt_path.exists() and time.time() < deadline and proc.poll() is None:
        time.sleep(0.01)
    assert ckpt_path.exists(), "no checkpoint appeared"
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    time.sleep(1.0)  # the worker dies with its parent
    ckpt = torch.load(ckpt_path, weights_only=True)
    k = int(ckpt["episode"])  # the checkpoint holds episodes 0..k-1
    assert 0 < int(ckpt["env_steps"]) < 150, "killed after training had finished: not a mid-run kill"
    assert not (out / "jobs" / jid / "result.json").exists()
    assert not (out / "jobs" / "traco__bottleneck__seed0" / "result.json").exists()
    before_kill = csv_rows(out / "jobs" / jid / "train_log.csv", drop=())[:k]
    assert [int(r["episode"]) for r in before_kill] == list(range(k))

    res = cli("run", *args, "--out", str(out))
    assert res.returncode == 0, res.stderr
    log = csv_rows(out / "jobs" / jid / "train_log.csv", drop=())
    assert log[:k] == before_kill  # not rewritten
    strip = lambda rows: [{c: v for c, v in r.items() if c != "wall_s"} for r in rows]  # noqa: E731
    assert strip(log) == strip(ref_log)  # the same episodes, returns, metrics, losses and update counts
    assert int(log[k - 1]["updates"]) > 0 and k < len(ref_log)
    result = json.loads((out / "jobs" / jid / "result.json").read_text())
    assert result["resumed_from_env_steps"] == int(ckpt["env_steps"])  # trained only the steps after it
    assert json.loads((reference_run / "jobs" / jid / "result.json").read_text())["resumed_from_env_steps"] == 0
    for j in (jid, "traco__bottleneck__seed0"):
        assert csv_rows(out / "jobs" / j / "test_episodes.csv") == \
            csv_rows(reference_run / "jobs" / j / "test_episodes.csv"), j


def test_failing_job_is_retried_then_reported(tmp_path):
    plugin = tmp_path / "broken.py"
    plugin.write_text(BROKEN_PLUGIN)
    out = tmp_path / "store"
    res = cli("run", "--methods", "itd3,broken-nan", "--plugin", str(plugin), "--scenarios", "bottleneck", *TINY,
              "--out", str(out))
    assert res.returncode == 1
    assert "broken-nan__bottleneck__seed0: FloatingPointError: loss is NaN" in res.stderr
    failed = [x.split("] ", 1)[1] for x in res.stderr.splitlines() if re.match(r"\[[\d:]+\] failed ", x)]
    assert [re.sub(r"after [\d:]+", "after T", x) for x in failed] == [  # its log: each failure, why, and what next
        "failed  broken-nan__bottleneck__seed0 after T, retrying (attempt 1 of 2): FloatingPointError: loss is NaN",
        "failed  broken-nan__bottleneck__seed0 after T, not retried (attempt 2 of 2): FloatingPointError: loss is NaN"]
    assert "started broken-nan__bottleneck__seed0 (attempt 2)" in res.stderr
    manifest = json.loads((out / "manifest.json").read_text())["jobs"]
    assert manifest["broken-nan__bottleneck__seed0"]["state"] == "failed"
    assert manifest["broken-nan__bottleneck__seed0"]["attempts"] == 2  # retried once
    assert manifest["itd3__bottleneck__seed0"]["state"] == "done"  # the other job still finished


@pytest.mark.parametrize("args, message", [
    (["--methods", "nope"], "unknown method"),
    (["--methods", "itd3", "--scenarios", "highway"], "valid scenarios: intersection"),
    (["--methods", "itd3", "--scenarios", "bottlenek"], "did you mean 'bottleneck'?"),
    (["--methods", "itd4", "--scenarios", "bottleneck"], "did you mean 'itd3'?"),
    (["--methods", "itd3", "--profile", "huge"], "unknown profile 'huge'"),
    (["--methods", "itd3", "--set", "protocol.train_seeds=seven"], "protocol.train_seeds must be list"),
    (["--methods", "itd3", "--set", "nonsense"], "must look like section.key=value"),
    pytest.param(["--methods", "itd3", "--executor", "ray", "--ray-address", "127.0.0.1:1"],
                 "cannot reach the Ray cluster", marks=needs_ray),
])
def test_bad_input_is_one_clear_line(tmp_path, args, message):
    res = cli("run", *args, "--profile" if "--profile" not in args else "--dry-run",
              *(["smoke"] if "--profile" not in args else []), "--out", str(tmp_path / "s"), timeout=300)
    assert res.returncode != 0
    assert message in res.stderr, res.stderr
    assert "Traceback" not in res.stderr and len(res.stderr.strip().splitlines()) == 1


def test_key_value_items_are_typed_one_way():
    """`run --set`, `train --set` and `train --env` share one parser: TOML, then Python numbers, then
    true/false in any case, else the string; a later item wins; an item that is no KEY=VALUE is one line."""
    from coin_sumo.bench.config import ConfigError, parse_kv

    items = ["a=3", "b=2.5", "c=1e-3", "d=.5", "e=true", "f=False", "g=[0, 1]", 'h="x y"', "i=itd3", "j=x=y",
             "k= 7 ", "a=4"]
    assert parse_kv(items, "--set") == {"a": 4, "b": 2.5, "c": 0.001, "d": 0.5, "e": True, "f": False, "g": [0, 1],
                                        "h": "x y", "i": "itd3", "j": "x=y", "k": 7}
    assert parse_kv(["protocol.train_seeds=[0, 2]"], "--set", dotted=True) == {"protocol.train_seeds": [0, 2]}
    for bad, dotted, message in (("hidden", False, "--env 'hidden' must look like KEY=VALUE"),
                                 ("=3", False, "must look like KEY=VALUE"),
                                 ("hidden=3", True, "must look like section.key=value")):
        with pytest.raises(ConfigError, match=message):
            parse_kv([bad], "--env", dotted=dotted)


def test_malformed_profile_file(tmp_path):
    bad = tmp_path / "mine.toml"
    bad.write_text("[protocol\ntrain_env_steps = 3\n")
    res = cli("run", "--methods", "itd3", "--profile", str(bad), "--dry-run")
    assert res.returncode != 0 and "malformed profile" in res.stderr and "Traceback" not in res.stderr


def test_unwritable_out(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("")
    res = cli("run", "--methods", "itd3", "--scenarios", "bottleneck", *TINY, "--out", str(blocker / "sub"))
    assert res.returncode != 0 and "cannot write to" in res.stderr and "Traceback" not in res.stderr


def test_run_without_a_profile_plans_the_smoke_profile():
    """Leaving --profile out must never start the paper profile's years of CPU: the default is smoke."""
    res = cli("run", "--all-methods", "--dry-run")
    assert res.returncode == 0, res.stderr
    assert "42 jobs = 7 methods x 3 scenarios x 2 train seeds (profile smoke)" in res.stdout


def test_dry_run_prints_the_plan():
    res = cli("run", "--all-methods", "--profile", "paper", "--dry-run")
    assert res.returncode == 0, res.stderr
    assert "168 jobs = 7 methods x 3 scenarios x 8 train seeds" in res.stdout
    assert "160 test episodes per method and scenario" in res.stdout


@needs_ray
@needs_netns
def test_ray_executor_matches_local(reference_run, tmp_path):
    out = tmp_path / "ray"
    res = cli("run", "--methods", "itd3,traco", "--scenarios", "bottleneck", *TINY, "--out", str(out),
              "--executor", "ray", "--workers", "2", netns=True, env={**os.environ, **RAY_PATIENT_ENV})
    assert res.returncode == 0, res.stderr
    assert store_differences(reference_run, out) == []  # every file the local executor writes, wall times aside
