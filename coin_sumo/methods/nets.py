"""Shared networks and tensor helpers for the methods (MLP, actor, twin critics, target updates).

Kept small and explicit (CleanRL style): every TD3-family method builds its networks from these.
"""
from __future__ import annotations

from collections.abc import Iterable, Sequence

import numpy as np
import torch
from torch import nn

from coin_sumo.methods import neighbours

#: scale of each of the 10 state entries: x, y /100 m; cos, sin as is; vx, vy /22.2 m/s (80 km/h);
#: the two checkpoint vectors (dx, dy) /50 m (the observation's navigation cap)
STATE_SCALE = np.array([100.0, 100.0, 1.0, 1.0, 22.2, 22.2, 50.0, 50.0, 50.0, 50.0], np.float32)


def normalise_state(states: np.ndarray | torch.Tensor) -> np.ndarray | torch.Tensor:
    """Bring world-frame SI states [..., 10] to O(1): positions/100, velocities/22.2, checkpoints/50."""
    if isinstance(states, torch.Tensor):
        return states / torch.as_tensor(STATE_SCALE, device=states.device, dtype=states.dtype)
    return np.asarray(states, np.float32) / STATE_SCALE


def neighbour_matrix(states: np.ndarray, radius: float) -> np.ndarray:
    """[N, N] bool: agent j is closer than ``radius`` metres to agent i (j != i), from one frame's states [N, 10].

    TraCo's execution-time domain (40 m); distances in float32. The comparison is
    :mod:`coin_sumo.methods.neighbours`' (the one every method uses).
    """
    return neighbours.neighbour_matrix(states, radius, np.float32)


def diag_gaussian_kl(mu0: torch.Tensor, log_std0: torch.Tensor, mu1: torch.Tensor, log_std1: torch.Tensor
                     ) -> torch.Tensor:
    """KL( N(mu0, diag exp(log_std0)^2) || N(mu1, diag exp(log_std1)^2) ), summed over the last dim.

    The one diagonal-Gaussian KL of the package: PPO's KL penalty (behaviour policy against the
    current one; RLlib's DiagGaussian.kl) and COIN's CVAE term (against the standard normal:
    ``coin.networks.kl_to_standard_normal``). Per dim: log(s1/s0) + (s0^2 + (mu0 - mu1)^2) / (2 s1^2) - 1/2.
    """
    var0, var1 = (2 * log_std0).exp(), (2 * log_std1).exp()
    return (log_std1 - log_std0 + (var0 + (mu0 - mu1) ** 2) / (2 * var1) - 0.5).sum(-1)


def ego_frame(ego_states: torch.Tensor, other_states: torch.Tensor) -> torch.Tensor:
    """Other agents' states relative to the ego, in the ego's heading frame (SI units).

    ``ego_states`` [B, 10], ``other_states`` [B, M, 10] -> [B, M, 6]: relative position (2),
    relative heading as cos/sin (2), relative velocity (2), all rotated into the ego frame.
    """
    c, s = ego_states[:, None, 2], ego_states[:, None, 3]

    def rot(dx: torch.Tensor, dy: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return c * dx + s * dy, -s * dx + c * dy

    px, py = rot(other_states[..., 0] - ego_states[:, None, 0], other_states[..., 1] - ego_states[:, None, 1])
    hc, hs = rot(other_states[..., 2], other_states[..., 3])
    vx, vy = rot(other_states[..., 4] - ego_states[:, None, 4], other_states[..., 5] - ego_states[:, None, 5])
    return torch.stack([px, py, hc, hs, vx, vy], dim=-1)


def mlp(in_dim: int, out_dim: int, hidden: Sequence[int] = (256, 256), activation: type[nn.Module] = nn.ReLU,
        out_activation: type[nn.Module] | None = None) -> nn.Sequential:
    """Plain MLP: Linear -> activation for each hidden size, then a Linear head (+ optional output activation)."""
    layers: list[nn.Module] = []
    d = in_dim
    for h in hidden:
        layers += [nn.Linear(d, h), activation()]
        d = h
    layers.append(nn.Linear(d, out_dim))
    if out_activation is not None:
        layers.append(out_activation())
    return nn.Sequential(*layers)


class Actor(nn.Module):
    """Deterministic policy mu(o) in [-1, 1]^act_dim: a three-layer MLP with a tanh head (COIN's actor)."""

    def __init__(self, obs_dim: int, act_dim: int, hidden: int = 256) -> None:
        super().__init__()
        self.net = mlp(obs_dim, act_dim, (hidden, hidden), out_activation=nn.Tanh)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.net(obs)


class TwinQ(nn.Module):
    """Two independent Q(x, a) heads (TD3's clipped double Q); ``x`` is any per-agent input vector."""

    def __init__(self, in_dim: int, act_dim: int, hidden: int = 256) -> None:
        super().__init__()
        self.q1 = mlp(in_dim + act_dim, 1, (hidden, hidden))
        self.q2 = mlp(in_dim + act_dim, 1, (hidden, hidden))

    def forward(self, x: torch.Tensor, a: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        xa = torch.cat([x, a], dim=-1)
        return self.q1(xa).squeeze(-1), self.q2(xa).squeeze(-1)

    def q1_only(self, x: torch.Tensor, a: torch.Tensor) -> torch.Tensor:
        return self.q1(torch.cat([x, a], dim=-1)).squeeze(-1)


@torch.no_grad()
def soft_update(target: nn.Module, source: nn.Module, tau: float) -> None:
    """Polyak averaging theta_targ <- tau * theta + (1 - tau) * theta_targ (fused over all tensors)."""
    tp = [p for p in target.parameters()]
    sp = [p for p in source.parameters()]
    torch._foreach_lerp_(tp, sp, tau)  # theta_targ + tau (theta - theta_targ): one pass over the tensors


@torch.no_grad()
def hard_update(target: nn.Module, source: nn.Module) -> None:
    """Copy parameters (and buffers) from source to target."""
    target.load_state_dict(source.state_dict())


def freeze(module: nn.Module) -> nn.Module:
    """Targets are never trained by an optimiser: switch off their gradients."""
    for p in module.parameters():
        p.requires_grad_(False)
    return module


def num_params(modules: Iterable[nn.Module]) -> int:
    return sum(p.numel() for m in modules for p in m.parameters())


__all__ = ["STATE_SCALE", "Actor", "TwinQ", "diag_gaussian_kl", "ego_frame", "freeze", "hard_update", "mlp", "neighbour_matrix",
           "normalise_state",
           "num_params", "soft_update"]
