"""`coin-bench run --dry-run`'s cost estimate (coin_sumo/bench/cost.py): per-method and total lines whose
numbers follow, by hand, from a constructed calibration file; the precision and widths the run will use
pick the rates; a corrupt calibration file is one clear line."""
from __future__ import annotations

import json
import os
import re

import pytest

from coin_sumo.bench import cost
from coin_sumo.cli import main

#: constructed rates (env steps per second) on the bottleneck; 36,000 env steps per job below
RATES = [("itd3", "fp32", None, 10.0), ("itd3", "bf16", None, 20.0), ("coin", "fp32", "narrow", 4.0),
         ("coin", "bf16", "narrow", 8.0), ("coin", "fp32", "paper", 1.0), ("ippo", "fp32", None, 20.0)]


def write_cal(path, rates=RATES, **extra):
    path.write_text(json.dumps({"format": cost.FORMAT, "cpu": "Test CPU 9000", "torch_threads": 1,
                                "measured": "2026-01-01 00:00", **extra,
                                "rates": [{"method": m, "scenario": "bottleneck", "precision": p, "widths": w,
                                           "env_steps_per_s": r} for m, p, w, r in rates]}))
    return path


def dry_run(capsys, cal, *extra: str) -> tuple[int, str, str]:
    code = main(["run", "--profile", "smoke", "--methods", "itd3,coin,ippo", "--scenarios", "bottleneck",
                 "--set", "protocol.train_env_steps=36000", "--dry-run", "--calibration", str(cal), *extra])
    out = capsys.readouterr()
    return code, out.out, out.err


def method_line(out: str, name: str) -> str:
    return next(ln for ln in out.splitlines() if ln.split()[:1] == [name])


def test_dry_run_prints_per_method_and_total_cost_from_the_calibration(tmp_path, capsys):
    """Smoke profile (2 train seeds, COIN at the narrow widths, fp32): itd3 2 x 36,000 / 10 s = 2 CPU hours,
    coin 2 x 36,000 / 4 s = 5, ippo 2 x 36,000 / 20 s = 1: 8 in all. Two local workers take the jobs in plan
    order (itd3 1 h + 1 h side by side, then coin 2.5 h each, then ippo 0.5 h each): 4 h."""
    code, out, err = dry_run(capsys, write_cal(tmp_path / "cal.json"), "--workers", "2")
    assert code == 0, err
    assert "from " + str(tmp_path / "cal.json") + ": Test CPU 9000" in out
    assert "2 jobs, 72,000 env steps (fp32): 2.00 CPU hours" in method_line(out, "itd3")
    assert "2 jobs, 72,000 env steps (fp32, narrow widths): 5.00 CPU hours" in method_line(out, "coin")
    assert "(fp32): 1.00 CPU hours" in method_line(out, "ippo")
    total = method_line(out, "total:").strip()
    wall = 4.0 if (os.cpu_count() or 1) >= 2 else 8.0
    assert total.startswith(f"total: 8.00 CPU hours (8.0 h of one core); wall time about {wall:.1f} h (local "
                            "executor, 2 workers")
    assert "longest single job: 2.5 h" in out  # a COIN job: 36,000 / 4 s
    # the test episodes are counted, not estimated: 2 test seeds + 2 sweep counts x 1 seed, 100 steps each
    assert re.search(r"not included: 2,400 env steps of test episodes", out)


def test_dry_run_uses_the_precision_and_widths_the_run_will_use_and_the_ray_assumption(tmp_path, capsys):
    """bf16 for the methods that have the setting (itd3 1 h, coin 2.5 h), fp32 for ippo (1 h); on 64 Ray
    workers every job runs at once: the wall time is the longest job, 1.25 h. COIN at the paper widths has
    no bf16 rate here: named and left out of the totals (itd3 1 h + ippo 1 h)."""
    cal = write_cal(tmp_path / "cal.json")
    code, out, err = dry_run(capsys, cal, "--set", "method_config.precision=bf16", "--executor", "ray",
                             "--workers", "64")
    assert code == 0, err
    assert "(bf16): 1.00 CPU hours" in method_line(out, "itd3")
    assert "(bf16, narrow widths): 2.50 CPU hours" in method_line(out, "coin")
    assert "(fp32): 1.00 CPU hours" in method_line(out, "ippo")
    total = method_line(out, "total:").strip()
    assert total.startswith("total: 4.50 CPU hours (4.5 h of one core); wall time about 1.2 h (ray executor, 64 "
                            "workers, assumed one core")
    code, out, err = dry_run(capsys, cal, "--set", "method_config.precision=bf16", "--set",
                             "method_config.widths=paper")
    assert code == 0, err
    assert "not estimated (no calibrated rate): coin on bottleneck (bf16, paper widths)" in method_line(out, "coin")
    assert "total: 2.00 CPU hours" in out and "(excluding the settings not estimated)" in out


@pytest.mark.parametrize("content, says", [
    ("{not json", "is not valid JSON"),
    (json.dumps({"format": "something else", "rates": []}), "is not a coin-bench calibration"),
    (json.dumps({"format": cost.FORMAT, "rates": [{"method": "itd3", "scenario": "bottleneck",
                                                   "precision": "fp32", "env_steps_per_s": -1}]}), "rate 0 is not"),
])
def test_a_corrupt_calibration_file_is_one_clear_line(tmp_path, capsys, content, says):
    bad = tmp_path / "cal.json"
    bad.write_text(content)
    code, out, err = dry_run(capsys, bad)
    assert code != 0 and "Traceback" not in err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and str(bad) in lines[0] and says in lines[0], err


def test_a_missing_calibration_file_is_one_clear_line(tmp_path, capsys):
    code, out, err = dry_run(capsys, tmp_path / "nope.json")
    assert code != 0 and len(err.strip().splitlines()) == 1 and "cannot read it" in err


def test_makespan_takes_jobs_in_order_on_the_next_free_worker():
    """Hand-checked: [3, 1, 1, 1] on 2 workers: 3 | 1+1+1 -> 3; [1, 1, 3] on 2 -> 1+3 = 4; on 1 worker the sum."""
    assert cost.makespan([3, 1, 1, 1], 2) == 3
    assert cost.makespan([1, 1, 3], 2) == 4
    assert cost.makespan([1, 1, 3], 1) == 5


def test_perf_writes_a_calibration_that_the_dry_run_reads(tmp_path, capsys):
    """`coin-bench perf --only methods` (one PPO method on the straight road, so it stays short) writes a
    calibration with the CPU it ran on and one rate per scenario; a dry run estimating from it prints that
    CPU and a cost that follows from the written rate."""
    cal_path = tmp_path / "cal.json"
    assert main(["perf", "--only", "methods", "--methods", "ippo", "--scenarios", "straight",
                 "--calibration", str(cal_path)]) == 0
    out = capsys.readouterr().out
    cal = json.loads(cal_path.read_text())
    assert cal["format"] == cost.FORMAT and cal["cpu"] == cost.cpu_model() and cal["torch_threads"] == 1
    assert f"to {cal_path}" in out and cal["cpu"] in out
    (row,) = cal["rates"]
    assert (row["method"], row["scenario"], row["precision"], row["widths"]) == ("ippo", "straight", "fp32", None)
    code = main(["run", "--profile", "smoke", "--methods", "ippo", "--scenarios", "straight", "--train-seeds", "0",
                 "--set", "protocol.train_env_steps=7200", "--dry-run", "--calibration", str(cal_path)])
    res = capsys.readouterr()
    out = res.out
    assert code == 0 and cal["cpu"] in out, res.err
    assert f"{7200 / row['env_steps_per_s'] / 3600:,.2f} CPU hours" in method_line(out, "ippo")


def test_per_agent_updates_are_costed_from_the_calibrated_update_time(tmp_path, capsys):
    """Algorithm 1's schedule on the bottleneck (20 agents): 19 critic steps per env step beyond the one the rates
    include. itd3: 36,000 x (1/10 s + 19 x 0.050 s) = 37,800 s = 10.5 h a job, 21 CPU hours for 2; coin (narrow):
    36,000 x (1/4 + 19 x 0.200) = 145,800 s = 40.5 h a job, 81; ippo (no schedule) stays 1. Total 103."""
    cal = write_cal(tmp_path / "cal.json", updates=[
        {"method": "itd3", "precision": "fp32", "widths": None, "update_cpu_ms": 50.0},
        {"method": "coin", "precision": "fp32", "widths": "narrow", "update_cpu_ms": 200.0}], updates_cpu="Test CPU 9000")
    code, out, err = dry_run(capsys, cal, "--set", 'method_config.update_schedule="per_agent"')
    assert code == 0, err
    assert "(fp32, up to 20 critic steps per env step): 21.00 CPU hours" in method_line(out, "itd3")
    assert "(fp32, narrow widths, up to 20 critic steps per env step): 81.00 CPU hours" in method_line(out, "coin")
    assert "(fp32): 1.00 CPU hours" in method_line(out, "ippo")
    assert method_line(out, "total:").strip().startswith("total: 103.00 CPU hours (4.3 days of one core)")
    assert "longest single job: 40.5 h" in out
    # two gradient steps per env step (per_env_step): one extra step each; itd3 36,000 x (0.1 + 0.05) = 1.5 h a job
    code, out, err = dry_run(capsys, cal, "--set", "method_config.gradient_steps=2")
    assert code == 0, err
    assert "up to 2 critic steps per env step): 3.00 CPU hours" in method_line(out, "itd3")


def test_per_agent_updates_without_a_calibrated_update_time_are_named_not_guessed(tmp_path, capsys):
    code, out, err = dry_run(capsys, write_cal(tmp_path / "cal.json"), "--set",
                             'method_config.update_schedule="per_agent"')
    assert code == 0, err
    assert "not estimated (no calibrated rate): itd3 on bottleneck (fp32, no update cost calibrated)" in out
    assert "(fp32): 1.00 CPU hours" in method_line(out, "ippo")


def test_the_paper_profile_follows_algorithm_1_and_quick_keeps_the_cheap_schedule():
    """The paper profile's promise is the paper's protocol: Algorithm 1 updates once per agent transition; the
    quick profile is the named cheaper schedule; the paper profile keeps the replay in its checkpoints."""
    from coin_sumo.bench.config import load_profile

    paper, quick = load_profile("paper")["method_config"], load_profile("quick")["method_config"]
    assert paper["update_schedule"] == "per_agent" and paper["checkpoint_replay"] is True
    assert quick["update_schedule"] == "per_env_step"


@pytest.mark.parametrize("hours,text", [(0.25, "15 min"), (3.21, "3.2 h"), (47.9, "47.9 h"), (72.0, "3.0 days"),
                                        (24 * 800, "2.2 years")])
def test_durations_are_printed_in_the_unit_a_person_plans_in(hours, text):
    assert cost.human_hours(hours) == text


def test_a_full_replay_checkpoint_weighs_what_the_dry_run_says(tmp_path):
    """An itd3 of 3,000 transitions keeping its replay in its checkpoints: its replay filled past capacity with
    synthetic frames and a real checkpoint written; the file's size is the footprint's state + replay (within
    3 %: torch's file headers), and the replay's part is the buffer's own arrays at full capacity."""
    from coin_sumo.bench.perf.frames import BENCH_FRAMES, synthetic_frames
    from coin_sumo.methods.registry import get_method, make_method
    from coin_sumo.train import save_checkpoint

    conf = {"buffer_size": 3000, "checkpoint_replay": True}
    fp = cost.method_footprint(get_method("itd3"), conf)
    m = make_method("itd3", device="cpu", seed=0, **conf)
    for f in synthetic_frames(400, 20, 0, **BENCH_FRAMES):
        m.observe(f)
    assert m.replay.high == m.replay.capacity  # full: every row is in the checkpoint
    save_checkpoint(tmp_path / "c.pt", m, "bottleneck", 400, 1)
    assert fp["checkpoint_replay"] and fp["replay"] == m.replay.nbytes()
    size = os.path.getsize(tmp_path / "c.pt")
    assert abs(size - (fp["state"] + fp["replay"])) < 0.03 * size
    assert not cost.method_footprint(get_method("itd3"), {"buffer_size": 3000})["checkpoint_replay"]


def test_dry_run_for_a_cluster_sizes_memory_disk_and_storage(tmp_path, capsys):
    """The per-job memory and disk, the store, and on Ray the checkpoint storage's peak: the running jobs'
    checkpoints (4 workers of 6 jobs: the 4 largest); a CPU calibration says no GPU was measured."""
    cal = write_cal(tmp_path / "cal.json")
    extra = ["--set", "method_config.buffer_size=3000", "--set", "method_config.checkpoint_replay=true"]
    code, out, err = dry_run(capsys, cal, *extra, "--executor", "ray", "--workers", "4")
    assert code == 0, err
    assert re.search(r"per job \(the largest\): memory about [\d.]+ MB .*disk about [\d.]+ MB", out)
    assert re.search(r"store: about [\d.]+ MB on the driver's disk; 4 jobs at once need about [\d.]+ (MB|GB) of "
                     r"memory on the nodes", out)
    line = method_line(out, "checkpoint")
    assert "checkpoint storage (--storage)" in line and "coin, itd3 keep the replay in theirs" in line
    assert "GPU: no GPU measured" in out
    code, out, err = dry_run(capsys, cal, *extra, "--workers", "2")
    assert code == 0 and "checkpoint storage" not in out and "store: about" in out


def test_sizes_in_human_units():
    assert [cost.human_bytes(n) for n in (512, 3 * 2**10, 3 * 2**20, 1.5 * 2**30, 2.3 * 2**40)] == \
        ["512 B", "3 kB", "3.0 MB", "1.5 GB", "2.3 TB"]
