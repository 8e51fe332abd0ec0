"""A scenario's ``.net.xml`` read with sumolib into plain arrays: its lanes and junction shapes.

Static data of the scenario layer (no simulation): the report draws these lanes, and the job names
the road an agent started on (``nearest_edges``) when it writes COIN's latents.
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np


@dataclass(frozen=True)
class Lane:
    id: str
    edge: str
    internal: bool  #: a lane inside a junction (its edge id starts with ':')
    shape: np.ndarray  #: [P, 2] centre line
    width: float


@dataclass(frozen=True)
class Network:
    path: Path
    lanes: tuple[Lane, ...]
    junctions: tuple[np.ndarray, ...]  #: junction outlines [P, 2]

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        pts = np.concatenate([ln.shape for ln in self.lanes])
        return float(pts[:, 0].min()), float(pts[:, 1].min()), float(pts[:, 0].max()), float(pts[:, 1].max())


@lru_cache(maxsize=8)
def read_network(net_file: str | Path) -> Network:
    """Every lane (normal and internal) and junction shape of ``net_file``."""
    import sumolib

    path = Path(net_file)
    if not path.is_file():
        raise FileNotFoundError(f"network file {path} does not exist (coin-bench networks build)")
    net = sumolib.net.readNet(str(path), withInternal=True)
    lanes = []
    for edge in net.getEdges(withInternal=True):
        for ln in edge.getLanes():
            lanes.append(Lane(ln.getID(), edge.getID(), edge.getID().startswith(":"),
                              np.asarray(ln.getShape(), float)[:, :2], float(ln.getWidth())))
    junctions = tuple(np.asarray(n.getShape(), float)[:, :2] for n in net.getNodes() if len(n.getShape()) >= 3)
    return Network(path, tuple(lanes), junctions)


def _dist_to_polyline(points: np.ndarray, shape: np.ndarray) -> np.ndarray:
    """[N] distance from each point to the polyline ``shape``."""
    a, b = shape[:-1], shape[1:]
    ab = b - a
    t = np.einsum("nsd,sd->ns", points[:, None] - a[None], ab) / np.maximum(np.einsum("sd,sd->s", ab, ab), 1e-12)
    proj = a[None] + np.clip(t, 0, 1)[..., None] * ab[None]
    return np.linalg.norm(points[:, None] - proj, axis=-1).min(axis=1)


def nearest_edges(net_file: str | Path, points: list[tuple[float, float]] | np.ndarray) -> list[str]:
    """The id of the normal (non-junction) edge whose lane is nearest to each point."""
    pts = np.asarray(points, float).reshape(-1, 2)
    if len(pts) == 0:
        return []
    lanes = [ln for ln in read_network(str(net_file)).lanes if not ln.internal and len(ln.shape) >= 2]
    d = np.stack([_dist_to_polyline(pts, ln.shape) for ln in lanes], axis=1)
    return [lanes[k].edge for k in d.argmin(axis=1)]


__all__ = ["Lane", "Network", "nearest_edges", "read_network"]
