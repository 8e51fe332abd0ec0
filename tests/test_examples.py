"""The example scripts the README and docs/ quote run as documented (short budgets)."""
from __future__ import annotations

import json
import multiprocessing
import subprocess
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import torch

ROOT = Path(__file__).resolve().parents[1]


def test_learning_run_then_plot(tmp_path):
    """A 5-second ITD3 learning run stops on its time budget with a checkpoint, writes its log, test episodes and
    summary; the plot script reads them."""
    out = tmp_path / "itd3"
    subprocess.run([sys.executable, str(ROOT / "examples/learning_run.py"), "--method", "itd3", "--scenario",
                    "bottleneck", "--minutes", "0.08", "--test-seeds", "100", "--out", str(out)],
                   check=True, capture_output=True, text=True, timeout=300)
    summary = json.loads((out / "summary.json").read_text())
    log = pd.read_csv(out / "train_log.csv")
    assert summary["method"] == "itd3" and summary["env_steps"] > 0
    assert len(log) == summary["episodes"]
    # it stopped on the wall-clock budget (mid-episode, far short of its 10^9 steps), with a checkpoint there
    last = log.iloc[-1]
    assert int(last["env_steps"]) == summary["env_steps"] and int(last["complete"]) == 0
    ckpt = torch.load(out / "checkpoint.pt", weights_only=True)
    assert ckpt["env_steps"] == summary["env_steps"] and ckpt["method"] == "itd3"
    assert len(pd.read_csv(out / "test_episodes.csv")) == 1
    png = tmp_path / "curves.png"
    subprocess.run([sys.executable, str(ROOT / "examples/plot_learning_runs.py"), str(out), "--out", str(png)],
                   check=True, capture_output=True, text=True, timeout=120)
    assert png.stat().st_size > 10_000


def train_reference_policy(out_dir: str) -> tuple[int, dict]:
    """study.py's tiny IPPO job trained by the train loop alone to 100 env steps, at one thread: (updates, policy)."""
    from coin_sumo.bench.jobs import build_method
    from coin_sumo.threads import set_threads
    from coin_sumo.train import train

    set_threads(1)
    spec = {"method": "ippo", "train_seed": 0, "device": "cpu",
            "method_config": {"update_schedule": "per_env_step", "batch_size": 25, "minibatch_size": 32}}
    ref, _ = build_method(spec)
    env = {"horizon": 60, "max_agent_steps": 60}
    res = train(ref, "intersection", 100, 0, out_dir, num_agents=4, env_overrides=env, checkpoint_every=5000)
    return int(res["updates"]), ref.state_dict()["policy"]


def test_study_then_plot(tmp_path):
    """study.py on a tiny budget keeps the policy at each milestone without disturbing the run (the one at 100
    env steps, an update step, equals the policy of a run the train loop stopped there, update included), tests
    every kept policy once (a rerun adds nothing), adds the scripted row; plot_study.py makes the figure and
    the table from them."""
    out = tmp_path / "study"
    tiny = ["--scenario", "intersection", "--agents", "4", "--test-seeds", "0", "--horizon", "60", "--out", str(out)]
    ppo = ["--method", "ippo", "--env-steps", "200", "--every", "100", "--set", "batch_size=25",
           "--set", "minibatch_size=32", *tiny]
    for argv in (ppo, ppo, ["--method", "scripted", *tiny]):  # the second ippo call: a rerun of a finished run
        subprocess.run([sys.executable, str(ROOT / "examples/study.py"), *argv], check=True, capture_output=True,
                       text=True, timeout=300)
    run = out / "ippo"
    tests = pd.read_csv(run / "test_episodes.csv")
    assert sorted(tests["checkpoint_env_steps"]) == [0, 100, 200]  # one episode each, not repeated by the rerun
    assert (tests["test_seed"] == 0).all() and (tests["seed"] == 1_000_003).all()  # the job's paired env seed
    log = pd.read_csv(run / "train_log.csv")
    assert int(log["env_steps"].iloc[-1]) == 200 and (log["wall_total_s"].diff().dropna() >= 0).all()
    summary = json.loads((run / "summary.json").read_text())
    assert summary["env_steps"] == 200 and summary["milestones"] == [100, 200] and len(summary["pieces"]) == 1
    assert summary["torch_threads"] == 1 and summary["pieces"][0]["load_avg_start"]
    assert len(pd.read_csv(out / "scripted" / "test_episodes.csv")) == 1

    # the reference: the same job trained by the train loop alone, stopped at 100 env steps, in a fresh
    # process at one thread as study.py runs (this process's thread pools are whatever earlier tests left)
    with ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("spawn")) as pool:
        updates, want = pool.submit(train_reference_policy, str(tmp_path / "ref")).result(timeout=300)
    assert updates == 4  # one PPO update per 25 env steps: the 4th at step 100 itself
    kept = {s: torch.load(run / "ckpt" / f"env{s:07d}.pt", weights_only=True)["method_state"]["policy"]
            for s in (0, 100)}
    assert all(torch.equal(kept[100][k], want[k]) for k in want)
    assert not all(torch.equal(kept[0][k], want[k]) for k in want)

    png = tmp_path / "curves.png"
    table = subprocess.run([sys.executable, str(ROOT / "examples/plot_study.py"), str(out), "--png", str(png)],
                           check=True, capture_output=True, text=True, timeout=120).stdout
    assert png.stat().st_size > 10_000
    header, _, *lines = table.splitlines()
    assert [c.strip() for c in header.split("|")[2:6]] == ["untrained (0)", "100", "200", "one hour"]
    rows = {cells[0]: cells[1:] for cells in ([c.strip() for c in line.split("|")[1:-1]] for line in lines)}
    assert set(rows) >= {"IPPO", "COIN", "scripted driver (no learning)"}
    assert rows["COIN"] == ["-"] * 5  # no results: every cell "-"
    mean_100 = tests[tests["checkpoint_env_steps"] == 100][["success_rate", "collision_rate"]].mean()
    assert rows["IPPO"][2] == f"{mean_100['success_rate']:.1f} / {mean_100['collision_rate']:.1f}"
    assert rows["IPPO"][3] == "-" and rows["scripted driver (no learning)"][1:] == ["-"] * 4


def _example(name: str):
    """examples/NAME.py as a module (the examples are scripts, not a package)."""
    import importlib.util

    spec = importlib.util.spec_from_file_location(name, ROOT / "examples" / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_coin_vs_itd3_pairs_each_checkpoint_on_the_seeds_both_methods_have():
    """Constructed test episodes: seed 0 has both methods at 0k and 25k, seed 1 both at 0k and COIN alone at 25k,
    seed 2 ITD3 alone. The success rows pair 0k on seeds 0-1 (10 pairs) and 25k on seed 0 (5); the full table is
    at 0k, the last checkpoint both have on every shared seed; the t statistic is scipy's on the same pairs."""
    from scipy import stats

    mod = _example("coin_vs_itd3")
    rows = []
    for method, seed, steps in [("coin", 0, 0), ("itd3", 0, 0), ("coin", 0, 25000), ("itd3", 0, 25000),
                                ("coin", 1, 0), ("itd3", 1, 0), ("coin", 1, 25000), ("itd3", 2, 0)]:
        for j in range(5):
            success = (10.0 * j + (3.0 if method == "coin" else 0.0) + j * j * (steps > 0) + seed)
            rows.append({"method": method, "train_seed": seed, "test_seed": j, "env_seed": 1000 * seed + j,
                         "checkpoint_env_steps": steps, "success_rate": success, "collision_rate": 50.0 - j,
                         "off_road_rate": float(j), "safety": -float(j), "efficiency": -2.0 * j})
    tests = pd.DataFrame(rows)
    have = {m: tests[tests["method"] == m] for m in mod.METHODS}
    assert mod.seeds_at(have) == {0: [0, 1], 25000: [0]}
    text = mod.paired(tests)
    lines = text.splitlines()
    zero = next(ln for ln in lines if ln.startswith("| 0k (0, 1) |"))
    assert zero.split("|")[2].strip() == "10" and "all paired differences are" not in zero
    assert next(ln for ln in lines if ln.startswith("| 25k (0) |")).split("|")[2].strip() == "5"
    assert "Every metric at 0 env steps" in text and "[0, 1]" in text
    # give COIN's success a spread across test seeds: the 25k row's t is scipy's on the same five pairs
    tests.loc[tests["method"] == "coin", "success_rate"] += tests.loc[tests["method"] == "coin", "test_seed"] * 0.5
    text = mod.paired(tests)
    t_row = next(ln for ln in text.splitlines() if ln.startswith("| 25k (0) |"))
    ref = tests[(tests.method == "coin") & (tests.train_seed == 0) & (tests.checkpoint_env_steps == 25000)]
    base = tests[(tests.method == "itd3") & (tests.train_seed == 0) & (tests.checkpoint_env_steps == 25000)]
    t = stats.ttest_rel(ref.sort_values("test_seed")["success_rate"].to_numpy(),
                        base.sort_values("test_seed")["success_rate"].to_numpy()).statistic
    assert float(t_row.split("|")[7]) == round(t, 2)


def _cpu_samples(pieces: list[tuple[int, list[tuple[float, int]]]]) -> pd.DataFrame:
    """Minute samples (process CPU s, env steps logged) of each piece (pid), pieces one after the other."""
    rows, t = [], 0
    for pid, samples in pieces:
        for cpu_s, steps in samples:
            t += 60
            rows.append({"unix_time": t, "pid": pid, "process_cpu_s": cpu_s, "env_steps_logged": steps, "load_1min": 1.0})
    return pd.DataFrame(rows)


def test_coin_vs_itd3_cpu_hours_add_pieces_count_redone_work_and_skip_a_stale_log_sample():
    """Two pieces: the first is sampled once while the log still holds a dropped piece's 6,000 env steps, then
    runs 0 -> 24,000 steps at 0.18 CPU s a step and is killed; the second resumes from the 20,000 checkpoint
    (at 4,320 s so far) and runs to 40,000 at 0.09 s a step. By hand: 5,000 steps at 900 s = 0.25 h; 10,000 at
    0.5 h; 22,000, reached by both pieces, is kept by the second: 4,320 + 180 s = 1.25 h; 30,000 at
    4,320 + 900 s = 1.45 h; the untrained policy costs 0."""
    mod = _example("coin_vs_itd3")
    cpu = _cpu_samples([(1, [(1.0, 6000), (0.0, 0), (1800.0, 10000), (3600.0, 20000), (4320.0, 24000)]),
                        (2, [(0.0, 20000), (900.0, 30000), (1800.0, 40000)])])
    assert mod.cpu_hours_at(cpu, 0) == 0.0
    assert mod.cpu_hours_at(cpu, 5000) == pytest.approx(0.25)  # below the stale sample's steps
    assert mod.cpu_hours_at(cpu, 10000) == pytest.approx(0.5)
    assert mod.cpu_hours_at(cpu, 22000) == pytest.approx(1.25)
    assert mod.cpu_hours_at(cpu, 30000) == pytest.approx(1.45)
    assert mod.cpu_hours_at(cpu, 41000) == pytest.approx(1.7 + 1000 * 0.09 / 3600)  # 2.5% past: extrapolated
    assert np.isnan(mod.cpu_hours_at(cpu, 60000))  # never reached while sampled


def test_coin_vs_itd3_equal_cpu_meets_the_itd3_policy_kept_with_no_more_cpu():
    """COIN keeps policies at 25k, 50k and 75k after 1.0, 2.0 and 3.0 CPU h on train seeds 0-1; ITD3 keeps 25k, 50k,
    75k after 0.4, 0.8, 1.2 h. At COIN's 25k (1.0 h) the ITD3 policy with the most CPU not above it is its 50k
    (0.8 h); at COIN's 50k (2.0 h) its 75k, its last on both seeds, which ends the table (no row for COIN's 75k). Each row's t is scipy's on the
    same ten pairs."""
    from scipy import stats

    mod = _example("coin_vs_itd3")
    rows = []
    for method, steps in [("coin", 0), ("coin", 25000), ("coin", 50000), ("coin", 75000), ("itd3", 0), ("itd3", 25000),
                          ("itd3", 50000), ("itd3", 75000)]:
        for seed in (0, 1):
            for j in range(5):
                success = steps / 1000 + (j * j if method == "coin" else 3.0 * j) + seed
                rows.append({"method": method, "train_seed": seed, "test_seed": j, "checkpoint_env_steps": steps,
                             "success_rate": float(success)})
    tests = pd.DataFrame(rows)
    rate = {"coin": 25000 / 3600.0, "itd3": 25000 / 1440.0}  # env steps per CPU second
    cpu = {(m, s): _cpu_samples([(10 + s, [(steps / rate[m], steps) for steps in range(0, 75001, 5000)])])
           for m in ("coin", "itd3") for s in (0, 1)}
    text = mod.equal_cpu(tests, cpu)
    body = [ln for ln in text.splitlines() if ln.startswith("| ") and "CPU h" not in ln]
    assert [ln.split("|")[1].strip() for ln in body] == ["25k (1.00, 1.00)", "50k (2.00, 2.00)"]
    assert [ln.split("|")[2].strip() for ln in body] == ["50k (0.80), 50k (0.80)", "75k (1.20), 75k (1.20)"]
    for line, (coin_at, itd3_at) in zip(body, [(25000, 50000), (50000, 75000)]):
        ref = tests[(tests.method == "coin") & (tests.checkpoint_env_steps == coin_at)].sort_values(["train_seed", "test_seed"])
        base = tests[(tests.method == "itd3") & (tests.checkpoint_env_steps == itd3_at)].sort_values(["train_seed", "test_seed"])
        t = stats.ttest_rel(ref["success_rate"].to_numpy(), base["success_rate"].to_numpy()).statistic
        assert line.split("|")[3].strip() == "10" and float(line.split("|")[8]) == round(t, 2)


BURN_THEN_WAIT = """
import sys, time
while time.process_time() < 0.3:
    pass
print(time.process_time(), flush=True)
sys.stdin.read()
"""


def test_cpu_sampler_records_each_running_study_with_its_cpu_time_and_logged_steps(tmp_path):
    """Three stand-in processes whose command lines are study runs (python -c CODE examples/study.py ...): one
    with --out and --ckpt-dir, one with study.py's defaults, one --test-only (not sampled). Each burns 0.3 CPU s
    and reports its own process_time; the sampler's CPU seconds must match it (to /proc's clock tick, plus what
    printing costs), its env steps must be the right train log's last row, and a second sample adds a row."""
    mod = _example("cpu_sampler")
    ckpt_log = tmp_path / "ck" / "itd3" / "train_log.csv"
    default_log = tmp_path / "results" / "study-bottleneck" / "coin" / "ckpt" / "train_log.csv"
    for log, last in [(ckpt_log, 2043), (default_log, 1990)]:
        log.parent.mkdir(parents=True)
        log.write_text(f"episode,env_steps,episode_steps\n0,990,990\n1,{last},1000\n")
    argvs = [["examples/study.py", "--method", "itd3", "--out", "runs/seed0", "--ckpt-dir", "ck"],
             ["examples/study.py", "--method=coin"],
             ["examples/study.py", "--method", "itd3", "--out", "runs/seed0", "--test-only"]]
    procs = [subprocess.Popen([sys.executable, "-c", BURN_THEN_WAIT, *a], cwd=tmp_path, stdin=subprocess.PIPE,
                              stdout=subprocess.PIPE, text=True) for a in argvs]
    try:
        own_cpu = [float(p.stdout.readline()) for p in procs]
        itd3_csv, coin_csv = tmp_path / "runs/seed0/itd3/cpu_time.csv", tmp_path / "results/study-bottleneck/coin/cpu_time.csv"
        assert sorted(mod.sample_once(pids={p.pid for p in procs})) == sorted([itd3_csv, coin_csv])
        for proc, cpu_s, csv_path, steps in [(procs[0], own_cpu[0], itd3_csv, 2043), (procs[1], own_cpu[1], coin_csv, 1990)]:
            rows = pd.read_csv(csv_path)
            assert list(rows.columns) == mod.COLUMNS and len(rows) == 1
            assert rows["pid"][0] == proc.pid and rows["env_steps_logged"][0] == steps
            assert cpu_s - 0.02 <= rows["process_cpu_s"][0] <= cpu_s + 0.3
        with open(ckpt_log, "a") as fh:
            fh.write("2,3087,1000\n")
        mod.sample_once(pids={procs[0].pid})
        assert list(pd.read_csv(itd3_csv)["env_steps_logged"]) == [2043, 3087]
    finally:
        for p in procs:
            p.kill()
            p.wait()

