"""The update-schedule figure: mean return per agent per training episode against env steps and against wall time.

    python examples/update_schedule/plot.py    # writes results/update-schedule/learning_curves.png

The last episode of each run was cut by the 20-minute limit (``complete`` = 0): drawn hollow.
"""
from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import pandas as pd  # noqa: E402

HERE = Path(__file__).resolve().parents[2] / "results" / "update-schedule"  # the data this script writes and reads
LABELS = {"per_env_step": "one update per env step", "per_agent": "per-agent loop (one update per live agent per env step)"}


def main() -> None:
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6))
    for run, label in LABELS.items():
        log = pd.read_csv(HERE / run / "train_log.csv")
        full = log["complete"] == 1
        for ax, x, xlabel in ((axes[0], "env_steps", "env steps"), (axes[1], "wall_s", "wall time (s), one core each")):
            line, = ax.plot(log.loc[full, x], log.loc[full, "mean_return"], "o-", ms=3, label=label)
            ax.plot(log.loc[~full, x], log.loc[~full, "mean_return"], "o", mfc="none", color=line.get_color())
            ax.set_xlabel(xlabel)
            ax.set_ylabel("mean return per agent")
    axes[0].set_title("per env step")
    axes[1].set_title("per wall second")
    axes[0].legend(fontsize=7)
    fig.suptitle("ITD3, bottleneck, train seed 0, 20 minutes each (episode ends; hollow = cut by the time limit)",
                 fontsize=9)
    fig.tight_layout()
    fig.savefig(HERE / "learning_curves.png", dpi=120)
    print(f"wrote {HERE / 'learning_curves.png'}")


if __name__ == "__main__":
    main()
