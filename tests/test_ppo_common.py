"""The shared PPO core: GAE, the clipped surrogate and value loss by hand; per-agent rollouts that are
bootstrapped / terminated correctly and never join two agents' trajectories; bad input for all four methods."""
from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from method_harness import ToyRespawnEnv

from baselines.ippo import IPPO, IPPOConfig
from baselines.ppo_common import (GaussianPolicy, ValueNet, clipped_surrogate, gae, gaussian_log_prob,
                                  nearest_neighbours, neighbour_mask, neighbour_mean, normc_init, value_loss)
from coin_sumo.methods.base import JointFrame
from coin_sumo.methods.registry import make_method

torch.set_num_threads(1)
PPO_NAMES = ["ippo", "cppo", "mfpo", "copo"]


def frame(ids: list[str], obs: np.ndarray, rewards: list[float], terminated: list[bool], truncated: list[bool],
          next_obs: np.ndarray, step: int = 0, actions: np.ndarray | None = None) -> JointFrame:
    n = len(ids)
    st = np.zeros((n, 10), np.float32)
    st[:, 0] = np.arange(n) * 100.0  # far apart: no neighbours
    st[:, 2] = 1.0
    return JointFrame(ids=ids, obs=np.asarray(obs, np.float32), states=st,
                      actions=np.zeros((n, 2), np.float32) if actions is None else actions,
                      rewards=np.asarray(rewards, np.float32), global_reward=float(np.mean(rewards)),
                      terminated=np.asarray(terminated, bool), truncated=np.asarray(truncated, bool),
                      next_obs=np.asarray(next_obs, np.float32), next_states=st.copy(), step=step)


def test_gae_function_on_hand_arrays():
    """Two trajectories in one 5-sample stream: a (steps 0-1, truncated) and b (steps 2-4, terminated)."""
    g, lam = 0.9, 0.8
    r = np.array([1.0, 2.0, -1.0, 0.5, 3.0])
    v = np.array([0.3, -0.2, 1.0, 0.4, -0.6])
    vb = 2.5  # V of a's next observation after its truncated step
    adv, ret = gae(r, v, terminated=[0, 0, 0, 0, 1], next_index=[1, -1, 3, 4, -1],
                   boot_values=[0, vb, 0, 0, 0], gamma=g, lam=lam)
    a1 = 2.0 + 0.9 * 2.5 - (-0.2)  # truncated: bootstrap with V(next obs)
    a0 = (1.0 + 0.9 * -0.2 - 0.3) + 0.9 * 0.8 * a1
    a4 = 3.0 - (-0.6)  # terminated: no bootstrap
    a3 = (0.5 + 0.9 * -0.6 - 0.4) + 0.72 * a4
    a2 = (-1.0 + 0.9 * 0.4 - 1.0) + 0.72 * a3
    np.testing.assert_allclose(adv, [a0, a1, a2, a3, a4], rtol=1e-6)
    np.testing.assert_allclose(ret, np.array([a0, a1, a2, a3, a4]) + v, rtol=1e-6)
    # the same numbers with a per-frame sweep (one sample per frame here)
    adv2, _ = gae(r, v, [0, 0, 0, 0, 1], [1, -1, 3, 4, -1], [0, vb, 0, 0, 0], g, lam, frame_starts=np.arange(5))
    np.testing.assert_array_equal(adv, adv2)
    assert adv.dtype == np.float32 and ret.dtype == np.float32
    # a terminated last step ignores whatever bootstrap value it is given; a one-sample rollout
    adv3, _ = gae(r, v, [0, 0, 0, 0, 1], [1, -1, 3, 4, -1], [0, vb, 0, 0, 99.0], g, lam)
    np.testing.assert_array_equal(adv, adv3)
    one, ret1 = gae([1.0], [0.5], [False], [-1], [2.0], 0.9, 0.8)
    np.testing.assert_allclose([one[0], ret1[0]], [1.0 + 0.9 * 2.0 - 0.5, 1.0 + 0.9 * 2.0], rtol=1e-6)


def test_gae_through_the_rollout_matches_a_hand_computation():
    """5 env steps: a lives steps 0-1 (truncated), b steps 2-4 (terminated), c steps 3-4 (alive at the cut-off).

    The advantages the method computes from its own value net equal the hand formula, with a's and
    c's last steps bootstrapped from V of their next observation and b's last step from 0.
    """
    m = IPPO(91, 10, 2, IPPOConfig(hidden=8, gamma=0.9, lam=0.8, batch_size=100), device="cpu", seed=0)
    rng = np.random.default_rng(0)
    o = {k: rng.uniform(0, 1, (6, 91)).astype(np.float32) for k in "abc"}  # o[k][t] = k's obs at its step t
    r = {"a": [1.0, 2.0], "b": [-1.0, 0.5, 3.0], "c": [0.25, -0.75]}
    m.observe(frame(["a"], o["a"][:1], [1.0], [False], [False], o["a"][1:2], 0))
    m.observe(frame(["a"], o["a"][1:2], [2.0], [False], [True], o["a"][2:3], 1))
    m.observe(frame(["b"], o["b"][:1], [-1.0], [False], [False], o["b"][1:2], 2))
    m.observe(frame(["c", "b"], np.stack([o["c"][0], o["b"][1]]), [0.25, 0.5], [False, False], [False, False],
                    np.stack([o["c"][1], o["b"][2]]), 3))
    m.observe(frame(["b", "c"], np.stack([o["b"][2], o["c"][1]]), [3.0, -0.75], [True, False], [False, False],
                    np.stack([o["b"][3], o["c"][2]]), 4))
    batch = m.prepare_batch()
    with torch.no_grad():
        V = {k: m.values["ind"](torch.as_tensor(o[k])).numpy().astype(np.float64) for k in "abc"}
    g, gl = 0.9, 0.72
    a1 = r["a"][1] + g * V["a"][2] - V["a"][1]
    a0 = r["a"][0] + g * V["a"][1] - V["a"][0] + gl * a1
    b2 = r["b"][2] - V["b"][2]
    b1 = r["b"][1] + g * V["b"][2] - V["b"][1] + gl * b2
    b0 = r["b"][0] + g * V["b"][1] - V["b"][0] + gl * b1
    c1 = r["c"][1] + g * V["c"][2] - V["c"][1]
    c0 = r["c"][0] + g * V["c"][1] - V["c"][0] + gl * c1
    # sample order = frame order: a0, a1, b0, c0, b1, b2, c1
    np.testing.assert_allclose(batch.adv["ind"].numpy(), [a0, a1, b0, c0, b1, b2, c1], rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(batch.returns["ind"].numpy(),
                               np.array([a0, a1, b0, c0, b1, b2, c1]) + np.r_[V["a"][:2], V["b"][0], V["c"][0],
                                                                               V["b"][1:3], V["c"][1]], rtol=1e-5, atol=1e-5)
    # and the policy trains on them standardised over the batch
    raw = batch.adv["ind"]
    torch.testing.assert_close(batch.pol_adv, (raw - raw.mean()) / (raw.std(unbiased=False) + 1e-4))


def test_clipped_surrogate_on_constructed_ratios():
    ratio = torch.tensor([0.5, 0.9, 1.0, 1.2, 1.5, 0.5, 1.5, 0.8, 1.2, 0.5], requires_grad=True)
    adv = torch.tensor([1.0, 1.0, -1.0, 1.0, 1.0, -1.0, -1.0, -2.0, 2.0, 4.0])
    loss = clipped_surrogate(ratio, adv, 0.3)
    # min(r A, clip(r, 0.7, 1.3) A) per sample, by hand (|A| != 1 in the last three: r A, not r / A)
    per = [0.5, 0.9, -1.0, 1.2, 1.3, -0.7, -1.5, -1.6, 2.4, 2.0]
    assert loss.item() == pytest.approx(-np.mean(per), abs=1e-6)
    loss.backward()
    # the clipped branch is the minimum for (1.5, A > 0) and (0.5, A < 0): no gradient there; 0.8 is inside the clip
    expected = -adv / 10
    expected[[4, 5]] = 0.0
    torch.testing.assert_close(ratio.grad, expected)


def test_value_loss_is_rllibs_clipped_max():
    v = torch.tensor([5.0, 0.0, 20.0])
    v_old = torch.tensor([0.0, 0.0, 0.0])
    target = torch.tensor([6.0, 1.0, 30.0])
    # sample 3: v moved 20 from v_old, clipped to 10 -> (10 - 30)^2 = 400 > (20 - 30)^2 = 100
    assert value_loss(v, v_old, target, 10.0).item() == pytest.approx((1 + 1 + 400) / 3)
    assert value_loss(v, v_old, target, 0.0).item() == pytest.approx((1 + 1 + 100) / 3)
    # a clip below 1, around old values that are not 0, moves of either sign: v - v_old = +1 (clipped to +0.5, further
    # from the target 3: (1.5 - 3)^2), -4 (clipped to -0.5: (0.5 + 4)^2) and +0.2 (inside the clip: (1.2 - 0)^2)
    v, v_old, target = torch.tensor([2.0, -3.0, 1.2]), torch.tensor([1.0, 1.0, 1.0]), torch.tensor([3.0, -4.0, 0.0])
    assert value_loss(v, v_old, target, 0.5).item() == pytest.approx((2.25 + 20.25 + 1.44) / 3)


def test_neighbour_helpers_use_strict_radius_and_nearest_first():
    pos = np.array([[0, 0], [5, 0], [0, 15], [-39.9, 0], [40, 0]], np.float32)
    mask = neighbour_mask(pos, 40.0)
    assert mask[0].tolist() == [False, True, True, True, False]  # 40 m exactly is outside, self never in
    idx, valid = nearest_neighbours(pos, 40.0, 4)
    assert idx[0][valid[0]].tolist() == [1, 2, 3]
    assert valid[0].tolist() == [True, True, True, False]


def test_no_trajectory_is_joined_to_another_agents_across_respawns(tmp_path):
    """ToyRespawnEnv: agents end (terminated or truncated) and new ids spawn every step, in shuffled order.

    Every link of the rollout joins a sample to the SAME agent's next step (same id, own step + 1);
    no sample after a termination or truncation has a successor; reused id strings start fresh.
    """
    from coin_sumo.train import train

    m = IPPO(91, 10, 2, IPPOConfig(hidden=8, batch_size=10**6), device="cpu", seed=0)
    train(m, "toy", 40, seed=0, out_dir=tmp_path, env_fn=lambda: ToyRespawnEnv(horizon=30), checkpoint_every=10**9)
    ro = m.rollout
    arr = ro.arrays()
    ids, nxt, obs = ro.ids, arr["next_index"], arr["pol_in"]
    assert len(set(ids)) > 20 and (nxt >= 0).sum() > 30
    for k in range(ro.n):
        j = nxt[k]
        if j >= 0:
            assert ids[j] == ids[k] and j > k
            assert obs[j, 0] == obs[k, 0]  # identity encoded in the obs
            assert obs[j, 1] == pytest.approx(obs[k, 1] + 1e-3)  # the agent's own next step
    ended = arr["terminated"] | np.isin(np.arange(ro.n), arr["boot_index"])
    assert (nxt[ended] == -1).all()
    # every trajectory is one agent's whole life from its step 0: a life is never split or joined,
    # including the ids the second episode reuses (toy_0, toy_1, ...)
    heads = set(range(ro.n)) - set(nxt[nxt >= 0].tolist())
    assert all(obs[h, 1] == 0 for h in heads)
    assert len(heads) == int((obs[:, 1] == 0).sum())
    assert len(ids) > len(set(ids))  # the run did cross into a second episode with reused ids

    # a reused id string after the agent ended is a new trajectory; an unrelated agent's rewards
    # never change another's advantages
    def run(reward_of_b: float) -> np.ndarray:
        mm = IPPO(91, 10, 2, IPPOConfig(hidden=8, batch_size=100), device="cpu", seed=0)
        z = np.zeros((1, 91), np.float32)
        mm.observe(frame(["a"], z, [1.0], [True], [False], z))
        z2 = np.full((2, 91), 0.5, np.float32)
        mm.observe(frame(["a", "b"], z2, [1.0, reward_of_b], [False, False], [False, True], z2))
        assert mm.rollout.next_index == [-1, -1, -1]
        return mm.prepare_batch().adv["ind"].numpy()

    a1, a2 = run(0.0), run(100.0)
    np.testing.assert_array_equal(a1[:2], a2[:2])
    assert a1[2] != a2[2]


def test_cut_off_at_update_and_episode_end_bootstraps_and_restarts():
    m = IPPO(91, 10, 2, IPPOConfig(hidden=8, batch_size=2, minibatch_size=4, num_epochs=1), device="cpu", seed=0)
    z = np.zeros((1, 91), np.float32)
    m.observe(frame(["a"], z, [1.0], [False], [False], z + 0.1))
    assert not m.update_due(1)
    m.observe(frame(["a"], z + 0.1, [1.0], [False], [False], z + 0.2))
    assert m.update_due(2)
    m.update()
    assert m.rollout.n == 0 and not m.rollout.open  # alive agents start a fresh segment
    m.observe(frame(["a"], z + 0.2, [1.0], [False], [False], z + 0.3))
    assert m.rollout.next_index == [-1]
    m.end_episode()
    assert m.rollout.boot_index == [0] and not m.rollout.open


@pytest.mark.parametrize("name", PPO_NAMES)
def test_lr_anneal_decays_linearly_to_zero_and_resumes_from_a_checkpoint(name):
    """lr_anneal_updates = N: update k (0-based) runs at lr (1 - k / N), so update N and later change nothing;
    0 (the default, CoPO's) keeps lr; the schedule counts the checkpointed updates, so a restored copy goes on."""
    def run(anneal: int, n_updates: int, m=None):
        m = m or make_method(name, device="cpu", seed=0, hidden=8, batch_size=2, minibatch_size=4, num_epochs=1,
                             lr=1e-2, lr_anneal_updates=anneal)
        lrs = []
        rng = np.random.default_rng(0)
        for _ in range(n_updates):
            for t in range(2):
                obs = rng.uniform(0, 1, (3, 91)).astype(np.float32)
                m.act(obs, ["a", "b", "c"])
                m.observe(frame(["a", "b", "c"], obs, [1.0, 0.0, 2.0], [False] * 3, [False] * 3, obs + 0.01, step=t))
            m.update()
            lrs.append(m.opt.param_groups[0]["lr"])
        return m, lrs

    _, const = run(0, 3)
    assert const == [1e-2] * 3
    m, lrs = run(4, 6)
    np.testing.assert_allclose(lrs, [1e-2, 0.75e-2, 0.5e-2, 0.25e-2, 0.0, 0.0])
    before = [p.detach().clone() for p in m.policy.parameters()]
    run(4, 1, m)  # past the schedule: lr 0, the policy does not move
    assert all(torch.equal(a, b) for a, b in zip(before, m.policy.parameters(), strict=True))
    m2, _ = run(4, 2)
    m3 = make_method(name, device="cpu", seed=1, hidden=8, batch_size=2, minibatch_size=4, num_epochs=1, lr=1e-2,
                     lr_anneal_updates=4)
    m3.load_state_dict(m2.state_dict())
    _, resumed = run(4, 1, m3)
    assert resumed == [0.5e-2]


def test_actions_are_clipped_but_log_probs_use_the_sampled_actions():
    m = IPPO(91, 10, 2, IPPOConfig(hidden=8, init_log_std=1.0), device="cpu", seed=0)
    obs = np.full((50, 91), 0.5, np.float32)
    ids = [f"a{i}" for i in range(50)]
    act = m.act(obs, ids)
    assert act.min() >= -1 and act.max() <= 1 and (np.abs(act) == 1).any()
    raw = np.stack([m._raw_actions[a] for a in ids])
    assert (np.abs(raw) > 1).any()
    n = len(ids)
    m.observe(JointFrame(ids=ids, obs=obs, states=np.zeros((n, 10), np.float32), actions=act,
                         rewards=np.zeros(n, np.float32), global_reward=0.0, terminated=np.ones(n, bool),
                         truncated=np.zeros(n, bool), next_obs=obs, next_states=np.zeros((n, 10), np.float32)))
    np.testing.assert_array_equal(m.rollout.arrays()["actions"], raw)
    det = m.act(obs, ids, deterministic=True)
    np.testing.assert_array_equal(det, m.act(obs, ids, deterministic=True))


@pytest.mark.parametrize("name", PPO_NAMES)
def test_bad_input_gives_clear_errors(name):
    m = make_method(name, device="cpu", hidden=8)
    with pytest.raises(ValueError, match=r"obs must have shape \[N, 91\]"):
        m.act(np.zeros((3, 90), np.float32), ["a", "b", "c"])
    with pytest.raises(ValueError, match="3 rows for 2 agent ids"):
        m.act(np.zeros((3, 91), np.float32), ["a", "b"])
    with pytest.raises(ValueError, match="NaN or infinite"):
        m.act(np.full((1, 91), np.nan, np.float32), ["a"])
    z = np.zeros((2, 91), np.float32)
    bad = frame(["a", "b"], z, [0.0, 0.0], [False, False], [False, False], z)
    bad.next_obs = np.zeros((2, 80), np.float32)
    with pytest.raises(ValueError, match="frame.next_obs must have shape"):
        m.observe(bad)
    bad = frame(["a", "b"], z, [0.0, np.inf], [False, False], [False, False], z)
    with pytest.raises(ValueError, match="NaN or infinite"):
        m.observe(bad)
    with pytest.raises(ValueError, match="minibatch_size"):
        make_method(name, device="cpu", minibatch_size=0)
    with pytest.raises(ValueError, match="gamma"):
        make_method(name, device="cpu", gamma=1.5)
    assert m.update() == {"n_updates": 0.0}  # nothing observed: a no-op, not a crash


# ---- settings the per-method test files share ---------------------------------------------------
#: small-but-real budgets for the smoke checks (updates happen within 200 env steps)
FAST_PPO = dict(hidden=64, batch_size=64, minibatch_size=256, num_epochs=2)
#: (the "straight" learning settings are the package's preset, coin_sumo/methods/presets.py, used by test_learning.py)



# ---- the policy's form and the init: CoPO's RLlib model ------------------------------------------
def manual_forward(layers: list[torch.nn.Linear], x: torch.Tensor) -> torch.Tensor:
    """Linear-tanh-Linear-tanh-Linear by hand, from the layers' weights."""
    (w1, b1), (w2, b2), (w3, b3) = ((layer.weight, layer.bias) for layer in layers)
    return torch.tanh(torch.tanh(x @ w1.T + b1) @ w2.T + b2) @ w3.T + b3


@pytest.mark.parametrize("name", PPO_NAMES)
def test_log_std_is_the_second_half_of_the_policy_output_by_default(name):
    """CoPO's RLlib model (free_log_std=False): the output layer has 2 x act_dim units, the first half the mean
    and the second the log std (RLlib's DiagGaussian split), so the log std depends on the observation;
    ``log_std="parameter"`` keeps one state-independent log std."""
    m = make_method(name, device="cpu", seed=0, hidden=16, init_log_std=-0.5)
    layers = [x for x in m.policy.net if isinstance(x, torch.nn.Linear)]
    assert layers[-1].out_features == 2 * m.act_dim and not any(n == "log_std" for n, _ in m.policy.named_parameters())
    with torch.no_grad():  # a trained-looking output layer, so the log std visibly varies
        layers[-1].weight.normal_(0.0, 0.5, generator=torch.Generator().manual_seed(1))
        x = torch.rand(6, m.policy_in_dim, generator=torch.Generator().manual_seed(2))
        mu, log_std = m.policy(x)
        out = manual_forward(layers, x)
    torch.testing.assert_close(mu, out[:, :2])
    torch.testing.assert_close(log_std, out[:, 2:])
    assert log_std.std(0).min() > 0.05  # differs between observations
    assert torch.equal(make_method(name, device="cpu", seed=0, hidden=16, init_log_std=-0.5).policy.net[-1].bias,
                       torch.tensor([0.0, 0.0, -0.5, -0.5]))  # the log-std bias starts at init_log_std
    p = make_method(name, device="cpu", seed=0, hidden=16, init_log_std=-0.5, log_std="parameter")
    assert p.policy.net[-1].out_features == p.act_dim
    with torch.no_grad():
        mu_p, log_std_p = p.policy(x)
    assert torch.equal(log_std_p, torch.full((6, 2), -0.5))
    torch.testing.assert_close(mu_p, manual_forward([x for x in p.policy.net if isinstance(x, torch.nn.Linear)], x))


@pytest.mark.parametrize("name", PPO_NAMES)
def test_init_is_rllibs_normc_and_orthogonal_stays_an_option(name):
    """normc (RLlib's normc_initializer): every unit's incoming weights have norm 1 in the hidden layers, 0.01 in
    the policy's output layer, 0.01 in the value output of CoPO's TF models (IPPO, CoPO) and 1.0 in its torch
    CCPPO model (CPPO, MFPO); biases 0. "orthogonal" (CleanRL): hidden W W^T = 2 I."""
    m = make_method(name, device="cpu", seed=0, hidden=16)
    v_out = 1.0 if name in ("cppo", "mfpo") else 0.01
    nets = [(m.policy.net, 0.01)] + [(v.net, v_out) for v in m.values.values()]
    for net, out_std in nets:
        lin = [x for x in net if isinstance(x, torch.nn.Linear)]
        for layer, std in zip(lin, (1.0, 1.0, out_std), strict=True):
            torch.testing.assert_close(layer.weight.norm(dim=1), torch.full((layer.out_features,), std))
            assert not layer.bias.any()
    o = make_method(name, device="cpu", seed=0, hidden=16, init="orthogonal")
    w = o.policy.net[2].weight.detach()
    torch.testing.assert_close(w @ w.T, 2.0 * torch.eye(16), atol=1e-5, rtol=0)
    wm = m.policy.net[2].weight.detach()
    assert (wm @ wm.T - torch.eye(16)).abs().max() > 0.1  # normc's rows are not orthogonal


def test_a_checkpoint_from_before_the_log_std_choice_loads_in_its_own_form():
    """A checkpoint whose config has no ``log_std`` (the state-independent form, its MLP named ``mean``) rebuilds
    the policy in that form, so it acts as it did when it was written."""
    old = make_method("ippo", device="cpu", seed=3, hidden=16, log_std="parameter", init="orthogonal")
    with torch.no_grad():
        old.policy.log_std.fill_(-0.7)
    state = old.state_dict()
    state["policy"] = {k.replace("net.", "mean.", 1): v for k, v in state["policy"].items()}
    state["config"] = {k: v for k, v in state["config"].items() if k not in ("log_std", "init")}
    new = make_method("ippo", device="cpu", seed=0, hidden=16)  # the default: network log std
    new.load_state_dict(state)
    assert new.config.log_std == "parameter" and float(new.policy.log_std[0].detach()) == pytest.approx(-0.7)
    assert new.config.init == "orthogonal"  # what that form was built with; the config stays valid
    new.config.validate()
    obs = np.random.default_rng(0).uniform(0, 1, (5, 91)).astype(np.float32)
    ids = [f"a{i}" for i in range(5)]
    np.testing.assert_array_equal(new.act(obs, ids, deterministic=True), old.act(obs, ids, deterministic=True))
    new.observe(frame(ids, obs, [1.0] * 5, [True] * 5, [False] * 5, obs, actions=new.act(obs, ids)))
    assert new.update()["n_updates"] == 1.0  # the rebuilt optimiser steps the rebuilt policy
    with pytest.raises(ValueError, match="log_std"):
        make_method("ippo", device="cpu", log_std="free")
    with pytest.raises(ValueError, match="init"):
        make_method("ippo", device="cpu", init="xavier")


# ---- the pieces, by hand: the log density, the neighbour helpers ---------------------------------
def test_gaussian_log_prob_is_the_normal_density_summed_over_action_dims():
    mu = torch.tensor([[0.0, 1.0], [-0.5, 0.2]])
    log_std = torch.tensor([[0.0, -1.0], [0.5, 0.3]])
    a = torch.tensor([[0.3, 0.4], [1.5, -2.0]])
    want = torch.distributions.Normal(mu, log_std.exp()).log_prob(a).sum(-1)
    torch.testing.assert_close(gaussian_log_prob(mu, log_std, a), want)
    # any leading shape: one action alone, and [2, 1, 2]
    torch.testing.assert_close(gaussian_log_prob(mu[1], log_std[1], a[1]), want[1])
    torch.testing.assert_close(gaussian_log_prob(mu[:, None], log_std[:, None], a[:, None]), want[:, None])
    # N(0, 1) at 0: -log(2 pi) / 2 per dim
    z = torch.zeros(1, 2)
    assert gaussian_log_prob(z, z, z).item() == pytest.approx(-math.log(2 * math.pi))


def test_neighbour_mean_divides_each_row_by_its_own_neighbour_count():
    """Row 0 has neighbours 1 and 2, row 1 has 0, row 2 none: (2 + 4) / 2, 1, and 0; float32 out."""
    mask = np.array([[False, True, True], [True, False, False], [False, False, False]])
    out = neighbour_mean(np.array([1.0, 2.0, 4.0], np.float32), mask)
    assert out.dtype == np.float32 and out.shape == (3, 1)
    np.testing.assert_array_equal(out[:, 0], [3.0, 1.0, 0.0])
    np.testing.assert_array_equal(neighbour_mean(np.array([[1.0, 10.0], [2.0, 20.0], [4.0, 40.0]]), mask),
                                  [[3.0, 30.0], [1.0, 10.0], [0.0, 0.0]])


#: a pair whose squared distance is inside 40 m in float64 (1599.99992) and rounds to 1600 (outside) in float32
NEAR_EDGE = np.array([[0.0, 0.0], [39.999996185302734, 0.015]], np.float32)


def test_neighbour_distances_are_float64_on_x_y_alone():
    assert neighbour_mask(NEAR_EDGE, 40.0)[0, 1]
    idx, valid = nearest_neighbours(NEAR_EDGE, 40.0, 1)
    assert idx[0, 0] == 1 and valid[0, 0]
    # a third column (a heading, a speed) is not a coordinate
    pos = np.array([[0.0, 0.0, 0.0], [3.0, 0.0, 50.0], [0.0, 4.0, 0.0]], np.float32)
    idx, valid = nearest_neighbours(pos, 40.0, 2)
    assert idx[0].tolist() == [1, 2] and valid.all()


def test_nearest_neighbours_fills_every_slot_it_can_and_breaks_ties_by_index():
    """k = 1 keeps the nearest; with every other agent inside, k >= N - 1 fills N - 1 slots; equal distances keep
    the agents' order (8 agents on a circle of 5 m around agent 0, so every one is 5 m from it)."""
    pos = np.array([[0.0, 0.0], [10.0, 0.0], [3.0, 0.0]], np.float32)
    idx, valid = nearest_neighbours(pos, 40.0, 1)
    assert idx[:, 0].tolist() == [2, 2, 0] and valid.all()
    idx, valid = nearest_neighbours(pos, 40.0, 3)
    assert idx.tolist() == [[2, 1, 0], [2, 0, 0], [0, 1, 0]]
    assert valid.tolist() == [[True, True, False]] * 3
    ring = np.array([[0, 0], [5, 0], [0, 5], [-5, 0], [0, -5], [3, 4], [4, 3], [-3, 4], [4, -3]], np.float64)
    idx, valid = nearest_neighbours(ring, 40.0, 8)
    assert idx[0].tolist() == [1, 2, 3, 4, 5, 6, 7, 8] and valid[0].all()
    assert nearest_neighbours(np.zeros((0, 2)), 40.0, 2)[0].shape == (0, 2)


# ---- one update by hand: a tiny IPPO (3 inputs, 3 hidden units) on a constructed 5-sample rollout ----------------
TINY_OBS = torch.tensor([[0.1, 0.2, 0.3], [0.5, -0.4, 0.2], [0.3, 0.3, -0.1], [-0.2, 0.6, 0.4], [0.7, 0.1, 0.0]])
TINY_ACT = torch.tensor([[0.5, -0.3], [-0.8, 0.9], [0.2, 0.1], [0.95, -0.6], [-0.1, -0.7]])
TINY = dict(hidden=3, gamma=0.9, lam=0.8, batch_size=100, num_epochs=1, minibatch_size=3, lr=0.01, clip=0.01,
            kl_coeff=0.7, vf_coeff=0.6, entropy_coeff=0.3, vf_clip=0.005)


def tiny_frame(ids: list[str], rows: list[int], rewards: list[float], term: list[bool],
               trunc: list[bool]) -> JointFrame:
    n = len(ids)
    st = np.zeros((n, 10), np.float32)
    st[:, 0] = np.arange(n) * 100.0
    o = TINY_OBS[rows].numpy()
    return JointFrame(ids=ids, obs=o, states=st, actions=TINY_ACT[rows].numpy(),
                      rewards=np.asarray(rewards, np.float32), global_reward=0.0, terminated=np.asarray(term),
                      truncated=np.asarray(trunc), next_obs=o + 0.05, next_states=st.copy())


def tiny_ippo(**kw) -> IPPO:
    """V = 0 at the start (its output weights zeroed), so the advantages are the rewards' GAE; a policy output layer
    of visible weights, so the mean and the log std differ between samples. Agent a lives 3 steps and terminates,
    b 2 steps and is truncated (bootstrap V = 0): samples a0, b0, a1, b1, a2 in frame order."""
    m = IPPO(3, 10, 2, IPPOConfig(**{**TINY, **kw}), device="cpu", seed=0)
    with torch.no_grad():
        m.values["ind"].net[-1].weight.zero_()
        m.policy.net[-1].weight.normal_(0.0, 0.5, generator=torch.Generator().manual_seed(3))
    m.observe(tiny_frame(["a", "b"], [0, 1], [1.0, -1.0], [False, False], [False, False]))
    m.observe(tiny_frame(["a", "b"], [2, 3], [2.0, 0.5], [False, False], [False, True]))
    m.observe(tiny_frame(["a"], [4], [3.0], [True], [False]))
    return m


def tiny_advantages() -> torch.Tensor:
    gl = 0.9 * 0.8
    a2, b1 = 3.0, 0.5  # the last steps: terminated (no bootstrap) and truncated with V = 0
    a1 = 2.0 + gl * a2
    return torch.tensor([1.0 + gl * a1, -1.0 + gl * b1, a1, b1, a2])


def mlp(ps: list[torch.Tensor], x: torch.Tensor) -> torch.Tensor:
    w1, b1, w2, b2, w3, b3 = ps
    return torch.tanh(torch.tanh(x @ w1.T + b1) @ w2.T + b2) @ w3.T + b3


def normal_logp(mu: torch.Tensor, log_std: torch.Tensor, a: torch.Tensor) -> torch.Tensor:
    return torch.distributions.Normal(mu, log_std.exp()).log_prob(a).sum(-1)


def ppo_loss_by_hand(cfg, pol: list[torch.Tensor], val: list[torch.Tensor], old: list[torch.Tensor], idx: torch.Tensor,
                     kl_coeff: float) -> tuple[torch.Tensor, list[float]]:
    """surrogate + kl_coeff KL + vf_coeff value loss - entropy_coeff entropy on the samples idx, from the formulas."""
    adv = tiny_advantages()
    pol_adv = (adv - adv.mean()) / (((adv - adv.mean()) ** 2).mean().sqrt() + 1e-4)
    with torch.no_grad():
        out0 = mlp(old, TINY_OBS[idx])
    mu0, ls0 = out0[:, :2], out0[:, 2:]
    out = mlp(pol, TINY_OBS[idx])
    mu, ls = out[:, :2], out[:, 2:]
    r = (normal_logp(mu, ls, TINY_ACT[idx]) - normal_logp(mu0, ls0, TINY_ACT[idx])).exp()
    a = pol_adv[idx]
    surr = -torch.minimum(r * a, r.clamp(1 - cfg.clip, 1 + cfg.clip) * a).mean()
    kl = torch.distributions.kl_divergence(torch.distributions.Normal(mu0, ls0.exp()),
                                           torch.distributions.Normal(mu, ls.exp())).sum(-1).mean()
    ent = torch.distributions.Normal(mu, ls.exp()).entropy().sum(-1).mean()
    v = mlp(val, TINY_OBS[idx]).squeeze(-1)  # V_old = 0 and the targets are the advantages
    vl = torch.maximum((v - adv[idx]) ** 2, (v.clamp(-cfg.vf_clip, cfg.vf_clip) - adv[idx]) ** 2).mean()
    loss = surr + kl_coeff * kl + cfg.vf_coeff * vl - cfg.entropy_coeff * ent
    return loss, [float(x.detach()) for x in (surr, vl, kl, ent)]


def hand_grad(cfg, pol, val, old, idx, kl_coeff):
    pol = [p.clone().requires_grad_(True) for p in pol]
    val = [p.clone().requires_grad_(True) for p in val]
    loss, parts = ppo_loss_by_hand(cfg, pol, val, old, idx, kl_coeff)
    return list(torch.autograd.grad(loss, pol + val)), parts


def test_an_update_is_two_adam_steps_on_the_ppo_loss_by_hand():
    """5 samples, minibatches of 3 then 2 (the order replayed from the method's generator). Step 1 at the start
    (ratio 1, no KL); Adam's first step moves each parameter by lr g / (|g| + 1e-8); step 2's gradient, by autograd on
    the loss written from torch.distributions (clipped ratio, KL, entropy, clipped value loss, each with its weight),
    is the one the method leaves in .grad; the stats are the two steps' means; the KL 0.0011 < target / 2 halves the
    coefficient."""
    m = tiny_ippo()
    cfg = m.config
    pol0 = [p.detach().clone() for p in m.policy.net.parameters()]
    val0 = [p.detach().clone() for p in m.values["ind"].net.parameters()]
    g = torch.Generator()
    g.set_state(m.gen.get_state())
    perm = torch.randperm(5, generator=g)
    assert sorted(perm[:3].tolist()) == [0, 2, 4]
    g0, parts0 = hand_grad(cfg, pol0, val0, pol0, perm[:3], 0.7)
    p1 = [p - cfg.lr * gr / (gr.abs() + 1e-8) for p, gr in zip(pol0 + val0, g0, strict=True)]
    g1, parts1 = hand_grad(cfg, p1[:6], p1[6:], pol0, perm[3:], 0.7)
    torch.manual_seed(0)  # torch's global stream would split the samples otherwise: {0, 1, 4} first, not {0, 2, 4}
    stats = m.update()
    got = [p.grad for p in list(m.policy.net.parameters()) + list(m.values["ind"].net.parameters())]
    for a, b in zip(got, g1, strict=True):
        torch.testing.assert_close(a, b, rtol=1e-4, atol=1e-6)
    assert m.sgd_steps == 2 and m.n_updates == 1
    names = ("policy_loss", "critic_loss", "kl", "entropy")
    want = {k: (x + y) / 2 for k, x, y in zip(names, parts0, parts1, strict=True)}
    assert parts0[2] == 0.0 and parts1[2] > 0  # the second step's KL is the first's move
    assert set(stats) == {*names, "actor_loss", "kl_coeff", "samples", "n_updates"}
    for k, v in want.items():
        assert stats[k] == pytest.approx(v, rel=1e-4, abs=1e-7), k
    assert stats["actor_loss"] == stats["policy_loss"]
    assert (stats["kl_coeff"], stats["samples"], stats["n_updates"]) == (0.35, 5.0, 1.0) and m.kl_coeff == 0.35
    # the clips were active in step 2: the ratio of one sample left [0.99, 1.01], one value left +-0.005
    with torch.no_grad():
        out, out0 = mlp(p1[:6], TINY_OBS[perm[3:]]), mlp(pol0, TINY_OBS[perm[3:]])
        a2 = TINY_ACT[perm[3:]]
        r = (normal_logp(out[:, :2], out[:, 2:], a2) - normal_logp(out0[:, :2], out0[:, 2:], a2)).exp()
        v = mlp(p1[6:], TINY_OBS[perm[3:]])
    assert ((r - 1).abs() > 0.01).any() and (v.abs() > 0.005).any()


def test_the_kl_coefficient_grows_above_twice_the_target_and_shrinks_below_half_of_it():
    """RLlib's rule on the update's mean KL K (the same in every copy: kl_target does not enter the loss):
    x 1.5 when K > 2 target, x 0.5 when K < target / 2, kept in between and at either edge exactly."""
    k = tiny_ippo().update()["kl"]
    assert k > 0
    for target, coeff in ((k / 2, 0.7), (np.nextafter(k / 2, 0.0), 1.05), (2 * k, 0.7),
                          (np.nextafter(2 * k, np.inf), 0.35), (k, 0.7)):
        m = tiny_ippo(kl_target=float(target))
        stats = m.update()
        assert stats["kl"] == k and m.kl_coeff == pytest.approx(coeff, rel=1e-12) and stats["kl_coeff"] == m.kl_coeff


def test_max_grad_norm_scales_the_whole_gradient_to_its_norm():
    """One minibatch of all 5 samples: the gradient left in .grad is the hand gradient at the start, scaled to a
    global norm of 0.05 (above the norm: unchanged; 0: no clipping)."""
    cfg = tiny_ippo().config
    m0 = tiny_ippo()
    pol0 = [p.detach().clone() for p in m0.policy.net.parameters()]
    val0 = [p.detach().clone() for p in m0.values["ind"].net.parameters()]
    g, _ = hand_grad(cfg, pol0, val0, pol0, torch.arange(5), 0.7)
    norm = float(torch.cat([x.flatten() for x in g]).norm())
    assert norm > 0.5
    for c, scale in ((0.05, 0.05 / norm), (10.0, 1.0), (0.0, 1.0)):
        m = tiny_ippo(minibatch_size=5, max_grad_norm=c)
        m.update()
        got = [p.grad for p in list(m.policy.net.parameters()) + list(m.values["ind"].net.parameters())]
        for a, b in zip(got, g, strict=True):
            torch.testing.assert_close(a, b * scale, rtol=1e-4, atol=1e-7)


# ---- acting ------------------------------------------------------------------------------------------------------
def test_act_is_the_clipped_mean_or_a_draw_from_the_methods_own_generator():
    """Means of either sign beyond 1 and inside: deterministic = clip(mu, -1, 1); a draw = clip(mu + exp(-0.5) eps)
    with eps replayed from a generator seeded seed + 1, whatever the global torch seed; float32; no agents: [0, 2]."""
    m = IPPO(3, 10, 2, IPPOConfig(hidden=3, log_std="parameter", init_log_std=-0.5), device="cpu", seed=4)
    with torch.no_grad():
        m.policy.net[-1].weight.normal_(0.0, 4.0, generator=torch.Generator().manual_seed(5))
    obs = torch.rand(40, 3, generator=torch.Generator().manual_seed(6)) * 2 - 1
    ids = [f"a{i}" for i in range(40)]
    with torch.no_grad():
        mu = mlp([p.detach() for p in m.policy.net.parameters()], obs)
    assert (mu > 1).any() and (mu < -1).any() and (mu.abs() < 1).any()
    det = m.act(obs.numpy(), ids, deterministic=True)
    assert det.dtype == np.float32 and not m._raw_actions
    np.testing.assert_allclose(det, mu.clamp(-1, 1).numpy(), rtol=1e-5, atol=1e-6)
    torch.manual_seed(123)
    act = m.act(obs.numpy(), ids)
    eps = torch.randn((40, 2), generator=torch.Generator().manual_seed(5))
    raw = (mu + math.exp(-0.5) * eps).numpy()
    assert act.dtype == np.float32 and m._raw_actions["a0"].dtype == np.float32
    np.testing.assert_allclose(np.stack([m._raw_actions[a] for a in ids]), raw, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(act, np.clip(raw, -1, 1), rtol=1e-5, atol=1e-5)
    none = m.act(np.zeros((0, 3), np.float32), [])
    assert none.shape == (0, 2) and none.dtype == np.float32


def test_acting_reads_the_normalised_observation_and_copo_acts_deterministically_at_its_mean_lcf():
    m = IPPO(3, 10, 2, IPPOConfig(hidden=3, obs_norm=True), device="cpu", seed=0)
    data = np.array([[0.0, 1.0, 5.0], [2.0, 3.0, 5.0], [4.0, 8.0, 5.0]])
    m.obs_normaliser.update(data)
    obs = np.array([[1.0, 2.0, 5.0], [100.0, -50.0, 6.0]], np.float32)
    z = np.clip((obs - data.mean(0)) / np.sqrt(data.var(0) + 1e-8), -10, 10)  # the constant column: 0 and clipped 1e4
    with torch.no_grad():
        mu = mlp([p.detach() for p in m.policy.net.parameters()], torch.as_tensor(z, dtype=torch.float32))[:, :2]
    np.testing.assert_allclose(m.act(obs, ["a", "b"], deterministic=True), mu.clamp(-1, 1).numpy(),
                               rtol=1e-5, atol=1e-6)
    c = make_method("copo", device="cpu", seed=0, hidden=8)
    obs = np.random.default_rng(0).uniform(0, 1, (3, 91)).astype(np.float32)
    det = c.act(obs, ["a", "b", "c"], deterministic=True)
    assert not c.lcf_map  # no LCF drawn for a deterministic step
    x = np.concatenate([obs, np.full((3, 1), (c.lcf_mean.item() + 1) / 2, np.float32)], 1)
    with torch.no_grad():
        want = c.policy(torch.as_tensor(x))[0].clamp(-1, 1).numpy()
    np.testing.assert_allclose(det, want, rtol=1e-5, atol=1e-6)


def test_a_checkpoint_with_no_config_is_read_as_the_old_form_and_a_new_one_never_changes_the_form():
    """No ``config`` entry at all: the old form, by its keys. A checkpoint of today's ``parameter`` form loaded into a
    ``network`` method is refused (its weights do not fit), not silently turned into the other form."""
    old = make_method("ippo", device="cpu", seed=3, hidden=16, log_std="parameter", init="orthogonal")
    state = old.state_dict()
    state["policy"] = {k.replace("net.", "mean.", 1): v for k, v in state["policy"].items()}
    del state["config"]
    new = make_method("ippo", device="cpu", seed=0, hidden=16)
    new.load_state_dict(state)
    assert new.config.log_std == "parameter"
    obs = np.random.default_rng(0).uniform(0, 1, (4, 91)).astype(np.float32)
    ids = [f"a{i}" for i in range(4)]
    np.testing.assert_array_equal(new.act(obs, ids, deterministic=True), old.act(obs, ids, deterministic=True))
    net = make_method("ippo", device="cpu", seed=0, hidden=16)
    with pytest.raises(RuntimeError, match="log_std"):
        net.load_state_dict(old.state_dict())
    assert net.config.log_std == "network"


def test_a_checkpoint_keeps_the_observation_statistics():
    """With ``obs_norm`` the running mean and variance travel in the checkpoint: a fresh method that loads it
    normalises as the saved one did, and a checkpoint without them is refused."""
    m = IPPO(3, 10, 2, IPPOConfig(hidden=3, obs_norm=True), device="cpu", seed=0)
    m.obs_normaliser.update(np.array([[0.0, 1.0, 5.0], [2.0, 3.0, 7.0], [4.0, 8.0, 9.0]]))
    state = m.state_dict()
    fresh = IPPO(3, 10, 2, IPPOConfig(hidden=3, obs_norm=True), device="cpu", seed=1)
    fresh.load_state_dict(state)
    np.testing.assert_allclose(fresh.obs_normaliser.stats.mean, [2.0, 4.0, 7.0])
    np.testing.assert_allclose(fresh.obs_normaliser.stats.var, [8 / 3, 26 / 3, 8 / 3])
    obs = np.array([[1.0, 2.0, 3.0]], np.float32)
    np.testing.assert_array_equal(fresh.act(obs, ["a"], deterministic=True), m.act(obs, ["a"], deterministic=True))
    del state["obs_norm"]
    with pytest.raises(ValueError, match="no observation statistics"):
        IPPO(3, 10, 2, IPPOConfig(hidden=3, obs_norm=True), device="cpu", seed=1).load_state_dict(state)


class RecordsOldPolicy(IPPO):
    """IPPO whose step after the epochs records the pre-update policy it is handed (CoPO's hook, keep_old_policy)."""

    keep_old_policy = True

    def frame_extras(self, frame):
        return {"twice_r": 2.0 * frame.rewards}

    def after_ppo(self, batch, old_policy):
        self.handed, self.batch = old_policy, batch
        return {"after": 1.0}


class RecordsNoOldPolicy(RecordsOldPolicy):
    keep_old_policy = False


def test_the_step_after_the_epochs_gets_the_policy_as_it_was_before_them():
    m = tiny_ippo()
    r = RecordsOldPolicy(3, 10, 2, m.config, device="cpu", seed=0)
    r.load_state_dict(m.state_dict())
    for f in (tiny_frame(["a", "b"], [0, 1], [1.0, -1.0], [False, False], [False, False]),
              tiny_frame(["a"], [2], [2.0], [True], [False])):
        r.observe(f)
    before = [p.detach().clone() for p in r.policy.parameters()]
    assert r.update()["after"] == 1.0
    # a per-sample extra rides along in the batch
    torch.testing.assert_close(r.batch.extras["twice_r"], torch.tensor([2.0, -2.0, 4.0]))
    assert r.handed is not r.policy
    assert all(torch.equal(a, b) for a, b in zip(r.handed.parameters(), before, strict=True))
    assert not all(torch.equal(a, b) for a, b in zip(r.policy.parameters(), before, strict=True))
    n = RecordsNoOldPolicy(3, 10, 2, m.config, device="cpu", seed=0)
    n.observe(tiny_frame(["a"], [0], [1.0], [True], [False]))
    n.update()
    assert n.handed is None


def test_an_anneal_over_one_update_runs_it_at_lr_and_the_next_at_0_and_the_counters_add_up():
    m = tiny_ippo(lr_anneal_updates=1)
    m.update()
    assert m.opt.param_groups[0]["lr"] == 0.01
    m.observe(tiny_frame(["a"], [0], [1.0], [True], [False]))
    m.update()
    assert m.opt.param_groups[0]["lr"] == 0.0
    assert (m.n_updates, m.sgd_steps) == (2, 3)  # 2 minibatches of the 5 samples, then 1 of the 1: the counts add up


def test_observe_names_the_array_of_a_wrong_shape_word_for_word():
    m = IPPO(91, 10, 2, IPPOConfig(hidden=8), device="cpu", seed=0)
    z = np.zeros((2, 91), np.float32)
    bad = frame(["a", "b"], z, [0.0, 0.0], [False, False], [False, False], z)
    bad.obs = np.zeros((2, 90), np.float32)
    with pytest.raises(ValueError, match=r"^ippo: frame\.obs must have shape \[N, 91\], got \(2, 90\)$"):
        m.observe(bad)
    bad = frame(["a", "b"], z, [0.0, 0.0], [False, False], [False, False], z)
    bad.states = np.zeros((2, 9), np.float32)
    with pytest.raises(ValueError, match=r"^ippo: frame\.states must have shape \[N, 10\], got \(2, 9\)$"):
        m.observe(bad)
    bad = frame(["a", "b"], z, [0.0, 0.0], [False, False], [False, False], z)
    bad.next_states = np.zeros((2, 11), np.float32)
    with pytest.raises(ValueError, match=r"^ippo: frame\.next_states must have shape \[N, 10\], got \(2, 11\)$"):
        m.observe(bad)
    bad = frame(["a", "b"], z, [0.0, 0.0], [False, False], [False, False], z, actions=np.zeros((2, 3), np.float32))
    with pytest.raises(ValueError, match=r"^ippo: frame\.actions must have shape \[N, 2\], got \(2, 3\)$"):
        m.observe(bad)
    bad = frame(["a", "b"], z, [0.0, 0.0], [False, False], [False, False], z, actions=np.array([[0.0, np.nan]] * 2))
    with pytest.raises(ValueError, match=r"^ippo: frame rewards/actions contain NaN or infinite values$"):
        m.observe(bad)
    assert m.rollout.n == 0


def test_float64_inputs_are_acted_on_and_stored_as_float32():
    """Observations given as float64 arrays or lists act like their float32 values; a float64 frame is stored in
    float32 and updates."""
    m = IPPO(3, 10, 2, IPPOConfig(hidden=3, batch_size=1, minibatch_size=4, num_epochs=1), device="cpu", seed=0)
    obs = np.array([[0.1, 0.2, 0.3], [0.4, 0.5, 0.6]])
    want = m.act(obs.astype(np.float32), ["a", "b"], deterministic=True)
    np.testing.assert_array_equal(m.act(obs, ["a", "b"], deterministic=True), want)
    np.testing.assert_array_equal(m.act(obs.tolist(), ["a", "b"], deterministic=True), want)
    f = JointFrame(ids=["a", "b"], obs=obs, states=np.zeros((2, 10)), actions=np.array([[0.5, -0.25], [1.0, 0.0]]),
                   rewards=np.array([1.0, 2.0]), global_reward=1.5, terminated=np.array([False, True]),
                   truncated=np.array([True, False]), next_obs=obs + 0.1, next_states=np.zeros((2, 10)))
    m.observe(f)
    arr = m.rollout.arrays()
    for k in ("pol_in", "crit_in", "actions", "r_ind"):
        assert arr[k].dtype == np.float32, k
    assert m.rollout.boot_input[0].dtype == np.float32
    np.testing.assert_array_equal(arr["actions"], [[0.5, -0.25], [1.0, 0.0]])
    assert m.update()["samples"] == 2.0


def test_with_obs_norm_the_rollout_keeps_what_the_networks_read_and_the_statistics_learn_the_raw_obs():
    """The step's inputs are normalised with the statistics before the step (those its act used), its truncated
    agent's bootstrap input too; then the raw observations (not the normalised ones) join the statistics."""
    m = IPPO(3, 10, 2, IPPOConfig(hidden=3, obs_norm=True), device="cpu", seed=0)
    data = np.array([[0.0, 1.0, 5.0], [2.0, 3.0, 7.0], [4.0, 8.0, 9.0]])
    m.obs_normaliser.update(data)
    obs = np.array([[1.0, 2.0, 3.0], [3.0, 5.0, 8.0]], np.float32)
    nxt = obs + 1.0
    m.observe(JointFrame(ids=["a", "b"], obs=obs, states=np.zeros((2, 10), np.float32),
                         actions=np.zeros((2, 2), np.float32), rewards=np.zeros(2, np.float32), global_reward=0.0,
                         terminated=np.array([False, False]), truncated=np.array([True, False]), next_obs=nxt,
                         next_states=np.zeros((2, 10), np.float32)))
    mean, std = data.mean(0), np.sqrt(data.var(0) + 1e-8)
    arr = m.rollout.arrays()
    np.testing.assert_allclose(arr["pol_in"], (obs - mean) / std, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(arr["crit_in"], (obs - mean) / std, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(m.rollout.boot_input[0], (nxt[0] - mean) / std, rtol=1e-5, atol=1e-6)
    m.rollout.close()
    np.testing.assert_allclose(m.rollout.boot_input[1], (nxt[1] - mean) / std, rtol=1e-5, atol=1e-6)
    both = np.concatenate([data, obs])
    np.testing.assert_allclose(m.obs_normaliser.stats.mean, both.mean(0), rtol=1e-9)
    np.testing.assert_allclose(m.obs_normaliser.stats.var, both.var(0), rtol=1e-9)


def test_each_value_head_is_discounted_with_its_own_gamma():
    """CoPO's global head has gamma 1, its individual and neighbour heads gamma: with every value head at 0, two steps
    of one agent (rewards 1 then 2, terminated) give A_ind(0) = 1 + gamma lam 2 and A_glob(0) = 1 + lam 2."""
    m = make_method("copo", device="cpu", seed=0, hidden=8, gamma=0.9, lam=0.8)
    with torch.no_grad():
        for v in m.values.values():
            v.net[-1].weight.zero_()
    z = np.zeros((1, 91), np.float32)
    m.observe(frame(["a"], z, [1.0], [False], [False], z))
    m.observe(frame(["a"], z, [2.0], [True], [False], z))
    b = m.prepare_batch()
    np.testing.assert_allclose(b.adv["ind"].numpy(), [1.0 + 0.72 * 2.0, 2.0], rtol=1e-6)
    np.testing.assert_allclose(b.adv["glob"].numpy(), [1.0 + 0.8 * 2.0, 2.0], rtol=1e-6)


# ---- the config, the construction ---------------------------------------------------------------------------------
@pytest.mark.parametrize("field,value,ok", [
    ("lr", 0.0, False), ("batch_size", 1, True), ("batch_size", 0, False), ("minibatch_size", 1, True),
    ("minibatch_size", 0, False), ("num_epochs", 1, True), ("num_epochs", 0, False), ("clip", 0.0, False),
    ("gamma", 0.0, True), ("gamma", 1.0, True), ("gamma", -0.1, False), ("gamma", 1.5, False), ("lam", 0.0, True),
    ("lam", 1.0, True), ("lam", 1.5, False), ("lam", -0.5, False), ("hidden", 1, True), ("hidden", 0, False),
    ("vf_clip", 0.0, True), ("vf_clip", 0.5, True), ("vf_clip", -1.0, False), ("kl_coeff", 0.0, True),
    ("kl_coeff", -0.1, False), ("kl_target", 0.0, False), ("max_grad_norm", 0.0, True),
    ("max_grad_norm", -1.0, False), ("lr_anneal_updates", 0, True), ("lr_anneal_updates", -1, False),
])
def test_config_accepts_its_bounds_and_names_the_field_out_of_range(field, value, ok):
    cfg = IPPOConfig(**{field: value})
    if ok:
        cfg.validate()
    else:
        with pytest.raises(ValueError, match=rf"^IPPOConfig\.{field} = {value!r} is out of range$"):
            cfg.validate()


def test_config_names_the_choices_of_the_policy_form_and_the_init():
    with pytest.raises(ValueError, match=r"^IPPOConfig\.log_std = 'free' must be one of \('network', 'parameter'\)$"):
        IPPOConfig(log_std="free").validate()
    with pytest.raises(ValueError, match=r"^IPPOConfig\.init = 'xavier' must be one of \('normc', 'orthogonal'\)$"):
        IPPOConfig(init="xavier").validate()
    with pytest.raises(ValueError, match=r"^log_std must be one of \('network', 'parameter'\), got 'free'$"):
        GaussianPolicy(3, 2, log_std="free")


def test_the_building_blocks_defaults_are_rllibs_model():
    """GaussianPolicy: 2 x 256, network log std started at 0, normc (hidden rows of norm 1, output 0.01); ValueNet:
    2 x 256, orthogonal with an output of scale 1; normc_init: rows of norm 1."""
    p = GaussianPolicy(3, 2)
    lin = [x for x in p.net if isinstance(x, torch.nn.Linear)]
    assert [x.out_features for x in lin] == [256, 256, 4] and p.form == "network"
    assert not lin[-1].bias.any()
    for layer, std in zip(lin, (1.0, 1.0, 0.01), strict=True):
        torch.testing.assert_close(layer.weight.norm(dim=1), torch.full((layer.out_features,), std))
    v = ValueNet(3)
    lin = [x for x in v.net if isinstance(x, torch.nn.Linear)]
    assert [x.out_features for x in lin] == [256, 256, 1]
    assert float(lin[-1].weight.detach().norm()) == pytest.approx(1.0, rel=1e-5)
    w = lin[1].weight.detach()
    torch.testing.assert_close(w @ w.T, 2.0 * torch.eye(256), atol=1e-4, rtol=0)
    layer = normc_init(torch.nn.Linear(5, 4))
    torch.testing.assert_close(layer.weight.norm(dim=1), torch.ones(4))


def test_the_parameter_form_follows_the_init_and_orthogonal_value_heads_end_at_scale_1():
    """log_std="parameter" with normc: hidden rows of norm 1 and an output of 0.01; with orthogonal init every
    value head's output row has norm 1 (IPPO's normc scale, 0.01, is normc's alone)."""
    p = make_method("ippo", device="cpu", seed=0, hidden=16, log_std="parameter")
    lin = [x for x in p.policy.net if isinstance(x, torch.nn.Linear)]
    for layer, std in zip(lin, (1.0, 1.0, 0.01), strict=True):
        torch.testing.assert_close(layer.weight.norm(dim=1), torch.full((layer.out_features,), std))
    o = make_method("ippo", device="cpu", seed=0, hidden=16, init="orthogonal")
    assert float(o.values["ind"].net[-1].weight.detach().norm()) == pytest.approx(1.0, rel=1e-5)


def test_construction_defaults_and_the_seed_decide_the_networks():
    m = IPPO()
    assert m.seed == 0 and m.device == torch.device("cuda" if torch.cuda.is_available() else "cpu")
    assert m.obs_dim == 91 and m.config == IPPOConfig()
    a, b, c = (IPPO(91, 10, 2, IPPOConfig(hidden=8), device="cpu", **kw) for kw in ({"seed": 5}, {"seed": 5}, {}))
    assert a.seed == 5 and torch.equal(a.policy.net[0].weight, b.policy.net[0].weight)
    assert not torch.equal(a.policy.net[0].weight, c.policy.net[0].weight)
    assert m.sgd_steps == 0 and m.n_updates == 0


def test_copo_stores_each_agents_own_lcf_and_forgets_only_the_agents_that_ended():
    """The LCFs are drawn from N(mu, sigma) by a numpy generator seeded seed + 2 (replayed here); the stored policy
    input carries each agent's own (LCF + 1) / 2; an agent that terminated is forgotten, the one alive is kept."""
    c = make_method("copo", device="cpu", seed=3, hidden=8)
    obs = np.random.default_rng(0).uniform(0, 1, (2, 91)).astype(np.float32)
    act = c.act(obs, ["a", "b"])
    want = np.clip(np.random.default_rng(5).normal(c.lcf_mean.item(), c.lcf_std.item(), 2), -1, 1)
    np.testing.assert_allclose([c.lcf_map["a"], c.lcf_map["b"]], want, rtol=1e-12)
    c.observe(frame(["a", "b"], obs, [0.0, 0.0], [True, False], [False, False], obs, actions=act))
    arr = c.rollout.arrays()
    np.testing.assert_allclose(arr["pol_in"][:, -1], (want + 1) / 2, rtol=1e-6)
    np.testing.assert_allclose(arr["x_lcf"], want, rtol=1e-6)
    assert list(c.lcf_map) == ["b"]
