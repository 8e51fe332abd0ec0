"""Bad input and faults: one clear line before any work is spent, and nothing lost.

Every class on real runs and real files: command-line and profile values refused before a store
exists, the env's argument and action checks, a store that never mixes two configs or counts an
episode twice, corrupt copies of a real small store (checkpoint, manifest, CSVs, trajectories,
latents) and a full disk (a 1 MB tmpfs when the machine lets us mount one).
"""
from __future__ import annotations

import errno
import json
import os
import shutil
import subprocess
import sys
import uuid
from pathlib import Path

import numpy as np
import pytest

import coin_sumo
from method_harness import csv_rows

from coin_sumo.cli import main
from coin_sumo.env import ActionError

TINY = ["--profile", "smoke", "--set", "protocol.train_env_steps=120", "--set", "protocol.checkpoint_every=30",
        "--set", "protocol.test_seeds=[0, 1]", "--set", "train_env.horizon=30",
        "--set", "test_env.horizon=40", "--set", "sweep.test_seeds=[0]", "--set", "sweep.bottleneck=[8]",
        "--set", "method_config.learning_starts=64", "--set", "method_config.warmup_transitions=64"]
JOB0, JOB1 = "itd3__bottleneck__seed0", "itd3__bottleneck__seed1"

NEW_FIELD_PLUGIN = '''
import dataclasses
from baselines.itd3 import ITD3


class KnobITD3(ITD3):
    """ITD3 whose Config has a field no built-in method has (as a method engineer might add one)."""

    name = "knob-itd3"
    summary = "ITD3 with a new config field"

    @dataclasses.dataclass
    class Config(ITD3.Config):
        my_new_knob: int = 1  #: a field added after the run config's key check was written
'''


def cli(*args: str, timeout: int = 600) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "coin_sumo.cli", *args], capture_output=True, text=True,
                          timeout=timeout)


def run_cli(capsys, *args: str) -> tuple[int, str]:
    """coin-bench in this process (validation only: nothing here starts a simulation)."""
    code = main(list(args))
    return code, capsys.readouterr().err


@pytest.fixture(scope="module")
def store(tmp_path_factory) -> Path:
    """A real small store: ITD3 on the bottleneck, train seeds 0 and 1 (two jobs, ~30 s of CPU)."""
    out = tmp_path_factory.mktemp("faults") / "store"
    res = cli("run", "--methods", "itd3", "--scenarios", "bottleneck", *TINY, "--train-seeds", "0,1",
              "--out", str(out), "--workers", "2")
    assert res.returncode == 0, res.stderr
    return out


def copy_store(store: Path, dest: Path) -> Path:
    shutil.copytree(store, dest, ignore=shutil.ignore_patterns("report", ".lock"))
    return dest


def tiny_args(store: Path, *extra: str) -> list[str]:
    return ["run", "--methods", "itd3", "--scenarios", "bottleneck", *TINY, "--train-seeds", "0,1", *extra,
            "--out", str(store), "--workers", "1"]


# ---- arguments and profile values: refused before anything is written ----------------------------------
@pytest.mark.parametrize("args, message", [
    (["--scenarios", ""], "--scenarios is empty"),
    (["--scenarios", "bottleneck,bottleneck"], "--scenarios names bottleneck twice"),
    (["--scenarios", "bottleneck,"], "has an empty entry"),
    (["--methods", ""], "--methods is empty"),
    (["--train-seeds", "3-1"], "--train-seeds '3-1' is an empty range"),
    (["--test-seeds", ","], "--test-seeds is empty"),
    (["--train-seeds", "0,0"], "--train-seeds holds 0 more than once"),
    (["--train-seeds", "-1"], "--train-seeds: -1 is out of range (accepted: 0..2147483647)"),
    (["--set", "protocol.test_seeds=[]"], "protocol.test_seeds is empty"),
    (["--set", "protocol.test_seeds=[1, 1]"], "protocol.test_seeds holds 1 more than once"),
    (["--set", "method_config.hiden=32"], "unknown key method_config.hiden: no method's config has it "
                                          "(did you mean hidden?)"),
    (["--set", "method_config.hidden=2.5"], "method_config.hidden must be int (as in itd3), got 2.5"),
    (["--set", "method_config.latent_dim=8"],  # COIN's, not ITD3's: typed for this run, it would be ignored
     "--set method_config.latent_dim: no chosen method (itd3) has it"),
    (["--set", "train_env.horizon=-5"], "train_env.horizon must be at least 1, got -5"),
    (["--set", "protocol.train_env_steps=0"], "protocol.train_env_steps must be at least 1, got 0"),
    (["--set", "protocol.train_env_step=5"], "unknown key protocol.train_env_step"),
    (["--set", "protocl.train_env_steps=5"], "(did you mean protocol?)"),
    (["--set", "sweep.bottleneck=[10000]"], "sweep.bottleneck: 10000 initial agents is out of range (accepted: 1..48"),
    (["--set", "sweep.bottleneck=[0]"], "sweep.bottleneck: 0 is out of range"),
    (["--set", "sweep.test_seeds=[]"], "sweep.test_seeds is empty"),
    (["--workers", "0"], "--workers must be at least 1"),
])
def test_bad_run_input_is_refused_before_any_work(capsys, tmp_path, args, message):
    out = tmp_path / "s"
    code, err = run_cli(capsys, "run", "--methods", "itd3", "--scenarios", "bottleneck", "--profile", "smoke",
                        *args, "--out", str(out))
    assert code == 2
    assert message in err, err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert not out.exists()  # refused before the store was created, let alone a job run


def test_method_config_keys_are_read_from_the_methods_at_run_time(capsys, tmp_path):
    # a field only COIN has passes when COIN is one of the methods (it applies to COIN only) ...
    code, err = run_cli(capsys, "run", "--methods", "itd3,coin", "--scenarios", "bottleneck", "--profile", "smoke",
                        "--set", "method_config.latent_dim=8", "--dry-run")
    assert code == 0, err
    # ... and in a profile file, which runs of other method subsets share, it passes an ITD3 run; a typo does not
    profile = tmp_path / "mine.toml"
    base = (Path(coin_sumo.__file__).parent / "bench" / "profiles" / "smoke.toml").read_text()
    profile.write_text(base.replace("[method_config]", "[method_config]\nlatent_dim = 8", 1))
    code, err = run_cli(capsys, "run", "--methods", "itd3", "--scenarios", "bottleneck", "--profile", str(profile),
                        "--dry-run")
    assert code == 0, err
    profile.write_text(base.replace("[method_config]", "[method_config]\nlatnt_dim = 8", 1))
    code, err = run_cli(capsys, "run", "--methods", "itd3", "--scenarios", "bottleneck", "--profile", str(profile),
                        "--dry-run")
    assert code == 2, err
    assert "unknown key method_config.latnt_dim: no method's config has it (did you mean latent_dim?)" in err
    # ... and a field a plugin's Config adds passes without any list being edited
    plugin = tmp_path / "knob.py"
    plugin.write_text(NEW_FIELD_PLUGIN)
    code, err = run_cli(capsys, "run", "--methods", "knob-itd3", "--plugin", str(plugin), "--scenarios", "bottleneck",
                        "--profile", "smoke", "--set", "method_config.my_new_knob=3", "--dry-run")
    assert code == 0, err
    code, err = run_cli(capsys, "run", "--methods", "knob-itd3", "--plugin", str(plugin), "--scenarios", "bottleneck",
                        "--profile", "smoke", "--set", "method_config.my_new_knb=3", "--dry-run")
    assert code == 2 and "(did you mean my_new_knob?)" in err


@pytest.mark.parametrize("args, message", [
    (["--against", "cpoo"], "--against 'cpoo' is not a registered method (did you mean"),
    (["--method", "coinn"], "--method 'coinn' is not a registered method (did you mean coin?)"),
    (["--against", ","], "--against is empty"),
    (["--bootstrap-resamples", "0"], "--bootstrap-resamples must be at least 1"),
    (["--alpha", "nan"], "--alpha must be in (0, 1)"),
])
def test_bad_report_arguments_are_refused_before_the_store_is_read(capsys, tmp_path, args, message):
    code, err = run_cli(capsys, "report", str(tmp_path / "no-store"), *args)
    assert code == 2 and message in err and len(err.strip().splitlines()) == 1, err


def test_unavailable_device_is_refused_before_the_run(capsys, tmp_path):
    import torch

    if torch.cuda.is_available():
        pytest.skip("this machine has CUDA")
    out = tmp_path / "s"
    code, err = run_cli(capsys, "run", "--methods", "itd3", "--scenarios", "bottleneck", *TINY, "--device", "cuda",
                        "--out", str(out))
    assert code == 2 and "--device cuda: CUDA is not available here" in err, err
    assert not out.exists()
    code, err = run_cli(capsys, "train", "--method", "itd3", "--scenario", "bottleneck", "--steps", "50",
                        "--device", "cuda", "--out", str(out))
    assert code == 2 and "CUDA is not available" in err and not out.exists()


@pytest.mark.parametrize("args, message", [
    (["--steps", "0"], "--steps must be at least 1, got 0"),
    (["--checkpoint-every", "0"], "--checkpoint-every must be at least 1"),
    (["--seed", "-3"], "--seed -3 is out of range"),
    (["--num-agents", "99"], "num_agents = 99 is out of range for bottleneck (accepted: 1..48)"),
    (["--env", "horizon=-5"], "env override horizon = -5 is out of range (accepted: 1..1000000)"),
    (["--env", "hoizon=5"], "unknown env override 'hoizon' (did you mean horizon?)"),
    (["--test-seeds", "3-1"], "--test-seeds '3-1' is an empty range"),
    (["--set", "hiden=5"], "--set hiden: itd3's config has no such field (did you mean hidden?)"),
    (["--scenario", "highway"], "unknown scenario 'highway'"),
])
def test_bad_train_input_is_refused_before_any_work(capsys, tmp_path, args, message):
    out = tmp_path / "t"
    code, err = run_cli(capsys, "train", "--method", "itd3", "--scenario", "bottleneck", "--steps", "50", *args,
                        "--out", str(out))
    assert code == 2 and message in err, err
    assert not (out / "checkpoint.pt").exists() and not (out / "train_log.csv").exists()


# ---- the env's own checks -----------------------------------------------------------------------------
@pytest.mark.parametrize("kwargs, exc, message", [
    ({"horizon": -5}, ValueError, "env override horizon = -5 is out of range (accepted: 1..1000000)"),
    ({"horizon": 2.5}, TypeError, "env override horizon must be an integer, got 2.5"),
    ({"max_agent_steps": 0}, ValueError, "max_agent_steps = 0 is out of range"),
    ({"allow_respawn": 1}, TypeError, "allow_respawn must be True or False"),
    ({"success_reward": float("nan")}, ValueError, "success_reward must be finite"),
    ({"num_agents": 2.5}, TypeError, "num_agents must be an integer or None, got 2.5"),
    ({"num_agents": True}, TypeError, "num_agents must be an integer or None, got True"),
    ({"num_agents": 0}, ValueError, "num_agents = 0 is out of range for bottleneck (accepted: 1..48)"),
    ({"num_agents": 49}, ValueError, "num_agents = 49 is out of range for bottleneck (accepted: 1..48)"),
    ({"horizn": 5}, TypeError, "unknown env override 'horizn' (did you mean horizon?)"),
    ({"seed": -1}, ValueError, "seed = -1 is out of range"),
    ({"seed": 1.5}, TypeError, "seed must be a non-negative integer or None, got 1.5"),
])
def test_make_env_refuses_bad_arguments(kwargs, exc, message):
    with pytest.raises(exc) as info:
        coin_sumo.make_env("bottleneck", **kwargs)
    assert message in str(info.value)


def test_make_env_takes_numpy_integers(make):
    env = make("bottleneck", num_agents=np.int64(3), horizon=np.int32(20))
    env.reset(seed=np.int64(4))
    assert len(env.agents) == 3


@pytest.mark.parametrize("spawns, message", [
    ([(99, 99, 99)], "spawn lane 99 is out of range (accepted: 0..7)"),
    ([(0, 6, None)], "slot 6 is out of range on spawn lane 0 (accepted: 0..5)"),
    ([(0, 0, 5)], "route 5 does not start on spawn lane 0 (accepted: [0] or None)"),
    ([(0, 0, None), (0, 0, None)], "slot 0 of spawn lane 0 is given twice"),
    ([(0, 0)], "must be (spawn lane, slot, route or None)"),
    ([(0, 0.5, None)], "slot 0.5 is out of range"),
])
def test_reset_refuses_spawns_out_of_range(make, spawns, message):
    env = make("bottleneck", num_agents=2)
    with pytest.raises(ValueError) as info:
        env.reset(seed=0, options={"spawns": spawns})
    assert message in str(info.value)
    obs, _ = env.reset(seed=0, options={"spawns": [(0, 0, None), (1, 2, 1)]})  # the env is still usable
    assert len(obs) == 2
    with pytest.raises(ValueError, match="unknown reset option 'spawn' .did you mean spawns"):
        env.reset(seed=0, options={"spawn": []})


@pytest.mark.parametrize("bad", ["ab", np.array(["0.1", "0.2"]), np.array([0.5 + 1j, 0.0]), [None, 0.1],
                                 [object(), object()], ["0.1", "0.2"]],
                         ids=["str", "str-array", "complex", "none", "object", "str-list"])
def test_step_refuses_non_real_actions(make, bad):
    env = make("bottleneck", num_agents=2)
    env.reset(seed=0)
    agents = list(env.agents)
    good = {a: np.zeros(2) for a in agents}
    with pytest.raises(ActionError, match=f"action for {agents[1]} must hold real numbers"):
        env.step({**good, agents[1]: bad})
    env.step({a: [0.1, 0.2] for a in env.agents})  # plain lists of floats still work


# ---- the store: one writer per job, one config, nothing counted twice ----------------------------------
def test_a_job_is_never_planned_or_written_twice(tmp_path):
    from coin_sumo.bench.jobs import JobLock, plan_jobs

    resolved = {"methods": ["itd3"], "scenarios": ["bottleneck"], "protocol": {
        "train_env_steps": 10, "train_seeds": [0, 0], "test_seeds": [0]}}
    with pytest.raises(ValueError, match="job itd3__bottleneck__seed0 is planned twice"):
        plan_jobs(resolved, tmp_path)
    with JobLock(tmp_path):
        with pytest.raises(RuntimeError, match="another process is writing job folder"):
            with JobLock(tmp_path):
                pass
    with JobLock(tmp_path):  # released: the next writer gets it
        pass


def test_provenance_is_checked_against_every_finished_job(store, tmp_path):
    copy = copy_store(store, tmp_path / "s")
    old_toml = (copy / "run.toml").read_text()
    (copy / "run.json").unlink()
    res = cli(*tiny_args(copy, "--set", "protocol.train_env_steps=150"))
    assert res.returncode == 2
    assert "protocol.train_env_steps: 120 -> 150, from run.toml" in res.stderr, res.stderr
    assert (copy / "run.toml").read_text() == old_toml  # nothing rewritten
    assert not (copy / "run.json").exists()
    # with run.toml gone too, the job folders alone still refuse another config ...
    (copy / "run.toml").unlink()
    res = cli(*tiny_args(copy, "--set", "protocol.test_seeds=[0, 2]"))
    assert res.returncode == 2 and f"job {JOB0} in" in res.stderr and "test_seeds: [0, 1] -> [0, 2]" in res.stderr
    # ... and the same config rebuilds both files and skips the finished jobs; a truncated manifest is rebuilt
    manifest = (copy / "manifest.json").read_text()
    (copy / "manifest.json").write_text(manifest[: len(manifest) // 2])
    res = cli(*tiny_args(copy))
    assert res.returncode == 0, res.stderr
    assert "manifest.json does not parse (JSONDecodeError); moved to manifest.json.corrupt" in res.stderr
    assert "0 jobs to run, 2 finished jobs skipped" in res.stderr
    assert json.loads((copy / "run.json").read_text()) == json.loads((store / "run.json").read_text())
    states = {k: v["state"] for k, v in json.loads((copy / "manifest.json").read_text())["jobs"].items()}
    assert states == {JOB0: "done", JOB1: "done"}


def test_corrupt_run_json_is_rebuilt_and_a_corrupt_job_config_is_refused(store, tmp_path):
    from coin_sumo.bench.jobs import plan_jobs
    from coin_sumo.bench.store import ResultsStore, StoreError

    copy = copy_store(store, tmp_path / "s")
    resolved = json.loads((copy / "run.json").read_text())
    jobs = plan_jobs(resolved, copy)
    (copy / "run.json").write_text('{"methods": ["itd3"], "proto')
    said: list[str] = []
    st = ResultsStore(copy, warn=said.append)
    assert st.open(resolved, jobs) is True  # checked against run.toml and the job folders instead
    st.close()
    assert "run.json does not parse" in said[0] and (copy / "run.json.corrupt").exists()
    assert json.loads((copy / "run.json").read_text()) == resolved
    (copy / "jobs" / JOB0 / "config.json").write_text("{")
    st = ResultsStore(copy, warn=said.append)
    with pytest.raises(StoreError, match=f"jobs/{JOB0}/config.json does not parse"):
        st.open(resolved, jobs)
    assert st._lock_fh is None  # the refusal released the store lock


def test_corrupt_checkpoint_is_moved_aside_and_the_job_restarts(store, tmp_path):
    copy = copy_store(store, tmp_path / "s")
    job = copy / "jobs" / JOB1
    (job / "result.json").unlink()  # the job is unfinished ...
    (job / "checkpoint.pt").write_bytes(np.random.default_rng(0).bytes(5000))  # ... and its checkpoint is garbage
    res = cli(*tiny_args(copy))
    assert res.returncode == 0, res.stderr
    assert f"checkpoint {job / 'checkpoint.pt'} does not load" in res.stderr
    assert "training this job from scratch" in res.stderr
    assert "weights_only=False" not in res.stderr and "Traceback" not in res.stderr
    assert (job / "checkpoint.pt.corrupt").exists() and (job / "result.json").exists()
    log = csv_rows(job / "train_log.csv")
    assert [int(r["episode"]) for r in log] == list(range(len(log)))  # from episode 0, none twice
    # from scratch with the same seed: the test episodes of the uninterrupted run, exactly
    assert csv_rows(job / "test_episodes.csv") == csv_rows(store / "jobs" / JOB1 / "test_episodes.csv")


def _job_files(job: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(job.iterdir()) if p.is_file() and p.name != ".job.lock"}


def _edit_json(path: Path, **changes) -> None:
    data = json.loads(path.read_text())
    for key, value in changes.items():
        section, _, sub = key.partition("__")
        if sub:
            data[section][sub] = value
        else:
            data[key] = value
    path.write_text(json.dumps(data))


@pytest.mark.parametrize("edit, message", [
    # run.json edited to another config: the same command is refused, naming run.json and the change
    (lambda c: _edit_json(c / "run.json", protocol__train_env_steps=150),
     "protocol.train_env_steps: 150 -> 120, from run.json"),
    # a finished job's config.json edited: refused, naming the job and the change
    (lambda c: _edit_json(c / "jobs" / JOB0 / "config.json", test_seeds=[0, 2]),
     f"job {JOB0} in"),
    # a finished job's config.json deleted: the config its results came from is unknown, so it is named
    (lambda c: (c / "jobs" / JOB1 / "config.json").unlink(),
     f"jobs/{JOB1}/config.json is missing, so the config that job's result.json came from is unknown"),
])
def test_resume_after_a_store_file_was_edited_names_the_file(store, tmp_path, edit, message):
    copy = copy_store(store, tmp_path / "s")
    edit(copy)
    before = {job: _job_files(copy / "jobs" / job) for job in (JOB0, JOB1)}
    res = cli(*tiny_args(copy))
    assert res.returncode == 2 and message in res.stderr, res.stderr
    assert len(res.stderr.strip().splitlines()) == 1 and "Traceback" not in res.stderr
    assert {job: _job_files(copy / "jobs" / job) for job in (JOB0, JOB1)} == before  # nothing rewritten


def test_resume_after_an_edited_run_toml_or_a_deleted_manifest_recovers(store, tmp_path):
    """run.json is the record: an edited run.toml is written again from it; a deleted manifest is rebuilt
    from the job folders; nothing is trained again and no finished file changes."""
    copy = copy_store(store, tmp_path / "s")
    toml = (copy / "run.toml").read_text()
    (copy / "run.toml").write_text(toml.replace("train_env_steps = 120", "train_env_steps = 999"))
    (copy / "manifest.json").unlink()
    before = {job: _job_files(copy / "jobs" / job) for job in (JOB0, JOB1)}
    res = cli(*tiny_args(copy))
    assert res.returncode == 0, res.stderr
    assert "run.toml differs from run.json (protocol.train_env_steps: 999 -> 120)" in res.stderr
    assert "0 jobs to run, 2 finished jobs skipped" in res.stderr
    assert (copy / "run.toml").read_text() == toml
    assert {k: v["state"] for k, v in json.loads((copy / "manifest.json").read_text())["jobs"].items()} == {
        JOB0: "done", JOB1: "done"}
    assert {job: _job_files(copy / "jobs" / job) for job in (JOB0, JOB1)} == before


def test_a_truncated_result_is_not_a_finished_job_and_its_rerun_gives_the_same_episodes(store, tmp_path):
    """A cut result.json no longer marks the job finished: it is resumed from its final checkpoint (no more
    training), tested again, and gives the recorded test episodes exactly; the other job is not touched."""
    copy = copy_store(store, tmp_path / "s")
    result = copy / "jobs" / JOB0 / "result.json"
    result.write_text(result.read_text()[:20])
    other = _job_files(copy / "jobs" / JOB1)
    res = cli(*tiny_args(copy))
    assert res.returncode == 0, res.stderr
    assert "1 jobs to run, 1 finished jobs skipped" in res.stderr
    assert json.loads(result.read_text())["resumed_from_env_steps"] == 120  # nothing trained twice
    assert csv_rows(copy / "jobs" / JOB0 / "train_log.csv") == csv_rows(store / "jobs" / JOB0 / "train_log.csv")
    assert csv_rows(copy / "jobs" / JOB0 / "test_episodes.csv") == csv_rows(store / "jobs" / JOB0 / "test_episodes.csv")
    assert _job_files(copy / "jobs" / JOB1) == other


def test_loading_random_bytes_names_the_file_and_never_advises_unsafe_loading(tmp_path):
    from coin_sumo.train import CheckpointLoadError, load_checkpoint, load_trained

    path = tmp_path / "checkpoint.pt"
    path.write_bytes(os.urandom(3000))
    for load in (load_checkpoint, load_trained):
        with pytest.raises(CheckpointLoadError) as info:
            load(path)
        assert str(path) in str(info.value) and "weights_only" not in str(info.value)


# ---- the report on corrupt copies of a real store --------------------------------------------------------
def _cut_mid_row(p: Path) -> None:
    text = p.read_text()
    p.write_text(text[: text.rindex("\n", 0, len(text) - 1) + 15])


def _bad_cell(p: Path) -> None:
    lines = p.read_text().splitlines(keepends=True)
    header = lines[0].rstrip("\n").split(",")
    cells = lines[1].rstrip("\n").split(",")
    cells[header.index("success_rate")] = "abc"
    p.write_text(lines[0] + ",".join(cells) + "\n" + "".join(lines[2:]))


def _twice(p: Path) -> None:
    lines = p.read_text().splitlines(keepends=True)
    p.write_text("".join(lines + lines[1:2]))


CORRUPTIONS = {
    "episodes-cut-mid-row": ("test_episodes.csv", _cut_mid_row, "test_episodes.csv: its last row is cut short"),
    "episodes-non-numeric": ("test_episodes.csv", _bad_cell, "row 2: success_rate 'abc' is not a finite number"),
    "episodes-twice": ("test_episodes.csv", _twice, "test_episodes.csv: test seed 0 appears 2 times"),
    "trajectories-truncated": ("trajectories.json", lambda p: p.write_text(p.read_text()[:200]),
                               "trajectories.json: does not parse (JSONDecodeError)"),
    "latents-bad": ("latents.npz", lambda p: p.write_bytes(b"PK\x03\x04" + os.urandom(300)),
                    "latents.npz: does not load"),
    "train-log-cut": ("train_log.csv", _cut_mid_row, "train_log.csv: its last row is cut short"),
    "result-deleted": ("result.json", lambda p: p.unlink(), "is incomplete: result.json is missing"),
}


@pytest.mark.parametrize("name", list(CORRUPTIONS))
def test_report_leaves_a_job_with_a_bad_file_out_and_writes_the_rest(store, tmp_path, name):
    from coin_sumo.report.build import build_report

    fname, corrupt, message = CORRUPTIONS[name]
    copy = copy_store(store, tmp_path / "s")
    corrupt(copy / "jobs" / JOB1 / fname)
    said: list[str] = []
    rep = build_report(copy, n_resamples=200, with_figures=name == "trajectories-truncated",
                       say=said.append)
    bad = [w for w in said if JOB1 in w]
    assert len(bad) == 1 and message in bad[0] and "left out; its rows are marked *" in bad[0], said
    assert not any(JOB0 in w for w in said)
    assert (rep.out / "index.html").exists() and (rep.out / "table1.tex").exists()
    assert "ITD3* &" in (rep.out / "table1.tex").read_text()
    from coin_sumo.report.data import load_store

    data = load_store(copy)
    assert sorted(set(data.episodes["train_seed"])) == [0] and len(data.episodes) == 2


def test_report_survives_a_manifest_that_does_not_parse(store, tmp_path):
    from coin_sumo.report.build import build_report

    copy = copy_store(store, tmp_path / "s")
    (copy / "manifest.json").write_text('{"jobs": {"itd3')
    said: list[str] = []
    rep = build_report(copy, n_resamples=200, with_figures=False, say=said.append)
    assert any("manifest.json does not parse" in w for w in said)
    assert len(rep.summary[rep.summary["metric"] == "success_rate"]) == 1 and (rep.out / "index.html").exists()


@pytest.mark.parametrize("row, message", [
    ("itd3,bottleneck,safety,1,", "line 2: std '' is missing"),
    ("itd3,bottleneck,safety,1,inf", "line 2: std 'inf' is not finite"),
    ("itd3,bottleneck,safety,nan,1", "line 2: mean 'nan' is not finite"),
    ("itd3,bottleneck,safety,1,-2", "line 2: std '-2' is negative"),
])
def test_reference_rows_need_finite_numbers(capsys, store, tmp_path, row, message):
    ref = tmp_path / "ref.csv"
    ref.write_text(f"method,scenario,metric,mean,std\n{row}\n")
    code, err = run_cli(capsys, "report", str(store), "--reference", str(ref), "--out", str(tmp_path / "r"),
                        "--no-figures")
    assert code == 2 and message in err, err
    assert not (tmp_path / "r" / "index.html").exists()


# ---- a full disk ---------------------------------------------------------------------------------------------
def test_failed_atomic_write_removes_its_temporary_file(tmp_path, monkeypatch):
    from coin_sumo.bench import store as storemod

    def full(fd):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(storemod.os, "fsync", full)
    target = tmp_path / "a" / "x.json"
    with pytest.raises(OSError) as info:
        storemod.atomic_write_json(target, {"a": 1})
    assert info.value.errno == errno.ENOSPC and info.value.filename == str(target)
    assert list(target.parent.iterdir()) == []


@pytest.fixture
def small_disk(tmp_path):
    """A 1 MB tmpfs (needs root and mount); skipped where the machine does not allow it."""
    mnt = tmp_path / f"disk-{uuid.uuid4().hex[:6]}"
    mnt.mkdir()
    if shutil.which("mount") is None or os.geteuid() != 0 or subprocess.run(
            ["mount", "-t", "tmpfs", "-o", "size=1M", "tmpfs", str(mnt)], capture_output=True).returncode != 0:
        pytest.skip("cannot mount a tmpfs here (the write-helper test above injects ENOSPC instead)")
    try:
        yield mnt
    finally:
        subprocess.run(["umount", "-l", str(mnt)], capture_output=True)


def test_full_disk_fails_the_job_with_one_line_and_the_store_resumes(small_disk):
    out = small_disk / "store"
    args = ["run", "--methods", "itd3", "--scenarios", "bottleneck", *TINY, "--train-seeds", "0,1", "--out", str(out),
            "--workers", "1"]
    res = cli(*args)
    assert res.returncode == 1, res.stderr
    assert "Traceback" not in res.stderr
    line = next(ln for ln in res.stderr.splitlines() if ln.startswith(f"  {JOB0}:"))
    assert "No space left on device" in line and str(out) in line, res.stderr
    assert "(not retried: the disk is still full)" in line
    # the run ends with the line that says why, and the job not started yet is not trained to fail the same way
    assert res.stderr.strip().splitlines()[-1].startswith("coin-bench: the disk is full ("), res.stderr
    assert "stopped with 1 jobs not run" in res.stderr and "the same command resumes" in res.stderr
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["jobs"][JOB0]["state"] == "failed" and manifest["jobs"][JOB0]["attempts"] == 1  # no retry
    assert manifest["jobs"][JOB1]["state"] == "pending" and manifest["jobs"][JOB1]["attempts"] == 0
    assert "stopped" not in manifest and not (out / "jobs" / JOB1).exists()
    assert not [p for p in out.rglob("*") if ".tmp" in p.name]  # no temporary file left behind
    subprocess.run(["mount", "-o", "remount,size=64M", str(small_disk)], check=True)
    res = cli(*args)
    assert res.returncode == 0, res.stderr
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["jobs"][JOB0]["state"] == "done" and manifest["jobs"][JOB1]["state"] == "done"


def test_a_full_disk_failure_is_retried_once_there_is_room(tmp_path):
    """The retry rule on its own: ENOSPC with room now free (the disk was cleared meanwhile) is retried once;
    with the disk still full it is not, and any other failure keeps its one retry."""
    from coin_sumo.bench import run as runmod

    spec = {"job_dir": str(tmp_path / "job")}
    (tmp_path / "job").mkdir()
    (tmp_path / "job" / "checkpoint.pt").write_bytes(b"x" * 1000)
    assert runmod._room_for(spec, tmp_path)  # a real disk with more than 64 MB free
    # a sparse file as large as the free space: its job would need twice that to be written again
    os.truncate(tmp_path / "job" / "checkpoint.pt", shutil.disk_usage(tmp_path).free)
    assert not runmod._room_for(spec, tmp_path)
    assert errno.ENOSPC in runmod.FULL_DISK and errno.EIO not in runmod.FULL_DISK
