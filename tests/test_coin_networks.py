"""COIN's networks (coin_sumo/coin/networks.py) piece by piece, against things written plainly here.

``tests/test_coin_equations.py`` checks the fused graph heads against the readable ones in
``reference_heads.py``; these tests check what that comparison cannot see: the hand-written backward of
the ego readout against autograd of the readout written with plain torch ops (scores of both signs, so
the ego's source term has a gradient, ties at 0, a bias, bf16), the layers each network is built of
(its parameter layout, by hand), the CVAE's and the local attention's formulas on their own
parameters, the GCN / GraphSAGE / mean ego-row weights on a graph written by hand, the latents'
reparameterisation replayed from the generator, and what the critic returns for each request.
Each test is well under a second.
"""
from __future__ import annotations

import math

import pytest
import torch
import torch.nn.functional as F
from torch.distributions import Normal, kl_divergence

from coin_sumo.coin.networks import CentralCritic, EgoReadout, GraphHead, GraphHeads, LocalAttention, LocalCVAE

torch.set_num_threads(1)

OBS, ST, ACT = 9, 4, 2
EGO, NODE, Y = OBS + ST + ACT, ST + ACT, OBS + ST + 1
#: tiny widths (CVAE hidden 8, latent 4, h^(0) 8, GAT 7, node-MLP hidden 6, observation MLP 5)
W = dict(latent_dim=4, local_hidden=8, feat_dim=8, gat_dim=7, mlp_hidden=6, obs_hidden=5)


def graph_batch(b: int, n: int, seed: int, dtype=torch.float32):
    """obs, node states, node actions and a mask whose row 0 is full and the rest keep 1..n agents."""
    g = torch.Generator().manual_seed(seed)
    obs = torch.rand(b, OBS, generator=g, dtype=dtype)
    node_s = torch.randn(b, n, ST, generator=g, dtype=dtype)
    node_a = torch.rand(b, n, ACT, generator=g, dtype=dtype) * 2 - 1
    counts = torch.randint(1, n + 1, (b,), generator=g)
    counts[0] = n
    return obs, node_s, node_a, torch.arange(n)[None, :] < counts[:, None]


# ---- EgoReadout's hand-written backward -----------------------------------------------------------
def plain_readout(agg, wf, bf, w_att, allowed, slope, b, n):
    """The ego readout as plain torch ops (autograd differentiates it): h1 = ReLU(agg Wf^T + bf),
    e_0j = LeakyReLU(a_src . h1_0 + a_dst . h1_j), alpha = masked softmax_j, out = sum_j alpha_j h1_j."""
    pre = agg @ wf.t() + (0 if bf is None else bf)
    h1 = torch.relu(pre).reshape(b, n, -1)
    x = (h1[:, 0] @ w_att[0])[:, None] + h1 @ w_att[1]  # [B, n]
    alpha = torch.softmax(F.leaky_relu(x, slope).masked_fill(~allowed, float("-inf")), dim=-1)
    return (alpha[..., None] * h1).sum(1), alpha, x


def readout_inputs(b: int, n: int, f0: int, f: int, dtype, seed: int, bias: bool, w_att_scale: float = 1.0):
    """Random readout inputs; with n > 1 and attention vectors, the first seed from ``seed`` on whose ego rows
    mix positive and negative scores (there the ego's own source score has a gradient)."""
    while True:
        agg, wf, bf, w_att, allowed = _readout_draw(b, n, f0, f, dtype, seed, bias, w_att_scale)
        x = plain_readout(agg, wf, bf, w_att, allowed, 0.2, b, n)[2]
        if n == 1 or w_att_scale == 0 or any(bool((x[i][allowed[i]] > 0).any() and (x[i][allowed[i]] < 0).any())
                                             for i in range(b)):
            return agg, wf, bf, w_att, allowed
        seed += 1000


def _readout_draw(b, n, f0, f, dtype, seed, bias, w_att_scale):
    g = torch.Generator().manual_seed(seed)
    agg = torch.randn(b * n, f0, generator=g, dtype=dtype)
    wf = torch.randn(f, f0, generator=g, dtype=dtype) / math.sqrt(f0)
    bf = torch.randn(f, generator=g, dtype=dtype) * 0.3 if bias else None
    # a small source vector and a larger destination vector of both signs: the ego row's scores straddle 0
    w_att = torch.randn(2, f, generator=g, dtype=dtype) * torch.tensor([[0.2], [2.0]], dtype=dtype) * w_att_scale
    allowed = torch.rand(b, n, generator=g) > 0.3
    allowed[:, 0] = True  # the ego always attends to itself
    allowed[-1, 1:] = False  # one ego alone (every other slot padding)
    return agg, wf, bf, w_att, allowed


def _grads(fn, inputs, g_out):
    leaves = [t.detach().clone().requires_grad_(True) if t is not None else None for t in inputs]
    out, alpha = fn(*leaves)[:2]
    used = [t for t in leaves if t is not None]
    return out, alpha, torch.autograd.grad((out * g_out).sum(), used)


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])  # float32: the numba kernels; float64: eager
@pytest.mark.parametrize("b, n, bias", [(1, 1, False), (3, 4, True), (6, 7, False), (5, 9, True)])
def test_ego_readout_gradients_are_autograds_of_the_plain_readout(dtype, b, n, bias):
    """Every gradient of the fused readout (input, weight, bias, both attention vectors) against autograd of
    the plain readout, with padded slots, a lone ego, and ego rows whose scores have both signs (there the
    ego's own source score gets a gradient: a LeakyReLU slope differs across the row)."""
    f0, f = 5, 6
    agg, wf, bf, w_att, allowed = readout_inputs(b, n, f0, f, dtype, seed=10 * b + n, bias=bias)
    g_out = torch.randn(b, f, generator=torch.Generator().manual_seed(3), dtype=dtype)
    got = _grads(lambda a, w, bb, wa: EgoReadout.apply(a, w, bb, wa, allowed, 0.2, b, n), (agg, wf, bf, w_att), g_out)
    ref = _grads(lambda a, w, bb, wa: plain_readout(a, w, bb, wa, allowed, 0.2, b, n), (agg, wf, bf, w_att), g_out)
    tol = dict(rtol=1e-4, atol=1e-5) if dtype == torch.float32 else dict(rtol=1e-10, atol=1e-12)
    torch.testing.assert_close(got[0], ref[0], **tol)
    torch.testing.assert_close(got[1], ref[1], **tol)
    assert len(got[2]) == len(ref[2]) == (5 if bias else 4) - 1
    for g, r in zip(got[2], ref[2], strict=True):
        torch.testing.assert_close(g, r, **tol)
    if n > 1:  # the check can fail: some ego row mixes both signs (readout_inputs), so a_src has a gradient
        assert float(ref[2][-1][0].abs().max()) > 1e-3


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_ego_readout_at_scores_exactly_zero_takes_leaky_relus_negative_slope(dtype):
    """Attention vectors of 0 make every score exactly 0, the kink of LeakyReLU: autograd's LeakyReLU gives
    the slope there (x > 0 is false), and so must the readout (the attention vectors' gradient carries it)."""
    b, n = 3, 5
    agg, wf, bf, w_att, allowed = readout_inputs(b, n, 4, 6, dtype, seed=2, bias=False, w_att_scale=0.0)
    g_out = torch.randn(b, 6, generator=torch.Generator().manual_seed(4), dtype=dtype)
    got = _grads(lambda a, w, wa: EgoReadout.apply(a, w, None, wa, allowed, 0.2, b, n), (agg, wf, w_att), g_out)
    ref = _grads(lambda a, w, wa: plain_readout(a, w, None, wa, allowed, 0.2, b, n), (agg, wf, w_att), g_out)
    assert float(ref[2][2][1].abs().max()) > 1e-3
    for g, r in zip(got[2], ref[2], strict=True):
        torch.testing.assert_close(g, r, rtol=1e-5, atol=1e-6)


def test_ego_readout_passes_gradcheck_in_float64():
    """Finite differences (torch.autograd.gradcheck) agree with the hand-written backward, bias included."""
    b, n = 2, 3
    agg, wf, bf, w_att, allowed = readout_inputs(b, n, 3, 4, torch.float64, seed=5, bias=True)
    inputs = tuple(t.requires_grad_(True) for t in (agg, wf, bf, w_att))
    assert torch.autograd.gradcheck(lambda a, w, bb, wa: EgoReadout.apply(a, w, bb, wa, allowed, 0.2, b, n)[0], inputs)


def test_ego_readout_under_bf16_autocast_gives_float32_gradients_close_to_float32():
    """Under CPU bf16 autocast the readout's two large products run in bf16 forward and backward (the
    gradients of agg and W in bf16 products, cast back to their inputs' dtypes); the result stays within
    bf16's rounding of the float32 gradients."""
    torch.manual_seed(0)
    heads = GraphHeads(1, NODE, OBS, feat_dim=16, gat_dim=32, mlp_hidden=16, obs_hidden=16)
    obs, node_s, node_a, mask = graph_batch(6, 5, seed=1)
    x = torch.cat([node_s, node_a], -1)
    grads = {}
    for name in ("fp32", "bf16"):
        heads.zero_grad(set_to_none=True)
        with torch.autocast("cpu", dtype=torch.bfloat16, enabled=name == "bf16"):
            v = heads(obs, x, mask)
        v.sum().backward()
        grads[name] = torch.cat([p.grad.flatten() for p in heads.parameters()])
    assert grads["bf16"].dtype == torch.float32 and not torch.equal(grads["bf16"], grads["fp32"])
    assert float((grads["bf16"] - grads["fp32"]).norm() / grads["fp32"].norm()) < 0.05
    # called on float32 leaves under autocast (h1 in bf16, agg and W float32): both products backward in bf16
    b, n = 4, 5
    agg, wf, _, w_att, allowed = readout_inputs(b, n, 16, 12, torch.float32, seed=6, bias=False)
    g_out = torch.randn(b, 12, generator=torch.Generator().manual_seed(5))
    ref = _grads(lambda a, w, wa: plain_readout(a, w, None, wa, allowed, 0.2, b, n), (agg, wf, w_att), g_out)[2]
    leaves = [t.clone().requires_grad_(True) for t in (agg, wf, w_att)]
    with torch.autocast("cpu", dtype=torch.bfloat16):
        out = EgoReadout.apply(leaves[0], leaves[1], None, leaves[2], allowed, 0.2, b, n)[0]
    assert out.dtype == torch.bfloat16
    got = torch.autograd.grad((out.float() * g_out).sum(), leaves)  # backward outside autocast, as in training
    for g, r in zip(got, ref, strict=True):
        assert g.dtype == torch.float32
        assert float((g - r).norm() / r.norm()) < 0.05


def _backward_nodes(t: torch.Tensor) -> set[str]:
    """The class names of every node of ``t``'s autograd graph."""
    seen, names, stack = set(), set(), [t.grad_fn]
    while stack:
        fn = stack.pop()
        if fn is None or fn in seen:
            continue
        seen.add(fn)
        names.add(type(fn).__name__)
        stack.extend(nxt for nxt, _ in fn.next_functions)
    return names


def test_fused_heads_run_the_numba_nodes_and_reference_heads_the_paper_formulas():
    """critic_impl = "fused" on CPU float32 puts the numba attention and the ego readout in the autograd graph
    (the fast path the performance figures are measured on); "reference" puts neither."""
    obs, node_s, node_a, mask = graph_batch(3, 4, seed=2)
    x = torch.cat([node_s, node_a], -1)
    for impl, expect in (("fused", {"GATAttentionBackward", "EgoReadoutBackward"}), ("reference", set())):
        heads = GraphHeads(1, NODE, OBS, impl=impl, feat_dim=8, gat_dim=7, mlp_hidden=6, obs_hidden=5)
        assert heads.impl == impl
        nodes = _backward_nodes(heads(obs, x.requires_grad_(True), mask))
        assert nodes & {"GATAttentionBackward", "EgoReadoutBackward"} == expect, nodes


# ---- construction: refusals, defaults, the layers --------------------------------------------------
def test_bad_kinds_are_refused_with_the_choices_named():
    with pytest.raises(ValueError, match=r"^graph must be one of \('gat', 'gcn', 'sage', 'mean'\), got 'gin'$"):
        GraphHead(NODE, OBS, graph="gin")
    with pytest.raises(ValueError, match=r"^critic_impl must be one of \('fused', 'reference'\), got 'fast'$"):
        GraphHeads(1, NODE, OBS, impl="fast")
    with pytest.raises(ValueError, match=r"^local must be one of \('cvae', 'attn', 'none'\), got 'mlp'$"):
        CentralCritic(OBS, ST, ACT, local="mlp")


def expected_layout(local: str, graph: str, latent_dim: int, local_hidden: int, feat_dim: int, gat_dim: int,
                    mlp_hidden: int, obs_hidden: int) -> dict[str, tuple[int, ...]]:
    """Every parameter of a CentralCritic by name and shape, from the paper's description: the CVAE's
    first layers split into an ego part (with the bias) and a pair part (none); two Q^G heads over
    [s_j, a_j, z_ij] and one V^b head over [s_j, a_j]; each head a node MLP, two graph layers without
    bias (GraphSAGE: the self weight has the bias, the neighbour weight none) and out([h_i, MLP(o_i)])."""
    lh, lat = local_hidden, latent_dim
    out: dict[str, tuple[int, ...]] = {}
    if local == "cvae":
        for part, first_in in (("enc", NODE), ("dec", NODE + lat)):
            out |= {f"cvae.{part}_ego.weight": (lh, EGO), f"cvae.{part}_ego.bias": (lh,),
                    f"cvae.{part}_node.weight": (lh, first_in), f"cvae.{part}_mid.weight": (lh, lh),
                    f"cvae.{part}_mid.bias": (lh,)}
        out |= {"cvae.enc_out.weight": (2 * lat, lh), "cvae.enc_out.bias": (2 * lat,),
                "cvae.dec_out.weight": (Y, lh), "cvae.dec_out.bias": (Y,)}
    elif local == "attn":
        out |= {"attn.query.0.weight": (lh, EGO), "attn.query.0.bias": (lh,), "attn.query.2.weight": (lat, lh),
                "attn.query.2.bias": (lat,), "attn.key_value.0.weight": (lh, NODE), "attn.key_value.0.bias": (lh,),
                "attn.key_value.2.weight": (2 * lat, lh), "attn.key_value.2.bias": (2 * lat,)}
    z = lat if local != "none" else 0
    for head, node_dim in (("q.heads.0", NODE + z), ("q.heads.1", NODE + z), ("v.heads.0", NODE)):
        p = {"w1.weight": (mlp_hidden, node_dim), "w1.bias": (mlp_hidden,), "w2.weight": (feat_dim, mlp_hidden),
             "w2.bias": (feat_dim,), "obs_mlp.0.weight": (obs_hidden, OBS), "obs_mlp.0.bias": (obs_hidden,),
             "obs_mlp.2.weight": (obs_hidden, obs_hidden), "obs_mlp.2.bias": (obs_hidden,),
             "out.weight": (1, (feat_dim if graph == "mean" else gat_dim) + obs_hidden), "out.bias": (1,)}
        if graph in ("gat", "gcn"):
            p |= {"g1.weight": (gat_dim, feat_dim), "g2.weight": (gat_dim, gat_dim)}
        if graph == "gat":
            p |= {"att1": (gat_dim, 2), "att2": (gat_dim, 2)}
        if graph == "sage":
            p |= {"s1_self.weight": (gat_dim, feat_dim), "s1_self.bias": (gat_dim,), "s1_nei.weight": (gat_dim, feat_dim),
                  "s2_self.weight": (gat_dim, gat_dim), "s2_self.bias": (gat_dim,), "s2_nei.weight": (gat_dim, gat_dim)}
        out |= {f"{head}.{k}": v for k, v in p.items()}
    return out


def _layout(net: torch.nn.Module) -> dict[str, tuple[int, ...]]:
    return {k: tuple(v.shape) for k, v in net.state_dict().items()}


@pytest.mark.parametrize("local, graph, impl", [("cvae", "gat", "fused"), ("attn", "sage", "reference"),
                                                ("cvae", "gcn", "fused"), ("none", "mean", "reference")])
def test_central_critic_is_built_of_the_layers_and_kinds_it_is_given(local, graph, impl):
    net = CentralCritic(OBS, ST, ACT, local=local, graph=graph, impl=impl, **W)
    assert _layout(net) == expected_layout(local, graph, **W)
    assert len(net.q.heads) == 2 and len(net.v.heads) == 1 and net.q.impl == net.v.impl == impl
    assert all(h.graph == graph and h.slope == 0.2 for h in (*net.q.heads, *net.v.heads))


def test_the_defaults_are_the_papers_widths():
    """CentralCritic: latent 20, CVAE hidden 256, h^(0) 128, GAT 256, node-MLP and observation MLP 256, GAT
    heads over the CVAE's latents, fused; a lone GraphHead the same head widths; the local modules 20 / 64."""
    net = CentralCritic(OBS, ST, ACT)
    assert _layout(net) == expected_layout("cvae", "gat", 20, 256, 128, 256, 256, 256)
    assert net.q.impl == "fused"
    head = GraphHead(NODE, OBS)
    assert head.graph == "gat" and head.slope == 0.2
    assert _layout(head) == {k.removeprefix("v.heads.0."): v for k, v in _layout(net).items() if k.startswith("v.")}
    assert _layout(LocalCVAE(OBS, ST, ACT)) == {k.removeprefix("cvae."): v for k, v in
                                                 expected_layout("cvae", "mean", 20, 64, 1, 1, 1, 1).items()
                                                 if k.startswith("cvae.")}
    assert _layout(LocalAttention(OBS, ST, ACT)) == {k.removeprefix("attn."): v for k, v in
                                                      expected_layout("attn", "mean", 20, 64, 1, 1, 1, 1).items()
                                                      if k.startswith("attn.")}


def test_gat_attention_vectors_start_uniform_within_one_over_root_width():
    """a_src, a_dst of both layers ~ U(-1/sqrt(D), 1/sqrt(D)) (D = 256: bound 1/16): inside the bound, both signs."""
    torch.manual_seed(0)
    head = GraphHead(NODE, OBS, gat_dim=256)
    for att in (head.att1.detach(), head.att2.detach()):
        assert float(att.abs().max()) <= 1 / 16
        assert float(att.min()) < -1 / 32 and float(att.max()) > 1 / 32


def test_observation_mlp_is_two_linear_layers_each_followed_by_relu():
    torch.manual_seed(1)
    head = GraphHead(NODE, OBS, **{k: W[k] for k in ("feat_dim", "gat_dim", "mlp_hidden", "obs_hidden")})
    p = dict(head.named_parameters())
    obs = torch.randn(20, OBS)
    h = F.linear(obs, p["obs_mlp.0.weight"], p["obs_mlp.0.bias"])
    assert (h < 0).any()  # the first ReLU matters
    expect = torch.relu(F.linear(torch.relu(h), p["obs_mlp.2.weight"], p["obs_mlp.2.bias"]))
    assert (expect == 0).any()  # and the second
    torch.testing.assert_close(head.obs_mlp(obs), expect)


# ---- the ego-row weights of the other graph kinds, on a graph written by hand ------------------------
def test_gcn_sage_and_mean_weights_on_a_hand_written_graph():
    """4 slots, the last padding; edges ego-1 and 1-2 (not ego-2). With self loops the degrees are 2, 3, 2
    (the padded slot 1): GCN's D^-1/2 A D^-1/2 ego row is (1/2, 1/sqrt(6), 0, 0); GraphSAGE's neighbour mean
    (self excluded) is (0, 1, 0, 0) for the ego and (1/2, 0, 1/2, 0) for agent 1; mean pooling 1/3 each."""
    mask = torch.tensor([[True, True, True, False]])
    adj = torch.tensor([[[1, 1, 0, 0], [1, 1, 1, 0], [0, 1, 1, 0], [0, 0, 0, 0]]], dtype=torch.bool)
    obs, node_s, node_a, _ = graph_batch(1, 4, seed=3)
    x = torch.cat([node_s, node_a], -1)
    r6 = 1 / math.sqrt(6)
    gcn_full = torch.tensor([[0.5, r6, 0, 0], [r6, 1 / 3, r6, 0], [0, r6, 0.5, 0], [0, 0, 0, 1]])
    expect = {"gcn": (gcn_full, gcn_full[0]),
              "sage": (torch.tensor([[0, 1, 0, 0], [0.5, 0, 0.5, 0], [0, 1, 0, 0], [0, 0, 0, 0]]),
                       torch.tensor([0.0, 1, 0, 0])),
              "mean": (None, torch.tensor([1 / 3, 1 / 3, 1 / 3, 0]))}
    for graph, (full, ego_row) in expect.items():
        heads = GraphHeads(1, NODE, OBS, graph=graph, feat_dim=8, gat_dim=7, mlp_hidden=6, obs_hidden=5)
        v, atts = heads(obs, x, mask, adj, return_attention=True)
        assert v.shape == (1, 1)
        layer1, ego = atts[0]
        torch.testing.assert_close(ego[0], ego_row)
        if full is None:
            assert layer1 is None
        else:
            torch.testing.assert_close(layer1[0], full)


# ---- what the critic returns ------------------------------------------------------------------------
def test_the_critic_returns_what_is_asked_and_only_that():
    """Default: Q^G [2, B] and V^b [B], no weights; return_attention: the same values with each head's
    weights (rows summing to 1); q_heads: only those heads; want="v": V^b alone, no latents and no draw."""
    torch.manual_seed(2)
    net = CentralCritic(OBS, ST, ACT, **W)
    obs, node_s, node_a, mask = graph_batch(5, 4, seed=4)
    b = obs.shape[0]
    base = net(obs, node_s, node_a, mask)
    assert base["q"].shape == (2, b) and base["v"].shape == (b,)
    assert base["q_att"] is None and base["v_att"] is None
    att = net(obs, node_s, node_a, mask, return_attention=True)
    torch.testing.assert_close(att["q"], base["q"])
    torch.testing.assert_close(att["v"], base["v"])
    assert len(att["q_att"]) == 2 and len(att["v_att"]) == 1
    for alpha1, alpha2 in att["q_att"] + att["v_att"]:
        assert alpha1.shape == (b, 4, 4) and alpha2.shape == (b, 4)
        torch.testing.assert_close(alpha2.sum(-1), torch.ones(b))
        assert torch.all(alpha2[~mask] == 0)
    second = net(obs, node_s, node_a, mask, q_heads=(1,), want="q")
    assert second["q"].shape == (1, b) and "v" not in second
    torch.testing.assert_close(second["q"][0], base["q"][1])
    gen = torch.Generator().manual_seed(9)
    state = gen.get_state()
    only_v = net(obs, node_s, node_a, mask, sample=True, want="v", generator=gen)
    assert set(only_v) == {"v", "v_att"} and torch.equal(gen.get_state(), state)
    torch.testing.assert_close(only_v["v"], base["v"])
    # the heads alone, without the flag, give values only
    x = torch.cat([node_s, node_a], -1)
    assert isinstance(net.v(obs, x, mask), torch.Tensor)
    allowed = mask[:, None, :] | torch.eye(4, dtype=torch.bool)
    assert isinstance(net.v.heads[0](obs, net.v.heads[0].node_features(x), mask, allowed), torch.Tensor)


def test_the_baseline_reads_the_ego_action_as_zero():
    """V^b = the V head on [s_j, a_j] with the ego's action set to 0 (not to any other value), written here."""
    torch.manual_seed(3)
    net = CentralCritic(OBS, ST, ACT, **W)
    obs, node_s, node_a, mask = graph_batch(5, 4, seed=5)
    v = net(obs, node_s, node_a, mask, want="v")["v"]
    by_action = {}
    for c in (0.0, 1.0):
        a = node_a.clone()
        a[:, 0] = c
        by_action[c] = net.v(obs, torch.cat([node_s, a], -1), mask)[0]
    torch.testing.assert_close(v, by_action[0.0], rtol=0, atol=0)
    assert (by_action[1.0] - by_action[0.0]).abs().min() > 1e-6


def test_latents_are_the_reparameterised_cvae_draws_zeroed_on_padding():
    """z = mu + eps exp(logvar / 2), eps replayed from the generator in the latents' own dtype (float64 here),
    zeroed on padded slots; without sampling z = mu and no log variance is computed."""
    torch.manual_seed(4)
    net = CentralCritic(OBS, ST, ACT, **W).double()
    obs, node_s, node_a, mask = graph_batch(5, 4, seed=6, dtype=torch.float64)
    assert not mask.all()
    ego = torch.cat([obs, node_s[:, 0], node_a[:, 0]], -1)
    mu, logvar = net.cvae.encode(ego, torch.cat([node_s, node_a], -1))
    gen = torch.Generator().manual_seed(11)
    state = gen.get_state()
    out = net.latents(obs, node_s, node_a, mask, sample=True, generator=gen)
    gen.set_state(state)
    eps = torch.randn(mu.shape, generator=gen, dtype=torch.float64)
    torch.testing.assert_close(out["z"], (mu + eps * torch.exp(0.5 * logvar)) * mask[..., None], rtol=1e-12, atol=1e-12)
    torch.testing.assert_close(out["logvar"], logvar)
    means = net.latents(obs, node_s, node_a, mask, sample=False)
    assert means["logvar"] is None
    torch.testing.assert_close(means["z"], mu * mask[..., None], rtol=0, atol=0)
    assert torch.all(means["z"][~mask] == 0) and (mu[~mask] != 0).all()


def test_local_attention_is_the_masked_scaled_dot_product_of_its_layers():
    """z_ij = alpha_ij v_j, alpha = softmax_j over present agents of q_i . k_j / sqrt(d), q = L2 ReLU L1 (ego),
    (k, v) = L2 ReLU L1 ([s_j, a_j]), written here on the module's parameters; the critic returns alpha."""
    torch.manual_seed(5)
    net = CentralCritic(OBS, ST, ACT, local="attn", **W)
    obs, node_s, node_a, mask = graph_batch(5, 4, seed=7)
    p = dict(net.attn.named_parameters())
    ego = torch.cat([obs, node_s[:, 0], node_a[:, 0]], -1)
    node = torch.cat([node_s, node_a], -1)
    q = F.linear(torch.relu(F.linear(ego, p["query.0.weight"], p["query.0.bias"])), p["query.2.weight"], p["query.2.bias"])
    hk = F.linear(node, p["key_value.0.weight"], p["key_value.0.bias"])
    assert (hk < 0).any()
    kv = F.linear(torch.relu(hk), p["key_value.2.weight"], p["key_value.2.bias"])
    k, v = kv[..., :4], kv[..., 4:]
    scores = (k * q[:, None, :]).sum(-1) / 2.0  # sqrt(latent 4)
    alpha = torch.softmax(scores.masked_fill(~mask, float("-inf")), -1)
    out = net.latents(obs, node_s, node_a, mask, sample=False)
    torch.testing.assert_close(out["local_alpha"], alpha)
    torch.testing.assert_close(out["z"], alpha[..., None] * v * mask[..., None])


# ---- the CVAE ---------------------------------------------------------------------------------------
def test_cvae_encoder_and_decoder_are_mlps_on_the_concatenated_inputs():
    """encode / decode against two-hidden-layer ReLU MLPs on [o_i, s_i, a_i, s_j, a_j (, z_ij)] with the split
    first layer joined back into one Linear; the means-only encoding equals the full one's means; log sigma^2
    clamped to [-10, 4] (pre-clamp values -12, -10.5, -3, 4.5, 6 set by hand)."""
    torch.manual_seed(6)
    cvae = LocalCVAE(OBS, ST, ACT, latent_dim=5, hidden=8)
    obs, node_s, node_a, _ = graph_batch(4, 3, seed=8)
    ego = torch.cat([obs, node_s[:, 0], node_a[:, 0]], -1)
    node = torch.cat([node_s, node_a], -1)
    pairs_in = torch.cat([ego[:, None].expand(-1, 3, -1), node], -1)

    def mlp(x, first_w, first_b, mid, out):
        return out(torch.relu(mid(torch.relu(F.linear(x, first_w, first_b)))))

    enc = mlp(pairs_in, torch.cat([cvae.enc_ego.weight, cvae.enc_node.weight], 1), cvae.enc_ego.bias, cvae.enc_mid,
              cvae.enc_out)
    mu, logvar = cvae.encode(ego, node)
    torch.testing.assert_close(mu, enc[..., :5])
    torch.testing.assert_close(logvar, enc[..., 5:].clamp(-10, 4))
    mu_only, none = cvae.encode(ego, node, need_logvar=False)
    assert none is None
    torch.testing.assert_close(mu_only, mu)
    z = torch.randn(4, 3, 5)
    dec = mlp(torch.cat([pairs_in, z], -1), torch.cat([cvae.dec_ego.weight, cvae.dec_node.weight], 1),
              cvae.dec_ego.bias, cvae.dec_mid, cvae.dec_out)
    torch.testing.assert_close(cvae.decode(ego, node, z), dec)
    with torch.no_grad():
        cvae.enc_out.weight[5:].zero_()
        cvae.enc_out.bias[5:] = torch.tensor([-12.0, -10.5, -3.0, 4.5, 6.0])
    _, logvar = cvae.encode(ego, node)
    assert torch.equal(logvar, torch.tensor([-10.0, -10.0, -3.0, 4.0, 4.0]).expand(4, 3, 5))


@pytest.mark.parametrize("rows", [[[True, True, False], [True, False, False]], [[True, False, False]]])
def test_cvae_loss_over_every_present_pair_with_the_default_kl_weight_1(rows):
    """``pairs=None`` decodes every slot and averages over the present ones alone (padded slots: weight 0, no
    division by it); one present pair is divided by 1; the default kl_weight is 1: loss = recon + KL."""
    torch.manual_seed(7)
    cvae = LocalCVAE(OBS, ST, ACT, latent_dim=4, hidden=8)
    mask = torch.tensor(rows)
    b = mask.shape[0]
    obs, node_s, node_a, _ = graph_batch(b, 3, seed=9)
    ego = torch.cat([obs, node_s[:, 0], node_a[:, 0]], -1)
    node = torch.cat([node_s, node_a], -1)
    mu, logvar = cvae.encode(ego, node)
    z = mu + torch.randn_like(mu) * torch.exp(0.5 * logvar)
    y = torch.randn(b, Y)
    got = cvae.loss(ego, node, mask, mu, logvar, z, y, None)
    recon, kl = [], []
    for i in range(b):
        for j in range(3):
            if mask[i, j]:
                y_hat = cvae.decode(ego[i:i + 1], node[i:i + 1, j:j + 1], z[i:i + 1, j:j + 1])[0, 0]
                recon.append(0.5 * ((y_hat - y[i]) ** 2).sum())
                q = Normal(mu[i, j], torch.exp(0.5 * logvar[i, j]))
                kl.append(kl_divergence(q, Normal(torch.zeros(4), torch.ones(4))).sum())
    recon, kl = torch.stack(recon).mean(), torch.stack(kl).mean()
    torch.testing.assert_close(got["recon"], recon)
    torch.testing.assert_close(got["kl"], kl)
    torch.testing.assert_close(got["loss"], recon + kl)
