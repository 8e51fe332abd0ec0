"""A wall-clock-bounded learning run: train one method on one scenario for N minutes, then test it.

    python examples/learning_run.py --method itd3 --scenario bottleneck --minutes 60 --out results/learning/itd3

Writes the training log (success rate per training episode) to OUT/train_log.csv, the test episodes
to OUT/test_episodes.csv and a one-line JSON summary to OUT/summary.json. Re-running resumes.
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

from coin_sumo.evaluate import evaluate, write_evaluation
from coin_sumo.methods.registry import make_method
from coin_sumo.threads import set_threads
from coin_sumo.train import read_log, train


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--method", required=True)
    p.add_argument("--scenario", default="bottleneck")
    p.add_argument("--minutes", type=float, default=60.0)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--test-seeds", default="100,101,102")
    p.add_argument("--out", required=True)
    p.add_argument("--threads", type=int, default=1)
    args = p.parse_args()
    set_threads(args.threads)
    method = make_method(args.method, device="cpu", seed=args.seed)
    res = train(method, args.scenario, 10**9, args.seed, args.out, checkpoint_every=20_000,
                max_wall_s=args.minutes * 60)
    seeds = [int(s) for s in args.test_seeds.split(",")]
    ev = evaluate(method, args.scenario, seeds, record_trajectories=False)
    write_evaluation(ev, args.out, train_seed=args.seed)
    log = read_log(args.out)
    summary = {"method": args.method, "scenario": args.scenario, "env_steps": res["env_steps"],
               "episodes": res["episodes"], "updates": res["updates"], "wall_s": round(res["wall_s"], 1),
               "train_success_first": [float(r["success_rate"]) for r in log[:3]],
               "train_success_last": [float(r["success_rate"]) for r in log[-3:]],
               "test_success": [r["success_rate"] for r in ev["episodes"]]}
    Path(args.out, "summary.json").write_text(json.dumps(summary, indent=1))
    print(json.dumps(summary))


if __name__ == "__main__":
    main()
