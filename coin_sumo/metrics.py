"""The names of the six per-episode metrics, defined once for every layer that writes or reads them.

``env.episode_metrics()`` computes them (docs/design.md section 4.7); the rollout, the training log,
the test files and the report all name them by these keys. This module imports nothing, so any
layer (the report included) may read it.
"""
from __future__ import annotations

#: the six metrics in the order the logs and test files write them
METRIC_KEYS = ("success_rate", "collision_rate", "off_road_rate", "safety", "efficiency", "avg_travel_steps")

__all__ = ["METRIC_KEYS"]
