"""COIN's pairwise latents z_ij, collected by the job for the report's t-SNE figure.

``collect_latents`` runs after a job's test episodes (``coin_sumo.bench.jobs.run_job``) for a method
whose ``latents(frame)`` returns something (COIN and its CVAE/attention variants): ONE deterministic
test episode (the job's first test seed) through :class:`coin_sumo.rollout.Rollout`, z_ij of up to
``per_step`` ordered pairs (i != j) on every ``stride``-th step, then a seeded subsample of
``max_pairs`` pairs written to ``latents.npz`` with the pair features the report uses to describe
each cluster (distance, the other agent's bearing in the ego frame, heading difference, closing
speed, spawn roads). Cost: one extra test episode plus a no-grad CVAE pass per sampled step.

The report only reads the file (``report/latents.py``); :data:`LATENTS_NAME` and :data:`FEATURES`
are its schema, and this module imports nothing heavy at import time so the report may read them.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

LATENTS_NAME = "latents.npz"
#: the per-pair feature arrays of latents.npz besides z, agent_i/j and road_i/j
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
    from coin_sumo.atomic import atomic_savez
    from coin_sumo.rollout import Rollout, method_act

    env = make_env(scenario, **(env_overrides or {}))
    zs: list[np.ndarray] = []
    feats: list[dict[str, np.ndarray]] = []
    ids_i: list[str] = []
    ids_j: list[str] = []
    first_pos: dict[str, tuple[float, float]] = {}
    rng = np.random.default_rng(seed)
    try:
        for step in Rollout(env, method_act(method, deterministic=True), int(env_seed)):
            ids, states, t = step.ids, step.states, step.t
            for a, st in zip(ids, states):
                first_pos.setdefault(a, (float(st[0]), float(st[1])))
            if t % stride == 0 and len(ids) > 1:
                lat = method.latents(step.frame)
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
    atomic_savez(path, **out)
    return path


def _spawn_roads(scenario: str, positions: dict[str, tuple[float, float]]) -> dict[str, str]:
    """Agent -> edge id of the lane nearest its first position, from the scenario's .net.xml."""
    from coin_sumo.netfile import nearest_edges
    from coin_sumo.scenarios import get_scenario

    agents = list(positions)
    edges = nearest_edges(get_scenario(scenario).net_file, [positions[a] for a in agents])
    return dict(zip(agents, edges))


__all__ = ["FEATURES", "LATENTS_NAME", "collect_latents", "pair_features"]
