"""Every value in its range: absurd sizes and non-finite settings are refused before any work (docs/limits.md).

Method config ranges (declared in the Config dataclasses' annotations, coin_sumo/methods/ranges.py), the
bounded sizes of profiles, scenario files and the env, exact action shapes, and, on the real CLI in
subprocesses, Ctrl-C during a run and a second run on the same store.
"""
from __future__ import annotations

import dataclasses
import json
import math
import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated

import numpy as np
import pytest

from coin_sumo.cli import main
from coin_sumo.methods.ranges import OneOf, Range, RangeError, check_config, constraints

ROOT = Path(__file__).resolve().parents[1]
RUN = ["run", "--methods", "itd3", "--scenarios", "bottleneck", "--profile", "smoke", "--dry-run"]


def run_cli(capsys, *args: str) -> tuple[int, str]:
    """coin-bench in this process (validation only: nothing here trains)."""
    code = main(list(args))
    return code, capsys.readouterr().err


# ---- the declarations themselves ---------------------------------------------------------------------------
def test_every_field_of_every_builtin_method_declares_what_it_accepts():
    """Each non-bool field of each registered method has a Range or a OneOf, and its default is inside it."""
    from coin_sumo.methods.registry import get_method, registered_names

    for name in registered_names():
        cls = get_method(name).Config
        rules = constraints(cls)
        for f in dataclasses.fields(cls):
            typ, rule = rules[f.name]
            if typ is bool:
                continue
            assert rule is not None, f"{name}: {cls.__qualname__}.{f.name} declares no Range or OneOf"
            kind = OneOf if typ is str else Range
            assert isinstance(rule, kind), f"{name}: {f.name} is {typ.__name__} but declares {rule!r}"
        check_config(cls())  # the defaults are in range


@dataclass
class _Base:
    n: Annotated[int, Range(1, 10)] = 3  #: closed both ends
    lr: Annotated[float, Range(0, 1, open_lo=True)] = 0.5  #: (0, 1]
    mode: Annotated[str, OneOf("a", "b")] = "a"  #: a set of strings
    plain: float = 1.0  #: no declaration: any finite float
    huge: Annotated[float, Range(0, None, finite=False)] = 1.0  #: inf allowed here, nan never


@dataclass
class _Child(_Base):
    n: int = 7  # a new default only: the parent's range still holds


@pytest.mark.parametrize("values, field, accepted", [
    ({"n": 0}, "n", "1..10"), ({"n": 11}, "n", "1..10"), ({"lr": 0.0}, "lr", "(0, 1]"), ({"lr": 1.0 + 1e-12}, "lr", "(0, 1]"),
    ({"lr": math.inf}, "lr", "(0, 1]"), ({"lr": math.nan}, "lr", "(0, 1]"), ({"mode": "c"}, "mode", "'a', 'b'"),
    ({"plain": math.inf}, "plain", ""), ({"plain": -math.nan}, "plain", ""), ({"huge": math.nan}, "huge", "[0, inf)"),
    ({"huge": -math.inf}, "huge", "[0, inf)"),
])
def test_a_value_outside_its_declaration_is_named_with_the_range(values, field, accepted):
    for cls in (_Base, _Child):
        with pytest.raises(RangeError) as err:
            check_config(cls(**values))
        assert err.value.field == field and f"{field} = " in str(err.value)
        assert (f"(accepted: {accepted})" in str(err.value)) if accepted else "accepted" not in str(err.value)


def test_values_inside_their_declaration_pass():
    for values in ({"n": 1}, {"n": 10}, {"lr": 1.0}, {"lr": 1e-300}, {"mode": "b"}, {"plain": -1e300},
                   {"huge": math.inf}):
        check_config(_Base(**values))
        check_config(_Child(**values))
    assert constraints(_Child)["n"] == (int, Range(1, 10))  # inherited through a re-annotation


# ---- method settings on the command line and in profiles -------------------------------------------------
@pytest.mark.parametrize("setting, message", [
    ("method_config.batch_size=0", "method_config.batch_size = 0 is out of range for itd3 (accepted: 1..100000)"),
    ("method_config.actor_lr=inf", "method_config.actor_lr = inf is not a finite number for itd3 (accepted: (0, 1])"),
    ("method_config.gamma=nan", "method_config.gamma = nan is not a finite number for itd3"),
    ("method_config.hidden=-64", "method_config.hidden = -64 is out of range for itd3 (accepted: 1..4096)"),
    ("method_config.tau=0", "method_config.tau = 0 is out of range for itd3 (accepted: (0, 1])"),
    ('method_config.update_schedule="sometimes"',
     "method_config.update_schedule = 'sometimes' is not accepted for itd3 (accepted: 'per_env_step', 'per_agent')"),
    ("method_config.precision=\"fp8\"", "method_config.precision = 'fp8' is not accepted for itd3"),
    ("method_config.buffer_size=1000000000", "accepted: 1..10000000; about 0.8 kB of memory per agent transition"),
])
def test_a_method_setting_out_of_range_is_refused_when_the_run_is_planned(capsys, tmp_path, setting, message):
    out = tmp_path / "s"
    code, err = run_cli(capsys, *RUN, "--set", setting, "--out", str(out))
    assert code == 2 and message in err, err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert not out.exists()


@pytest.mark.parametrize("method, settings, message", [
    ("traco", ("method_config.d_model=60", "method_config.heads=8"),
     "method_config is not valid for traco: d_model (60) must be divisible by heads (8)"),
    ("ippo", ("method_config.log_std=\"network\"",), None),  # validate() runs and accepts a valid config
])
def test_settings_each_in_range_that_conflict_are_refused_when_the_run_is_planned(capsys, tmp_path, method, settings,
                                                                                 message):
    """Each field within its range, but not together: refused with the Config's own reason before any job
    runs (not in every worker), no store written."""
    out = tmp_path / "s"
    args = ["run", "--methods", method, "--scenarios", "bottleneck", "--profile", "smoke", "--dry-run"]
    for kv in settings:
        args += ["--set", kv]
    code, err = run_cli(capsys, *args, "--out", str(out))
    if message is None:
        assert code == 0, err
        return
    assert code == 2 and message in err, err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert not out.exists()


def test_a_real_run_with_a_setting_out_of_range_creates_no_store(capsys, tmp_path):
    """Without --dry-run too: refused when planned, so no store, no job folder and no worker exist."""
    out = tmp_path / "s"
    code, err = run_cli(capsys, *RUN[:-1], "--set", "method_config.hidden=-64", "--out", str(out))
    assert code == 2 and "method_config.hidden = -64 is out of range for itd3" in err, err
    assert not out.exists()


def test_every_chosen_method_checks_the_fields_it_has(capsys, tmp_path):
    """A COIN-only field is checked for COIN; a PPO field for the PPO family, against the PPO range."""
    out = tmp_path / "s"
    args = ["run", "--methods", "itd3,coin,ippo", "--scenarios", "bottleneck", "--profile", "smoke", "--dry-run",
            "--out", str(out)]
    code, err = run_cli(capsys, *args, "--set", 'method_config.widths="wide"')
    assert code == 2 and "method_config.widths = 'wide' is not accepted for coin (accepted: 'paper', 'narrow')" in err
    code, err = run_cli(capsys, *args, "--set", "method_config.num_epochs=0")
    assert code == 2 and "method_config.num_epochs = 0 is out of range for ippo (accepted: 1..1000)" in err
    code, err = run_cli(capsys, *args, "--set", "method_config.hidden=5000")  # all three have it: the first names it
    assert code == 2 and "method_config.hidden = 5000 is out of range for itd3" in err
    profile = tmp_path / "p.toml"  # the same from a profile file
    profile.write_text((ROOT / "coin_sumo/bench/profiles/smoke.toml").read_text().replace("batch_size = 64",
                                                                                        "actor_lr = inf"))
    code, err = run_cli(capsys, *args[:-5], "--profile", str(profile), "--dry-run", "--out", str(out))
    assert code == 2 and "method_config.actor_lr = inf is not a finite number for itd3" in err
    assert not out.exists()


PLUGIN = '''
from dataclasses import dataclass
from typing import Annotated

from baselines.itd3 import ITD3
from coin_sumo.methods.ranges import OneOf, Range


class RangedITD3(ITD3):
    name = "ranged-itd3"
    summary = "ITD3 with fields of its own"

    @dataclass
    class Config(ITD3.Config):
        knob: Annotated[int, Range(2, 5)] = 3  #: a field with its own range
        style: Annotated[str, OneOf("calm", "bold")] = "calm"  #: a set of strings
        weight: float = 0.5  #: no declaration: finite is all it must be
        hidden: int = 32  #: a new default of a built-in field: the built-in range still holds
'''


@pytest.mark.parametrize("setting, message", [
    ("method_config.knob=6", "method_config.knob = 6 is out of range for ranged-itd3 (accepted: 2..5)"),
    ('method_config.style="wild"', "method_config.style = 'wild' is not accepted for ranged-itd3"),
    ("method_config.weight=-inf", "method_config.weight = -inf is not a finite number for ranged-itd3"),
    ("method_config.hidden=0", "method_config.hidden = 0 is out of range for ranged-itd3 (accepted: 1..4096)"),
])
def test_a_plugin_config_gets_the_same_check_with_no_code_of_its_own(capsys, tmp_path, setting, message):
    plugin = tmp_path / "ranged.py"
    plugin.write_text(PLUGIN)
    out = tmp_path / "s"
    code, err = run_cli(capsys, "run", "--plugin", str(plugin), "--methods", "ranged-itd3", "--scenarios", "bottleneck",
                        "--profile", "smoke", "--dry-run", "--set", setting, "--out", str(out))
    assert code == 2 and message in err, err
    code, err = run_cli(capsys, "run", "--plugin", str(plugin), "--methods", "ranged-itd3", "--scenarios", "bottleneck",
                        "--profile", "smoke", "--dry-run", "--set", "method_config.knob=5", "--out", str(out))
    assert code == 0, err  # in range: planned (a dry run writes nothing)
    assert not out.exists()


@pytest.mark.parametrize("setting, message", [
    ("hidden=abc", "--set hidden='abc': itd3's hidden must be int"),
    ("batch_size=0", "--set batch_size = 0 is out of range for itd3 (accepted: 1..100000)"),
    ("critic_lr=nan", "--set critic_lr = nan is not a finite number for itd3"),
])
def test_train_names_the_key_and_the_flag(capsys, tmp_path, setting, message):
    out = tmp_path / "t"
    code, err = run_cli(capsys, "train", "--method", "itd3", "--scenario", "bottleneck", "--steps", "10",
                        "--out", str(out), "--set", setting)
    assert code == 2 and message in err, err
    assert "could not convert" not in err and len(err.strip().splitlines()) == 1
    assert not out.exists()


# ---- sizes: bounded, with the reason -----------------------------------------------------------------------
@pytest.mark.parametrize("args, message", [
    (["--set", "train_env.horizon=100000000"], "train_env.horizon = 100000000 is more than 1000000 (the env names "
                                               "one agent per possible spawn"),
    (["--set", "test_env.max_agent_steps=1000001"], "test_env.max_agent_steps = 1000001 is more than 1000000"),
    (["--set", "mixed.enabled=true", "--set", "mixed.background=10000"],
     "mixed.background = 10000 is more than 1000 (SUMO keeps every one in its books"),
    (["--train-seeds", "0-100000"], "--train-seeds '0-100000' holds 100001 seeds, more than 1000 (each train seed "
                                    "is one job per method and scenario)"),
    (["--train-seeds", "0-10000000000000"], "holds 10000000000001 seeds, more than 1000"),  # never built
    (["--set", f"protocol.test_seeds={list(range(10_001))}"], "protocol.test_seeds holds 10001 values, more than 10000"),
    (["--set", "protocol.train_env_steps=10000000000"], "protocol.train_env_steps = 10000000000 is more than 1000000000"),
])
def test_a_size_beyond_its_bound_is_refused_with_the_reason(capsys, tmp_path, args, message):
    out = tmp_path / "s"
    code, err = run_cli(capsys, *RUN, *args, "--out", str(out))
    assert code == 2 and message in err, err
    assert len(err.strip().splitlines()) == 1 and not out.exists()


def test_long_seed_lists_at_the_bound_are_planned_and_a_late_repeat_is_named(capsys, tmp_path):
    """1000 train seeds (the bound) plan 1000 jobs; a repeat at the end of 1000 seeds is found and named."""
    from coin_sumo.bench.config import ConfigError, check_int_list

    code, err = run_cli(capsys, *RUN, "--train-seeds", "0-999", "--out", str(tmp_path / "s"))
    assert code == 0, err
    with pytest.raises(ConfigError, match=r"x holds 5 more than once \(\[0, 1, 2, .*\(1000 values\)\]\)"):
        check_int_list([*range(999), 5], "x", 0, 10**6)
    with pytest.raises(ConfigError, match="x holds 3 more than once"):  # the smallest repeat, as before
        check_int_list([9, 3, 9, 3], "x", 0, 10)


def test_make_env_refuses_sizes_that_would_hang_it():
    import coin_sumo

    with pytest.raises(ValueError, match=r"horizon = 100000000 is out of range \(accepted: 1\.\.1000000; the env "
                                         "names one agent per possible spawn"):
        coin_sumo.make_env("bottleneck", horizon=100_000_000)
    with pytest.raises(ValueError, match=r"background = 10000 is out of range \(accepted: 0\.\.1000; SUMO keeps"):
        coin_sumo.make_env("bottleneck", background=10_000)
    with pytest.raises(ValueError, match="max_agent_steps = 1000001 is out of range"):
        coin_sumo.make_env("bottleneck", max_agent_steps=1_000_001)


@pytest.fixture
def scenario_text() -> str:
    from coin_sumo.scenarios import networks_dir

    arms = ("N", "E", "S", "W")
    spawn = "".join(f"[spawn.{a}_in]\nroutes = {[[f'{a}_in', f'{b}_out'] for b in arms]}\n" for a in arms)
    return (f'net_file = "{networks_dir() / "intersection" / "intersection.net.xml"}"\nagents = 4\n'
            f"{spawn}").replace("'", '"')


@pytest.mark.parametrize("line, message", [
    ("slots = [nan]", "slots = [nan] holds nan: each slot is a finite distance in m"),
    ("slots = [4.0, inf]", "holds inf: each slot is a finite distance in m"),
    ("slots = [4.0, nan, 20.0]", "holds nan"),
    ("horizon = 100000000", "horizon = 100000000 is more than 1000000 (the env names one agent per possible spawn"),
])
def test_a_scenario_file_with_a_non_finite_slot_or_a_huge_horizon_is_refused(tmp_path, scenario_text, line, message):
    from coin_sumo.scenario_file import ScenarioFileError
    from coin_sumo.scenarios import get_scenario

    path = tmp_path / "bad.toml"
    path.write_text(line + "\n" + scenario_text)
    with pytest.raises(ScenarioFileError) as err:
        get_scenario(str(path))
    assert message in str(err.value) and str(path) in str(err.value)
    path.write_text(scenario_text)  # the same file without the line is a good scenario
    assert get_scenario(str(path)).default_agents == 4


# ---- action shapes -----------------------------------------------------------------------------------------
@pytest.mark.parametrize("first, second, culprit, named", [
    (np.zeros((1, 2)), np.zeros((1, 2)), 0, "(1, 2)"),  # 2 values each, one row too deep: still refused
    (np.zeros((2, 1)), np.zeros((2, 1)), 0, "(2, 1)"),
    (np.zeros(2), np.zeros((2, 1)), 1, "(2, 1)"),
    (np.zeros(2), [0.1], 1, "(1,)"),  # ragged across agents
    ([0.1, [0.2, 0.3]], [0.0, 0.0], 0, "a ragged sequence"),  # ragged within one action
    (0.5, 0.5, 0, "()"),
    (np.zeros(4), np.zeros(4), 0, "(4,)"),
])
def test_an_action_of_another_shape_raises_action_error_naming_the_agent(first, second, culprit, named):
    import coin_sumo
    from coin_sumo.env import ActionError

    env = coin_sumo.make_env("bottleneck", num_agents=2, horizon=5)
    try:
        env.reset(seed=0)
        agents = list(env.agents)
        with pytest.raises(ActionError) as err:
            env.step(dict(zip(agents, (first, second))))
        assert f"action for {agents[culprit]} must have shape (2,), got {named}" in str(err.value), str(err.value)
        _, rewards, *_ = env.step({agents[0]: np.zeros(2), agents[1]: (0.0, 0.0)})  # the env is still usable
        assert set(rewards) == set(agents)
    finally:
        env.close()


# ---- the real CLI: Ctrl-C, and a second run on the same store ----------------------------------------------
SMALL = ["run", "--methods", "itd3", "--scenarios", "bottleneck", "--profile", "smoke", "--train-seeds", "0,1",
         "--workers", "1", "--set", "protocol.train_env_steps=400", "--set", "protocol.checkpoint_every=50",
         "--set", "protocol.test_seeds=[0]", "--set", "train_env.horizon=30", "--set", "test_env.horizon=30",
         "--set", "sweep.enabled=false", "--set", "method_config.learning_starts=64",
         "--set", "method_config.warmup_transitions=64", "--set", "method_config.buffer_size=5000"]
JOB0, JOB1 = "itd3__bottleneck__seed0", "itd3__bottleneck__seed1"


def _states(out: Path) -> dict[str, str]:
    try:
        return {k: v["state"] for k, v in json.loads((out / "manifest.json").read_text())["jobs"].items()}
    except (OSError, ValueError, KeyError):
        return {}


def _wait(proc: subprocess.Popen, cond, what: str, limit: float = 600) -> None:
    t0 = time.monotonic()
    while not cond():
        assert proc.poll() is None, f"the run ended before {what}: {proc.communicate()[1]}"
        assert time.monotonic() - t0 < limit, f"no {what} after {limit} s"
        time.sleep(0.2)


def _alive_in_group(pgid: int) -> list[str]:
    """The processes of process group ``pgid`` that still run (a zombie awaiting its reaper has exited)."""
    alive = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[2]) == pgid and fields[0] not in ("Z", "X"):
            alive.append(f"{stat.parent.name} ({fields[0]})")
    return alive


def _files(job: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(job.iterdir()) if p.is_file() and p.name != ".job.lock"}


def test_ctrl_c_stops_the_workers_keeps_finished_jobs_and_the_same_command_resumes(tmp_path):
    """A run in its own process group, as a terminal starts it: a second run on its --out is refused while it
    trains; SIGINT to the group (what Ctrl-C sends) during the second job ends it (exit 130, one line), no worker
    is left, the finished job's files are unchanged, and the same command then finishes the run."""
    out = tmp_path / "store"
    args = [sys.executable, "-m", "coin_sumo.cli", *SMALL, "--out", str(out)]
    proc = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        _wait(proc, lambda: _states(out).get(JOB0) in ("running", "done"), "the first job")
        second = subprocess.run(args, capture_output=True, text=True, timeout=300)
        assert proc.poll() is None, "the first run ended before the second was refused: make its jobs longer"
        assert second.returncode == 2 and f"coin-bench: error: another coin-bench run is using {out}" in second.stderr
        assert "Traceback" not in second.stderr
        _wait(proc, lambda: _states(out).get(JOB1) == "running" and (out / "jobs" / JOB1 / "config.json").exists(),
              "the second job")
        finished = _files(out / "jobs" / JOB0)
        assert "result.json" in finished
        os.killpg(proc.pid, signal.SIGINT)  # the whole foreground group, workers included
        _, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 130 and err.strip().splitlines()[-1] == "coin-bench: interrupted", err
    assert "Traceback" not in err
    # no worker of the group outlived the run: on a loaded machine a process may take a few seconds to finish
    # exiting (multiprocessing's resource tracker reads its pipe's end), a leaked job worker would train on for minutes
    deadline = time.monotonic() + 20
    while _alive_in_group(proc.pid) and time.monotonic() < deadline:
        time.sleep(0.2)
    assert _alive_in_group(proc.pid) == []
    assert _states(out) == {JOB0: "done", JOB1: "interrupted"}
    assert _files(out / "jobs" / JOB0) == finished
    assert not (out / "jobs" / JOB1 / "result.json").exists()
    res = subprocess.run(args, capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr
    assert "1 jobs to run, 1 finished jobs skipped" in res.stderr
    assert _states(out) == {JOB0: "done", JOB1: "done"}
    assert _files(out / "jobs" / JOB0) == finished  # resuming changed nothing finished
    rows = (out / "jobs" / JOB1 / "train_log.csv").read_text().splitlines()[1:]
    episodes = [int(r.split(",")[0]) for r in rows]
    assert episodes == list(range(len(episodes)))  # no episode logged twice across the interruption


def _ignore_sigterm_and_sleep(ready) -> None:
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    ready.set()
    time.sleep(120)


def test_stop_kills_a_worker_that_ignores_sigterm_and_reaps_it():
    """A worker still busy after SIGTERM and its grace is killed and joined: stop() returns with no worker
    left running or unreaped (a zombie would hold its slot in the process table until the run exits)."""
    from coin_sumo.bench.executors import LocalExecutor

    ex = LocalExecutor()
    ex.stop_grace_s = 0.5
    ready = ex.ctx.Event()
    proc = ex.ctx.Process(target=_ignore_sigterm_and_sleep, args=(ready,))
    proc.start()
    assert ready.wait(120), "the worker did not start"  # its handler is in place before the SIGTERM
    ex.running["j"] = (proc, {}, None)
    ex.stop()
    assert ex.running == {}
    assert proc.exitcode == -signal.SIGKILL  # set only once the process was reaped
    assert not Path(f"/proc/{proc.pid}").exists() or Path(f"/proc/{proc.pid}/stat").read_text().split()[2] != "Z"
