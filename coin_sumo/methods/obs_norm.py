"""Running observation normalisation: an option of every method (``obs_norm``; off = the paper's raw inputs).

Why it exists: the env's observation is MetaDrive's, every feature in [0, 1], and the features that say
where a car is across the road barely move: the road-edge distances are in units of 18 m (crossing a
3.5 m lane moves them by 0.19) and the lane-relative offset reads the same in either lane. On the
learning tests' straight road the seeds that failed drove one lane's curve from both lanes; with the
edge distances made larger they learned (docs/learning-tests.md). Dividing each feature by its running
standard deviation, as gymnasium's ``NormalizeObservation`` (CleanRL's PPO), SB3's ``VecNormalize`` and
RLlib's ``MeanStdFilter`` do, makes those features as large as the others without changing the env.

How the methods use it: the statistics are updated from every observed frame's observations; a method
stores raw observations (its replay or rollout) where it can, and normalises each observation with the
current statistics when a network reads it, so a replayed transition is read as the latest statistics
say (SB3's way for off-policy replay). The statistics are gymnasium's ``RunningMeanStd`` (float64).
"""
from __future__ import annotations

from typing import Any

import numpy as np
import torch
from gymnasium.wrappers.utils import RunningMeanStd


class ObsNormaliser:
    """(obs - running mean) / sqrt(running var + eps), clipped to +-``clip``, per feature."""

    def __init__(self, dim: int, clip: float = 10.0, eps: float = 1e-8) -> None:
        self.dim, self.clip, self.eps = int(dim), float(clip), float(eps)
        # a negligible prior count (gymnasium's default is 1e-4 of mean 0 and var 1): the statistics are the data's
        self.stats = RunningMeanStd(epsilon=1e-12, shape=(self.dim,))
        #: (mean, 1/std) in float32, as numpy arrays and per torch device; dropped whenever the statistics change
        self._cache: dict[str | torch.device, tuple[Any, Any]] = {}

    def update(self, obs: np.ndarray) -> None:
        """Add a batch of raw observations [n, dim] to the statistics."""
        obs = np.asarray(obs, np.float64).reshape(-1, self.dim)
        if len(obs):
            self.stats.update(obs)
            self._cache.clear()

    def _scale(self, device: torch.device | None = None) -> tuple[Any, Any]:
        """(mean, 1/std) as float32 numpy arrays (device None) or tensors on ``device``, computed once per update."""
        key = "numpy" if device is None else device
        if key not in self._cache:
            if "numpy" not in self._cache:
                self._cache["numpy"] = (self.stats.mean.astype(np.float32),
                                        (1.0 / np.sqrt(self.stats.var + self.eps)).astype(np.float32))
            if device is not None:
                self._cache[device] = tuple(torch.from_numpy(a).to(device) for a in self._cache["numpy"])
        return self._cache[key]

    def __call__(self, obs: np.ndarray | torch.Tensor) -> np.ndarray | torch.Tensor:
        """Normalised float32 copy of raw observations [..., dim] (a numpy array or a tensor, as given)."""
        if isinstance(obs, torch.Tensor):
            mean_t, inv_t = self._scale(obs.device)
            return ((obs.float() - mean_t) * inv_t).clamp(-self.clip, self.clip)
        mean, inv = self._scale()
        return np.clip((np.asarray(obs, np.float32) - mean) * inv, -self.clip, self.clip).astype(np.float32)

    def state_dict(self) -> dict[str, Any]:
        return {"mean": torch.from_numpy(self.stats.mean.copy()), "var": torch.from_numpy(self.stats.var.copy()),
                "count": float(self.stats.count)}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.stats.mean = np.asarray(state["mean"], np.float64).copy()
        self.stats.var = np.asarray(state["var"], np.float64).copy()
        self.stats.count = float(state["count"])
        self._cache.clear()



def checkpoint_entry(normaliser: ObsNormaliser | None) -> dict[str, Any]:
    """The method checkpoint's ``obs_norm`` entry (none without the option), for a method's ``state_dict``."""
    return {} if normaliser is None else {"obs_norm": normaliser.state_dict()}


def restore(normaliser: ObsNormaliser | None, state: dict[str, Any]) -> None:
    """Load a method checkpoint's statistics into ``normaliser``; a checkpoint without them is refused when the
    option is on (its networks were trained on other inputs)."""
    if normaliser is None:
        return
    if "obs_norm" not in state:
        raise ValueError("this checkpoint has no observation statistics, but the method's obs_norm is on")
    normaliser.load_state_dict(state["obs_norm"])


__all__ = ["ObsNormaliser", "checkpoint_entry", "restore"]
