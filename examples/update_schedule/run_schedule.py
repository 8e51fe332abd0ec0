"""ITD3 on the bottleneck under one update schedule, for a fixed wall time, keeping a checkpoint per episode.

    taskset -c 0 nice -n 5 python examples/update_schedule/run_schedule.py --schedule per_env_step --minutes 20
    taskset -c 1 nice -n 5 python examples/update_schedule/run_schedule.py --schedule per_agent --minutes 20

Writes OUT/train_log.csv (one row per training episode), OUT/summary.json, and a copy of the checkpoint
at every episode end under CKPT/ (not committed), so that the faster run can be tested at the env-step
count the slower one reached (``evaluate_at.py``).
"""
from __future__ import annotations

import argparse
import json
import shutil
from pathlib import Path

import torch

from coin_sumo.methods.registry import make_method
from coin_sumo.threads import set_threads
from coin_sumo.train import train

HERE = Path(__file__).resolve().parents[2] / "results" / "update-schedule"  # the data this script writes and reads


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--schedule", required=True, choices=["per_env_step", "per_agent"])
    p.add_argument("--minutes", type=float, default=20.0)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--ckpt-dir", default="/tmp/update-schedule-ckpt")
    args = p.parse_args()
    set_threads(1)
    out = HERE / args.schedule
    ckdir = Path(args.ckpt_dir) / args.schedule
    ckdir.mkdir(parents=True, exist_ok=True)
    method = make_method("itd3", device="cpu", seed=args.seed, update_schedule=args.schedule)

    def keep(row: dict) -> None:  # called at an episode end, before that end's checkpoint is written
        ck = out / "checkpoint.pt"
        if ck.exists():
            steps = int(torch.load(ck, weights_only=True)["env_steps"])
            shutil.copy(ck, ckdir / f"env{steps:07d}.pt")

    res = train(method, "bottleneck", 10**9, args.seed, out, checkpoint_every=1, max_wall_s=args.minutes * 60,
                progress=keep, resume=False)
    shutil.copy(out / "checkpoint.pt", ckdir / f"env{res['env_steps']:07d}.pt")
    (out / "checkpoint.pt").unlink()
    summary = {"schedule": args.schedule, "env_steps": res["env_steps"], "episodes": res["episodes"],
               "update_calls": res["updates"], "gradient_steps": method.n_updates, "wall_s": round(res["wall_s"], 1)}
    (out / "summary.json").write_text(json.dumps(summary, indent=1))
    print(json.dumps(summary))


if __name__ == "__main__":
    main()
