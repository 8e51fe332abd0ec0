"""The precision comparison's figure and numbers: fp32 against bf16 per method, at equal env steps.

    python examples/precision_bottleneck/plot.py

Reads <method>-<precision>/train_log.csv, cuts both runs of a method at the env steps both reached,
plots success rate and mean return per training episode against env steps (raw and a 5-episode
moving mean) into precision_curves.png, and prints per method: the common env steps, the mean return
and success over the episodes in the last third of them, and the episode-to-episode spread of the
return there (the noise one run shows by itself).
"""
from __future__ import annotations

import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

HERE = Path(__file__).resolve().parents[2] / "results" / "precision-bottleneck"  # the data this script writes and reads
METHODS = ("itd3", "coin")


def main() -> None:
    fig, axes = plt.subplots(2, 2, figsize=(10, 6.4))
    out = {}
    for row, method in enumerate(METHODS):
        logs = {p: pd.read_csv(HERE / f"{method}-{p}" / "train_log.csv") for p in ("fp32", "bf16")
                if (HERE / f"{method}-{p}" / "train_log.csv").exists()}
        logs = {p: log for p, log in logs.items() if len(log)}
        if len(logs) < 2:
            continue
        common = min(int(log["env_steps"].max()) for log in logs.values())
        out[method] = {"common_env_steps": common}
        for p, log in logs.items():
            log = log[log["env_steps"] <= common]
            late = log[log["env_steps"] > 2 * common / 3]
            out[method][p] = {"episodes": len(log), "total_env_steps": int(logs[p]["env_steps"].max()),
                              "late_mean_return": round(float(late["mean_return"].mean()), 2),
                              "late_return_sd": round(float(late["mean_return"].std(ddof=1)), 2),
                              "late_mean_success": round(float(late["success_rate"].mean()), 2),
                              "late_episodes": len(late)}
            for ax, col, title in ((axes[row, 0], "success_rate", "success rate per episode (%)"),
                                   (axes[row, 1], "mean_return", "mean return per agent")):
                line, = ax.plot(log["env_steps"], log[col], alpha=0.3, marker=".")
                ax.plot(log["env_steps"], log[col].rolling(5, min_periods=1).mean(), color=line.get_color(),
                        label=f"{method} {p} (5-episode mean)")
                ax.set_title(f"{method.upper()}: {title}")
                ax.set_xlabel("env steps")
                ax.set_xlim(0, common)
                ax.axvspan(2 * common / 3, common, color="0.9", zorder=0)
        axes[row, 0].legend(fontsize=8)
    fig.suptitle("bf16 against fp32 on the bottleneck, seed 0, equal env steps (shaded: the last third)", fontsize=10)
    fig.tight_layout()
    fig.savefig(HERE / "precision_curves.png", dpi=120)
    clean = json.loads(json.dumps(out).replace("NaN", "null"))  # NaN (one late episode) is not JSON
    (HERE / "comparison.json").write_text(json.dumps(clean, indent=1) + "\n")
    print(json.dumps(out, indent=1))
    for method, r in out.items():
        d = r["bf16"]["late_mean_return"] - r["fp32"]["late_mean_return"]
        se = np.hypot(r["fp32"]["late_return_sd"] / np.sqrt(r["fp32"]["late_episodes"]),
                      r["bf16"]["late_return_sd"] / np.sqrt(r["bf16"]["late_episodes"]))
        print(f"{method}: bf16 - fp32 late mean return {d:+.2f} (within-run standard error of the difference {se:.2f};"
              " nan: one episode per run)")


if __name__ == "__main__":
    main()
