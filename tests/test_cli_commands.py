"""The `coin-bench` commands the README and docs/ quote, run as commands: perf, networks build, list and train --plugin.

(`coin-bench run` and `report` are in test_run.py and test_report.py.)
"""
from __future__ import annotations

import csv
import filecmp
import json
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from coin_sumo.sim import netgen

ROOT = Path(__file__).resolve().parents[1]
TEMPLATE = ROOT / "examples" / "plugin_template.py"


def cli(*args: str, timeout: int = 600) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "coin_sumo.cli", *args], capture_output=True, text=True,
                          timeout=timeout, cwd=ROOT)


def test_perf_env_prints_the_table_and_writes_consistent_json(tmp_path):
    """`coin-bench perf --only env`: one row per scenario, printed and in the JSON, with figures whose units
    agree (ms per step = 1000 x live agents / agent-steps per second; env/raw = env ms / raw ms)."""
    out = tmp_path / "perf.json"
    res = cli("perf", "--only", "env", "--scenarios", "bottleneck", "--steps", "60", "--json", str(out))
    assert res.returncode == 0, res.stderr
    assert "beside raw libsumo doing the same moves" in res.stdout and f"wrote {out}" in res.stdout
    data = json.loads(out.read_text())
    assert set(data) == {"env"} and len(data["env"]) == 1
    r = data["env"][0]
    assert (r["scenario"], r["agents"], r["env_steps"]) == ("bottleneck", 20, 60)
    assert 0 < r["mean_live_agents"] <= 20
    assert r["env_ms_per_step"] == pytest.approx(1e3 * r["mean_live_agents"] / r["random_agent_steps_per_s"])
    assert r["env_over_raw_libsumo"] == pytest.approx(r["env_ms_per_step"] / r["raw_libsumo_ms_per_step"])
    row = next(ln for ln in res.stdout.splitlines() if ln.startswith("bottleneck"))
    assert row.split()[:3] == ["bottleneck", "20", f"{r['mean_live_agents']:.1f}"]
    assert row.split()[-1] == f"{r['env_over_raw_libsumo']:.2f}"


def test_perf_refuses_an_unknown_part():
    res = cli("perf", "--only", "gpu")
    assert res.returncode != 0 and "--only takes env, methods and/or options, not gpu" in res.stderr
    assert "Traceback" not in res.stderr and len(res.stderr.strip().splitlines()) == 1


def test_networks_build_rebuilds_every_network_as_committed(tmp_path):
    res = cli("networks", "build", "--out", str(tmp_path))
    assert res.returncode == 0, res.stderr
    built = sorted(ln.split(" ", 1)[1] for ln in res.stdout.splitlines() if ln.startswith("built "))
    names = ["bottleneck", "intersection", "roundabout", "straight"]
    assert built == sorted(str(tmp_path / s / f"{s}.net.xml") for s in names)
    for s in names:
        assert filecmp.cmp(tmp_path / s / f"{s}.net.xml", netgen.networks_dir() / s / f"{s}.net.xml", shallow=False), s


def test_list_shows_the_builtins_and_a_plugin_only_when_given():
    plain = cli("list")
    assert plain.returncode == 0, plain.stderr
    marked = {ln.split()[1]: True for ln in plain.stdout.splitlines() if ln.startswith("* ")}
    names = {ln.split()[0] for ln in plain.stdout.splitlines() if ln.startswith("  ")} | set(marked)
    for name in ("coin", "ippo", "itd3", "cppo", "mfpo", "copo", "traco", "coin-no-gat"):
        assert name in names, name
    # the seven methods of the paper's Table 1 are marked, an ablation is not
    assert set(marked) == {"coin", "ippo", "itd3", "cppo", "mfpo", "copo", "traco"}
    assert "my-ddpg" not in plain.stdout
    res = cli("list", "--plugin", str(TEMPLATE))
    assert res.returncode == 0, res.stderr
    line = next(ln for ln in res.stdout.splitlines() if ln.lstrip("* ").split()[:1] == ["my-ddpg"])
    assert "example plugin: independent DDPG with parameter sharing" in line


def test_train_with_a_plugin_trains_checkpoints_and_tests(tmp_path):
    out = tmp_path / "my-ddpg"
    res = cli("train", "--plugin", str(TEMPLATE), "--method", "my-ddpg", "--scenario", "straight", "--steps", "60",
              "--seed", "2", "--out", str(out), "--device", "cpu", "--set", "learning_starts=20",
              "--set", "batch_size=16", "--env", "horizon=1", "--env", "max_agent_steps=20", "--test-seeds", "5,6")
    assert res.returncode == 0, res.stderr
    summary = json.loads(next(ln for ln in res.stdout.splitlines() if ln.startswith("{")))
    assert summary["env_steps"] == 60 and summary["updates"] == 60 - 20 + 1  # one per step from 20 stored on
    ckpt = torch.load(out / "checkpoint.pt", weights_only=True)
    assert ckpt["method"] == "my-ddpg" and ckpt["scenario"] == "straight" and ckpt["env_steps"] == 60
    assert ckpt["config"]["batch_size"] == 16
    with open(out / "train_log.csv") as fh:
        log = list(csv.DictReader(fh))
    assert [int(r["episode"]) for r in log] == list(range(len(log))) and int(log[-1]["env_steps"]) == 60
    with open(out / "test_episodes.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert [r["seed"] for r in rows] == ["5", "6"] and all(r["method"] == "my-ddpg" for r in rows)


def test_train_with_a_preset_starts_from_its_settings_and_the_flags_override_them(tmp_path, capsys):
    """`coin-bench train --preset straight`: the scenario, the env and the config come from the preset (its
    values written out here by hand) unless a flag gives them; a flag wins over the preset field by field.
    In-process (``main``), so the interpreter and torch start once."""
    from coin_sumo.cli import main

    out = tmp_path / "itd3"
    assert main(["train", "--preset", "straight", "--method", "itd3", "--steps", "30", "--out", str(out),
                 "--device", "cpu", "--set", "hidden=16", "--env", "max_agent_steps=10"]) == 0
    assert "preset straight: --scenario straight --steps 30" in capsys.readouterr().out
    ckpt = torch.load(out / "checkpoint.pt", weights_only=True)
    assert ckpt["scenario"] == "straight" and ckpt["env_steps"] == 30
    cfg = ckpt["config"]
    assert cfg["hidden"] == 16  # --set wins
    assert (cfg["gradient_steps"], cfg["gamma"], cfg["actor_lr"], cfg["critic_lr"], cfg["obs_norm"]) == (4, 0.95, 1e-4, 3e-4, True)
    assert (cfg["actor_init_scale"], cfg["actor_preact_l2"], cfg["exploration_noise_rho"]) == (3e-3, 0.01, 0.9)
    with open(out / "train_log.csv") as fh:
        log = list(csv.DictReader(fh))
    # --env max_agent_steps=10 wins over the preset's 100; the preset's horizon=1 keeps one car per episode
    assert [int(r["env_steps"]) for r in log] == [10, 20, 30]
    assert all(int(r["agents"]) == 1 for r in log)
    for argv, message in ((["--preset", "straigth"], "unknown preset 'straigth' (did you mean straight?)"),
                          ([], "--scenario is required")):
        assert main(["train", *argv, "--method", "itd3", "--out", str(tmp_path / "x")]) == 2
        err = capsys.readouterr().err
        assert message in err and len(err.strip().splitlines()) == 1, err
        assert not (tmp_path / "x").exists()


def test_train_with_an_unregistered_method_is_one_clear_line(tmp_path):
    res = cli("train", "--method", "my-ddpg", "--scenario", "straight", "--steps", "10", "--out", str(tmp_path / "x"))
    assert res.returncode != 0 and "my-ddpg" in res.stderr
    assert "Traceback" not in res.stderr and len(res.stderr.strip().splitlines()) == 1


def test_perf_options_prints_both_options_beside_the_mirror_and_writes_json(tmp_path):
    """`coin-bench perf --only options`: SSM off/on and background 0/10 rows per scenario, with raw libsumo's
    mirror, their ratios consistent with their own figures."""
    out = tmp_path / "perf.json"
    res = cli("perf", "--only", "options", "--scenarios", "bottleneck", "--steps", "40", "--json", str(out), timeout=600)
    assert res.returncode == 0, res.stderr
    assert "SSM device" in res.stdout and "Mixed traffic" in res.stdout
    data = json.loads(out.read_text())["options"]
    (ssm,), (mixed,) = data["ssm"], data["mixed"]
    assert ssm["scenario"] == mixed["scenario"] == "bottleneck"
    assert ssm["ssm_on_over_off"] == pytest.approx(ssm["env_ms_per_step_ssm_on"] / ssm["env_ms_per_step_ssm_off"])
    assert ssm["raw_libsumo_ms_per_step"] > 0 and mixed["raw_libsumo_mirror_ms_per_step"] > 0
    assert mixed["background"] == 10 and mixed["n_over_0"] == pytest.approx(mixed["env_ms_per_step_n"] / mixed["env_ms_per_step_0"])
    assert mixed["extra_ms_per_step"] == pytest.approx(mixed["env_ms_per_step_n"] - mixed["env_ms_per_step_0"])
