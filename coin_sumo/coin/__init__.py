"""COIN (CIG-TD3) and its ablations/variants; registered as methods through entry points."""
from __future__ import annotations

from coin_sumo.coin.coin import COIN, COINConfig
from coin_sumo.coin.variants import VARIANTS

__all__ = ["COIN", "COINConfig", "VARIANTS"]
