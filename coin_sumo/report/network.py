"""The drawn road network, read straight from a scenario's ``.net.xml`` with sumolib (``coin_sumo.netfile``).

The trajectory figures draw these lanes (each lane's centre-line shape widened by its width, the
junction shapes filled), so what is drawn is the network the simulator ran, not a hand-made sketch.
"""
from __future__ import annotations

import numpy as np

from coin_sumo.netfile import Lane, Network, nearest_edges, read_network


def lane_outline(lane: Lane) -> np.ndarray:
    """The lane as a closed polygon: its centre line offset by half its width on both sides."""
    s = lane.shape
    if len(s) < 2:
        return s
    seg = np.diff(s, axis=0)
    seg /= np.maximum(np.linalg.norm(seg, axis=1, keepdims=True), 1e-9)
    tang = np.vstack([seg[:1], seg[:-1] + seg[1:], seg[-1:]])
    tang /= np.maximum(np.linalg.norm(tang, axis=1, keepdims=True), 1e-9)
    normal = np.stack([-tang[:, 1], tang[:, 0]], axis=1) * lane.width / 2
    return np.vstack([s + normal, (s - normal)[::-1]])


__all__ = ["Lane", "Network", "lane_outline", "nearest_edges", "read_network"]
