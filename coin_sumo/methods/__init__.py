"""Methods: the contract (`base`), the registry (`registry`), shared networks (`nets`), the replay
buffer (`replay`) and the shared TD3 core (`td3`)."""
from __future__ import annotations

from coin_sumo.methods.base import (
    ACT_DIM,
    OBS_DIM,
    STATE_DIM,
    ContractError,
    JointFrame,
    Method,
    config_from_dict,
    resolve_device,
    validate_method_class,
)
from coin_sumo.methods.replay import JointReplay, ReplayBatch

__all__ = [
    "ACT_DIM", "OBS_DIM", "STATE_DIM", "ContractError", "JointFrame", "JointReplay", "Method",
    "ReplayBatch", "config_from_dict", "resolve_device", "validate_method_class",
]
