"""Test the kept checkpoints of ``run_schedule.py``: each run's last one, and the faster run's at the env-step
count the slower run reached (the first checkpoint at or after it), 3 deterministic episodes (seeds 100-102).

    python examples/update_schedule/evaluate_at.py

Writes results/update-schedule/tests.csv: one row per (run, checkpoint env steps, test seed).
"""
from __future__ import annotations

import csv
import json
from pathlib import Path

from coin_sumo.evaluate import evaluate
from coin_sumo.methods.registry import make_method
from coin_sumo.threads import set_threads
from coin_sumo.train import load_checkpoint

HERE = Path(__file__).resolve().parents[2] / "results" / "update-schedule"  # the data this script writes and reads
CKPT = Path("/tmp/update-schedule-ckpt")
SEEDS = [100, 101, 102]


def steps_of(p: Path) -> int:
    return int(p.stem[3:])


def main() -> None:
    set_threads(1)
    runs = {s: sorted(CKPT.glob(f"{s}/env*.pt"), key=steps_of) for s in ("per_env_step", "per_agent")}
    reached = {s: json.loads((HERE / s / "summary.json").read_text())["env_steps"] for s in runs}
    slow = min(reached, key=reached.get)
    fast = max(reached, key=reached.get)
    todo = [(slow, runs[slow][-1]), (fast, runs[fast][-1])]
    at = next((p for p in runs[fast] if steps_of(p) >= reached[slow]), runs[fast][-1])
    todo.insert(1, (fast, at))
    rows = []
    for schedule, path in todo:
        m = make_method("itd3", device="cpu", seed=0)
        load_checkpoint(path, m, "bottleneck")
        ev = evaluate(m, "bottleneck", SEEDS, record_trajectories=False)
        for r in ev["episodes"]:
            rows.append({"schedule": schedule, "checkpoint_env_steps": steps_of(path), "test_seed": r["seed"],
                         **{k: r[k] for k in ("success_rate", "collision_rate", "off_road_rate", "safety", "efficiency")}})
        print(schedule, steps_of(path), [round(r["success_rate"], 1) for r in ev["episodes"]], flush=True)
    with open(HERE / "tests.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)


if __name__ == "__main__":
    main()
