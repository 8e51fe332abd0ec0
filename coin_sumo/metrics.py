"""The names of the six per-episode metrics, defined once for every layer that writes or reads them.

``env.episode_metrics()`` computes them (docs/design.md section 4.7); the rollout, the training log,
the test files and the report all name them by these keys. This module imports nothing, so any
layer (the report included) may read it.
"""
from __future__ import annotations

#: the six metrics in the order the logs and test files write them
METRIC_KEYS = ("success_rate", "collision_rate", "off_road_rate", "safety", "efficiency", "avg_travel_steps")

#: SUMO's surrogate safety measures, added to ``episode_metrics()`` only by ``make_env(..., ssm=True)``
#: (docs/ssm.md): the least time-to-collision (s), the conflicts with TTC under
#: :data:`TTC_THRESHOLD` (counted per agent), the greatest deceleration rate to avoid a crash (m/s^2) and the
#: least post-encroachment time (s); NaN where SUMO logged no such value
SSM_KEYS = ("min_ttc", "ttc_conflicts", "max_drac", "min_pet")
#: s: SUMO's default TTC threshold (``--device.ssm.thresholds``), below which an encounter is a conflict
TTC_THRESHOLD = 3.0

__all__ = ["METRIC_KEYS", "SSM_KEYS", "TTC_THRESHOLD"]
