"""One learning run of the precision comparison: train METHOD on the bottleneck for MINUTES of wall time.

    taskset -c 0 python examples/precision_bottleneck/run_one.py --method itd3 --precision fp32 --minutes 20 \
        --out results/precision-bottleneck/itd3-fp32

The paper's defaults otherwise (one update per env step, batch 256, 5,000 warm-up transitions), one
thread, train seed 0; ``--set KEY=VALUE`` overrides a config field (COIN ran with ``widths=narrow``).
Writes OUT/train_log.csv (one row per training episode) and OUT/summary.json.
"""
from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

from coin_sumo.methods.registry import make_method
from coin_sumo.threads import set_threads
from coin_sumo.train import train


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--method", required=True)
    p.add_argument("--precision", required=True, choices=["fp32", "bf16"])
    p.add_argument("--minutes", type=float, default=20.0)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    p.add_argument("--out", required=True)
    args = p.parse_args()
    set_threads(1)
    over = dict(kv.split("=", 1) for kv in args.set)
    method = make_method(args.method, device="cpu", seed=args.seed, precision=args.precision, **over)
    t0 = time.time()
    res = train(method, "bottleneck", 10**9, args.seed, args.out, checkpoint_every=10**9,
                max_wall_s=args.minutes * 60)
    summary = {"method": args.method, "precision": method.precision, "config_overrides": over,
               "env_steps": res["env_steps"], "episodes": res["episodes"], "updates": res["updates"],
               "wall_s": round(time.time() - t0, 1), "load_average_at_end": os.getloadavg()}
    Path(args.out, "summary.json").write_text(json.dumps(summary, indent=1))
    print(json.dumps(summary))


if __name__ == "__main__":
    main()
