"""The shared PPO core: GAE, the clipped surrogate and value loss by hand; per-agent rollouts that are
bootstrapped / terminated correctly and never join two agents' trajectories; bad input for all four methods."""
from __future__ import annotations

import numpy as np
import pytest
import torch
from method_harness import ToyRespawnEnv

from baselines.ippo import IPPO, IPPOConfig
from baselines.ppo_common import clipped_surrogate, gae, nearest_neighbours, neighbour_mask, value_loss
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
    ratio = torch.tensor([0.5, 0.9, 1.0, 1.2, 1.5, 0.5, 1.5, 0.8], requires_grad=True)
    adv = torch.tensor([1.0, 1.0, -1.0, 1.0, 1.0, -1.0, -1.0, -2.0])
    loss = clipped_surrogate(ratio, adv, 0.3)
    # min(r A, clip(r, 0.7, 1.3) A) per sample, by hand
    per = [0.5, 0.9, -1.0, 1.2, 1.3, -0.7, -1.5, -1.6]
    assert loss.item() == pytest.approx(-np.mean(per), abs=1e-6)
    loss.backward()
    # the clipped branch is the minimum for (1.5, A > 0) and (0.5, A < 0): no gradient there; 0.8 is inside the clip
    expected = -adv / 8
    expected[[4, 5]] = 0.0
    torch.testing.assert_close(ratio.grad, expected)


def test_value_loss_is_rllibs_clipped_max():
    v = torch.tensor([5.0, 0.0, 20.0])
    v_old = torch.tensor([0.0, 0.0, 0.0])
    target = torch.tensor([6.0, 1.0, 30.0])
    # sample 3: v moved 20 from v_old, clipped to 10 -> (10 - 30)^2 = 400 > (20 - 30)^2 = 100
    assert value_loss(v, v_old, target, 10.0).item() == pytest.approx((1 + 1 + 400) / 3)
    assert value_loss(v, v_old, target, 0.0).item() == pytest.approx((1 + 1 + 100) / 3)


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
    assert new.config.log_std == "parameter" and float(new.policy.log_std[0]) == pytest.approx(-0.7)
    obs = np.random.default_rng(0).uniform(0, 1, (5, 91)).astype(np.float32)
    ids = [f"a{i}" for i in range(5)]
    np.testing.assert_array_equal(new.act(obs, ids, deterministic=True), old.act(obs, ids, deterministic=True))
    new.observe(frame(ids, obs, [1.0] * 5, [True] * 5, [False] * 5, obs, actions=new.act(obs, ids)))
    assert new.update()["n_updates"] == 1.0  # the rebuilt optimiser steps the rebuilt policy
    with pytest.raises(ValueError, match="log_std"):
        make_method("ippo", device="cpu", log_std="free")
    with pytest.raises(ValueError, match="init"):
        make_method("ippo", device="cpu", init="xavier")
