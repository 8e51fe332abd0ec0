"""COIN's networks: the local interaction module (CVAE, or attention for a variant), the graph
modules (dense GAT / GCN / GraphSAGE / mean pooling) and the dual-level centralised critic that
produces Q^G_1, Q^G_2 and the counterfactual baseline V^b in one network (paper Algorithm 1).

Conventions (all dense, padded, masked):

- B = batch of ego transitions, n = nodes per ego = the ego (always node 0) + the other agents of
  its frame, padded to the batch's largest frame; ``mask`` [B, n] is True for real agents.
- Every node feature depends on the ego (z_ij is the pair (ego i, agent j)'s latent), so the graph
  work is B x n wide. What keeps it fast (the update-time target: docs/design.md section 9):
  * the node MLP is the paper's two linear layers, each followed by LeakyReLU, so h^(0) (128-d) is
    computed in full; what stays exact is linear algebra after it: a GAT layer's aggregation is done
    on h^(0) before its weight W (sum_j alpha_ij W h_j = W sum_j alpha_ij h_j: 128-d instead of the
    layer's width), and the attention vectors are folded into W (a . W h = (W^T a) . h);
  * attention scores use the additive form a_src . Wh_i + a_dst . Wh_j (two [B, n] vectors; the
    [B, n, n, 2H] concatenation is never built);
  * the second graph layer is only evaluated for the ego's row (the critic reads h^(2)_i only);
  * the twin heads Q^G_1, Q^G_2 (and V^b) are independent GraphHeads over the same node inputs, run one
    after the other (running them as one batched network was measured no faster: the work is arithmetic);
  * ego-only terms of first layers are computed once per ego, not once per pair.
- Padding never changes a result: padded nodes are zeroed, get attention exactly 0 (exp(-inf)) and
  are excluded from every mean and every loss.
"""
from __future__ import annotations

import math

import numpy as np
import torch
import torch.nn.functional as F
from numba import njit, prange
from torch import nn

from coin_sumo.coin.reference_heads import reference_head
from coin_sumo.methods.neighbours import within_radius
from coin_sumo.methods.nets import diag_gaussian_kl
from coin_sumo.precision import f32

GRAPHS = ("gat", "gcn", "sage", "mean")  #: graph module kinds ("mean" = no GAT: masked mean pooling)
LOCALS = ("cvae", "attn", "none")  #: local interaction module kinds
#: forms of the graph heads: "fused" (this module's fast path) or "reference" (reference_heads.py, the paper's formulas)
IMPLS = ("fused", "reference")


# ---------------------------------------------------------------------------------------------
# building blocks
# ---------------------------------------------------------------------------------------------
def masked_softmax(scores: torch.Tensor, allowed: torch.Tensor) -> torch.Tensor:
    """Softmax over the last dim where ``allowed``; disallowed entries get exactly 0 (in float32 at least:
    under bf16 autocast the scores are upcast, as exponentials and their sums need fp32)."""
    return torch.softmax(f32(scores).masked_fill(~allowed, float("-inf")), dim=-1)


def kl_to_standard_normal(mu: torch.Tensor, logvar: torch.Tensor) -> torch.Tensor:
    """The CVAE's KL( N(mu, exp(logvar)) || N(0, I) ), summed over the last dim: the shared diagonal-Gaussian
    KL (:func:`coin_sumo.methods.nets.diag_gaussian_kl`) with log std = logvar / 2 against mean 0, log std 0."""
    zero = torch.zeros_like(mu)
    return diag_gaussian_kl(mu, 0.5 * logvar, zero, zero)


def radius_adjacency(pos: torch.Tensor, mask: torch.Tensor, radius: float) -> torch.Tensor:
    """[B, n, n] bool: j and k both present and closer than ``radius`` metres (positions in metres; the
    shared strict test of :mod:`coin_sumo.methods.neighbours`; j == k is in for any radius > 0)."""
    return within_radius(pos, pos, radius) & mask[:, :, None] & mask[:, None, :]


# ---------------------------------------------------------------------------------------------
# local interaction modules: per-pair latents z_ij
# ---------------------------------------------------------------------------------------------
class LocalCVAE(nn.Module):
    """Paper Eqs. 1-3: encoder q(z_ij | o_i, s_i, s_j, a_i, a_j), decoder p(y | z_ij, o_i, s_i, s_j, a_i, a_j),
    y = [o_i', s_i', r_i]. The first layer of each is split into an ego part (once per ego) and a
    pair part (once per pair); that is exactly one Linear on the concatenation."""

    def __init__(self, obs_dim: int, state_dim: int, act_dim: int, latent_dim: int = 20, hidden: int = 64) -> None:
        super().__init__()
        self.ego_dim = obs_dim + state_dim + act_dim
        self.node_dim = state_dim + act_dim
        self.y_dim = obs_dim + state_dim + 1
        self.latent_dim = latent_dim
        self.enc_ego = nn.Linear(self.ego_dim, hidden)
        self.enc_node = nn.Linear(self.node_dim, hidden, bias=False)
        self.enc_mid = nn.Linear(hidden, hidden)
        self.enc_out = nn.Linear(hidden, 2 * latent_dim)
        self.dec_ego = nn.Linear(self.ego_dim, hidden)
        self.dec_node = nn.Linear(self.node_dim + latent_dim, hidden, bias=False)
        self.dec_mid = nn.Linear(hidden, hidden)
        self.dec_out = nn.Linear(hidden, self.y_dim)

    def encode(self, ego: torch.Tensor, node: torch.Tensor, need_logvar: bool = True
               ) -> tuple[torch.Tensor, torch.Tensor | None]:
        """ego [B, ego_dim] = [o_i, s_i, a_i]; node [B, n, node_dim] = [s_j, a_j] -> mu, logvar [B, n, latent].

        ``need_logvar=False`` (posterior means only: targets, the actor step) computes just the mu half
        of the output layer and returns logvar None."""
        h = F.relu(self.enc_ego(ego)[:, None, :] + self.enc_node(node))
        h = F.relu(self.enc_mid(h))
        if not need_logvar:
            k = self.latent_dim
            return F.linear(h, self.enc_out.weight[:k], self.enc_out.bias[:k]), None
        mu, logvar = self.enc_out(h).chunk(2, dim=-1)
        return mu, logvar.clamp(-10.0, 4.0)

    def decode(self, ego: torch.Tensor, node: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        """ego [B, ego_dim]; node [B, m, node_dim]; z [B, m, latent] -> y_hat [B, m, y_dim]."""
        h = F.relu(self.dec_ego(ego)[:, None, :] + self.dec_node(torch.cat([node, z], dim=-1)))
        return self.dec_out(F.relu(self.dec_mid(h)))

    def loss(self, ego: torch.Tensor, node: torch.Tensor, mask: torch.Tensor, mu: torch.Tensor,
             logvar: torch.Tensor, z: torch.Tensor, y: torch.Tensor, pairs: torch.Tensor | None,
             kl_weight: float = 1.0) -> dict[str, torch.Tensor]:
        """Negative ELBO (Eq. 3) with a unit-variance Gaussian likelihood:
        recon = 0.5 ||y - y_hat||^2 over the decoded pairs (mean), KL = closed form (mean over all
        present pairs), loss = recon + kl_weight * KL. ``pairs`` [B, m] indexes the pairs to decode
        (None = all n, then padded pairs are excluded from the mean)."""
        if pairs is None:
            node_sel, z_sel, w = node, z, mask.float()
        else:
            idx = pairs[..., None]
            node_sel = node.gather(1, idx.expand(-1, -1, node.shape[-1]))
            z_sel = z.gather(1, idx.expand(-1, -1, z.shape[-1]))
            w = mask.gather(1, pairs).float()
        y_hat = self.decode(ego, node_sel, z_sel)
        sq = 0.5 * (f32(y_hat) - y[:, None, :]).pow(2).sum(-1)
        recon = (sq * w).sum() / w.sum().clamp_min(1.0)
        maskf = mask.float()
        kl = (kl_to_standard_normal(f32(mu), f32(logvar)) * maskf).sum() / maskf.sum().clamp_min(1.0)
        return {"loss": recon + kl_weight * kl, "recon": recon, "kl": kl}


class LocalAttention(nn.Module):
    """Variant ``coin-attn-local``: attention-based pairwise fusion instead of the CVAE.

    z_ij = alpha_ij * v_j with alpha_ij = softmax_j(q_i . k_j / sqrt(d)) over present agents, query
    from the ego [o_i, s_i, a_i], key/value from [s_j, a_j]; trained end to end by the critic loss
    (no ELBO). Same 20-d latent size as the CVAE so the graph module is unchanged."""

    def __init__(self, obs_dim: int, state_dim: int, act_dim: int, latent_dim: int = 20, hidden: int = 64) -> None:
        super().__init__()
        self.ego_dim = obs_dim + state_dim + act_dim
        self.node_dim = state_dim + act_dim
        self.latent_dim = latent_dim
        self.query = nn.Sequential(nn.Linear(self.ego_dim, hidden), nn.ReLU(), nn.Linear(hidden, latent_dim))
        self.key_value = nn.Sequential(nn.Linear(self.node_dim, hidden), nn.ReLU(), nn.Linear(hidden, 2 * latent_dim))

    def forward(self, ego: torch.Tensor, node: torch.Tensor, mask: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """-> z [B, n, latent], alpha [B, n]."""
        q = self.query(ego)
        k, v = self.key_value(node).chunk(2, dim=-1)
        scores = (k @ q[:, :, None]).squeeze(-1) / math.sqrt(self.latent_dim)
        alpha = masked_softmax(scores, mask)
        return alpha[..., None] * v, alpha


@njit(parallel=True, fastmath=True, cache=True)
def _row_dot(h1: np.ndarray, g: np.ndarray, n: int, out: np.ndarray) -> None:  # pragma: no cover - compiled
    """out[p] = h1[p] . g[p // n]: one read of h1 (CPU backward of EgoReadout)."""
    for b in prange(g.shape[0]):
        gb = g[b]
        for p in range(b * n, (b + 1) * n):
            acc = np.float32(0.0)
            for f in range(h1.shape[1]):
                acc += h1[p, f] * gb[f]
            out[p] = acc


@njit(parallel=True, fastmath=True, cache=True)
def _readout_grad(h1: np.ndarray, alpha: np.ndarray, d_x: np.ndarray, g: np.ndarray, w_dst: np.ndarray,
                  w_src: np.ndarray, d_src: np.ndarray, n: int, out: np.ndarray) -> None:  # pragma: no cover
    """out = ReLU'(h1) * (alpha_j g_b + d_x_j w_dst [+ d_src_b w_src on the ego row]), in one pass."""
    zero = np.float32(0.0)
    for b in prange(g.shape[0]):
        gb = g[b]
        for p in range(b * n, (b + 1) * n):
            a, dx = alpha[p], d_x[p]
            ds = d_src[b] if p == b * n else zero
            for f in range(h1.shape[1]):
                v = a * gb[f] + dx * w_dst[f] + ds * w_src[f]
                out[p, f] = v if h1[p, f] > zero else zero


@njit(parallel=True, fastmath=True, cache=True)
def _gat_alpha(s: np.ndarray, allowed: np.ndarray, slope: float, out: np.ndarray) -> None:  # pragma: no cover
    """out[b, i, j] = softmax_j over allowed j of LeakyReLU(s[b, i, 0] + s[b, j, 1]) (exactly 0 elsewhere).

    Only O(B n) exponentials: with D = max_j s_j,dst and t = s_i,src + D, m_i = LeakyReLU(t) bounds the
    row, and exp(LeakyReLU(x_ij) - m_i) = max(exp(t - m_i) exp(s_j,dst - D), exp(slope t - m_i) exp(slope (s_j,dst - D)))
    (exp is monotonic, LeakyReLU(x) = max(x, slope x)); every factor is <= 1, so nothing overflows.
    A row whose allowed entries all underflow (scores ~90 below the bound) is redone with its exact max.
    """
    bsz, n = allowed.shape[0], allowed.shape[1]
    sl = np.float32(slope)
    for b in prange(bsz):
        dst = s[b, :, 1].copy()
        top = dst.max()
        e_pos = np.exp(dst - top)
        e_neg = np.exp(sl * (dst - top))
        for i in range(n):
            src = s[b, i, 0]
            t = src + top
            m = t if t > 0 else sl * t
            f_pos = np.float32(np.exp(t - m))
            f_neg = np.float32(np.exp(sl * t - m))
            tot = np.float32(0.0)
            for j in range(n):
                v = max(f_pos * e_pos[j], f_neg * e_neg[j]) * allowed[b, i, j]
                out[b, i, j] = v
                tot += v
            if not tot > 1e-30:  # underflow: the exact row maximum instead of the bound
                row_max = -np.inf
                for j in range(n):
                    if allowed[b, i, j]:
                        x = src + dst[j]
                        row_max = max(row_max, max(x, sl * x))
                tot = np.float32(0.0)
                for j in range(n):
                    x = src + dst[j]
                    v = np.float32(np.exp(max(x, sl * x) - row_max)) if allowed[b, i, j] else np.float32(0.0)
                    out[b, i, j] = v
                    tot += v
            inv = np.float32(1.0) / tot
            for j in range(n):
                out[b, i, j] *= inv


@njit(parallel=True, fastmath=True, cache=True)
def _gat_alpha_grad(s: np.ndarray, alpha: np.ndarray, d_alpha: np.ndarray, slope: float,
                    d_s: np.ndarray) -> None:  # pragma: no cover - compiled
    """Softmax and LeakyReLU backward of :func:`_gat_alpha`: d_s[b, i, 0] (source) and d_s[b, j, 1] (destination)."""
    bsz, n = alpha.shape[0], alpha.shape[1]
    sl = np.float32(slope)
    for b in prange(bsz):
        dst = s[b, :, 1].copy()
        d_dst = np.zeros(n, np.float32)
        for i in range(n):
            src = s[b, i, 0]
            dot = np.float32(0.0)
            for j in range(n):
                dot += alpha[b, i, j] * d_alpha[b, i, j]
            acc = np.float32(0.0)
            for j in range(n):
                d_e = alpha[b, i, j] * (d_alpha[b, i, j] - dot)  # 0 where not allowed (alpha = 0)
                d_x = d_e if src + dst[j] > 0 else sl * d_e
                acc += d_x
                d_dst[j] += d_x
            d_s[b, i, 0] = acc
        for j in range(n):
            d_s[b, j, 1] = d_dst[j]


class GATAttention(torch.autograd.Function):
    """Layer-1 GAT weights alpha_ij = softmax_j LeakyReLU(s_i,src + s_j,dst) over ``allowed`` as one node.

    Eager torch runs this as five [B, n, n] passes forward (add, LeakyReLU, masked fill, softmax, ...)
    and as many backward, each slow on rows of only n = 40; the numba kernels make one pass each way.
    The measured gain against the eager form is in docs/performance.md ("Method costs"). CPU float32 only:
    :func:`gat_attention` casts bf16 scores to float32 at the boundary, and uses the eager form
    elsewhere (CUDA, float64).
    """

    @staticmethod
    def forward(ctx, s, allowed, slope):
        s = s.detach().contiguous()
        allowed = allowed.contiguous()
        alpha = torch.empty(allowed.shape, dtype=s.dtype)
        _gat_alpha(s.numpy(), allowed.numpy(), slope, alpha.numpy())
        ctx.save_for_backward(s, alpha)
        ctx.slope = slope
        return alpha

    @staticmethod
    def backward(ctx, g_alpha):
        s, alpha = ctx.saved_tensors
        d_s = torch.empty_like(s)
        _gat_alpha_grad(s.numpy(), alpha.numpy(), g_alpha.contiguous().numpy(), ctx.slope, d_s.numpy())
        return d_s, None, None


def gat_attention(s: torch.Tensor, allowed: torch.Tensor, slope: float) -> torch.Tensor:
    """alpha [B, n, n] from additive scores ``s`` [B, n, 2] (source, destination) over ``allowed`` [B, n, n]."""
    s = f32(s)  # bf16 scores (autocast) enter the kernels in float32; alpha is float32
    if s.device.type == "cpu" and s.dtype == torch.float32:
        return GATAttention.apply(s, allowed, slope)
    e = F.leaky_relu(s[:, :, 0:1] + s[:, None, :, 1], slope)  # [B, n(i), n(j)]
    return masked_softmax(e, allowed)


class EgoReadout(torch.autograd.Function):
    """GAT layer 1's output and layer 2 for the ego's row only, as one autograd node.

    forward: h1 = ReLU(agg @ Wf^T (+ bf)) [B*n, F] (``bf`` may be None); t = h1 @ w_att^T (w_att = [a_src; a_dst]^T W, [2, F]);
    e_0j = LeakyReLU(t_0,src + t_j,dst); alpha = softmax_j over ``allowed_ego``; out = sum_j alpha_j h1_j [B, F].
    Why hand-written: autograd would materialise three [B*n, F] gradients of h1 (from the scores, from
    the aggregation, and their sum); here one batched rank-2 product gives it, then the ReLU mask. On
    CPU float32 two numba kernels make each [B*n, F] pass once (measured faster than the eager form:
    docs/performance.md, "Method costs"); elsewhere the eager form.
    Precision: under bf16 autocast the two large products (h1 = agg W^T and, backward, its input and
    weight gradients) run in bf16; the scores, the softmax and everything between them in float32, so
    the numba kernels always see float32 (h1 and g_out are upcast at their boundary).
    ``tests/test_coin_equations.py`` checks values and gradients against the naive formulation.
    """

    @staticmethod
    def forward(ctx, agg, wf, bf, w_att, allowed_ego, slope, b, n):
        h1 = (agg @ wf.t() if bf is None else torch.addmm(bf, agg, wf.t())).relu_()  # [P, F]; bf16 under autocast
        t = f32(F.linear(h1, w_att)).reshape(b, n, 2)
        x = t[:, 0:1, 0] + t[:, :, 1]  # [B, n] pre-LeakyReLU scores of the ego row
        alpha = masked_softmax(F.leaky_relu(x, slope), allowed_ego)
        out = torch.bmm(alpha[:, None, :], h1.reshape(b, n, -1)).squeeze(1)
        ctx.save_for_backward(agg, wf, w_att, h1, x, alpha)
        ctx.slope, ctx.b, ctx.n = slope, b, n
        ctx.mark_non_differentiable(alpha)
        return out, alpha

    @staticmethod
    def backward(ctx, g_out, _g_alpha):
        agg, wf, w_att, h1_lp, x, alpha = ctx.saved_tensors
        b, n, slope = ctx.b, ctx.n, ctx.slope
        lp = h1_lp.dtype  # the large products' dtype: bf16 under autocast, else h1's own
        h1 = f32(h1_lp)  # everything between the two large products in float32 (float64 stays)
        w_att = f32(w_att.detach())
        h1v = h1.reshape(b, n, -1)
        g_out = f32(g_out).contiguous()
        fused = h1.device.type == "cpu" and h1.dtype == torch.float32
        if fused:  # numba: each [B*n, F] pass once instead of 3-4 eager passes
            d_alpha = torch.empty(b * n, dtype=h1.dtype)
            _row_dot(h1.numpy(), g_out.numpy(), n, d_alpha.numpy())
            d_alpha = d_alpha.reshape(b, n)
        else:
            d_alpha = (h1v * g_out[:, None, :]).sum(-1)  # [B, n]
        d_e = alpha * (d_alpha - (alpha * d_alpha).sum(-1, keepdim=True))  # softmax backward (0 where masked)
        d_x = torch.where(x > 0, d_e, d_e * slope)  # LeakyReLU backward
        d_src = d_x.sum(-1)  # [B]: every score of the row shares the ego's source term
        # dL/dpre_j = ReLU'(h1_j) (alpha_j g_out + d_x_j a_dst (+ d_src a_src for the ego row))
        if fused:
            g_pre = torch.empty_like(h1)
            _readout_grad(h1.numpy(), alpha.contiguous().reshape(-1).numpy(), d_x.contiguous().reshape(-1).numpy(),
                          g_out.numpy(), w_att[1].contiguous().numpy(), w_att[0].contiguous().numpy(),
                          d_src.contiguous().numpy(), n, g_pre.numpy())
        else:
            left = torch.stack([alpha, d_x], dim=-1)  # [B, n, 2]
            right = torch.stack([g_out, w_att[1].expand_as(g_out)], dim=1)  # [B, 2, F]
            g_h1 = torch.bmm(left, right)
            g_h1[:, 0] += d_src[:, None] * w_att[0]
            g_pre = torch.ops.aten.threshold_backward(g_h1.reshape(b * n, -1), h1, 0)  # ReLU mask
        g_lp = g_pre.to(lp)
        g_agg = g_lp @ wf.to(lp) if ctx.needs_input_grad[0] else None
        g_wf = g_lp.t() @ agg.to(lp) if ctx.needs_input_grad[1] else None
        g_bf = g_pre.sum(0) if ctx.needs_input_grad[2] else None
        g_watt = None
        if ctx.needs_input_grad[3]:
            g_watt = torch.stack([d_src @ h1v[:, 0], torch.mv(h1.t(), d_x.reshape(-1))])
        return g_agg, g_wf, g_bf, g_watt, None, None, None, None


# ---------------------------------------------------------------------------------------------
# graph heads: x_j -> node MLP -> 2 graph layers -> ego readout, + MLP(o_i) -> value
# ---------------------------------------------------------------------------------------------
class GraphHead(nn.Module):
    """One value head over node inputs x_j (Q^G_k, or V^b).

    h^(0)_j = LeakyReLU(W2 LeakyReLU(W1 x_j)) (the paper's "two linear layers with LeakyReLU", to
    ``feat_dim`` = 128); two graph layers of width ``gat_dim`` (GAT: e_ij = LeakyReLU(a_src.Wh_i + a_dst.Wh_j),
    alpha_ij = softmax_j e_ij, h'_i = ReLU(sum_j alpha_ij Wh_j), no bias); the ego's h^(2)_i is
    concatenated with a 2-layer MLP of o_i and a linear head gives the value.
    ``graph`` = "gcn" (symmetric-normalised adjacency with self loops), "sage" (W_self h_i + W_nei
    mean of the neighbours) or "mean" (no graph: masked mean of h^(0)) swap the graph layers.
    """

    def __init__(self, node_dim: int, obs_dim: int, graph: str = "gat", feat_dim: int = 128, gat_dim: int = 256,
                 mlp_hidden: int = 256, obs_hidden: int = 256, negative_slope: float = 0.2) -> None:
        super().__init__()
        if graph not in GRAPHS:
            raise ValueError(f"graph must be one of {GRAPHS}, got {graph!r}")
        self.graph, self.slope = graph, negative_slope
        self.w1 = nn.Linear(node_dim, mlp_hidden)
        self.w2 = nn.Linear(mlp_hidden, feat_dim)
        if graph in ("gat", "gcn"):
            self.g1 = nn.Linear(feat_dim, gat_dim, bias=False)  # layer-1 W
            self.g2 = nn.Linear(gat_dim, gat_dim, bias=False)  # layer-2 W
        if graph == "gat":
            b = 1.0 / math.sqrt(gat_dim)
            self.att1 = nn.Parameter(torch.empty(gat_dim, 2).uniform_(-b, b))  # columns a_src, a_dst (layer 1)
            self.att2 = nn.Parameter(torch.empty(gat_dim, 2).uniform_(-b, b))  # layer 2
        if graph == "sage":
            self.s1_self = nn.Linear(feat_dim, gat_dim)
            self.s1_nei = nn.Linear(feat_dim, gat_dim, bias=False)
            self.s2_self = nn.Linear(gat_dim, gat_dim)
            self.s2_nei = nn.Linear(gat_dim, gat_dim, bias=False)
        self.obs_mlp = nn.Sequential(nn.Linear(obs_dim, obs_hidden), nn.ReLU(), nn.Linear(obs_hidden, obs_hidden),
                                     nn.ReLU())
        self.out = nn.Linear((feat_dim if graph == "mean" else gat_dim) + obs_hidden, 1)

    def node_features(self, x: torch.Tensor) -> torch.Tensor:
        """h^(0)_j = LeakyReLU(W2 LeakyReLU(W1 x_j)): [P, node_dim] -> [P, feat_dim]."""
        return F.leaky_relu(self.w2(F.leaky_relu(self.w1(x), self.slope)), self.slope)

    def forward(self, obs: torch.Tensor, h0: torch.Tensor, mask: torch.Tensor, allowed: torch.Tensor,
                return_attention: bool = False):
        """obs [B, obs_dim]; h0 [B, n, feat_dim] node features; mask [B, n];
        allowed [B, n, n] edges (self loops included, padded rows only to themselves).
        -> value [B] (and (layer-1 weights [B, n, n] or None, ego-row weights [B, n]) if asked)."""
        b, n, f0 = h0.shape
        h02 = h0.reshape(b * n, f0)
        allowed_ego = allowed[:, 0, :]
        if self.graph == "gat":
            # scores a.(W h0) without building Wh: two [B, n] vectors, additive form, a folded into W
            # (F.linear with a contiguous [2, D] weight: the skinny product measured several times faster than h @ [D, 2] on CPU)
            s = F.linear(h02, self.att1.t() @ self.g1.weight).reshape(b, n, 2)
            alpha1 = gat_attention(s, allowed, self.slope)  # [B, n(i), n(j)]
            agg = torch.bmm(alpha1, h0).reshape(b * n, f0)  # aggregate h^(0) (128-d), then apply W
            # layer-1 output h1 = ReLU(W agg) and the ego-row layer 2, with a hand-written backward
            agg2, alpha2 = EgoReadout.apply(agg, self.g1.weight, None, self.att2.t() @ self.g2.weight, allowed_ego,
                                            self.slope, b, n)
            h2 = F.relu(self.g2(agg2))
            att = (alpha1, alpha2)
        elif self.graph == "gcn":
            a = allowed.to(torch.promote_types(h0.dtype, torch.float32))  # degrees and norms in fp32 at least
            deg = a.sum(-1)  # includes the self loop
            norm = a * torch.rsqrt(deg[:, :, None] * deg[:, None, :])  # D^-1/2 A D^-1/2
            agg = torch.bmm(norm, h0).reshape(b * n, f0)  # A_hat h0 W^T = (A_hat h0) W^T
            h1 = F.relu(self.g1(agg))
            agg2 = torch.bmm(norm[:, 0:1, :], h1.reshape(b, n, -1)).squeeze(1)
            h2 = F.relu(self.g2(agg2))
            att = (norm, norm[:, 0, :])
        elif self.graph == "sage":
            nei = allowed & ~torch.eye(n, dtype=torch.bool, device=h0.device)  # neighbours exclude self
            ft = torch.promote_types(h0.dtype, torch.float32)
            mean_op = nei.to(ft) / nei.sum(-1, keepdim=True).clamp_min(1).to(ft)  # no neighbours -> 0
            # h1 = ReLU(S h0_i + b_S + N mean_j h0_j), (S, N) applied to [h0_i, mean_j h0_j] as one matrix
            agg = torch.bmm(mean_op, h0).reshape(b * n, f0)
            w_cat = torch.cat([self.s1_self.weight, self.s1_nei.weight], dim=1)
            h1 = F.relu(torch.addmm(self.s1_self.bias, torch.cat([h02, agg], dim=1), w_cat.t())).reshape(b, n, -1)
            m2 = torch.bmm(mean_op[:, 0:1, :], h1).squeeze(1)
            h2 = F.relu(self.s2_self(h1[:, 0]) + self.s2_nei(m2))
            att = (mean_op, mean_op[:, 0, :])
        else:  # "mean": no graph, masked mean of h^(0) over present agents
            ft = torch.promote_types(h0.dtype, torch.float32)
            w = mask.to(ft) / mask.to(ft).sum(-1, keepdim=True)  # [B, n]
            h2 = torch.bmm(w[:, None, :], h0).squeeze(1)
            att = (None, w)
        v = f32(self.out(torch.cat([h2, self.obs_mlp(obs)], dim=-1)).squeeze(-1))  # values in fp32 (losses)
        return (v, att) if return_attention else v


class GraphHeads(nn.Module):
    """K independent :class:`GraphHead` s over the same node inputs (K=2: Q^G_1, Q^G_2; K=1: V^b).

    ``impl`` = "fused" runs each head's fast path; "reference" the same parameters through the paper's
    formulas in ``reference_heads.py`` (slower; for reading and checking)."""

    def __init__(self, k: int, node_dim: int, obs_dim: int, impl: str = "fused", **kw) -> None:
        super().__init__()
        if impl not in IMPLS:
            raise ValueError(f"critic_impl must be one of {IMPLS}, got {impl!r}")
        self.impl = impl
        self.heads = nn.ModuleList(GraphHead(node_dim, obs_dim, **kw) for _ in range(k))

    def forward(self, obs: torch.Tensor, x: torch.Tensor, mask: torch.Tensor, adj: torch.Tensor | None = None,
                heads: tuple[int, ...] | None = None, return_attention: bool = False):
        """obs [B, obs_dim]; x [B, n, node_dim] (node 0 = ego); mask [B, n]; adj [B, n, n] bool or None
        (None = fully connected over present agents). -> values [K, B] (and per-head attention)."""
        b, n, d = x.shape
        idx = range(len(self.heads)) if heads is None else heads
        hs = [self.heads[i] for i in idx]
        x2 = (x * mask[..., None]).reshape(b * n, d)  # padded nodes are exactly zero
        allowed = mask[:, None, :] if adj is None else (adj & mask[:, None, :])
        allowed = (allowed | torch.eye(n, dtype=torch.bool, device=x.device)).expand(b, n, n)
        vals, atts = [], []
        if self.impl == "reference":
            for h in hs:
                v, a = reference_head(h, obs, x2.reshape(b, n, d), mask, allowed)
                vals.append(v)
                atts.append(a)
            v = torch.stack(vals)
            return (v, atts) if return_attention else v
        # padded rows of h^(0) are finite (a function of the biases) and every use of them is weighted exactly 0
        us = [h.node_features(x2) for h in hs]
        for h, u in zip(hs, us):
            r = h(obs, u.reshape(b, n, -1), mask, allowed, return_attention)
            v, a = r if return_attention else (r, None)
            vals.append(v)
            atts.append(a)
        v = torch.stack(vals)
        return (v, atts) if return_attention else v


# ---------------------------------------------------------------------------------------------
# the centralised critic
# ---------------------------------------------------------------------------------------------
class CentralCritic(nn.Module):
    """One network producing Q^G_1, Q^G_2 (twin heads over x_j = [s_j, a_j, z_ij]) and the
    counterfactual baseline V^b (its own graph head over [s_j, a_j] with the ego's action zeroed
    and no latents), sharing the local interaction module (paper Algorithm 1).

    Inputs are normalised: ``obs`` [B, obs_dim]; ``node_s`` [B, n, state_dim]; ``node_a`` [B, n, act_dim]
    with node 0 = the ego; ``mask`` [B, n] (node 0 always True); ``adj`` optional [B, n, n].
    """

    def __init__(self, obs_dim: int, state_dim: int, act_dim: int, local: str = "cvae", graph: str = "gat",
                 latent_dim: int = 20, local_hidden: int = 256, feat_dim: int = 128, gat_dim: int = 256,
                 mlp_hidden: int = 256, obs_hidden: int = 256, impl: str = "fused") -> None:
        super().__init__()
        if local not in LOCALS:
            raise ValueError(f"local must be one of {LOCALS}, got {local!r}")
        self.local, self.latent_dim = local, (latent_dim if local != "none" else 0)
        if local == "cvae":
            self.cvae = LocalCVAE(obs_dim, state_dim, act_dim, latent_dim, local_hidden)
        elif local == "attn":
            self.attn = LocalAttention(obs_dim, state_dim, act_dim, latent_dim, local_hidden)
        node_dim = state_dim + act_dim
        kw = dict(graph=graph, feat_dim=feat_dim, gat_dim=gat_dim, mlp_hidden=mlp_hidden, obs_hidden=obs_hidden,
                  impl=impl)
        self.q = GraphHeads(2, node_dim + self.latent_dim, obs_dim, **kw)
        self.v = GraphHeads(1, node_dim, obs_dim, **kw)

    def latents(self, obs: torch.Tensor, node_s: torch.Tensor, node_a: torch.Tensor, mask: torch.Tensor,
                sample: bool, generator: torch.Generator | None = None) -> dict[str, torch.Tensor]:
        """z_ij for every pair (ego i = node 0 of each row, j = every node, including i itself)."""
        out: dict[str, torch.Tensor] = {}
        if self.local == "none":
            return out
        ego = torch.cat([obs, node_s[:, 0], node_a[:, 0]], dim=-1)
        node = torch.cat([node_s, node_a], dim=-1)
        out["ego"], out["node"] = ego, node
        if self.local == "cvae":
            mu, logvar = self.cvae.encode(ego, node, need_logvar=sample)  # no sampling: the means alone
            if sample:
                eps = torch.randn(mu.shape, generator=generator, device=mu.device, dtype=f32(mu).dtype)
                z = mu + eps * torch.exp(0.5 * f32(logvar))
            else:
                z = mu
            out.update(mu=mu, logvar=logvar, z=z)
        else:
            z, alpha = self.attn(ego, node, mask)
            out.update(z=z, local_alpha=alpha)
        out["z"] = out["z"] * mask[..., None]
        return out

    def forward(self, obs: torch.Tensor, node_s: torch.Tensor, node_a: torch.Tensor, mask: torch.Tensor,
                adj: torch.Tensor | None = None, sample: bool = False, want: str = "qv",
                q_heads: tuple[int, ...] | None = None, generator: torch.Generator | None = None,
                return_attention: bool = False) -> dict[str, torch.Tensor]:
        """-> dict with ``q`` [K, B] (K = heads asked) if "q" in want, ``v`` [B] if "v" in want,
        the latents (``z``, ``mu``, ``logvar``, ``ego``, ``node``) and, if asked, attention weights."""
        out = self.latents(obs, node_s, node_a, mask, sample, generator) if "q" in want else {}
        if "q" in want:
            parts = [node_s, node_a] + ([out["z"]] if self.local != "none" else [])
            res = self.q(obs, torch.cat(parts, dim=-1), mask, adj, q_heads, return_attention)
            out["q"], out["q_att"] = res if return_attention else (res, None)
        if "v" in want:
            a_cf = node_a.clone()
            a_cf[:, 0] = 0.0  # the counterfactual baseline never sees the ego's action
            res = self.v(obs, torch.cat([node_s, a_cf], dim=-1), mask, adj, None, return_attention)
            v, out["v_att"] = res if return_attention else (res, None)
            out["v"] = v[0]
        return out
