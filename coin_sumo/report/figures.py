"""The report's figures, PNG and PDF at fixed sizes, drawn with matplotlib's object API (no pyplot state).

Each function takes what it needs from the store (:class:`~coin_sumo.report.data.StoreData`) or from the
summary frame, writes ``<name>.png`` and ``<name>.pdf`` into ``out`` and returns a :class:`FigureFile`
with the PNG's pixel size (figsize x DPI exactly: no tight bounding box), or None when there is nothing
to draw (the reason goes to ``notes``).
"""
from __future__ import annotations

import json
import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
from matplotlib.collections import PolyCollection
from matplotlib.figure import Figure

from coin_sumo.report.data import StoreData
from coin_sumo.report.network import lane_outline, nearest_edges, read_network

DPI = 150
PALETTE = ["#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2", "#7f7f7f",
           "#bcbd22", "#17becf", "#393b79", "#637939", "#8c6d31", "#843c39"]


@dataclass
class FigureFile:
    name: str
    png: Path
    pdf: Path
    size: tuple[int, int]  #: (width, height) of the PNG in pixels
    caption: str


def _save(fig: Figure, out: Path, name: str, caption: str) -> FigureFile:
    out.mkdir(parents=True, exist_ok=True)
    png, pdf = out / f"{name}.png", out / f"{name}.pdf"
    fig.savefig(png, dpi=DPI)
    fig.savefig(pdf, metadata={"CreationDate": None})  # reproducible bytes: no timestamp
    w, h = fig.get_size_inches()
    return FigureFile(name, png, pdf, (int(round(w * DPI)), int(round(h * DPI))), caption)


def method_colors(methods: list[str]) -> dict[str, str]:
    return {m: PALETTE[i % len(PALETTE)] for i, m in enumerate(methods)}


def _scenario_title(s: str) -> str:
    return s.capitalize()


def figure_legend(fig: Figure) -> None:
    """One legend under the panels with every labelled line of any panel, once (a method may miss a scenario)."""
    seen: dict[str, object] = {}
    for ax in fig.axes:
        for h, lab in zip(*ax.get_legend_handles_labels()):
            seen.setdefault(lab, h)
    if seen:
        fig.legend(list(seen.values()), list(seen), loc="lower center", ncol=min(len(seen), 7), fontsize=9,
                   frameon=False)


# ---- training curves ------------------------------------------------------------------------------
def smooth(y: np.ndarray, window: int) -> np.ndarray:
    """Trailing moving average over ``window`` episodes (shorter at the start), NaNs ignored."""
    y = np.asarray(y, float)
    out = np.empty_like(y)
    for i in range(len(y)):
        seg = y[max(0, i - window + 1): i + 1]
        out[i] = np.nanmean(seg) if np.isfinite(seg).any() else np.nan
    return out


def training_curves(data: StoreData, out: Path, metrics: tuple[str, ...] = ("success_rate", "mean_return"),
                    window: int = 10, points: int = 60) -> FigureFile | None:
    """Smoothed mean +- std over train seeds of each method's training episodes, one column per scenario."""
    logs = data.train_logs
    if logs.empty:
        return None
    scen = [s for s in data.scenarios if (logs["scenario"] == s).any()]
    colors = method_colors(data.methods)
    fig = Figure(figsize=(max(4.6 * len(scen), 6.0), 3.0 * len(metrics)))
    axes = fig.subplots(len(metrics), len(scen), squeeze=False)
    for c, s in enumerate(scen):
        for r, metric in enumerate(metrics):
            ax = axes[r][c]
            for m in data.methods:
                g = logs[(logs["scenario"] == s) & (logs["method"] == m)]
                if g.empty or metric not in g:
                    continue
                series = []
                for _, run in g.groupby("train_seed"):
                    run = run.sort_values("env_steps")
                    series.append((run["env_steps"].to_numpy(float), smooth(run[metric].to_numpy(float), window)))
                end = min(x[-1] for x, _ in series)
                grid = np.linspace(min(x[0] for x, _ in series), end, points) if end > 0 else np.array([0.0])
                ys = np.stack([np.interp(grid, x, np.nan_to_num(y, nan=0.0)) for x, y in series])
                mu, sd = ys.mean(0), ys.std(0)
                if max(len(x) for x, _ in series) < 4:  # a short run: show the logged episodes themselves
                    xs = series[0][0]
                    pts = np.mean([np.interp(xs, x, np.nan_to_num(y, nan=0.0)) for x, y in series], axis=0)
                    ax.plot(xs, pts, color=colors[m], label=data.display_name(m), lw=1.5, marker="o", ms=4)
                    continue
                ax.plot(grid, mu, color=colors[m], label=data.display_name(m), lw=1.5)
                if len(series) > 1:
                    ax.fill_between(grid, mu - sd, mu + sd, color=colors[m], alpha=0.2, lw=0)
            ax.set_title(f"{_scenario_title(s)}" if r == 0 else "")
            ax.set_xlabel("env steps")
            ax.set_xlim(left=0)
            ax.set_ylabel({"success_rate": "success rate (%)", "mean_return": "mean return"}.get(metric, metric))
            if metric.endswith("_rate"):
                ax.set_ylim(-3, 103)
            ax.grid(alpha=0.3)
    figure_legend(fig)
    fig.suptitle(f"Training: moving average over {window} episodes, mean $\\pm$ std over train seeds", fontsize=9)
    fig.subplots_adjust(left=0.14, right=0.97, top=0.9, bottom=0.14, hspace=0.45, wspace=0.35)
    return _save(fig, out, "training_curves",
                 f"Training curves: per-episode success rate and mean return, moving average over {window} "
                 "episodes, mean and std over train seeds.")


# ---- radar -----------------------------------------------------------------------------------------
RADAR_METRICS = ("success_rate", "safety", "efficiency")


def minmax(values: np.ndarray) -> np.ndarray:
    """Min-max normalise to [0, 1]; all-equal values map to 0.5 (no method is better)."""
    v = np.asarray(values, float)
    lo, hi = np.nanmin(v), np.nanmax(v)
    return np.full_like(v, 0.5) if not np.isfinite(hi - lo) or hi == lo else (v - lo) / (hi - lo)


def radar(summary: pd.DataFrame, scenarios: list[str], methods: list[str], out: Path,
          all_methods: list[str] | None = None, label: Callable[[str], str] = str) -> FigureFile | None:
    """Per scenario: success, safety and efficiency means, min-max normalised over the run's methods;
    ``label`` gives a method's legend name (the store's display name)."""
    s_run = summary[summary["metric"].isin(RADAR_METRICS)]
    scen = [s for s in scenarios if (s_run["scenario"] == s).any()]
    if not scen:
        return None
    colors = method_colors(all_methods or methods)
    fig = Figure(figsize=(3.6 * len(scen), 4.2))
    angles = np.linspace(0, 2 * np.pi, len(RADAR_METRICS), endpoint=False)
    for c, s in enumerate(scen):
        ax = fig.add_subplot(1, len(scen), c + 1, projection="polar")
        here = s_run[s_run["scenario"] == s].pivot_table(index="method", columns="metric", values="mean")
        here = here.reindex([m for m in methods if m in here.index])
        norm = {k: minmax(here[k].to_numpy()) for k in RADAR_METRICS}
        for i, m in enumerate(here.index):
            vals = np.array([norm[k][i] for k in RADAR_METRICS])
            ax.plot(np.r_[angles, angles[:1]], np.r_[vals, vals[:1]], color=colors[m], lw=1.5, label=label(m))
            ax.fill(np.r_[angles, angles[:1]], np.r_[vals, vals[:1]], color=colors[m], alpha=0.08)
        ax.set_xticks(angles)
        ax.set_xticklabels(["success", "safety", "efficiency"], fontsize=8)
        ax.set_ylim(0, 1.05)
        ax.set_yticks([0.25, 0.5, 0.75, 1.0])
        ax.set_yticklabels([], fontsize=8)
        ax.set_title(_scenario_title(s), fontsize=10, pad=14)
    figure_legend(fig)
    fig.subplots_adjust(left=0.1, right=0.9, top=0.82, bottom=0.16, wspace=0.6)
    return _save(fig, out, "radar", "Radar: success rate, safety and efficiency per scenario, min-max normalised "
                                    "over the run's methods (1 = best of the run; all-equal values sit at 0.5).")


# ---- generalisation -----------------------------------------------------------------------------
def generalisation(data: StoreData, out: Path) -> FigureFile | None:
    """Success rate vs initial agent count (the sweep plus the regular test episodes), one line per method."""
    frames = [f for f in (data.sweep, data.episodes) if not f.empty and "initial_agents" in f]
    if not frames or data.sweep.empty:
        return None
    rows = pd.concat([f[["method", "scenario", "initial_agents", "success_rate"]] for f in frames])
    scen = [s for s in data.scenarios if (rows["scenario"] == s).any()]
    colors = method_colors(data.methods)
    fig = Figure(figsize=(4.2 * len(scen), 3.4))
    axes = fig.subplots(1, len(scen), squeeze=False)[0]
    for ax, s in zip(axes, scen):
        g = rows[rows["scenario"] == s]
        for m in data.methods:
            h = g[g["method"] == m].groupby("initial_agents")["success_rate"].agg(["mean", "std"]).sort_index()
            if h.empty:
                continue
            ax.errorbar(h.index, h["mean"], yerr=h["std"].fillna(0), color=colors[m], marker="o", ms=3, lw=1.4,
                        capsize=2, label=data.display_name(m))
        ax.set_title(_scenario_title(s))
        ax.set_xlabel("initial agents")
        ax.set_ylabel("success rate (%)")
        ax.set_ylim(-3, 103)
        ax.grid(alpha=0.3)
    figure_legend(fig)
    fig.subplots_adjust(left=0.08, right=0.98, top=0.88, bottom=0.26, wspace=0.3)
    return _save(fig, out, "generalisation", "Generalisation: success rate (mean, std over episodes) of the "
                                             "trained policies at other initial agent counts.")


# ---- trajectories -------------------------------------------------------------------------------
def draw_network(ax, net_file: Path) -> int:
    """Draw the lanes (centre line widened by the lane width) and junction shapes; returns the lanes drawn."""
    net = read_network(net_file)
    if net.junctions:
        ax.add_collection(PolyCollection(list(net.junctions), facecolor="#d9d9d9", edgecolor="none", zorder=0))
    polys = [lane_outline(ln) for ln in net.lanes if len(ln.shape) >= 2]
    coll = PolyCollection(polys, facecolor="#e6e6e6", edgecolor="#a0a0a0", linewidth=0.3, zorder=1)
    coll.set_gid("lanes")
    ax.add_collection(coll)
    x0, y0, x1, y1 = net.bounds
    pad = 5.0
    ax.set_xlim(x0 - pad, x1 + pad)
    ax.set_ylim(y0 - pad, y1 + pad)
    ax.set_aspect("equal")
    return len(polys)


def pick_episode(data: StoreData, scenario: str) -> tuple[int, int] | None:
    """(train seed, test seed) of the episode to draw: the first one every finished method has."""
    e = data.episodes
    if e.empty:
        return None
    e = e[e["scenario"] == scenario]
    keys = None
    for _, g in e.groupby("method"):
        k = set(zip(g["train_seed"].astype(int), g["test_seed"].astype(int)))
        keys = k if keys is None else keys & k
    if not keys:
        keys = set(zip(e["train_seed"].astype(int), e["test_seed"].astype(int)))
    return min(keys) if keys else None


def _points(path: Path, test_seed: int) -> pd.DataFrame | None:
    """The rows of a collisions.csv-like file for one test seed (None when the file is absent or empty)."""
    if not path.exists() or path.stat().st_size <= 1:
        return None
    df = pd.read_csv(path)
    return df[df["test_seed"] == test_seed] if "test_seed" in df else df


def trajectories(data: StoreData, scenario: str, out: Path, net_file: Path | None = None) -> FigureFile | None:
    """One test episode per method over the scenario's network, coloured by spawn road, collisions black, cars
    that left the road red crosses (off_roads.csv; a store written without it shows collisions only)."""
    from coin_sumo.scenarios import get_scenario

    ep = pick_episode(data, scenario)
    if ep is None:
        return None
    k, j = ep
    net_file = Path(net_file) if net_file else get_scenario(scenario).net_file
    panels = []
    for m in data.methods:
        job = next((jb for jb in data.done(m, scenario) if jb.train_seed == k), None)
        if job is None or not (job.dir / "trajectories.json").exists():
            continue
        trajs = json.loads((job.dir / "trajectories.json").read_text()).get(str(j), {})
        col, off = (_points(job.dir / name, j) for name in ("collisions.csv", "off_roads.csv"))
        panels.append((m, trajs, col, off))
    if not panels:
        return None
    n = len(panels)
    ncol = min(n, 4)
    nrow = math.ceil(n / ncol)
    fig = Figure(figsize=(3.6 * ncol, 3.8 * nrow))
    axes = fig.subplots(nrow, ncol, squeeze=False).ravel()
    starts = {(m, a): tr[0][1:] for m, trajs, _, _ in panels for a, tr in trajs.items() if tr}
    roads = dict(zip(starts, nearest_edges(net_file, list(starts.values())))) if starts else {}
    road_names = sorted(set(roads.values()))
    road_color = {r: PALETTE[i % len(PALETTE)] for i, r in enumerate(road_names)}
    for ax, (m, trajs, col, off) in zip(axes, panels):
        draw_network(ax, net_file)
        for a, tr in trajs.items():
            if not tr:
                continue
            xy = np.asarray(tr, float)[:, 1:]
            color = road_color.get(roads.get((m, a)), "k")
            ax.plot(xy[:, 0], xy[:, 1], color=color, lw=0.8, alpha=0.85, zorder=2)
            ax.plot(xy[:1, 0], xy[:1, 1], "o", color=color, ms=1.8, zorder=2)  # start (visible if it never moved)
        ncoll = len(col) if col is not None else 0
        if ncoll:
            ax.scatter(col["x"], col["y"], s=16, c="black", zorder=3)
        noff = len(off) if off is not None else 0
        if noff:
            ax.scatter(off["x"], off["y"], s=22, c="#d62728", marker="x", linewidths=1.2, zorder=3)
        ax.set_title(f"{data.display_name(m)}: {len(trajs)} agents, {ncoll} collisions, {noff} off road", fontsize=10)
        ax.set_xticks([])
        ax.set_yticks([])
    for ax in axes[n:]:
        ax.set_axis_off()
    handles = [axes[0].plot([], [], color=road_color[r], lw=2)[0] for r in road_names]
    handles.append(axes[0].scatter([], [], s=16, c="black"))
    handles.append(axes[0].scatter([], [], s=22, c="#d62728", marker="x", linewidths=1.2))
    fig.legend(handles, [f"from {r}" for r in road_names] + ["collision", "left the road"], loc="lower center",
               ncol=min(len(handles), 6), fontsize=9, frameon=False)
    fig.suptitle(f"{_scenario_title(scenario)}: test episode (train seed {k}, test seed {j})", fontsize=10)
    fig.subplots_adjust(left=0.02, right=0.98, top=0.9, bottom=0.1, wspace=0.05, hspace=0.15)
    return _save(fig, out, f"trajectories_{scenario}",
                 f"{_scenario_title(scenario)}: trajectories of one test episode (train seed {k}, test seed {j}, "
                 f"the same scenario instance for every method) over the lanes of {net_file.name}, coloured by "
                 "spawn road; black dots are collisions, red crosses cars that left the road.")
