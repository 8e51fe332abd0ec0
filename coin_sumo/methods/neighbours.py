"""Who is within radius of whom: the one definition every method's neighbourhood uses.

TraCo's domain (40 m, at execution and in training), CoPO's neighbour rewards (40 m), MFPO's
mean field (10 m), CPPO's nearest neighbours (40 m) and COIN's sparse graph (the ``coin-sparse-graph`` variant, 40 m) all ask
the same question: is agent j closer than ``radius`` metres to agent i? They ask it here.

The comparison is strict, ``distance < radius``: an agent exactly ``radius`` metres away is outside.
Why strict: four of the five places that had their own copy (TraCo's two masks, the PPO family's
mask and CPPO's nearest neighbours) already used ``<``, and "within 40 m" reads as "closer than
40 m"; COIN's sparse graph used ``<=`` and now agrees. The two differ only for a pair at exactly
the radius, which float positions from the simulator practically never give.
The squared distance is compared with ``radius ** 2`` (no square root), in the dtype of the positions.
"""
from __future__ import annotations

from typing import TypeVar

import numpy as np
import torch

Array = TypeVar("Array", np.ndarray, torch.Tensor)


def squared_distances(a: Array, b: Array) -> Array:
    """[..., N, M] squared distances between points ``a`` [..., N, D] and ``b`` [..., M, D] (numpy or torch)."""
    diff = a[..., :, None, :] - b[..., None, :, :]
    return (diff * diff).sum(-1)


def within(d2: Array, radius: float) -> Array:
    """THE comparison: True where a squared distance ``d2`` is strictly inside ``radius`` (see the module)."""
    return d2 < radius * radius


def within_radius(a: Array, b: Array, radius: float) -> Array:
    """[..., N, M] bool: point ``b[..., j]`` is closer than ``radius`` to point ``a[..., i]`` (self included)."""
    return within(squared_distances(a, b), radius)


def neighbour_matrix(positions: np.ndarray, radius: float, dtype: type = np.float64) -> np.ndarray:
    """[N, N] bool from one frame's positions [N, >= 2] (x, y first): j != i and j closer than ``radius`` to i.

    ``dtype`` is the precision the distances are computed in (TraCo's execution uses float32, the
    PPO family float64, as each did before this helper)."""
    p = np.asarray(positions, dtype)[:, :2]
    out = within_radius(p, p, radius)
    np.fill_diagonal(out, False)
    return out


__all__ = ["neighbour_matrix", "squared_distances", "within", "within_radius"]
