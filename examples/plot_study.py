"""The learning study's figure and table, from whatever methods ``examples/study.py`` has written so far.

    python examples/plot_study.py                          # reads results/study-bottleneck/*/
    python examples/plot_study.py results/study-bottleneck --table results/study-bottleneck/table.md

Writes STUDY/learning_curves.png: success rate and mean return per training episode against env steps
(a moving average, one line per method; a middle panel zooms on the first 150k env steps), the deterministic tests of the kept policies as markers and the
scripted driver's test success as a dashed line. Prints (and with ``--table`` writes) the table of docs/learning-study.md:
test success / collision rate at every kept checkpoint, env steps per second with the load it ran under,
and the untrained and scripted rows; a method or checkpoint without results is "-".
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from matplotlib.figure import Figure
from matplotlib.ticker import FuncFormatter

from coin_sumo.report.figures import DPI, PALETTE, figure_legend, smooth

#: the paper's Table 1 methods in its row order; colours are fixed by this list
TABLE1 = ("ippo", "mfpo", "cppo", "copo", "itd3", "traco", "coin")
SCRIPTED = "scripted"


def display_name(method: str) -> str:
    try:
        from coin_sumo.methods.base import method_info
        from coin_sumo.methods.registry import get_method

        return method_info(get_method(method))["display_name"]
    except Exception:  # noqa: BLE001 - a folder of a method no longer registered keeps its folder name
        return method


def load_study(folder: Path) -> dict[str, dict[str, Any]]:
    """method -> {"summary", "log" (DataFrame or None), "tests" (DataFrame or None)} for every run folder."""
    runs: dict[str, dict[str, Any]] = {}
    for sub in sorted(p for p in folder.iterdir() if p.is_dir() and (p / "summary.json").exists()):
        log = sub / "train_log.csv"
        tests = sub / "test_episodes.csv"
        runs[sub.name] = {"summary": json.loads((sub / "summary.json").read_text()),
                          "log": pd.read_csv(log) if log.exists() else None,
                          "tests": pd.read_csv(tests) if tests.exists() else None}
    return runs


def ordered(runs: dict[str, Any]) -> list[str]:
    return [m for m in TABLE1] + sorted(m for m in runs if m not in TABLE1 and m != SCRIPTED)


def colors(methods: list[str]) -> dict[str, str]:
    return {m: PALETTE[i % len(PALETTE)] for i, m in enumerate(methods)}


#: the zoomed panel's x range: the budgets where COIN and TraCo have been trained, which fill a few
#: percent of an axis that runs to the PPO family's 1M env steps
ZOOM_ENV_STEPS = 150_000


def plot(runs: dict[str, dict[str, Any]], out: Path, window: int) -> None:
    fig = Figure(figsize=(14.0, 3.9))
    ax_s, ax_z, ax_r = fig.subplots(1, 3)
    methods = ordered(runs)
    col = colors(methods)
    for m in methods:
        run = runs.get(m)
        if run is None or run["log"] is None or run["log"].empty:
            continue
        log = run["log"]
        if "complete" in log:  # an episode cut by the budget is not a whole episode's return
            log = log[(log["complete"] == 1) | (log.index < len(log) - 1)]
        x = log["env_steps"].to_numpy(float)
        for ax, key in ((ax_s, "success_rate"), (ax_z, "success_rate"), (ax_r, "mean_return")):
            ax.plot(x, smooth(log[key].to_numpy(float), window), color=col[m], lw=1.5,
                    label=display_name(m) if ax is ax_s else None)
        if run["tests"] is not None:
            t = run["tests"].groupby("checkpoint_env_steps")["success_rate"].mean()
            for ax in (ax_s, ax_z):
                ax.plot(t.index, t.values, ls="none", marker="o", ms=4, color=col[m], mec="black", mew=0.5)
    peaks = [np.nanmax(np.asarray(line.get_ydata(), float)) for line in ax_s.get_lines() if len(line.get_ydata())]
    top = max([5.0] + [float(p) for p in peaks if np.isfinite(p)]) * 1.15  # low rates would vanish on 0-100
    # the zoom's own scale, from what lies inside its x range
    inside = [np.asarray(line.get_ydata(), float)[np.asarray(line.get_xdata(), float) <= ZOOM_ENV_STEPS]
              for line in ax_z.get_lines()]
    top_z = max([5.0] + [float(np.nanmax(v)) for v in inside if v.size and np.isfinite(np.nanmax(v))]) * 1.15
    scripted = runs.get(SCRIPTED)
    if scripted is not None and scripted["tests"] is not None:
        rate = float(scripted["tests"]["success_rate"].mean())
        if rate <= top:
            ax_s.axhline(rate, color="gray", ls="--", lw=1, label="scripted driver")
        else:  # far above the learners: said in words rather than squashing their curves
            ax_s.text(0.02, 0.95, f"scripted driver: {rate:.1f}% (off the scale)", transform=ax_s.transAxes,
                      fontsize=8, va="top", color="gray")
    ax_s.set_ylabel("success rate (%)")
    ax_s.set_ylim(-0.03 * top, top)
    ax_z.set_ylim(-0.03 * top_z, top_z)
    ax_r.set_ylabel("mean return per agent")
    for ax in (ax_s, ax_z, ax_r):
        ax.set_xlabel("env steps")
        ax.xaxis.set_major_formatter(FuncFormatter(lambda x, _pos: f"{x / 1000:g}k" if x else "0"))
        ax.set_xlim(left=0)
        ax.grid(alpha=0.3)
    ax_z.set_xlim(0, ZOOM_ENV_STEPS)
    ax_s.set_title("success rate: training (line), test of the policy (dots)", fontsize=9)
    ax_z.set_title(f"the same, first {ZOOM_ENV_STEPS // 1000}k env steps", fontsize=9)
    ax_r.set_title("mean return per training episode", fontsize=9)
    figure_legend(fig)
    s = next(iter(runs.values()))["summary"]
    agents = s.get("agents") if isinstance(s.get("agents"), int) else "default"
    fig.suptitle(f"{s.get('scenario', '?').capitalize()}, {agents} agents, train seed {s.get('train_seed', '?')}: "
                 f"moving average over {window} training episodes; dots = mean of "
                 f"{len(s.get('test_seeds', []))} deterministic test episodes", fontsize=9)
    fig.subplots_adjust(left=0.06, right=0.99, top=0.86, bottom=0.24, wspace=0.22)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=DPI)


def _cell(tests: pd.DataFrame | None, steps: int) -> str:
    if tests is None:
        return "-"
    t = tests[tests["checkpoint_env_steps"] == steps]
    if t.empty:
        return "-"
    return f"{t['success_rate'].mean():.1f} / {t['collision_rate'].mean():.1f}"


def _rate(summary: dict[str, Any]) -> str:
    rate = summary.get("env_steps_per_s_to_budget")
    if rate is None:
        return "-"
    # the 1-minute load at each piece's start, and the 1-, 5- and 15-minute loads at its end (the last 15 minutes)
    loads = [p["load_avg_start"][0] for p in summary.get("pieces", [])] + \
            [x for p in summary.get("pieces", []) for x in p["load_avg_end"]]
    cpu = summary.get("cpu", "")
    where = f", {cpu.replace('(R)', '').replace(' Processor', '')}" if cpu else ""
    return f"{rate:.0f} (load {min(loads):.0f}-{max(loads):.0f}{where})" if loads else f"{rate:.0f}{where}"


def table(runs: dict[str, dict[str, Any]]) -> str:
    """The study table (docs/learning-study.md): test success / collision rate (%) per checkpoint, mean of the test episodes.

    The columns are the runs' milestones (study.py's ``--every`` up to ``--env-steps``: 10k..50k)."""
    milestones = sorted({int(k) for r in runs.values() for k in r["summary"].get("milestones", [])}) or \
        [10_000, 20_000, 30_000, 40_000, 50_000]
    head = ["method", "untrained (0)", *[f"{m // 1000}k" if m % 1000 == 0 else str(m) for m in milestones], "one hour", "env steps/s (load)"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for m in ordered(runs):
        run = runs.get(m)
        if run is None:
            lines.append("| " + " | ".join([display_name(m)] + ["-"] * (len(head) - 1)) + " |")
            continue
        s, tests = run["summary"], run["tests"]
        hour = s.get("minutes")
        hour_cell = "-" if not hour else f"{_cell(tests, int(hour['env_steps']))} ({int(hour['env_steps']):,} steps)"
        lines.append("| " + " | ".join([display_name(m), _cell(tests, 0), *[_cell(tests, k) for k in milestones],
                                        hour_cell, _rate(s)]) + " |")
    sc = runs.get(SCRIPTED)
    cells = [_cell(sc["tests"] if sc else None, 0)] + ["-"] * (len(head) - 2)
    lines.append("| " + " | ".join(["scripted driver (no learning)", *cells]) + " |")
    return "\n".join(lines)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("study", nargs="?", default="results/study-bottleneck", help="the study folder")
    p.add_argument("--png", default=None, help="figure path (default STUDY/learning_curves.png)")
    p.add_argument("--table", default=None, help="also write the markdown table here")
    p.add_argument("--window", type=int, default=5, help="moving-average window in training episodes")
    args = p.parse_args()
    folder = Path(args.study)
    if not folder.is_dir():
        sys.exit(f"plot_study: {folder} is not a folder")
    runs = load_study(folder)
    if not runs:
        sys.exit(f"plot_study: no run folders with summary.json under {folder}")
    png = Path(args.png) if args.png else folder / "learning_curves.png"
    plot(runs, png, max(1, args.window))
    md = table(runs)
    if args.table:
        Path(args.table).write_text(md + "\n")
    print(md)
    print(f"wrote {png}", file=sys.stderr)


if __name__ == "__main__":
    main()
