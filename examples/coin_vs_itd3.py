"""COIN against ITD3 on the bottleneck, trained long enough to compare: curves, table and paired test.

The runs are ``examples/study.py`` at the learning study's setting (the bottleneck with 20 agents, the
paper profile's 1000-step train and test env, test seeds 0-4 on the job's paired env seeds), one update
per env step (the quick profile's schedule), COIN at the narrow widths, 150,000 env steps, the policy
kept and tested every 25,000, each run pinned to one core, in pieces that resume with the replay:

    taskset -c 0 python examples/study.py --method coin --seed 0 --env-steps 150000 --every 25000 \\
        --set checkpoint_replay=true --set update_schedule='"per_env_step"' --set widths='"narrow"' \\
        --checkpoint-every 10000 --out results/coin-vs-itd3/seed0
    (the same for --method itd3 without widths, and for --seed 1; examples/cpu_sampler.py running beside them)
    python examples/coin_vs_itd3.py        # results/coin-vs-itd3/curves.png, table.md, docs/coin-vs-itd3.md's table

Reads results/coin-vs-itd3/seed*/{coin,itd3}/ (test_episodes.csv, train_log.csv, summary.json, and
cpu_time.csv, the process CPU time that examples/cpu_sampler.py samples once a minute beside each run). Writes:

- ``curves.png``: test success (mean over test seeds, one line per train seed, the mean of the seeds bold)
  against env steps, and against the training process's CPU hours;
- ``table.md``: test success / collision / off-road (%) per method, train seed and kept policy;
- the paired comparison (the benchmark's paired t-test, ``coin_sumo.stats.paired_ttest``, on episodes paired
  by (train seed, test seed), i.e. the same scenario instance, with the number of pairs it rests on): test
  success at every checkpoint both methods have on some shared train seed, and every metric at the last
  checkpoint both have on every shared train seed.
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import pandas as pd

ROOT = Path(__file__).resolve().parents[1]
STUDY = ROOT / "results" / "coin-vs-itd3"
DOC = ROOT / "docs" / "coin-vs-itd3.md"
METHODS = ("itd3", "coin")
COLOURS = {"itd3": "#1f77b4", "coin": "#d62728", "traco": "#2ca02c"}
DISPLAY = {"itd3": "ITD3", "coin": "COIN", "traco": "TraCo"}
BEGIN, END = "<!-- coin-vs-itd3 table: begin -->", "<!-- coin-vs-itd3 table: end -->"


def load(study: Path) -> tuple[pd.DataFrame, dict[tuple[str, int], pd.DataFrame], dict[tuple[str, int], dict]]:
    """(test episodes of every run, each run's CPU-time samples, each run's summary)."""
    tests, cpu, summaries = [], {}, {}
    for run in sorted(study.glob("seed*/*/")):
        method, seed = run.name, int(run.parent.name.removeprefix("seed"))
        if (run / "test_episodes.csv").exists():
            df = pd.read_csv(run / "test_episodes.csv")
            df["method"], df["train_seed"] = method, seed
            tests.append(df)
        if (run / "cpu_time.csv").exists():
            cpu[(method, seed)] = pd.read_csv(run / "cpu_time.csv")
        if (run / "summary.json").exists():
            summaries[(method, seed)] = json.loads((run / "summary.json").read_text())
    return (pd.concat(tests, ignore_index=True) if tests else pd.DataFrame()), cpu, summaries


def pieces(samples: pd.DataFrame) -> list[pd.DataFrame]:
    """A run's CPU samples split into its pieces (one process each), in the order they ran."""
    return [g for _, g in samples.sort_values("unix_time").groupby("pid", sort=False)]


def fresh(steps_logged: np.ndarray) -> np.ndarray:
    """Which samples of one piece to trust: a piece that starts afresh may be sampled once before it rewrites
    the log of a piece that ended before its first checkpoint, so keep only samples no later one goes below."""
    return steps_logged <= np.minimum.accumulate(steps_logged[::-1])[::-1]


def cpu_hours_at(samples: pd.DataFrame | None, env_steps: int) -> float:
    """The run's process CPU hours when it kept the policy of ``env_steps``: pieces (one process each) add up in
    time order, so the work a killed piece did past its last checkpoint, redone by the next, is counted; the
    policy kept is the one of the last time the log rose past ``env_steps`` (a redone stretch keeps its policy
    anew), interpolated between minute samples; a checkpoint up to 5% past the last sample is extrapolated at
    the last ten minutes' rate."""
    if env_steps <= 0:  # the untrained policy: kept before the first update
        return 0.0
    if samples is None or samples.empty:
        return float("nan")
    total, parts = 0.0, []
    for g in pieces(samples):  # pieces follow each other
        keep = fresh(g["env_steps_logged"].to_numpy())
        parts.append((g["env_steps_logged"].to_numpy()[keep], g["process_cpu_s"].to_numpy()[keep] + total))
        total = float(parts[-1][1][-1])
    steps = np.concatenate([[0], *[p[0] for p in parts]])  # a run starts at 0 env steps and 0 CPU seconds
    secs = np.concatenate([[0.0], *[p[1] for p in parts]])
    rises = np.flatnonzero((steps[1:] >= env_steps) & (steps[:-1] < env_steps)) + 1
    if rises.size:
        i = rises[-1]
        x0, x1, y0, y1 = steps[i - 1], steps[i], secs[i - 1], secs[i]
        return float(y0 + (y1 - y0) * (env_steps - x0) / max(x1 - x0, 1)) / 3600
    gap = env_steps - steps[-1]
    if gap > 0.05 * env_steps:  # not reached while sampled
        return float("nan")
    # the last minute's sample came just before the run's end: go on at the last piece's last ten minutes' rate
    last_steps, last_secs = parts[-1]
    k = max(0, len(last_steps) - 11)
    rate = (last_secs[-1] - last_secs[k]) / max(last_steps[-1] - last_steps[k], 1)
    return float(secs[-1] + rate * gap) / 3600


def table(tests: pd.DataFrame) -> str:
    g = tests.groupby(["method", "train_seed", "checkpoint_env_steps"])
    agg = g[["success_rate", "collision_rate", "off_road_rate"]].mean().reset_index()
    n = g.size().reset_index(name="episodes")
    agg = agg.merge(n, on=["method", "train_seed", "checkpoint_env_steps"])
    steps = sorted(agg["checkpoint_env_steps"].unique())
    head = "| method | train seed | " + " | ".join(f"{s // 1000}k" for s in steps) + " |"
    lines = [head, "|---|---|" + "---|" * len(steps)]
    for (method, seed), rows in agg.groupby(["method", "train_seed"], sort=False):
        by = rows.set_index("checkpoint_env_steps")
        cells = [f"{by.loc[s, 'success_rate']:.1f} / {by.loc[s, 'collision_rate']:.1f} / {by.loc[s, 'off_road_rate']:.1f}"
                 if s in by.index else "-" for s in steps]
        lines.append(f"| {DISPLAY.get(method, method)} | {seed} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _pairs_at(have: dict[str, pd.DataFrame], at: int, seeds: list[int]) -> tuple[pd.DataFrame, pd.DataFrame]:
    """COIN's and ITD3's test episodes of the policies kept at `at` env steps on the train seeds `seeds`."""
    pick = [have[m][(have[m]["checkpoint_env_steps"] == at) & have[m]["train_seed"].isin(seeds)] for m in ("coin", "itd3")]
    return pick[0], pick[1]


def seeds_at(have: dict[str, pd.DataFrame]) -> dict[int, list[int]]:
    """Each checkpoint tested for both methods on some train seed -> the train seeds that have it for both."""
    out: dict[int, list[int]] = {}
    for s in sorted(set(have["coin"]["train_seed"]) & set(have["itd3"]["train_seed"])):
        both = set.intersection(*(set(have[m][have[m]["train_seed"] == s]["checkpoint_env_steps"]) for m in METHODS))
        for at in both:
            out.setdefault(int(at), []).append(int(s))
    return dict(sorted(out.items()))


def test_cells(r) -> str:
    """A paired test's cells: pairs, the two means, the difference, its CI, t, p and d_z (or why none was made)."""
    if np.isnan(r.p):
        return (f"{r.n_pairs} | {r.mean_reference:.2f} | {r.mean_baseline:.2f} | {r.mean_diff:.2f} | - | - | - | "
                f"- ({r.note})")
    return (f"{r.n_pairs} | {r.mean_reference:.2f} | {r.mean_baseline:.2f} | {r.mean_diff:+.2f} | "
            f"[{r.ci_low:.2f}, {r.ci_high:.2f}] | {r.t:.2f} | {r.p:.3f} | {r.cohen_dz:.2f}")


def paired(tests: pd.DataFrame) -> str:
    """The paired t-test of COIN against ITD3: success at every checkpoint both have on some shared train seed,
    and every metric at the last checkpoint both have on every shared train seed."""
    from coin_sumo.stats import paired_ttest

    have = {m: tests[tests["method"] == m] for m in METHODS}
    if any(d.empty for d in have.values()):
        return "No paired comparison yet: " + ", ".join(m for m, d in have.items() if d.empty) + " has no tests."
    by_step = seeds_at(have)
    if not by_step:
        return "No checkpoint is tested for both methods on a shared train seed yet."
    shared = sorted(set(have["coin"]["train_seed"]) & set(have["itd3"]["train_seed"]))

    def row(label: str, r) -> str:
        return f"| {label} | {test_cells(r)} |"

    head = ["| {} | pairs | COIN | ITD3 | difference | 95% CI | t | p | Cohen's d_z |", "|---|---|---|---|---|---|---|---|---|"]
    lines = ["Test success (%) at each checkpoint, COIN minus ITD3 on the train seeds that have it for both, test "
             "episodes paired by scenario instance (train seed, test seed): the benchmark's paired t-test "
             "(scipy's ttest_rel, two-sided), no correction across checkpoints.", "",
             head[0].format("env steps (train seeds)"), head[1]]
    for at, seeds in by_step.items():
        ref, base = _pairs_at(have, at, seeds)
        lines.append(row(f"{at // 1000}k ({', '.join(map(str, seeds))})",
                         paired_ttest(ref, base, "success_rate", reference="coin", baseline="itd3")))
    full = [at for at, seeds in by_step.items() if seeds == shared]
    if full:
        at = max(full)
        lines += ["", f"Every metric at {at:,} env steps, the last checkpoint tested for both on every shared train seed "
                  f"{shared}:", "", head[0].format("metric"), head[1]]
        ref, base = _pairs_at(have, at, shared)
        for metric in ("success_rate", "collision_rate", "off_road_rate", "safety", "efficiency"):
            lines.append(row(metric, paired_ttest(ref, base, metric, reference="coin", baseline="itd3")))
    return "\n".join(lines)


def cpu_table(tests: pd.DataFrame, cpu: dict) -> str:
    """Each run's process CPU hours (one core) when it kept each policy."""
    steps = sorted(tests["checkpoint_env_steps"].unique())
    lines = ["| method | train seed | " + " | ".join(f"{s // 1000}k" for s in steps) + " |", "|---|---|" + "---|" * len(steps)]
    for (method, seed), rows in tests.groupby(["method", "train_seed"], sort=False):
        kept = set(rows["checkpoint_env_steps"])
        cells = [f"{cpu_hours_at(cpu.get((method, seed)), int(s)):.2f}" if s in kept else "-" for s in steps]
        lines.append(f"| {DISPLAY.get(method, method)} | {seed} | " + " | ".join(cells).replace("nan", "?") + " |")
    return "\n".join(lines)


def pieces_table(cpu: dict) -> str:
    """Each run's pieces (one process each): the env steps it covered, its CPU hours and the 1-min load while
    it ran, from the minute samples (a piece's first sample may still show the log of the one before; a process
    sampled once, gone within a minute, is left out)."""
    lines = ["| method | train seed | piece | env steps | CPU h | load (1-min: median, max) |", "|---|---|---|---|---|---|"]
    order = list(DISPLAY)
    for (method, seed), samples in sorted(cpu.items(), key=lambda kv: (order.index(kv[0][0]) if kv[0][0] in order
                                                                         else len(order), kv[0])):
        runs = [g for g in pieces(samples) if len(g) > 1]  # one sample: a process gone within a minute
        for k, g in enumerate(runs, 1):
            steps = g["env_steps_logged"].to_numpy()
            first = int(steps[fresh(steps)][0])
            lines.append(f"| {DISPLAY.get(method, method)} | {seed} | {k} | {first:,}-{int(steps[-1]):,} | "
                         f"{g['process_cpu_s'].max() / 3600:.2f} | {g['load_1min'].median():.1f}, {g['load_1min'].max():.1f} |")
    return "\n".join(lines)


def equal_cpu(tests: pd.DataFrame, cpu: dict) -> str:
    """COIN's kept policies against ITD3's at equal CPU time: on each shared train seed, each COIN policy meets
    the ITD3 policy of the same seed kept after the most CPU time not above COIN's (so ITD3 never has more),
    until ITD3's last kept policy is reached on every seed (past it, ITD3 has no more CPU time to give)."""
    from coin_sumo.stats import paired_ttest

    have = {m: tests[tests["method"] == m] for m in METHODS}
    if any(d.empty for d in have.values()):
        return ""
    shared = sorted(set(have["coin"]["train_seed"]) & set(have["itd3"]["train_seed"]))
    hours = {(m, s, int(c)): cpu_hours_at(cpu.get((m, s)), int(c))
             for m in METHODS for s in shared for c in set(have[m][have[m]["train_seed"] == s]["checkpoint_env_steps"])}
    lines = ["Test success (%) at equal CPU time: each COIN policy against the ITD3 policy of the same train seed kept "
             "after the most process CPU time not above COIN's, paired by scenario instance (the same t-test):", "",
             "| COIN kept at (CPU h) | ITD3 kept at (CPU h) | pairs | COIN | ITD3 | difference | 95% CI | t | p | Cohen's d_z |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for at in sorted(set(have["coin"]["checkpoint_env_steps"])):
        if at == 0:  # both untrained: the equal-env-steps table's first row
            continue
        picks = {}
        for s in shared:
            h = hours.get(("coin", s, int(at)))
            if h is None or np.isnan(h):
                continue
            fit = [(hh, c) for (m, ss, c), hh in hours.items() if m == "itd3" and ss == s and hh <= h]
            if fit:
                picks[s] = max(fit)[1]
        if not picks:
            continue
        ref = have["coin"][(have["coin"]["checkpoint_env_steps"] == at) & have["coin"]["train_seed"].isin(picks)]
        base = pd.concat([have["itd3"][(have["itd3"]["train_seed"] == s) & (have["itd3"]["checkpoint_env_steps"] == c)]
                          for s, c in picks.items()])
        r = paired_ttest(ref, base, "success_rate", reference="coin", baseline="itd3")
        coin_hours = ", ".join(f"{hours[('coin', s, int(at))]:.2f}" for s in picks)
        coin_at = f"{at // 1000}k ({coin_hours})"
        itd3_at = ", ".join(f"{c // 1000}k ({hours[('itd3', s, c)]:.2f})" for s, c in picks.items())
        lines.append(f"| {coin_at} | {itd3_at} | {test_cells(r)} |")
        last = {s: max(c for (m, ss, c) in hours if m == "itd3" and ss == s) for s in picks}
        if len(picks) == len(shared) and all(picks[s] == last[s] for s in picks):
            break
    return "\n".join(lines) if len(lines) > 4 else ""


def figure(tests: pd.DataFrame, cpu: dict, out: Path) -> None:
    from matplotlib.figure import Figure

    fig = Figure(figsize=(11, 4.2), dpi=150)
    axes = fig.subplots(1, 2)
    per = tests.groupby(["method", "train_seed", "checkpoint_env_steps"])["success_rate"].mean().reset_index()
    for method, g in per.groupby("method"):
        colour = COLOURS.get(method, "k")
        for seed, gs in g.groupby("train_seed"):
            gs = gs.sort_values("checkpoint_env_steps")
            axes[0].plot(gs["checkpoint_env_steps"] / 1000, gs["success_rate"], "o-", color=colour, alpha=0.45, lw=1)
            hours = [cpu_hours_at(cpu.get((method, seed)), int(s)) for s in gs["checkpoint_env_steps"]]
            axes[1].plot(hours, gs["success_rate"], "o-", color=colour, alpha=0.45, lw=1)
        n_seeds = g["train_seed"].nunique()
        by_step = g.groupby("checkpoint_env_steps")["success_rate"]
        mean = by_step.mean()[by_step.count() == n_seeds]  # only where every train seed has been tested
        axes[0].plot(mean.index / 1000, mean.values, "-", color=colour, lw=2.5,
                     label=f"{DISPLAY.get(method, method)} (bold: " + (f"mean of its {n_seeds} train seeds where all are "
                                                                         "tested)" if n_seeds > 1 else "its one train seed)"))
    axes[0].set_xlabel("training env steps (thousands)")
    axes[1].set_xlabel("training process CPU hours (one core)")
    for ax in axes:
        ax.set_ylabel("test success (%), 5 test seeds")
        ax.grid(alpha=0.3)
        ax.tick_params(labelsize=9)
    axes[0].legend(fontsize=8, loc="upper left")
    fig.suptitle("Bottleneck, 20 agents, one update per env step: thin lines = train seeds", fontsize=10)
    fig.tight_layout()
    fig.savefig(out / "curves.png")


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--study", default=str(STUDY))
    args = p.parse_args(argv)
    study = Path(args.study)
    tests, cpu, summaries = load(study)
    if tests.empty:
        raise SystemExit(f"coin_vs_itd3: no test_episodes.csv under {study}/seed*/*/ yet")
    figure(tests, cpu, study)
    cpus = sorted({s.get("cpu", "?") for s in summaries.values()}) or ["?"]
    text = "\n\n".join([
        "Test success / collision / off-road rate (%), mean of the 5 test episodes of each kept policy:", table(tests),
        paired(tests),
        equal_cpu(tests, cpu),
        "Process CPU hours (one core) of each run when it kept each policy (sampled once a minute beside it):",
        cpu_table(tests, cpu),
        "The pieces each run went in (one process each, pinned to one core; load is the machine's, both cores):",
        pieces_table(cpu),
        f"CPU: {', '.join(cpus)}. Written by `python examples/coin_vs_itd3.py` from results/coin-vs-itd3/."])
    (study / "table.md").write_text(text + "\n")
    if DOC.exists() and BEGIN in DOC.read_text():
        head, rest = DOC.read_text().split(BEGIN, 1)
        DOC.write_text(head + BEGIN + "\n" + text + "\n" + END + rest.split(END, 1)[1])
    print(text)


if __name__ == "__main__":
    main()
