"""Named presets: settings measured to learn a task, per method, for a user to start from.

A preset is, for each method that has it, the method's Config overrides, the env's overrides and the
training budget, on the scenario they were measured on. ``straight`` is the one every method is shown to
learn (tests/test_learning.py trains it on several seeds); why each setting is what it is, and every seed
measured with it: docs/learning-tests.md. On the command line::

    coin-bench train --preset straight --method itd3 --out runs/itd3_straight

(``--set``, ``--env`` and ``--steps`` still override the preset's fields one by one.)
"""
from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any


@dataclass(frozen=True)
class Preset:
    """One method's settings in a preset (read-only: copy ``method_config`` and ``env`` before changing them)."""

    method_config: Mapping[str, Any]  #: the method's Config fields to override; the others keep their defaults
    env: Mapping[str, Any]  #: ``make_env`` overrides
    env_steps: int  #: env steps of training
    scenario: str = "straight"  #: the scenario the settings were measured on


def _frozen(**settings: Any) -> Mapping[str, Any]:
    return MappingProxyType(settings)


# ---- "straight": one agent on the 100 m straight road, no respawn (docs/learning-tests.md) --------------
#: the TD3 family's base
STRAIGHT_TD3 = _frozen(
    hidden=64,  # a small network
    batch_size=64,
    buffer_size=20_000,
    warmup_transitions=300,  # a short random warm-up
    learning_starts=300,
    policy_delay=2,
    actor_lr=3e-4,
    critic_lr=1e-3,
    exploration_noise=0.2,
    exploration_noise_rho=0.9,  # noise correlated in time: a drift of about 1 s, not a jitter
    target_noise=0.1,
    tau=0.05,  # faster targets than the paper's 0.005
    actor_init_scale=3e-3,  # the actor's output layer starts near 0: the untrained car drives straight
    obs_norm=True,  # observations normalised by their running mean and std
)
#: ITD3 and TraCo: four gradient steps per env step and one cure per way their seeds failed
STRAIGHT_TD3_FOUR_STEPS = _frozen(**{
    **STRAIGHT_TD3,
    "gradient_steps": 4,
    "gamma": 0.95,  # cure: the critic's throttle slope turning negative at speed
    "critic_lr": 3e-4,  # cure: the critic's first-layer ReLUs dying
    "actor_preact_l2": 0.01,  # cure: an actor parked in tanh's saturation at full brake
    "actor_lr": 1e-4,  # cure: seeds weaving off the road at full throttle
})
#: COIN: the same at two gradient steps per env step, at its narrow widths
STRAIGHT_COIN = _frozen(**{
    **STRAIGHT_TD3_FOUR_STEPS,
    "gradient_steps": 2,
    "local_hidden": 32,
    "gat_dim": 64,
    "gat_mlp_hidden": 32,
    "node_feat_dim": 128,
})
#: env steps of ITD3's training (18 of 18 seeds learned in it; at 2,500 one fresh seed of six did not, nor at 5,000)
STRAIGHT_TD3_STEPS = 5000
#: env steps of COIN's and TraCo's training: half ITD3's, every fresh seed measured learned in it
STRAIGHT_TD3_HALF_STEPS = 2500
#: env steps of the PPO family's training: 80 rollouts of 200
STRAIGHT_PPO_STEPS = 16_000
#: the PPO family (IPPO, CPPO, MFPO, CoPO)
STRAIGHT_PPO = _frozen(
    hidden=64,
    batch_size=200,  # 200-step rollouts
    minibatch_size=50,
    num_epochs=10,
    lr=1e-3,
    init_log_std=-1.0,  # initial std 0.37
    kl_coeff=0.2,  # RLlib's adaptive KL penalty, kept
    vf_clip=0.0,  # no value clip
    gamma=0.95,
    lam=0.9,
    lr_anneal_updates=STRAIGHT_PPO_STEPS // 200,  # the learning rate decayed to 0 over the run's 80 updates
    obs_norm=True,
)
#: one agent, episodes of 10 s (100 steps of 0.1 s)
STRAIGHT_ENV_10S = _frozen(horizon=1, max_agent_steps=100)
#: one agent, episodes of 15 s
STRAIGHT_ENV_15S = _frozen(horizon=1, max_agent_steps=150)

#: preset name -> method -> its settings
PRESETS: Mapping[str, Mapping[str, Preset]] = MappingProxyType({
    "straight": MappingProxyType({
        "itd3": Preset(STRAIGHT_TD3_FOUR_STEPS, STRAIGHT_ENV_10S, STRAIGHT_TD3_STEPS),
        "traco": Preset(STRAIGHT_TD3_FOUR_STEPS, STRAIGHT_ENV_15S, STRAIGHT_TD3_HALF_STEPS),
        "coin": Preset(STRAIGHT_COIN, STRAIGHT_ENV_10S, STRAIGHT_TD3_HALF_STEPS),
        **{name: Preset(STRAIGHT_PPO, STRAIGHT_ENV_15S, STRAIGHT_PPO_STEPS) for name in ("ippo", "cppo", "mfpo", "copo")},
    }),
})


def get_preset(name: str, method: str) -> Preset:
    """``method``'s settings in preset ``name``; a one-line ValueError names what exists where either is unknown."""
    from coin_sumo.names import nearest

    if name not in PRESETS:
        raise ValueError(f"unknown preset '{name}'{nearest(name, list(PRESETS))}; presets: {', '.join(PRESETS)}")
    per_method = PRESETS[name]
    if method not in per_method:
        raise ValueError(f"preset '{name}' has no settings for method '{method}'; it has: {', '.join(per_method)}")
    return per_method[method]


__all__ = ["PRESETS", "Preset", "get_preset"]
