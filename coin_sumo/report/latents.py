"""COIN's pairwise latents z_ij in the report: read from each job's latents.npz, clustered and projected.

The job writes ``latents.npz`` (``coin_sumo.bench.latents.collect_latents``, one deterministic test
episode per train seed); the report only reads those files: k-means on z (6 clusters), a 2-D t-SNE,
one line per cluster from its pairs' median features, and the figure.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from coin_sumo.bench.latents import FEATURES, LATENTS_NAME


def load_latents(data: Any, method: str = "coin") -> dict[str, dict[str, np.ndarray]]:
    """Scenario -> the latents.npz arrays of ``method``'s finished jobs, concatenated over train seeds."""
    out: dict[str, dict[str, np.ndarray]] = {}
    for s in data.scenarios:
        parts = []
        for job in data.done(method, s):
            p = job.dir / LATENTS_NAME
            if p.exists():
                with np.load(p) as f:
                    parts.append({k: f[k] for k in ("z", "road_i", "road_j", *FEATURES)})
        if parts:
            out[s] = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
    return out


def cluster_labels(lat: dict[str, np.ndarray], labels: np.ndarray) -> list[str]:
    """One line per cluster from its pairs' median features: what kind of interaction it holds."""
    lines = []
    for c in range(int(labels.max()) + 1):
        sel = labels == c
        d = float(np.median(lat["distance"][sel]))
        bearing = float(np.median(np.abs(lat["bearing_deg"][sel])))
        hd = float(np.median(np.abs(lat["heading_diff_deg"][sel])))
        closing = float(np.median(lat["closing_speed"][sel]))
        same = float(np.mean(lat["road_i"][sel] == lat["road_j"][sel])) * 100
        where = "ahead" if bearing < 60 else "beside" if bearing < 120 else "behind"
        course = "same course" if hd < 30 else "crossing" if hd < 150 else "opposing"
        lines.append(f"C{c + 1} (n={int(sel.sum())}): {d:.0f} m, {where}, {course}, "
                     f"{'closing' if closing > 0.5 else 'opening' if closing < -0.5 else 'steady'} "
                     f"{closing:+.1f} m/s, same road {same:.0f}%")
    return lines


def embed(z: np.ndarray, seed: int = 0, clusters: int = 6) -> tuple[np.ndarray, np.ndarray]:
    """(2-D t-SNE embedding, k-means cluster of each z) — both seeded; clustering is done on z, not on the map."""
    from sklearn.cluster import KMeans
    from sklearn.manifold import TSNE

    n = len(z)
    k = max(1, min(clusters, n))
    labels = KMeans(n_clusters=k, n_init=4, random_state=seed).fit_predict(z) if n > 1 else np.zeros(n, int)
    if n < 5:
        return np.zeros((n, 2)), labels
    xy = TSNE(n_components=2, perplexity=min(30.0, (n - 1) / 3), init="pca", random_state=seed,
              max_iter=500).fit_transform(z)
    return xy, labels


def tsne_figure(data: Any, out: Path, method: str = "coin", per_scenario: int = 1500, seed: int = 0,
                clusters: int = 6) -> tuple[Any, pd.DataFrame] | None:
    """(a) z_ij of all scenarios coloured by scenario, then one panel per scenario coloured by 6 k-means clusters.

    Returns the FigureFile and a frame describing each cluster (written as latent_clusters.csv).
    """
    from matplotlib.figure import Figure

    from coin_sumo.report.figures import PALETTE, _save

    lat = load_latents(data, method)
    if not lat:
        return None
    rng = np.random.default_rng(seed)
    take = {s: np.sort(rng.permutation(len(v["z"]))[:per_scenario]) for s, v in lat.items()}
    lat = {s: {k: a[take[s]] for k, a in v.items()} for s, v in lat.items()}
    scen = list(lat)
    fig = Figure(figsize=(3.8 * (len(scen) + 1), 4.2))
    axes = fig.subplots(1, len(scen) + 1, squeeze=False)[0]
    # (a) all scenarios: an equal share of each, at most per_scenario in all
    share = max(1, per_scenario // len(scen))
    pooled = np.concatenate([lat[s]["z"][:share] for s in scen])
    owner = np.concatenate([[i] * len(lat[s]["z"][:share]) for i, s in enumerate(scen)])
    xy, _ = embed(pooled, seed, clusters)
    for i, s in enumerate(scen):
        sel = owner == i
        axes[0].scatter(xy[sel, 0], xy[sel, 1], s=3, color=PALETTE[i], label=s, rasterized=True)
    axes[0].set_title("(a) all scenarios", fontsize=9)
    axes[0].legend(fontsize=7, markerscale=3)
    rows = []
    for p, s in enumerate(scen, start=1):
        xy, labels = embed(lat[s]["z"], seed, clusters)
        for c in range(int(labels.max()) + 1):
            sel = labels == c
            axes[p].scatter(xy[sel, 0], xy[sel, 1], s=3, color=PALETTE[c], label=f"C{c + 1}", rasterized=True)
        axes[p].set_title(f"({chr(ord('a') + p)}) {s}: {len(labels)} pairs, {int(labels.max()) + 1} clusters",
                          fontsize=9)
        axes[p].legend(fontsize=6, markerscale=3, loc="best")
        for c, line in enumerate(cluster_labels(lat[s], labels)):
            sel = labels == c
            rows.append({"scenario": s, "cluster": c + 1, "pairs": int(sel.sum()), "description": line,
                         **{f"median_{k}": float(np.median(lat[s][k][sel])) for k in FEATURES if k != "step"},
                         "same_road_fraction": float(np.mean(lat[s]["road_i"][sel] == lat[s]["road_j"][sel]))})
    for ax in axes:
        ax.set_xticks([])
        ax.set_yticks([])
    fig.suptitle(f"t-SNE of {method}'s latents z_ij (k-means with {clusters} clusters on z)", fontsize=10)
    fig.subplots_adjust(left=0.02, right=0.98, top=0.85, bottom=0.04, wspace=0.08)
    ff = _save(fig, out, "tsne_latents", f"t-SNE of {method}'s pairwise latents z_ij from one deterministic test "
                                         f"episode per train seed (up to {per_scenario} pairs per scenario); "
                                         f"(a) all scenarios, then per scenario coloured by {clusters} k-means "
                                         "clusters of z (see latent_clusters.csv for what each cluster holds).")
    return ff, pd.DataFrame(rows)


__all__ = ["cluster_labels", "embed", "load_latents", "tsne_figure"]
