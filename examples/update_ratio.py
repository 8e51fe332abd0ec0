"""What the TD3 family's update ratio does to learning: ITD3 and COIN on the straight road at several ratios.

The ratio is critic gradient steps per agent transition. Algorithm 1 of the COIN paper takes one per
agent transition (``update_schedule = "per_agent"``); one update per env step (``"per_env_step"``, the
quick profile's) takes 1/N at N agents. The straight road has one agent, so every ratio is set with
``update_every`` (env steps between update calls) and ``gradient_steps`` (steps per call):

    ratio 1/4: update_every = 4   (one update per env step at 4 agents)
    ratio 1/2: update_every = 2
    ratio 1:   Algorithm 1's (per agent transition)
    ratio 2, 4: the learning tests' settings (COIN 2, ITD3 4 gradient steps per env step)

Each run is one seed of the learning test's task (the "straight" preset, coin_sumo/methods/presets.py: 5,000 env
steps, its settings apart from the ratio), tested on the same six test episodes. Per run the CPU seconds
of the process are recorded (``time.process_time``: hardly changed by other load on a shared machine).

    taskset -c 1 python examples/update_ratio.py --methods itd3,coin --seeds 0,1,2,3
    python examples/update_ratio.py --plot    # update_ratio.png, table.md, and the table in docs/update-schedule.md

Rows already in results/update-ratio/runs.csv are skipped, so a killed run goes on with the same command.
"""
from __future__ import annotations

import argparse
import csv
import os
import sys
import tempfile
from fractions import Fraction
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "results" / "update-ratio"
DOC = ROOT / "docs" / "update-schedule.md"
#: ratio label -> (update_every, gradient_steps)
RATIOS: dict[str, tuple[int, int]] = {"1/4": (4, 1), "1/2": (2, 1), "1": (1, 1), "2": (1, 2), "4": (1, 4)}
DEFAULT_RATIOS = {"itd3": ("1/4", "1/2", "1", "4"), "coin": ("1/4", "1/2", "1", "2")}
COLUMNS = ("method", "ratio", "seed", "update_every", "gradient_steps", "env_steps", "critic_steps", "cpu_s",
           "success_before", "success_after", "cpu", "load_start", "load_end")


def learning_settings(method: str) -> tuple[dict[str, Any], int, dict[str, Any]]:
    """The learning test's (config, env steps, env overrides) for ``method``: the "straight" preset."""
    from coin_sumo.methods.presets import get_preset

    p = get_preset("straight", method)
    return dict(p.method_config), p.env_steps, dict(p.env)


def run_one(method: str, ratio: str, seed: int) -> dict[str, Any]:
    import numpy as np

    from coin_sumo.bench.cost import cpu_model
    from coin_sumo.evaluate import evaluate
    from coin_sumo.methods.registry import make_method
    from coin_sumo.threads import set_threads
    from coin_sumo.train import train

    set_threads(1)
    config, steps, env = learning_settings(method)
    every, grad = RATIOS[ratio]
    cfg = {**config, "update_every": every, "gradient_steps": grad, "update_schedule": "per_env_step"}
    eval_seeds = list(range(100, 106))
    load0 = os.getloadavg()[0]
    m = make_method(method, device="cpu", seed=seed, **cfg)
    ev0 = evaluate(m, "straight", eval_seeds, env_overrides=env, record_trajectories=False)
    t0 = time.process_time()
    with tempfile.TemporaryDirectory() as d:
        train(m, "straight", steps, seed=seed, out_dir=Path(d), env_overrides=env, checkpoint_every=10**9)
    cpu_s = time.process_time() - t0
    ev1 = evaluate(m, "straight", eval_seeds, env_overrides=env, record_trajectories=False)

    def success(ev: dict[str, Any]) -> float:
        return round(float(np.mean([r["success_rate"] for r in ev["episodes"]])), 1)

    return {"method": method, "ratio": ratio, "seed": seed, "update_every": every, "gradient_steps": grad,
            "env_steps": steps, "critic_steps": int(m.n_updates), "cpu_s": round(cpu_s, 1),
            "success_before": success(ev0), "success_after": success(ev1), "cpu": cpu_model(),
            "load_start": round(load0, 2), "load_end": round(os.getloadavg()[0], 2)}


def done_keys(path: Path) -> set[tuple[str, str, int]]:
    if not path.exists():
        return set()
    with open(path, newline="") as fh:
        return {(r["method"], r["ratio"], int(r["seed"])) for r in csv.DictReader(fh)}


def append_row(path: Path, row: dict[str, Any]) -> None:
    new = not path.exists()
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "a", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=COLUMNS)
        if new:
            w.writeheader()
        w.writerow(row)
        fh.flush()
        os.fsync(fh.fileno())


def plot(out: Path) -> None:
    """``update_ratio.png`` (success against the ratio and against CPU seconds) and ``table.md``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import pandas as pd

    df = pd.read_csv(out / "runs.csv")
    df["r"] = df["ratio"].map(lambda s: float(Fraction(s)))  # "1/4" -> 0.25
    fig, axes = plt.subplots(1, 2, figsize=(10, 4), dpi=150)
    lines = ["| method | critic steps per agent transition | seeds | test success % per seed | mean | "
             "CPU s per run (mean) | success % per CPU minute |", "|---|---|---|---|---|---|---|"]
    for method, g in df.groupby("method", sort=False):
        agg = g.groupby("r").agg(mean=("success_after", "mean"), cpu=("cpu_s", "mean")).reset_index()
        axes[0].plot(agg["r"], agg["mean"], "o-", label=method)
        axes[0].scatter(g["r"], g["success_after"], s=10, alpha=0.4)
        axes[1].plot(agg["cpu"], agg["mean"], "o-", label=method)
        for r, gr in g.groupby("r"):
            per_seed = " / ".join(f"{v:.0f}" for v in gr.sort_values("seed")["success_after"])
            mean, cpu = gr["success_after"].mean(), gr["cpu_s"].mean()
            lines.append(f"| {method} | {gr['ratio'].iloc[0]} | {len(gr)} | {per_seed} | {mean:.1f} | {cpu:.0f} | "
                         f"{mean / (cpu / 60):.1f} |")
    axes[0].set_xscale("log", base=2)
    axes[0].set_xlabel("critic gradient steps per agent transition (Algorithm 1 = 1)")
    axes[0].set_ylabel("test success after 5,000 env steps (%)")
    axes[1].set_xlabel("CPU seconds per run (process time, 1 thread)")
    axes[1].set_ylabel("test success (%)")
    for ax in axes:
        ax.legend()
        ax.grid(alpha=0.3)
    cpu = df["cpu"].iloc[0]
    fig.suptitle(f"Straight road, 5,000 env steps, one agent: dots are seeds, lines their mean ({cpu})", fontsize=10)
    fig.tight_layout()
    fig.savefig(out / "update_ratio.png")
    loads = f"{df['load_start'].min():.1f}-{df['load_end'].max():.1f}"
    lines += ["", f"CPU: {cpu}; load average during the runs {loads}; "
              f"written by `python examples/update_ratio.py --plot` from runs.csv."]
    (out / "table.md").write_text("\n".join(lines) + "\n")
    write_into_doc(DOC, "\n".join(lines))
    print("\n".join(lines))


def write_into_doc(doc: Path, table: str) -> None:
    """Replace the block between the doc's two table markers with ``table`` (the doc quotes what this wrote)."""
    begin, end = "<!-- update-ratio table: begin -->", "<!-- update-ratio table: end -->"
    text = doc.read_text()
    if begin not in text or end not in text:
        return
    head, rest = text.split(begin, 1)
    doc.write_text(head + begin + "\n" + table + "\n" + end + rest.split(end, 1)[1])


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--methods", default="itd3,coin")
    p.add_argument("--ratios", default=None, help="comma list of " + ", ".join(RATIOS) + " (default per method)")
    p.add_argument("--seeds", default="0,1,2")
    p.add_argument("--out", default=str(OUT))
    p.add_argument("--plot", action="store_true", help="only write the figure and table from runs.csv")
    args = p.parse_args(argv)
    out = Path(args.out)
    if args.plot:
        plot(out)
        return
    runs = out / "runs.csv"
    seeds = [int(s) for s in args.seeds.split(",")]
    for method in args.methods.split(","):
        ratios = args.ratios.split(",") if args.ratios else DEFAULT_RATIOS[method]
        for ratio in ratios:
            if ratio not in RATIOS:
                sys.exit(f"update_ratio: unknown ratio {ratio!r} (one of {', '.join(RATIOS)})")
            for seed in seeds:
                if (method, ratio, seed) in done_keys(runs):
                    continue
                row = run_one(method, ratio, seed)
                append_row(runs, row)
                print(f"{method} ratio {ratio} seed {seed}: {row['success_before']} -> {row['success_after']}% "
                      f"({row['critic_steps']} critic steps, {row['cpu_s']} CPU s)", flush=True)


if __name__ == "__main__":
    main()
