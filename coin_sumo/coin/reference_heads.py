"""COIN's graph heads written the way the paper states them: the readable form of :class:`GraphHead`.

The fast path in ``networks.py`` computes the same values with algebra that hides the algorithm
(aggregation before the weight, attention vectors folded into W, only the ego's row of the second
layer, hand-written backwards and numba kernels). These functions are the formulas one by one, on
the same parameters (so a checkpoint works with either), for reading and for checking:
``COINConfig.critic_impl = "reference"`` trains with them, and the tests check that both forms give
the same values and gradients at the paper's widths.

Shapes: ``obs`` [B, obs_dim]; ``x`` [B, n, node_dim] the node inputs x_j (node 0 = the ego, padded
nodes zero); ``mask`` [B, n] real nodes; ``allowed`` [B, n, n] edges (self loops included). Each
returns the value [B] and, like the fast path, (layer-1 weights [B, n, n], the ego row's layer-2
weights [B, n]) where the graph has such weights.
"""
from __future__ import annotations

from typing import Protocol

import torch
import torch.nn.functional as F
from torch import nn

from coin_sumo.precision import f32


class GraphHead(Protocol):
    """The parameters these formulas read: those of ``networks.GraphHead`` (which imports this module, so
    it is named here by its shape, not imported). ``g1``/``g2``/``att1``/``att2`` exist for "gat" and
    "gcn" (no attention for "gcn"), ``s1_*``/``s2_*`` for "sage"."""

    graph: str  #: "gat", "gcn", "sage" or "mean"
    slope: float  #: LeakyReLU's negative slope
    w1: nn.Linear  #: node MLP, first layer
    w2: nn.Linear  #: node MLP, second layer (to h^(0))
    g1: nn.Linear  #: graph layer 1's W
    g2: nn.Linear  #: graph layer 2's W
    att1: torch.Tensor  #: [D, 2] layer 1's a = (a_src, a_dst)
    att2: torch.Tensor  #: [D, 2] layer 2's a
    s1_self: nn.Linear  #: GraphSAGE layer 1, self weight
    s1_nei: nn.Linear  #: GraphSAGE layer 1, neighbour weight
    s2_self: nn.Linear  #: GraphSAGE layer 2, self weight
    s2_nei: nn.Linear  #: GraphSAGE layer 2, neighbour weight
    obs_mlp: nn.Module  #: MLP(o_i)
    out: nn.Linear  #: value = out([h_i, MLP(o_i)])


def node_mlp(head: GraphHead, x: torch.Tensor) -> torch.Tensor:
    """h^(0)_j = LeakyReLU(W2 LeakyReLU(W1 x_j)): "two linear layers with LeakyReLU activation functions"."""
    return F.leaky_relu(head.w2(F.leaky_relu(head.w1(x), head.slope)), head.slope)


def readout(head: GraphHead, obs: torch.Tensor, h_ego: torch.Tensor) -> torch.Tensor:
    """value = Linear([h_i, MLP(o_i)]): the ego's graph feature beside its own observation's features."""
    return f32(head.out(torch.cat([h_ego, head.obs_mlp(obs)], dim=-1)).squeeze(-1))


def masked_softmax(scores: torch.Tensor, allowed: torch.Tensor) -> torch.Tensor:
    """softmax_j over the allowed j (others get exactly 0)."""
    return torch.softmax(f32(scores).masked_fill(~allowed, float("-inf")), dim=-1)


def gat_layer(h: torch.Tensor, w: torch.nn.Linear, att: torch.Tensor, allowed: torch.Tensor,
              slope: float) -> tuple[torch.Tensor, torch.Tensor]:
    """One GAT layer (Velickovic et al.): e_ij = LeakyReLU(a^T [W h_i || W h_j]), alpha_ij = softmax_j e_ij,
    h'_i = ReLU(sum_j alpha_ij W h_j). ``att`` [D, 2] holds a's two halves (a_src, a_dst)."""
    wh = w(h)  # [B, n, D]
    n = wh.shape[1]
    pairs = torch.cat([wh[:, :, None, :].expand(-1, -1, n, -1), wh[:, None, :, :].expand(-1, n, -1, -1)], dim=-1)
    a = torch.cat([att[:, 0], att[:, 1]]).to(pairs.dtype)  # a = [a_src; a_dst], 2D
    alpha = masked_softmax(F.leaky_relu(pairs @ a, slope), allowed)  # [B, n, n]
    return F.relu(alpha.to(wh.dtype) @ wh), alpha


def gat_head(head: GraphHead, obs: torch.Tensor, x: torch.Tensor, allowed: torch.Tensor):
    """Q^G_k or V^b with the paper's GAT: node MLP, two GAT layers over every node, the ego's h^(2)_i."""
    h0 = node_mlp(head, x)
    h1, alpha1 = gat_layer(h0, head.g1, head.att1, allowed, head.slope)
    h2, alpha2 = gat_layer(h1, head.g2, head.att2, allowed, head.slope)
    return readout(head, obs, h2[:, 0]), (alpha1, alpha2[:, 0])


def gcn_head(head: GraphHead, obs: torch.Tensor, x: torch.Tensor, allowed: torch.Tensor):
    """Variant ``coin-gcn`` (Kipf and Welling): h' = ReLU(D^-1/2 A D^-1/2 W h), A with self loops."""
    a = allowed.to(torch.promote_types(x.dtype, torch.float32))
    deg = a.sum(-1)
    norm = a / torch.sqrt(deg[:, :, None] * deg[:, None, :])
    h = node_mlp(head, x)
    for w in (head.g1, head.g2):
        wh = w(h)
        h = F.relu(norm.to(wh.dtype) @ wh)
    return readout(head, obs, h[:, 0]), (norm, norm[:, 0])


def sage_head(head: GraphHead, obs: torch.Tensor, x: torch.Tensor, allowed: torch.Tensor):
    """Variant ``coin-sage`` (GraphSAGE, mean aggregator): h'_i = ReLU(W_self h_i + b + W_nei mean_{j != i} h_j)."""
    n = allowed.shape[-1]
    nei = (allowed & ~torch.eye(n, dtype=torch.bool, device=allowed.device)).to(torch.promote_types(x.dtype, torch.float32))
    mean = nei / nei.sum(-1, keepdim=True).clamp_min(1)  # an ego without neighbours aggregates 0
    h = node_mlp(head, x)
    for w_self, w_nei in ((head.s1_self, head.s1_nei), (head.s2_self, head.s2_nei)):
        h = F.relu(w_self(h) + w_nei(mean.to(h.dtype) @ h))
    return readout(head, obs, h[:, 0]), (mean, mean[:, 0])


def mean_head(head: GraphHead, obs: torch.Tensor, x: torch.Tensor, mask: torch.Tensor):
    """Ablation ``coin-no-gat``: no graph, the mean of h^(0) over the real nodes."""
    w = mask.to(torch.promote_types(x.dtype, torch.float32))
    w = w / w.sum(-1, keepdim=True)
    h0 = node_mlp(head, x)
    return readout(head, obs, (w[..., None].to(h0.dtype) * h0).sum(1)), (None, w)


def reference_head(head: GraphHead, obs: torch.Tensor, x: torch.Tensor, mask: torch.Tensor, allowed: torch.Tensor):
    """The value of ``head`` (its ``graph`` kind) in the paper's form: (value [B], attention)."""
    if head.graph == "gat":
        return gat_head(head, obs, x, allowed)
    if head.graph == "gcn":
        return gcn_head(head, obs, x, allowed)
    if head.graph == "sage":
        return sage_head(head, obs, x, allowed)
    return mean_head(head, obs, x, mask)


__all__ = ["gat_head", "gat_layer", "gcn_head", "mean_head", "node_mlp", "reference_head", "sage_head"]
