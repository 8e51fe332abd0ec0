"""The example scripts the README quotes run as documented (short budgets)."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pandas as pd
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
