"""Plot learning runs of ``examples/learning_run.py`` side by side: success rate and mean return per
training episode against env steps.

    python examples/plot_learning_runs.py results/learning-bottleneck/itd3 results/learning-bottleneck/coin \
        --out results/learning-bottleneck/learning_curves.png
"""
from __future__ import annotations

import argparse
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import pandas as pd  # noqa: E402


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("runs", nargs="+", help="run folders holding train_log.csv")
    p.add_argument("--out", required=True, help="PNG to write")
    p.add_argument("--window", type=int, default=5, help="moving-average window in episodes")
    args = p.parse_args()
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6))
    for run in args.runs:
        log = pd.read_csv(Path(run, "train_log.csv"))
        label = Path(run).name
        for ax, col, title in ((axes[0], "success_rate", "success rate per episode (%)"),
                               (axes[1], "mean_return", "mean return per agent")):
            line, = ax.plot(log["env_steps"], log[col], alpha=0.3)
            ax.plot(log["env_steps"], log[col].rolling(args.window, min_periods=1).mean(), color=line.get_color(),
                    label=f"{label} ({args.window}-episode mean)")
            ax.set_xlabel("env steps")
            ax.set_title(title)
    axes[0].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(args.out, dpi=120)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
