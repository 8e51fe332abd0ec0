"""CoPO's mechanics (its SB3-style checks are in test_ppo_family.py): per-agent LCFs, neighbour reward within 40 m, the advantage
mix, the global value with gamma 1, IPPO's gradient at phi = 0, and the direction of the meta-gradient."""
from __future__ import annotations

import copy
import math

import numpy as np
import pytest
import test_ppo_common as common
import torch
from method_harness import feed_random_frames
from test_cppo import placed_frame

from baselines.copo import CoPO, CoPOConfig, neighbour_rewards
from baselines.ippo import IPPO, IPPOConfig
from baselines.ppo_common import PPOBatch, gae, standardise
from coin_sumo.methods.registry import make_method

torch.set_num_threads(1)


def make(seed: int = 0, **kw) -> CoPO:
    return make_method("copo", device="cpu", seed=seed, **{**common.FAST_PPO, **kw})


def test_defaults_are_copos():
    cfg = CoPOConfig()
    assert (cfg.radius, cfg.initial_lcf_mean, cfg.initial_lcf_std, cfg.lcf_lr, cfg.lcf_num_iters) == \
        (40.0, 0.0, 0.1, 1e-4, 5)
    m = CoPO(91, 10, 2, cfg, device="cpu")
    assert m.lcf_mean.item() == 0.0 and m.lcf_std.item() == pytest.approx(0.1)
    assert m.policy_in_dim == 92 and set(m.values) == {"ind", "nei", "glob"}
    assert m.head_gamma("glob") == 1.0 and m.head_gamma("nei") == m.head_gamma("ind") == 0.99


def test_each_new_agent_draws_an_lcf_keeps_it_for_life_and_the_policy_sees_it():
    m = CoPO(91, 10, 2, CoPOConfig(hidden=8, initial_lcf_mean=0.5, initial_lcf_std=0.1), device="cpu", seed=0)
    obs = np.full((3, 91), 0.5, np.float32)
    m.act(obs, ["a", "b", "c"])
    lcf = dict(m.lcf_map)
    assert len(set(lcf.values())) == 3  # one draw per agent
    x = m.policy_inputs(obs, ["c", "a", "b"], False)
    np.testing.assert_allclose(x[:, -1], [(lcf[k] + 1) / 2 for k in "cab"], rtol=1e-6)  # (LCF + 1) / 2 appended
    np.testing.assert_array_equal(x[:, :91], obs)
    m.act(obs, ["a", "b", "d"])
    assert all(m.lcf_map[k] == lcf[k] for k in "abc") and "d" in m.lcf_map  # kept; the newcomer draws its own
    # a frame in which "a" ends: its samples carry its LCF, then it is forgotten
    f = placed_frame([0.0, 1.0])
    f.ids = ["a", "b"]
    f.terminated = np.array([True, False])
    f.truncated = np.array([False, False])
    m.observe(f)
    np.testing.assert_array_equal(m.rollout.arrays()["x_lcf"], np.float32([lcf["a"], lcf["b"]]))
    assert "a" not in m.lcf_map and m.lcf_map["b"] == lcf["b"]
    # deterministic acting (the test protocol) uses LCF = mu and draws nothing
    xd = m.policy_inputs(obs, ["z1", "z2", "z3"], True)
    np.testing.assert_allclose(xd[:, -1], (0.5 + 1) / 2, rtol=1e-6)
    assert "z1" not in m.lcf_map


def test_lcfs_are_drawn_from_the_normal_clipped_to_minus1_1():
    m = CoPO(91, 10, 2, CoPOConfig(hidden=8, initial_lcf_mean=0.3, initial_lcf_std=0.1), device="cpu", seed=0)
    d = m.lcfs([f"a{i}" for i in range(4000)])
    assert abs(d.mean() - 0.3) < 0.01 and abs(d.std() - 0.1) < 0.01
    wide = CoPO(91, 10, 2, CoPOConfig(hidden=8, initial_lcf_std=2.0), device="cpu", seed=0)
    d = wide.lcfs([f"a{i}" for i in range(4000)])
    assert d.min() == -1.0 and d.max() == 1.0 and (np.abs(d) == 1.0).mean() > 0.3


def test_neighbour_reward_is_the_mean_over_exactly_the_others_within_40m():
    pos = np.zeros((5, 10), np.float32)
    pos[:, :2] = [[0, 0], [30, 0], [0, 39.9], [40.5, 0], [500, 500]]
    r = np.array([1.0, 2.0, 4.0, 100.0, 7.0], np.float32)
    # 0: 1 (30 m) and 2 (39.9 m), not 3 (40.5 m); 1: 0 (30) and 3 (10.5), not 2 (49.9); 2: only 0;
    # 3: only 1 (0 is 40.5 m away); 4: nobody -> 0
    np.testing.assert_allclose(neighbour_rewards(r, pos, 40.0), [3.0, 50.5, 1.0, 2.0, 0.0])
    # through the method: the frame's positions after the step decide, the rewards are per head
    m = CoPO(91, 10, 2, CoPOConfig(hidden=8), device="cpu")
    f = placed_frame([0.0] * 5)
    f.next_states = pos
    f.rewards = r
    f.global_reward = float(r.mean())
    m.observe(f)
    arr = m.rollout.arrays()
    np.testing.assert_allclose(arr["r_nei"], [3.0, 50.5, 1.0, 2.0, 0.0])
    np.testing.assert_array_equal(arr["r_ind"], r)
    np.testing.assert_allclose(arr["r_glob"], np.full(5, r.mean()))


def test_global_head_uses_gamma_1_and_the_policy_advantage_mixes_by_each_samples_lcf():
    m = CoPO(91, 10, 2, CoPOConfig(hidden=8, gamma=0.9, lam=0.8), device="cpu", seed=0)
    feed_random_frames(m, 12, n_agents=4, seed=3)
    arr = m.rollout.arrays()
    m.rollout.close()
    arr = m.rollout.arrays()
    b = m.prepare_batch()
    bv = np.zeros(len(b), np.float32)
    boot = torch.as_tensor(np.stack(m.rollout.boot_input))
    with torch.no_grad():
        bv[arr["boot_index"]] = m.values["glob"](boot).numpy()
    a_g, _ = gae(arr["r_glob"], b.values["glob"].numpy(), arr["terminated"], arr["next_index"], bv, 1.0, 0.8)
    np.testing.assert_allclose(b.adv["glob"].numpy(), a_g, rtol=1e-5, atol=1e-5)
    a_g09, _ = gae(arr["r_glob"], b.values["glob"].numpy(), arr["terminated"], arr["next_index"], bv, 0.9, 0.8)
    assert not np.allclose(a_g, a_g09)
    phi = b.extras["lcf"] * math.pi / 2
    raw = torch.cos(phi) * b.adv["ind"] + torch.sin(phi) * b.adv["nei"]
    torch.testing.assert_close(b.pol_adv, standardise(raw))
    assert m._raw_adv_mean == pytest.approx(float(raw.mean()), abs=1e-6)


def copy_into(dst: torch.nn.Module, src: torch.nn.Module) -> None:
    """Copy src's weights into dst whose first layer has one more input (the LCF), given weight 0."""
    with torch.no_grad():
        for pd, ps in zip(dst.parameters(), src.parameters(), strict=True):
            if pd.shape != ps.shape:
                pd.zero_()
                pd[:, :ps.shape[1]] = ps
            else:
                pd.copy_(ps)


def test_with_phi_zero_the_policy_gradient_equals_ippos():
    cfg = dict(hidden=16, gamma=0.95, lam=0.9)
    ippo = IPPO(91, 10, 2, IPPOConfig(**cfg), device="cpu", seed=0)
    copo = CoPO(91, 10, 2, CoPOConfig(**cfg), device="cpu", seed=1)
    with torch.no_grad():
        copo.lcf_params[1] = -30.0  # sigma = e^-20: every LCF is 0 (to 1e-8), phi = 0
    copy_into(copo.policy, ippo.policy)
    copy_into(copo.values["ind"], ippo.values["ind"])
    feed_random_frames(ippo, 30, seed=7)
    feed_random_frames(copo, 30, seed=7)
    bi, bc = ippo.prepare_batch(), copo.prepare_batch()
    assert np.abs(bc.extras["lcf"].numpy()).max() < 1e-7
    torch.testing.assert_close(bc.logp_old, bi.logp_old)
    torch.testing.assert_close(bc.adv["ind"], bi.adv["ind"])
    torch.testing.assert_close(bc.pol_adv, bi.pol_adv, atol=1e-6, rtol=1e-5)
    idx = torch.arange(len(bi))
    # move both policies off the behaviour policy the same way so the ratio (and the clip) matter
    with torch.no_grad():
        for p in ippo.policy.parameters():
            p.add_(0.05 * torch.sign(p))
    copy_into(copo.policy, ippo.policy)
    names = [k for k, _ in ippo.policy.named_parameters()]
    gi = dict(zip(names, torch.autograd.grad(ippo.policy_loss(bi, idx)[0], list(ippo.policy.parameters())), strict=True))
    gc = dict(zip(names, torch.autograd.grad(copo.policy_loss(bc, idx)[0], list(copo.policy.parameters())), strict=True))
    for k in names:  # every weight, the first layer without CoPO's extra LCF input column
        torch.testing.assert_close(gc[k][:, :91] if k == "net.0.weight" else gc[k], gi[k], atol=1e-6, rtol=1e-4)
    assert max(float(g.abs().max()) for g in gi.values()) > 1e-3  # a real, non-trivial gradient
    # and with phi = pi/2 (LCF 1) it is the neighbour advantage that drives it: not IPPO's any more
    bc.pol_adv = standardise(copo.coordinated(bc.adv, torch.ones(len(bc))))
    torch.testing.assert_close(bc.pol_adv, standardise(bc.adv["nei"]))
    g1 = torch.autograd.grad(copo.policy_loss(bc, idx)[0], list(copo.policy.parameters()))
    assert not torch.allclose(g1[-2], gc["net.4.weight"], atol=1e-5)


def constructed_batch(m: CoPO, global_sign: float) -> tuple[PPOBatch, torch.Tensor]:
    """64 samples with the same observation; actions mu + sigma z with z in [1.5, 2.5] (both dims).

    A_N is positive on average (the neighbours did well), A_i is zero-mean noise, and the global
    advantage is +-z: with the + sign, making these actions more likely (what the neighbour-weighted
    PPO step does) raises the global objective, i.e. the global advantage favours cooperation.
    """
    n = 64
    g = torch.Generator().manual_seed(0)
    pol_in = torch.full((n, 92), 0.5)
    with torch.no_grad():
        mu, log_std = m.policy(pol_in)
        z = torch.linspace(1.5, 2.5, n)[:, None].expand(n, 2)
        actions = mu + log_std.exp() * z
        logp = m.policy.log_prob(pol_in, actions)
    a_ind = standardise(torch.randn(n, generator=g))
    a_nei = 1.0 + 0.1 * torch.randn(n, generator=g)
    a_glob = global_sign * z[:, 0]
    adv = {"ind": a_ind, "nei": a_nei, "glob": a_glob}
    lcf = torch.zeros(n)
    batch = PPOBatch(pol_in, actions, logp, mu, log_std.clone(), pol_in, {h: torch.zeros(n) for h in adv}, adv,
                     {h: torch.zeros(n) for h in adv}, standardise(m.policy_advantage(adv, {"lcf": lcf})),
                     {"lcf": lcf})
    return batch, standardise(a_glob)


@pytest.mark.parametrize("global_sign, direction", [(1.0, 1.0), (-1.0, -1.0)])
def test_one_meta_step_moves_mu_towards_cooperation_when_the_global_advantage_favours_it(global_sign, direction):
    m = CoPO(91, 10, 2, CoPOConfig(hidden=16), device="cpu", seed=0)
    batch, a_glob = constructed_batch(m, global_sign)
    old = copy.deepcopy(m.policy)
    mu0, sigma0 = m.lcf_mean.item(), m.lcf_std.item()
    stats = m.meta_step(batch, torch.arange(len(batch)), old, a_glob)
    assert np.sign(stats["grad_value"]) == -direction  # <grad of the global loss, grad of mean log pi_old>
    assert np.sign(m.lcf_mean.item() - mu0) == direction
    assert abs(m.lcf_mean.item() - mu0) == pytest.approx(1e-4, rel=0.05)  # one Adam step of lr 1e-4
    assert m.lcf_std.item() != sigma0  # sigma is learned too (reparameterised draws)
    assert all(p.grad is None for p in m.policy.parameters())  # the policy is not touched


def test_update_runs_the_meta_gradient_and_broadcasts_the_new_distribution():
    """After an update, agents already alive keep their LCF; agents new from then on draw from the updated N(mu, sigma)."""
    m = make(lcf_lr=1e-2)
    feed_random_frames(m, 40, n_agents=6)
    alive = [f"old{i}" for i in range(5)]
    before = m.lcfs(alive).copy()
    params0 = m.lcf_params.detach().clone()
    stats = m.update()
    p = m.lcf_params.detach()
    assert not torch.equal(params0, p)
    mu, sigma = math.tanh(float(p[0])), math.exp(float(p[1]))  # mu = tanh(param 0), sigma = exp(param 1), by hand
    assert stats["lcf_mean"] == pytest.approx(mu, abs=1e-6) and stats["lcf_std"] == pytest.approx(sigma, rel=1e-6)
    assert abs(mu - math.tanh(float(params0[0]))) > 0.02  # moved far enough that the check below tells them apart
    np.testing.assert_array_equal(m.lcfs(alive), before)  # kept for life
    d = m.lcfs([f"new{i}" for i in range(3000)])  # new agents draw from the updated distribution
    assert abs(d.mean() - mu) < 0.006 and abs(d.std() - sigma) < 0.006


def test_config_errors():
    with pytest.raises(ValueError, match="initial_lcf_mean"):
        CoPO(91, 10, 2, CoPOConfig(initial_lcf_mean=1.0), device="cpu")
    with pytest.raises(ValueError, match="initial_lcf_std"):
        CoPO(91, 10, 2, CoPOConfig(initial_lcf_std=0.0), device="cpu")
    with pytest.raises(ValueError, match="radius"):
        CoPO(91, 10, 2, CoPOConfig(radius=0.0), device="cpu")


class _RecordingCoPO(CoPO):
    """CoPO that keeps the batch and the pre-update policy its meta-gradient was given (the real update runs)."""

    def after_ppo(self, batch, old_policy):
        self.seen = (batch, copy.deepcopy(old_policy))
        return super().after_ppo(batch, old_policy)


def _hand_log_prob(net: torch.nn.Module, x: torch.Tensor, a: torch.Tensor) -> torch.Tensor:
    mu, log_std = net(x)
    return (-0.5 * ((a - mu) / log_std.exp()) ** 2 - log_std - 0.5 * math.log(2 * math.pi)).sum(-1)


def test_meta_gradient_takes_the_old_policy_term_at_theta_old_after_a_real_ppo_epoch():
    """After the PPO epochs have moved the policy from theta_old to theta, one meta-step's inner product is
    <grad_theta L_clip(theta; A_G), grad_theta_old mean log pi_theta_old(a|o)>, computed here by hand
    (log-densities, the clipped surrogate, standardised A_G). The same product with the second gradient
    taken at the updated theta differs by far more than the tolerance."""
    cfg = CoPOConfig(hidden=16, batch_size=64, minibatch_size=32, num_epochs=8, lr=3e-3, lcf_num_iters=1,
                     lcf_minibatch_size=100_000)
    m = _RecordingCoPO(91, 10, 2, cfg, device="cpu", seed=0)
    feed_random_frames(m, 40, n_agents=6, seed=2)
    theta_old = copy.deepcopy(m.policy)
    stats = m.update()
    batch, old = m.seen
    for p0, p1 in zip(theta_old.parameters(), old.parameters(), strict=True):
        assert torch.equal(p0, p1)  # what the meta-gradient got is the pre-update policy
    moved = max(float((p1 - p0).abs().max()) for p0, p1 in zip(theta_old.parameters(), m.policy.parameters()))
    assert moved > 1e-3  # a real PPO epoch moved it
    x, a = batch.pol_in, batch.actions
    with torch.no_grad():
        logp_old = _hand_log_prob(theta_old, x, a)
    torch.testing.assert_close(batch.logp_old, logp_old)
    g = batch.adv["glob"]
    adv = (g - g.mean()) / (g.std(unbiased=False) + 1e-4)
    ratio = (_hand_log_prob(m.policy, x, a) - logp_old).exp()
    surr = -torch.minimum(ratio * adv, ratio.clamp(1 - cfg.clip, 1 + cfg.clip) * adv).mean()
    g_new = torch.autograd.grad(surr, list(m.policy.parameters()))
    g_old = torch.autograd.grad(_hand_log_prob(theta_old, x, a).mean(), list(theta_old.parameters()))
    g_at_new = torch.autograd.grad(_hand_log_prob(m.policy, x, a).mean(), list(m.policy.parameters()))
    expect = float(sum((u * v).sum() for u, v in zip(g_new, g_old, strict=True)))
    wrong = float(sum((u * v).sum() for u, v in zip(g_new, g_at_new, strict=True)))
    assert stats["grad_value"] == pytest.approx(expect, rel=1e-4, abs=1e-7)
    assert abs(wrong - expect) > 0.05 * abs(expect) + 1e-5  # the check above tells theta_old from theta


def test_config_accepts_its_bounds_and_names_the_field_out_of_range():
    """Open at mu = -1 too; a radius under 1 m, a learning rate of 0 and no meta iterations are allowed;
    each refusal names its field."""
    with pytest.raises(ValueError, match="initial_lcf_mean"):
        CoPOConfig(initial_lcf_mean=-1.0).validate()
    CoPOConfig(radius=0.5, lcf_lr=0.0, lcf_num_iters=0, lcf_minibatch_size=0, initial_lcf_mean=-0.99).validate()
    for field in ("lcf_lr", "lcf_num_iters", "lcf_minibatch_size"):
        with pytest.raises(ValueError) as err:
            CoPOConfig(**{field: -1}).validate()
        assert str(err.value) == f"CoPOConfig.{field} = -1 is out of range"


@pytest.mark.parametrize("n", [1, 2, 4])
def test_policy_advantage_mixes_by_lcf_and_keeps_the_batchs_raw_mean_and_population_std(n):
    """LCF 0 -> A_i, LCF 1 -> A_N (phi = 90 degrees): raw = 0.1, 0.2, 0.3, 0.4 (first n); the meta-gradient's
    normalisation is their mean and population std (0.25 and sqrt(0.0125) for 4, 0.15 and 0.05 for 2), and
    mean = the value, std = 1 for one sample (no spread to divide by)."""
    m = make()
    ind = torch.tensor([0.1, 9.0, 0.3, 9.0])[:n]
    nei = torch.tensor([9.0, 0.2, 9.0, 0.4])[:n]
    lcf = torch.tensor([0.0, 1.0, 0.0, 1.0])[:n]
    raw = m.policy_advantage({"ind": ind, "nei": nei}, {"lcf": lcf})
    vals = [0.1, 0.2, 0.3, 0.4][:n]
    torch.testing.assert_close(raw, torch.tensor(vals), rtol=0, atol=1e-5)
    mean = sum(vals) / n
    std = math.sqrt(sum((v - mean) ** 2 for v in vals) / n) if n > 1 else 1.0
    # (cos 90 degrees is -4e-8 in float32, times the 9.0 of the other head)
    assert m._raw_adv_mean == pytest.approx(mean, abs=1e-5) and m._raw_adv_std == pytest.approx(std, rel=1e-4)


def test_forgetting_an_agent_never_drawn_is_harmless_and_the_update_reports_the_mean_in_degrees():
    """Deterministic acting draws no LCF, so an agent may end without one: forgetting it is a no-op. The
    update's stats: lcf_deg = 90 lcf_mean; with no meta iterations, grad_value 0 and the distribution unmoved."""
    m = make(lcf_num_iters=0)
    m.lcfs(["a"])
    m.forget(["never-drawn", "a"])
    assert m.lcf_map == {}
    feed_random_frames(m, 40, n_agents=6)
    p0 = m.lcf_params.detach().clone()
    stats = m.update()
    assert torch.equal(m.lcf_params.detach(), p0) and stats["grad_value"] == 0.0
    assert stats["lcf_deg"] == pytest.approx(90.0 * stats["lcf_mean"], abs=1e-12)
    moved = make(lcf_lr=1e-2)
    feed_random_frames(moved, 40, n_agents=6)
    s = moved.update()
    assert abs(s["lcf_mean"]) > 1e-3 and s["lcf_deg"] == pytest.approx(90.0 * s["lcf_mean"], rel=1e-9)


def test_the_meta_gradient_draws_only_from_the_methods_own_generator():
    """Two same-seed CoPOs updated after different global torch seeds end with the same (mu, sigma): the
    meta-gradient's minibatch order and its reparameterised LCF draws come from the method's generator."""
    out = []
    for global_seed in (1, 2):
        m = make(lcf_lr=1e-2)
        feed_random_frames(m, 40, n_agents=6)
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(global_seed)
            m.update()
        out.append(m.lcf_params.detach().clone())
    assert torch.equal(out[0], out[1])


class _MetaRecordingCoPO(CoPO):
    """CoPO that keeps what its (single) meta-step started from: the generator's state, (p0, p1), the samples."""

    def meta_step(self, batch, idx, old_policy, adv_glob):
        start = (self.gen.get_state(), self.lcf_params.detach().clone(), idx.clone(), batch)
        out = super().meta_step(batch, idx, old_policy, adv_glob)
        self.rec = (*start, out["grad_value"])
        return out


def test_the_meta_step_gradient_on_mu_and_sigma_is_the_reparameterised_chain_rule_by_hand():
    """One meta-step on the whole rollout: with eps replayed from the generator, LCF = tanh(p0) + exp(p1) eps,
    phi = LCF pi/2, loss = <g_new, g_old> mean((cos phi A_i + sin phi A_N - m) / s) with the batch's raw mean
    and population std m, s; its gradient on (p0, p1), by autograd on this formula, is the one the method's
    Adam step used (left in ``lcf_params.grad``)."""
    cfg = CoPOConfig(hidden=16, batch_size=64, minibatch_size=32, num_epochs=2, lcf_num_iters=1,
                     lcf_minibatch_size=100_000, lcf_lr=1e-2, initial_lcf_std=0.5)
    m = _MetaRecordingCoPO(91, 10, 2, cfg, device="cpu", seed=0)
    feed_random_frames(m, 40, n_agents=6, seed=3)
    m.update()
    state, p_before, idx, batch, grad_value = m.rec
    g = torch.Generator().manual_seed(0)
    g.set_state(state)
    eps = torch.randn(len(idx), generator=g)
    p = p_before.clone().requires_grad_(True)
    lcf = torch.tanh(p[0]) + torch.exp(p[1]) * eps
    phi = lcf * math.pi / 2
    a_i, a_n = batch.adv["ind"][idx], batch.adv["nei"][idx]
    raw = torch.cos(batch.extras["lcf"] * math.pi / 2) * batch.adv["ind"] + \
        torch.sin(batch.extras["lcf"] * math.pi / 2) * batch.adv["nei"]
    mean, std = float(raw.mean()), float(raw.std(unbiased=False))
    loss = grad_value * ((torch.cos(phi) * a_i + torch.sin(phi) * a_n - mean) / std).mean()
    expect, = torch.autograd.grad(loss, p)
    assert std < 0.9 or std > 1.1  # dividing by s, not multiplying, shows
    torch.testing.assert_close(m.lcf_params.grad, expect, rtol=1e-4, atol=1e-9)
