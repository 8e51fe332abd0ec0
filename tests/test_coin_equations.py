"""COIN's equations on tiny, partly hand-set networks (paper Eqs. 3, 7-12; docs/fidelity.md, COIN).

The fast dense implementation (additive attention, aggregation before W, ego-row readout, the numba
kernels) is checked against naive reference implementations written the way the paper states them,
at tiny widths and at the paper's (node MLP 256 -> 128, GAT 256).
"""
from __future__ import annotations

import copy
import math
import sys
from pathlib import Path

import pytest
import torch
import torch.nn.functional as F
from torch.distributions import Normal, kl_divergence

sys.path.insert(0, str(Path(__file__).parent))
from method_harness import feed_random_frames  # noqa: E402

from coin_sumo.coin import COIN, VARIANTS  # noqa: E402
from coin_sumo.coin.networks import CentralCritic, GraphHeads, LocalCVAE, radius_adjacency  # noqa: E402

torch.set_num_threads(1)

OBS, ST, ACT = 91, 10, 2
#: GraphHead widths: tiny, and the paper's (h^(0) 128, node-MLP hidden 256, GAT 256, observation MLP 256)
HEAD_WIDTHS = {"tiny": dict(feat_dim=8, gat_dim=7, mlp_hidden=6, obs_hidden=16),
               "paper": dict(feat_dim=128, gat_dim=256, mlp_hidden=256, obs_hidden=256)}
TINY = dict(hidden=16, local_hidden=8, node_feat_dim=8, gat_dim=7, gat_mlp_hidden=6, latent_dim=4, batch_size=16,
            buffer_size=5000, warmup_transitions=0, learning_starts=16)


def random_graph(b: int = 5, n: int = 6, seed: int = 0, min_present: int = 1):
    g = torch.Generator().manual_seed(seed)
    obs = torch.rand(b, OBS, generator=g)
    node_s = torch.randn(b, n, ST, generator=g)
    node_a = torch.rand(b, n, ACT, generator=g) * 2 - 1
    counts = torch.randint(min_present, n + 1, (b,), generator=g)
    counts[0] = n  # one full row
    mask = torch.arange(n)[None, :] < counts[:, None]
    return obs, node_s, node_a, mask


def pad(x: torch.Tensor, extra: int, value: float) -> torch.Tensor:
    shape = list(x.shape)
    shape[1] = extra
    return torch.cat([x, torch.full(shape, value, dtype=x.dtype)], dim=1)


def tiny_coin(cls=COIN, seed: int = 0, **over) -> COIN:
    m = cls(config=cls.Config(**{**TINY, **over}), device="cpu", seed=seed)
    feed_random_frames(m, 40, n_agents=6, seed=seed)
    return m


# ---- the fast path against the paper's formulas (coin_sumo/coin/reference_heads.py) ----------------
@pytest.mark.parametrize("widths", ["tiny", "paper"])
@pytest.mark.parametrize("graph", ["gat", "gcn", "sage", "mean"])
@pytest.mark.parametrize("sparse", [False, True])
def test_graph_heads_match_reference(graph, sparse, widths):
    """The fused heads (aggregation before W, attention folded into W, ego-row layer 2, hand-written
    backward) give the reference heads' values, attention weights and gradients (float64), with
    padding and with a radius graph: ``critic_impl = "reference"`` is the same network."""
    torch.manual_seed(0)
    fused = GraphHeads(2, ST + ACT, OBS, graph=graph, **HEAD_WIDTHS[widths]).double()
    ref_heads = GraphHeads(2, ST + ACT, OBS, graph=graph, impl="reference", **HEAD_WIDTHS[widths]).double()
    ref_heads.load_state_dict(fused.state_dict())  # one parameter layout for both forms
    obs, node_s, node_a, mask = (t.double() if t.is_floating_point() else t for t in random_graph(b=7, n=6))
    x = torch.cat([node_s, node_a], -1)
    adj = radius_adjacency(node_s[..., :2] * 2, mask, 1.5) if sparse else None
    res = {}
    for name, heads in (("fused", fused), ("reference", ref_heads)):
        xr = x.clone().requires_grad_(True)
        got, atts = heads(obs, xr, mask, adj, return_attention=True)
        w = torch.randn(got.shape, dtype=got.dtype, generator=torch.Generator().manual_seed(1))
        grads = torch.autograd.grad((got * w).sum(), [xr] + list(heads.parameters()), allow_unused=True)
        res[name] = (got, atts, grads)
    (got, atts, grads), (ref, ref_atts, ref_grads) = res["fused"], res["reference"]
    torch.testing.assert_close(got, ref, rtol=1e-9, atol=1e-9)
    for a, r in zip(atts, ref_atts, strict=True):
        for a_k, r_k in zip(a, r, strict=True):  # (layer-1 weights, the ego row's layer-2 weights)
            if r_k is not None and graph == "gat":
                torch.testing.assert_close(a_k, r_k, rtol=1e-9, atol=1e-12)
    for g, r in zip(grads, ref_grads, strict=True):
        if r is None:
            assert g is None or torch.all(g == 0)
        else:
            torch.testing.assert_close(g, r, rtol=1e-8, atol=1e-9)


def test_reference_gat_layer_is_the_textbook_formula():
    """The readable GAT layer on hand-set numbers: 2 nodes, W = I, a_src = (1, 0), a_dst = (0, 1)."""
    from coin_sumo.coin.reference_heads import gat_layer

    lin = torch.nn.Linear(2, 2, bias=False)
    with torch.no_grad():
        lin.weight.copy_(torch.eye(2))
    att = torch.tensor([[1.0, 0.0], [0.0, 1.0]])  # columns a_src, a_dst
    h = torch.tensor([[[1.0, 2.0], [3.0, -1.0]]])
    allowed = torch.ones(1, 2, 2, dtype=torch.bool)
    out, alpha = gat_layer(h, lin, att, allowed, 0.2)
    # e_ij = LeakyReLU(h_i[0] + h_j[1]): row 0: 1 + 2 = 3, 1 - 1 = 0; row 1: 3 + 2 = 5, 3 - 1 = 2
    e = torch.tensor([[3.0, 0.0], [5.0, 2.0]])
    expect_alpha = torch.softmax(e, -1)
    torch.testing.assert_close(alpha[0], expect_alpha)
    torch.testing.assert_close(out[0], torch.relu(expect_alpha @ h[0]))
    allowed[0, 0, 1] = False  # node 0 may only attend to itself
    out, alpha = gat_layer(h, lin, att, allowed, 0.2)
    assert alpha[0, 0].tolist() == [1.0, 0.0]
    torch.testing.assert_close(out[0, 0], torch.tensor([1.0, 2.0]))


@pytest.mark.parametrize("name", ["coin", "coin-sage"])
def test_coin_with_reference_heads_gives_the_same_update(name):
    """A COIN built with ``critic_impl="reference"`` and one with the fused heads, from the same seed
    (so the same parameters), give the same critic and actor losses and gradients at float32 tolerance."""
    ms = [tiny_coin(VARIANTS[name], critic_impl=impl) for impl in ("fused", "reference")]
    batch = ms[0].replay.sample(16, "cpu", others=True, others_next_obs=True)
    out = []
    for m in ms:
        st = m.gen.get_state()
        closs, _ = m.critic_loss(batch)
        m.gen.set_state(st)
        gc = torch.autograd.grad(closs, list(m.critic.parameters()), allow_unused=True)
        aloss, _ = m.actor_loss(batch)
        ga = torch.autograd.grad(aloss, list(m.actor.parameters()))
        out.append((closs, aloss, gc, ga))
    (c0, a0, gc0, ga0), (c1, a1, gc1, ga1) = out
    torch.testing.assert_close(c0, c1)
    torch.testing.assert_close(a0, a1)
    for g, r in zip(gc0 + ga0, gc1 + ga1, strict=True):
        if g is None or r is None:
            assert (g is None or torch.all(g == 0)) and (r is None or torch.all(r == 0))
        else:
            torch.testing.assert_close(g, r, rtol=1e-4, atol=1e-6)


def test_gat_attention_rows_sum_to_one_over_present_agents_only():
    torch.manual_seed(1)
    heads = GraphHeads(2, ST + ACT, OBS, graph="gat", feat_dim=8, gat_dim=7, mlp_hidden=6, obs_hidden=16)
    obs, node_s, node_a, mask = random_graph(b=8, n=7, seed=3)
    for adj in (None, radius_adjacency(node_s[..., :2] * 3, mask, 2.0)):
        _, atts = heads(obs, torch.cat([node_s, node_a], -1), mask, adj, return_attention=True)
        allowed = mask[:, None, :] & (torch.ones_like(mask[:, :, None]) if adj is None else adj)
        allowed = allowed | torch.eye(7, dtype=torch.bool)
        for alpha1, alpha2 in atts:
            rows = mask[:, :, None].expand_as(alpha1)  # rows of real agents
            torch.testing.assert_close(alpha1.sum(-1)[mask], torch.ones(int(mask.sum())))
            assert torch.all(alpha1[rows & ~allowed] == 0)  # masked / out-of-graph agents: exactly 0
            assert torch.all(alpha1[rows & allowed] > 0)
            torch.testing.assert_close(alpha2.sum(-1), torch.ones(8))  # the ego's layer-2 row
            assert torch.all(alpha2[~allowed[:, 0]] == 0) and torch.all(alpha2[~mask] == 0)
            assert torch.all(alpha2[allowed[:, 0]] > 0)


@pytest.mark.parametrize("local,graph,radius", [("cvae", "gat", 0.0), ("cvae", "gat", 1.0), ("attn", "gat", 0.0),
                                                ("none", "mean", 0.0), ("cvae", "gcn", 0.0), ("cvae", "sage", 1.0)])
def test_padding_never_changes_a_result(local, graph, radius):
    torch.manual_seed(2)
    net = CentralCritic(OBS, ST, ACT, local=local, graph=graph, latent_dim=4, local_hidden=8, feat_dim=8,
                        gat_dim=7, mlp_hidden=6, obs_hidden=16)
    obs, node_s, node_a, mask = random_graph(b=6, n=5, seed=4)

    def run(s, a, m):
        adj = radius_adjacency(s[..., :2], m, radius) if radius > 0 else None
        return net(obs, s, a, m, adj, sample=False, want="qv")

    base = run(node_s, node_a, mask)
    # garbage in padded slots (even inf/nan-free huge values), and 4 extra padded nodes
    s2 = pad(node_s.masked_fill(~mask[..., None], 1e3), 4, -7e2)
    a2 = pad(node_a.masked_fill(~mask[..., None], 5.0), 4, 3.0)
    m2 = pad(mask, 4, False)
    padded = run(s2, a2, m2)
    torch.testing.assert_close(padded["q"], base["q"], rtol=0, atol=1e-6)
    torch.testing.assert_close(padded["v"], base["v"], rtol=0, atol=1e-6)
    if local != "none":
        torch.testing.assert_close(padded["z"][:, :5][mask], base["z"][mask], rtol=0, atol=1e-6)


def test_baseline_ignores_ego_action_and_latents_while_q_does_not():
    torch.manual_seed(3)
    net = CentralCritic(OBS, ST, ACT, latent_dim=4, local_hidden=8, feat_dim=8, gat_dim=7, mlp_hidden=6, obs_hidden=16)
    obs, node_s, node_a, mask = random_graph(b=6, n=5, seed=5)
    base = net(obs, node_s, node_a, mask, want="qv")
    a2 = node_a.clone()
    a2[:, 0] = -a2[:, 0]  # another ego action
    other_action = net(obs, node_s, a2, mask, want="qv")
    torch.testing.assert_close(other_action["v"], base["v"], rtol=0, atol=0)
    assert (other_action["q"] - base["q"]).abs().min() > 1e-6
    with torch.no_grad():  # other latents: perturb the CVAE encoder only
        for p in net.cvae.parameters():
            p.add_(0.3 * torch.randn_like(p))
    other_z = net(obs, node_s, node_a, mask, want="qv")
    assert (other_z["z"] - base["z"]).abs().max() > 1e-3
    torch.testing.assert_close(other_z["v"], base["v"], rtol=0, atol=0)
    assert (other_z["q"] - base["q"]).abs().min() > 1e-6
    # ...and V^b does depend on the other agents' actions (it is V(o_i, s_i, s_-i, a_-i))
    a3 = node_a.clone()
    a3[:, 1:] = -a3[:, 1:]
    assert (net(obs, node_s, a3, mask, want="v")["v"] - base["v"])[mask[:, 1]].abs().min() > 1e-7


def test_cvae_loss_is_reconstruction_plus_closed_form_kl():
    torch.manual_seed(4)
    cvae = LocalCVAE(OBS, ST, ACT, latent_dim=4, hidden=8)
    obs, node_s, node_a, mask = random_graph(b=6, n=5, seed=6)
    ego = torch.cat([obs, node_s[:, 0], node_a[:, 0]], -1)
    node = torch.cat([node_s, node_a], -1)
    mu, logvar = cvae.encode(ego, node)
    z = mu + torch.randn_like(mu) * torch.exp(0.5 * logvar)
    y = torch.randn(6, OBS + ST + 1)
    pairs = torch.multinomial(mask.float(), 3, replacement=True)
    got = cvae.loss(ego, node, mask, mu, logvar, z, y, pairs, kl_weight=1.0)
    # reference: decode each sampled pair from the concatenated inputs; unit-variance Gaussian NLL (no const)
    recon_terms, kl_terms = [], []
    for b in range(6):
        for p in pairs[b].tolist():
            assert mask[b, p]
            y_hat = cvae.decode(ego[b:b + 1], node[b:b + 1, p:p + 1], z[b:b + 1, p:p + 1])[0, 0]
            recon_terms.append(0.5 * ((y_hat - y[b]) ** 2).sum())
        for j in range(5):
            if mask[b, j]:
                q = Normal(mu[b, j], torch.exp(0.5 * logvar[b, j]))
                kl_terms.append(kl_divergence(q, Normal(torch.zeros(4), torch.ones(4))).sum())
    recon, kl = torch.stack(recon_terms).mean(), torch.stack(kl_terms).mean()
    torch.testing.assert_close(got["recon"], recon)
    torch.testing.assert_close(got["kl"], kl)
    torch.testing.assert_close(got["loss"], recon + kl)
    # the encoder's factored first layer is one Linear on the concatenation [o_i, s_i, a_i, s_j, a_j]
    w = torch.cat([cvae.enc_ego.weight, cvae.enc_node.weight], 1)
    full = F.linear(torch.cat([ego[:, None].expand(-1, 5, -1), node], -1), w, cvae.enc_ego.bias)
    torch.testing.assert_close(cvae.enc_ego(ego)[:, None] + cvae.enc_node(node), full)


def _set_constant(linear: torch.nn.Linear, value: float) -> None:
    with torch.no_grad():
        linear.weight.zero_()
        linear.bias.fill_(value)


@pytest.mark.parametrize("name", ["coin", "coin-no-vae-gat"])
def test_actor_loss_is_eq12(name):
    m = tiny_coin(VARIANTS[name])
    batch = m.replay.sample(16, "cpu", others=True, others_next_obs=True)
    # 1) against the method's own networks evaluated independently
    loss, _ = m.actor_loss(batch)
    a = m.actor(batch.obs)
    q_i1 = m.critic.local_q.q1(torch.cat([batch.obs, a], -1)).squeeze(-1)
    node_s, node_a, mask, adj = m.graph_inputs(batch.obs, batch.states, a, batch.others_states,
                                               batch.others_actions, batch.others_mask)
    out = m.critic.central(batch.obs, node_s, node_a, mask, adj, want="qv")
    torch.testing.assert_close(loss, -(q_i1 + out["q"][0] - out["v"]).mean())
    # V^b is the critic's value as it is when the actor step runs: after a critic optimiser step on the
    # same batch the actor loss uses the new V^b, not the one the critic loss computed before the step
    closs, _ = m.critic_loss(batch)
    m.critic_opt.zero_grad()
    closs.backward()
    m.critic_opt.step()
    t = m.actor_terms(batch)
    with torch.no_grad():
        v_new = m.critic.central(batch.obs, node_s, node_a, mask, adj, want="v")["v"]
    torch.testing.assert_close(t["v_b"], v_new)
    assert not torch.allclose(t["v_b"], out["v"].detach())
    # only the actor gets gradients from the actor loss
    m.actor.zero_grad(set_to_none=True)
    m.critic.zero_grad(set_to_none=True)
    loss.backward()
    assert all(p.grad is None for p in m.critic.parameters())
    assert any(p.grad is not None and p.grad.abs().sum() > 0 for p in m.actor.parameters())
    # 2) hand-set heads: Q^I_1 = 1.5, Q^G_1 = 4.0, V^b = 2.5  ->  L = -(1.5 + 4.0 - 2.5) = -3
    _set_constant(m.critic.local_q.q1[-1], 1.5)
    _set_constant(m.critic.central.q.heads[0].out, 4.0)
    _set_constant(m.critic.central.q.heads[1].out, -100.0)  # Q^G_2 must not enter
    _set_constant(m.critic.central.v.heads[0].out, 2.5)
    _set_constant(m.critic.local_q.q2[-1], -100.0)  # nor Q^I_2
    loss, stats = m.actor_loss(batch)
    torch.testing.assert_close(loss, torch.tensor(-3.0))
    # what the train log records: the loss, and the global advantage Q^G_1 - V^b = 4.0 - 2.5
    assert stats["actor_loss"] == pytest.approx(-3.0, rel=1e-6)
    assert stats["advantage_global"] == pytest.approx(1.5, rel=1e-6)


@pytest.mark.parametrize("others_next_actions", ["stored", "target_policy"])
def test_clipped_double_q_targets_with_clipped_smoothing_noise(others_next_actions):
    m = tiny_coin(target_noise=50.0, target_noise_clip=0.3, gamma=0.9, others_next_actions=others_next_actions)
    batch = m.replay.sample(16, "cpu", others=True, others_next_obs=True)
    state = m.gen.get_state()
    y_i, y_g = m.targets(batch)
    # replay the same noise draws by hand: ego's a' first, then the present others' a'
    g = torch.Generator().manual_seed(0)
    g.set_state(state)
    with torch.no_grad():
        mu = m.actor_target(batch.next_obs)
        eps = (torch.randn(mu.shape, generator=g) * 50.0).clamp(-0.3, 0.3)
        a2 = (mu + eps).clamp(-1, 1)
        assert (eps.abs() == 0.3).float().mean() > 0.9  # the clip is what bounds the noise here
        assert torch.all((a2 - mu).abs() <= 0.3 + 1e-6) and torch.all(a2.abs() <= 1)
        q1 = m.critic_target.local_q.q1(torch.cat([batch.next_obs, a2], -1)).squeeze(-1)
        q2 = m.critic_target.local_q.q2(torch.cat([batch.next_obs, a2], -1)).squeeze(-1)
        ref_i = batch.rewards + 0.9 * (1 - batch.terminated) * torch.minimum(q1, q2)
        torch.testing.assert_close(y_i, ref_i)
        om = batch.others_mask
        a_o = torch.zeros_like(batch.others_actions)
        if others_next_actions == "target_policy":  # Eq. 11's text: smoothed target policy on o'_-i
            mu_o = m.actor_target(batch.others_next_obs[om])
            a_o[om] = (mu_o + (torch.randn(mu_o.shape, generator=g) * 50.0).clamp(-0.3, 0.3)).clamp(-1, 1)
        else:  # Algorithm 1: a'_j = mu(o'_j) + eps stored when observed, looked up by the others' rows
            rows = batch.others_rows[om.numpy()]
            a_o[om] = torch.from_numpy(m.next_actions[rows])
            assert torch.all(a_o[om].abs() <= 1) and a_o[om].abs().sum() > 0
        next_mask = om & (batch.others_terminated < 0.5)
        node_s, node_a, mask, adj = m.graph_inputs(batch.next_obs, batch.next_states, a2, batch.others_next_states,
                                                   a_o, next_mask)
        qg = m.critic_target.central(batch.next_obs, node_s, node_a, mask, adj, want="q")["q"]
        ref_g = batch.global_rewards + 0.9 * (1 - batch.terminated) * torch.minimum(qg[0], qg[1])
        torch.testing.assert_close(y_g, ref_g)
        assert not torch.equal(qg[0], qg[1])


def _msq(c: float, ys: list[float]) -> float:
    return sum((c - y) ** 2 for y in ys) / len(ys)


def _hand_set_critic(m: COIN):
    """A batch whose individual and global rewards differ, and constant value heads: Q^I = (1, 2),
    Q^G = (3, 4), V^b = 5; targets Q^I = (0.5, 0.7), Q^G = (-0.4, 0.2) (gamma 0.9). -> (batch, y^I, y^G) by hand."""
    batch = m.replay.sample(16, "cpu", others=True, others_next_obs=True)
    batch.rewards = torch.linspace(-1.0, 2.0, 16)
    batch.global_rewards = torch.linspace(3.0, 0.5, 16)
    batch.terminated = (torch.arange(16) % 4 == 0).float()  # some terminal transitions: no bootstrap
    heads = {"local_q.q1": 1.0, "local_q.q2": 2.0, "central.q.heads.0": 3.0, "central.q.heads.1": 4.0,
             "central.v.heads.0": 5.0}
    target_heads = {"local_q.q1": 0.5, "local_q.q2": 0.7, "central.q.heads.0": -0.4, "central.q.heads.1": 0.2,
                    "central.v.heads.0": 9.0}

    def last_linear(net, path):
        mod = net.get_submodule(path)
        return mod.out if hasattr(mod, "out") else mod[-1]

    for path, v in heads.items():
        _set_constant(last_linear(m.critic, path), v)
    for path, v in target_heads.items():
        _set_constant(last_linear(m.critic_target, path), v)
    r, rg, d = batch.rewards.tolist(), batch.global_rewards.tolist(), batch.terminated.tolist()
    y_i = [r[k] + 0.9 * (1 - d[k]) * 0.5 for k in range(16)]
    y_g = [rg[k] + 0.9 * (1 - d[k]) * -0.4 for k in range(16)]
    return batch, y_i, y_g


def test_critic_loss_is_eqs_7_9_10_on_hand_set_heads():
    """Hand-set value heads (constant outputs) on a batch whose individual and global rewards differ:
    y^I = r^I + gamma (1 - d) min(0.5, 0.7), y^G = r^G + gamma (1 - d) min(-0.4, 0.2), and the loss is
    sum_k (Q^I_k - y^I)^2 + sum_k (Q^G_k - y^G)^2 + (V^b - y^G)^2 (batch means), computed here by hand.
    Swapping y^I and y^G, or dropping V^b's term, changes the value by far more than the tolerance."""
    m = tiny_coin(gamma=0.9, vae_weight=0.0)  # the ELBO is checked on its own above
    batch, y_i, y_g = _hand_set_critic(m)
    msq = _msq
    expect = msq(1.0, y_i) + msq(2.0, y_i) + msq(3.0, y_g) + msq(4.0, y_g) + msq(5.0, y_g)
    loss, stats = m.critic_loss(batch)
    assert float(loss.detach()) == pytest.approx(expect, rel=1e-5)
    assert stats["critic_loss"] == pytest.approx(expect, rel=1e-5)  # what the train log records
    assert stats["baseline_loss"] == pytest.approx(msq(5.0, y_g), rel=1e-5)
    # the other terms the train log records, each by its name: the local and global twin losses, and the
    # batch means of Q^I_1, Q^G_1 (head 1's 3.0, not head 2's 4.0) and V^b
    assert stats["critic_loss_local"] == pytest.approx(msq(1.0, y_i) + msq(2.0, y_i), rel=1e-5)
    assert stats["critic_loss_global"] == pytest.approx(msq(3.0, y_g) + msq(4.0, y_g), rel=1e-5)
    assert (stats["q_local"], stats["q_global"], stats["v_baseline"]) == pytest.approx((1.0, 3.0, 5.0), rel=1e-6)
    swapped = msq(1.0, y_g) + msq(2.0, y_g) + msq(3.0, y_i) + msq(4.0, y_i) + msq(5.0, y_i)
    assert abs(swapped - expect) > 1.0 and msq(5.0, y_g) > 1.0  # the checks above can fail


def test_the_negative_elbo_enters_the_critic_loss_with_its_two_weights():
    """critic loss = the value terms + vae_weight (recon + kl_weight KL), here with vae_weight 2 and
    kl_weight 0.5, all by hand: the value heads as above; the decoder's output layer set to 0, so
    recon = 0.5 ||y_i||^2 (egos' mean, y_i = [o_i', s_i' normalised, r_i]); the encoder's output layer set
    to mu = 0.5, log sigma^2 = ln 2 in every latent dimension of every pair, so each pair's
    KL(N(mu, sigma^2) || N(0, I)) = 0.5 sum_d (sigma^2 + mu^2 - 1 - ln sigma^2) = 2 (1.25 - ln 2)."""
    m = tiny_coin(gamma=0.9, vae_weight=2.0, kl_weight=0.5)
    batch, y_i, y_g = _hand_set_critic(m)
    value_terms = _msq(1.0, y_i) + _msq(2.0, y_i) + _msq(3.0, y_g) + _msq(4.0, y_g) + _msq(5.0, y_g)
    cvae = m.critic.central.cvae
    _set_constant(cvae.dec_out, 0.0)
    with torch.no_grad():
        cvae.enc_out.weight.zero_()
        cvae.enc_out.bias.copy_(torch.tensor([0.5] * 4 + [math.log(2.0)] * 4))
    ns = batch.next_states / torch.tensor([100.0, 100.0, 1.0, 1.0, 22.2, 22.2, 50.0, 50.0, 50.0, 50.0])
    recon = float(0.5 * ((batch.next_obs ** 2).sum(-1) + (ns ** 2).sum(-1) + batch.rewards ** 2).mean())
    kl = 2 * (1.25 - math.log(2.0))
    loss, stats = m.critic_loss(batch)
    assert stats["vae_recon"] == pytest.approx(recon, rel=1e-5)
    assert stats["vae_kl"] == pytest.approx(kl, rel=1e-5)
    assert float(loss.detach()) == pytest.approx(value_terms + 2.0 * (recon + 0.5 * kl), rel=1e-5)
    assert stats["critic_loss"] == pytest.approx(value_terms + 2.0 * (recon + 0.5 * kl), rel=1e-5)


def test_actor_gradient_is_the_same_with_and_without_the_baseline():
    """Eq. 12's V^b(o_i, s_i, s_-i, a_-i) does not depend on the actor's parameters: on the same batch,
    COIN and coin-no-baseline (same seed, so the same networks) give the same actor gradient, while
    their losses differ by exactly the batch mean of V^b."""
    with_b = tiny_coin(VARIANTS["coin"])
    without = tiny_coin(VARIANTS["coin-no-baseline"])
    for a, b in zip(with_b.critic.state_dict().values(), without.critic.state_dict().values(), strict=True):
        assert torch.equal(a, b)  # identical networks
    batch = with_b.replay.sample(16, "cpu", others=True, others_next_obs=True)
    grads, losses = [], []
    for m in (with_b, without):
        m.actor.zero_grad(set_to_none=True)
        loss, _ = m.actor_loss(batch)
        loss.backward()
        losses.append(float(loss.detach()))
        grads.append(torch.cat([p.grad.flatten() for p in m.actor.parameters()]))
    assert grads[0].abs().max() > 1e-6
    torch.testing.assert_close(grads[0], grads[1], rtol=1e-5, atol=1e-7)
    node_s, node_a, mask, adj = with_b.graph_inputs(batch.obs, batch.states, batch.actions, batch.others_states,
                                                    batch.others_actions, batch.others_mask)
    with torch.no_grad():
        v = with_b.critic.central(batch.obs, node_s, node_a, mask, adj, want="v")["v"]
    assert abs(float(v.mean())) > 1e-4  # V^b is not zero: the losses do differ
    assert losses[0] - losses[1] == pytest.approx(float(v.mean()), rel=1e-4, abs=1e-6)


def test_latents_give_every_ordered_pair():
    m = tiny_coin()
    from method_harness import ToyRespawnEnv  # noqa: F401  (harness import check only)
    import numpy as np
    from coin_sumo.methods.replay import frame_from_arrays
    rng = np.random.default_rng(0)
    n = 4
    fr = frame_from_arrays([f"a{i}" for i in range(n)], rng.uniform(0, 1, (n, OBS)), rng.normal(0, 10, (n, ST)),
                           rng.uniform(-1, 1, (n, ACT)), rng.normal(size=n), rng.uniform(0, 1, (n, OBS)),
                           rng.normal(0, 10, (n, ST)))
    z = m.latents(fr)["z"]
    assert z.shape == (n, n, 4) and np.isfinite(z).all()
    assert not np.allclose(z[0, 1], z[1, 0])  # z_ij is conditioned on the ego: not symmetric


@pytest.mark.parametrize("widths", ["tiny", "paper"])
@pytest.mark.parametrize("sparse", [False, True])
def test_fused_cpu_kernels_match_eager_float32(sparse, widths):
    """The numba kernels (layer-1 attention forward/backward, EgoReadout's backward: the float32 CPU path)
    give the eager formulation's values and gradients (the path float64 takes), with padding and with a
    radius graph."""
    torch.manual_seed(5)
    heads = GraphHeads(1, ST + ACT, OBS, graph="gat", **HEAD_WIDTHS[widths])
    obs, node_s, node_a, mask = random_graph(b=9, n=7, seed=8)
    adj = radius_adjacency(node_s[..., :2] * 2, mask, 1.5) if sparse else None
    x = torch.cat([node_s, node_a], -1)
    res = {}
    for dtype in (torch.float32, torch.float64):
        h = copy.deepcopy(heads).to(dtype)
        xr = x.to(dtype).requires_grad_(True)
        out, atts = h(obs.to(dtype), xr, mask, adj, return_attention=True)
        res[dtype] = (out, atts[0][0]) + torch.autograd.grad(out.sum(), [xr] + list(h.parameters()))
    for a, b in zip(res[torch.float32], res[torch.float64], strict=True):
        assert a.dtype == torch.float32
        torch.testing.assert_close(a.double(), b, rtol=1e-4, atol=1e-5)


def test_fused_attention_survives_underflow_and_matches_softmax():
    """Scores spread far beyond float32's exp range (a masked node with a huge score sets the bound)
    still give the exact masked softmax: rows sum to 1, masked entries are exactly 0."""
    from coin_sumo.coin.networks import gat_attention, masked_softmax

    g = torch.Generator().manual_seed(3)
    s = torch.randn(4, 6, 2, generator=g) * 3
    s[:, 5, 1] = 500.0  # destination score of a node nobody may attend to
    allowed = torch.ones(4, 6, 6, dtype=torch.bool)
    allowed[:, :, 5] = False
    allowed[:, 5, 5] = True  # its own self loop
    s.requires_grad_(True)
    got = gat_attention(s, allowed, 0.2)
    ref = masked_softmax(F.leaky_relu(s[:, :, 0:1] + s[:, None, :, 1], 0.2), allowed)
    torch.testing.assert_close(got, ref)
    assert torch.all(got[~allowed] == 0)
    w = torch.randn(got.shape, generator=g)
    g_got, = torch.autograd.grad((got * w).sum(), s)
    g_ref, = torch.autograd.grad((ref * w).sum(), s)
    torch.testing.assert_close(g_got, g_ref, rtol=1e-4, atol=1e-5)

def test_sparse_graph_links_agents_30_m_apart_and_not_50_m_apart():
    """coin-sparse-graph's 40 m radius is in metres on the raw positions: ego at (120, -80), one agent 30 m
    east, one 50 m north (58.3 m from the first). The adjacency, by hand: ego-east linked, ego-north and
    east-north not; every node with itself. Measured on the normalised states (positions / 100 m) every
    pair would be 0.3-0.58 units apart, far inside 40, and the graph would be fully connected."""
    m = tiny_coin(VARIANTS["coin-sparse-graph"])
    assert m.config.graph_radius == 40.0
    states = torch.zeros(1, ST)
    states[0, :2] = torch.tensor([120.0, -80.0])
    o_states = torch.zeros(1, 3, ST)
    o_states[0, 0, :2] = torch.tensor([150.0, -80.0])  # 30 m east
    o_states[0, 1, :2] = torch.tensor([120.0, -30.0])  # 50 m north
    o_mask = torch.tensor([[True, True, False]])  # the third is padding
    _, _, mask, adj = m.graph_inputs(torch.rand(1, OBS), states, torch.zeros(1, ACT), o_states,
                                     torch.zeros(1, 3, ACT), o_mask)
    expect = torch.tensor([[1, 1, 0, 0], [1, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 0]], dtype=torch.bool)
    assert torch.equal(mask[0], torch.tensor([True, True, True, False]))
    assert torch.equal(adj[0], expect)
    # any radius > 0 makes a graph, one under 1 m too; the distance is on (x, y) alone, not the heading's cos
    # that follows them in the state: ego at the origin heading east (cos 1), one agent 0.6 m east heading
    # west (cos -1: 2.09 m away if the cos counted), one 1.2 m north; radius 0.9 m
    m.config.graph_radius = 0.9
    states = torch.zeros(1, ST)
    states[0, 2] = 1.0
    o_states = torch.zeros(1, 2, ST)
    o_states[0, 0, :3] = torch.tensor([0.6, 0.0, -1.0])
    o_states[0, 1, :3] = torch.tensor([0.0, 1.2, 1.0])
    _, _, _, adj = m.graph_inputs(torch.rand(1, OBS), states, torch.zeros(1, ACT), o_states,
                                  torch.zeros(1, 2, ACT), torch.ones(1, 2, dtype=torch.bool))
    expect = torch.tensor([[1, 1, 0], [1, 1, 0], [0, 0, 1]], dtype=torch.bool)
    assert adj is not None and torch.equal(adj[0], expect)
    # and the fully connected graph (radius 0, COIN's) is no adjacency at all: every present agent attends to every other
    m.config.graph_radius = 0.0
    assert m.graph_inputs(torch.rand(1, OBS), states, torch.zeros(1, ACT), o_states, torch.zeros(1, 2, ACT),
                          torch.ones(1, 2, dtype=torch.bool))[3] is None


@pytest.mark.parametrize("name", ["coin", "coin-sparse-graph"])
def test_the_radius_graph_reaches_the_targets_the_critic_loss_and_the_actor_terms(name):
    """Every row: the ego at the origin, one other 10 m east (inside coin-sparse-graph's 40 m), one 500 m
    north (outside it, and far from both), the rest padding. Changing the far agent's speeds, action and
    next observation (not its position) changes y^G, the critic's global and baseline losses, Q^G_1 and
    V^b of the actor step with COIN's fully connected graph; with the 40 m graph it changes none of them
    (nothing reaches the ego from an agent with no edge), while the same change to the near agent does."""
    import dataclasses

    m = tiny_coin(VARIANTS[name], vae_weight=0.0)
    batch = m.replay.sample(16, "cpu", others=True, others_next_obs=True)
    mask = torch.zeros_like(batch.others_mask)
    mask[:, :2] = True
    batch.others_mask = mask
    batch.others_terminated = torch.zeros_like(batch.others_terminated)
    for st in (batch.states, batch.next_states):
        st[:, :2] = 0.0
    for st in (batch.others_states, batch.others_next_states):
        st[:, 0, :2] = torch.tensor([10.0, 0.0])
        st[:, 1, :2] = torch.tensor([0.0, 500.0])
    gen_state = m.gen.get_state()

    def terms(b):
        with torch.no_grad():
            m.gen.set_state(gen_state)
            _, y_g = m.targets(b)
            m.gen.set_state(gen_state)
            _, stats = m.critic_loss(b)
            t = m.actor_terms(b)
        return {"y_g": y_g, "loss_g": torch.tensor(stats["critic_loss_global"]),
                "loss_v": torch.tensor(stats["baseline_loss"]), "q_g1": t["q_g1"], "v_b": t["v_b"]}

    def changed(j):
        b = dataclasses.replace(batch, others_states=batch.others_states.clone(),
                                others_next_states=batch.others_next_states.clone(),
                                others_actions=batch.others_actions.clone(), others_next_obs=batch.others_next_obs.clone())
        b.others_states[:, j, 4:] += 1.0
        b.others_next_states[:, j, 4:] += 1.0
        b.others_actions[:, j] = -b.others_actions[:, j].sign() * 0.9
        b.others_next_obs[:, j] = 1.0 - b.others_next_obs[:, j]
        return {k: (v - base[k]).abs().max().item() for k, v in terms(b).items()}

    base = terms(batch)
    far, near = changed(1), changed(0)
    assert all(d > 1e-5 for d in near.values()), near
    if name == "coin":
        assert all(d > 1e-5 for d in far.values()), far
    else:
        assert all(d <= 1e-6 for d in far.values()), far


def test_cvae_reconstructs_the_agents_own_reward_not_the_global_one():
    """With the decoder's output layer set to 0, the reconstruction term is 0.5 ||y_i||^2 averaged over
    the egos (every decoded pair of ego i has the target y_i = [o_i', s_i' normalised, r_i]), computed
    here by hand with the own rewards r_i. Individual rewards 10..25 and global rewards -3: the global
    reward as the target would change the term by 0.5 mean(r_i^2 - 9), about 150."""
    m = tiny_coin()
    batch = m.replay.sample(16, "cpu", others=True, others_next_obs=True)
    batch.rewards = torch.linspace(10.0, 25.0, 16)
    batch.global_rewards = torch.full((16,), -3.0)
    _set_constant(m.critic.central.cvae.dec_out, 0.0)
    _, stats = m.critic_loss(batch)
    # the state layout: x, y /100 m; cos, sin as is; vx, vy /22.2 m/s; two checkpoint vectors /50 m
    ns = batch.next_states / torch.tensor([100.0, 100.0, 1.0, 1.0, 22.2, 22.2, 50.0, 50.0, 50.0, 50.0])
    own = 0.5 * ((batch.next_obs ** 2).sum(-1) + (ns ** 2).sum(-1) + batch.rewards ** 2).mean()
    glob = 0.5 * ((batch.next_obs ** 2).sum(-1) + (ns ** 2).sum(-1) + batch.global_rewards ** 2).mean()
    assert float(own - glob) > 100.0
    assert stats["vae_recon"] == pytest.approx(float(own), rel=1e-5)
