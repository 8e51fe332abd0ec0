"""COIN's pairwise latents z_ij for the t-SNE figure: collected once per job, clustered and projected in the report.

``collect_latents`` runs after a job's test episodes (``coin_sumo.bench.jobs.run_job``) for a method whose
``latents(frame)`` returns something (COIN and its CVAE/attention variants): ONE deterministic test
episode (the job's first test seed), z_ij of up to ``per_step`` ordered pairs (i != j) on every ``stride``-th
step, then a seeded subsample of ``max_pairs`` pairs written to ``latents.npz`` with the pair features the report uses
to describe each cluster (distance, the other agent's bearing in the ego frame, heading difference, closing
speed, spawn roads). Cost: one extra test episode plus a no-grad CVAE pass per sampled step.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

LATENTS_NAME = "latents.npz"
FEATURES = ("distance", "bearing_deg", "heading_diff_deg", "closing_speed", "speed_i", "speed_j", "step")


def pair_features(states: np.ndarray, i: np.ndarray, j: np.ndarray) -> dict[str, np.ndarray]:
    """Geometric features of pairs (i, j) from the 10-float world states (x, y, cos, sin, vx, vy, ...).

    bearing_deg: where j is seen from i, degrees from i's heading (0 ahead, +90 left); heading_diff_deg:
    j's heading minus i's in (-180, 180]; closing_speed: rate at which the distance shrinks (m/s, > 0 closing).
    """
    p, c, s, v = states[:, 0:2], states[:, 2], states[:, 3], states[:, 4:6]
    rel = p[j] - p[i]
    dist = np.linalg.norm(rel, axis=1)
    hi, hj = np.arctan2(s[i], c[i]), np.arctan2(s[j], c[j])
    bearing = np.degrees(np.angle(np.exp(1j * (np.arctan2(rel[:, 1], rel[:, 0]) - hi))))
    hdiff = np.degrees(np.angle(np.exp(1j * (hj - hi))))
    relv = v[j] - v[i]
    closing = -np.einsum("nd,nd->n", rel, relv) / np.maximum(dist, 1e-6)
    return {"distance": dist, "bearing_deg": bearing, "heading_diff_deg": hdiff, "closing_speed": closing,
            "speed_i": np.linalg.norm(v[i], axis=1), "speed_j": np.linalg.norm(v[j], axis=1)}


def collect_latents(method: Any, scenario: str, env_seed: int, out_path: str | Path,
                    env_overrides: dict[str, Any] | None = None, max_pairs: int = 1500, stride: int = 2,
                    per_step: int = 64, seed: int = 0, meta: dict[str, Any] | None = None) -> Path | None:
    """Run one deterministic test episode, write ``latents.npz`` (z, pair features, spawn roads); None if no latents.

    Spawn road of an agent = the edge of the network lane nearest to its first position (sumolib), so
    the report can tell same-road from crossing pairs.
    """
    from coin_sumo import make_env
    from coin_sumo.train import agent_states, build_frame, stack_rows

    env = make_env(scenario, **(env_overrides or {}))
    zs: list[np.ndarray] = []
    feats: list[dict[str, np.ndarray]] = []
    ids_i: list[str] = []
    ids_j: list[str] = []
    first_pos: dict[str, tuple[float, float]] = {}
    rng = np.random.default_rng(seed)
    try:
        obs_d, info_d = env.reset(seed=int(env_seed))
        t = 0
        while env.agents:
            ids = list(env.agents)
            obs = stack_rows(obs_d, ids, "observation")
            states = agent_states(info_d, ids)
            for a, st in zip(ids, states):
                first_pos.setdefault(a, (float(st[0]), float(st[1])))
            actions = method.act(obs, ids, states, deterministic=True)
            step_out = env.step({a: actions[k] for k, a in enumerate(ids)})
            if t % stride == 0 and len(ids) > 1:
                frame = build_frame(ids, obs, states, actions, step_out, step=t)
                lat = method.latents(frame)
                if lat is None:
                    return None
                z = np.asarray(lat["z"], np.float32)  # [N, N, d], row = ego i, column = other j
                ii, jj = np.nonzero(~np.eye(len(ids), dtype=bool))
                if len(ii) > per_step:  # bounded memory on long, dense episodes; spread over the episode
                    pick = np.sort(rng.choice(len(ii), per_step, replace=False))
                    ii, jj = ii[pick], jj[pick]
                zs.append(z[ii, jj])
                f = pair_features(states, ii, jj)
                f["step"] = np.full(len(ii), t)
                feats.append(f)
                ids_i += [ids[k] for k in ii]
                ids_j += [ids[k] for k in jj]
            obs_d, info_d = step_out[0], step_out[4]
            t += 1
    finally:
        env.close()
    if not zs:
        return None
    z_all = np.concatenate(zs)
    keep = np.sort(rng.permutation(len(z_all))[:max_pairs])
    roads = _spawn_roads(scenario, first_pos)
    out = {"z": z_all[keep], **{k: np.concatenate([f[k] for f in feats])[keep] for k in FEATURES},
           "agent_i": np.asarray(ids_i)[keep], "agent_j": np.asarray(ids_j)[keep],
           "road_i": np.asarray([roads.get(a, "") for a in np.asarray(ids_i)[keep]]),
           "road_j": np.asarray([roads.get(a, "") for a in np.asarray(ids_j)[keep]]),
           "scenario": np.asarray(scenario), "env_seed": np.asarray(int(env_seed)),
           "pairs_total": np.asarray(len(z_all))}
    for k, v in (meta or {}).items():
        out[k] = np.asarray(v)
    path = Path(out_path)
    tmp = path.with_name(f".{path.name}.tmp.npz")
    np.savez_compressed(tmp, **out)
    tmp.replace(path)
    return path


def _spawn_roads(scenario: str, positions: dict[str, tuple[float, float]]) -> dict[str, str]:
    """Agent -> edge id of the lane nearest its first position, from the scenario's .net.xml."""
    from coin_sumo.report.network import nearest_edges
    from coin_sumo.scenarios import get_scenario

    agents = list(positions)
    edges = nearest_edges(get_scenario(scenario).net_file, [positions[a] for a in agents])
    return dict(zip(agents, edges))


__all__ = ["FEATURES", "LATENTS_NAME", "collect_latents", "pair_features"]


# ---- report side: clustering, t-SNE and the figure -----------------------------------------------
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
