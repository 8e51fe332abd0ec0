"""The parts that make CPPO, MFPO, CoPO and COIN differ from the independent methods, with two agents.

On the single-agent learning road the neighbour slots, the mean field, the LCF mixing and COIN's
centralised critic see nobody, so a method whose neighbour part were disconnected would still pass
its learning test. Here each method is trained on constructed two-agent frames in which another
agent's action decides part of the reward, and the test checks the behaviour that part exists for:

- CPPO / MFPO: the ego's reward is its own throttle plus the neighbour's. A critic that sees the
  neighbour (CPPO within 40 m, MFPO's mean field within 10 m) learns the neighbour's share, so the
  ego's advantage credits its own throttle and no longer carries the neighbour's; with the neighbour
  beyond the radius (and for IPPO) the advantage keeps the neighbour's share (correlation ~0.7).
- CoPO: each agent's throttle earns it +1 and costs its neighbour -1. With LCF 0 degrees the policy
  learns to speed up, with LCF 90 degrees (neighbour reward only) to slow down, and beyond 40 m the
  90-degree policy has nothing to follow.
- COIN: the global reward is the product of the two agents' throttles and the individual rewards are
  0. After its critics are trained, the gradient of Eq. 12 reaching the ego's action points towards
  the neighbour's throttle (sign flips with it); the local critics alone cannot see the neighbour.

Each check was confirmed to fail with its part disconnected (neighbour slots zeroed in CPPO's critic
input, MFPO's mean field zeroed, CoPO's neighbour reward set to 0, Q^G dropped from COIN's actor loss).
Frames are constructed (every agent lives one step, so value targets are the rewards), which keeps the
tests to a few seconds each.
"""
from __future__ import annotations

import copy

import numpy as np
import pytest
import torch

from coin_sumo.methods.base import JointFrame
from coin_sumo.methods.registry import make_method

torch.set_num_threads(1)

#: small PPO settings: 100-frame rollouts of 200 agent transitions, 10 epochs of minibatch 50
PPO_SMALL = dict(hidden=64, batch_size=100, minibatch_size=50, num_epochs=10, lr=1e-3, init_log_std=-1.0,
                 kl_coeff=0.0, vf_clip=0.0)


def pair_frame(k: int, obs: np.ndarray, actions: np.ndarray, distance: float, rewards: np.ndarray,
               global_reward: float | None = None) -> JointFrame:
    """Two agents ``distance`` metres apart on the x axis, living one step (terminated: targets = rewards)."""
    st = np.zeros((2, 10), np.float32)
    st[1, 0] = distance
    st[:, 2] = 1.0
    return JointFrame(ids=[f"a{k}", f"b{k}"], obs=obs, states=st, actions=np.asarray(actions, np.float32),
                      rewards=np.asarray(rewards, np.float32),
                      global_reward=float(np.mean(rewards)) if global_reward is None else float(global_reward),
                      terminated=np.ones(2, bool), truncated=np.zeros(2, bool), next_obs=obs, next_states=st)


# ---- CPPO and MFPO: the centralised / mean-field critic takes the neighbour's share of the reward ----------
def own_plus_neighbour_advantages(name: str, distance: float, updates: int = 20, seed: int = 0
                                  ) -> tuple[float, float]:
    """Train on r_i = throttle_i + throttle_j; corr(A_i, throttle_i) and corr(A_i, throttle_j) on a fresh rollout."""
    m = make_method(name, device="cpu", seed=seed, **PPO_SMALL)
    rng = np.random.default_rng(seed)
    k = 0

    def rollout() -> np.ndarray:
        nonlocal k
        acts = []
        for _ in range(PPO_SMALL["batch_size"]):
            obs = rng.uniform(0.45, 0.55, (2, 91)).astype(np.float32)  # the obs say little: the neighbour matters
            a = np.clip(rng.normal(0, 0.4, (2, 2)), -1, 1).astype(np.float32)  # fixed behaviour: the critic is tested
            m.observe(pair_frame(k, obs, a, distance, rewards=a[:, 1] + a[::-1, 1]))
            acts.append(a[:, 1])
            k += 1
        return np.stack(acts)  # [frames, 2] throttles

    for _ in range(updates):
        rollout()
        m.update()
    thr = rollout().reshape(-1)  # frame-major, as the rollout stores the samples
    adv = m.prepare_batch().adv["ind"].numpy()
    m.rollout.clear()
    other = thr.reshape(-1, 2)[:, ::-1].reshape(-1)
    return float(np.corrcoef(adv, thr)[0, 1]), float(np.corrcoef(adv, other)[0, 1])


@pytest.mark.parametrize(("name", "near", "far"), [("cppo", 20.0, 50.0), ("mfpo", 5.0, 15.0)])
def test_the_critic_takes_the_neighbours_share_of_the_reward_within_its_radius(name, near, far):
    own, nb = own_plus_neighbour_advantages(name, near)
    assert own > 0.9 and abs(nb) < 0.4, (own, nb)  # the ego is credited with its own throttle, not the neighbour's
    own_far, nb_far = own_plus_neighbour_advantages(name, far)
    assert own_far < 0.85 and nb_far > 0.6, (own_far, nb_far)  # beyond the radius the critic cannot see it


def test_ippo_advantage_carries_the_neighbours_share():
    """The reference point: an independent critic cannot take the neighbour's share at any distance."""
    own, nb = own_plus_neighbour_advantages("ippo", 5.0)
    assert own < 0.85 and nb > 0.6, (own, nb)


# ---- CoPO: the LCF angle decides whether the policy serves itself or its neighbour -------------------------
def copo_throttle_change(lcf: float, distance: float, updates: int = 6, seed: int = 0) -> float:
    """Each agent's throttle gives it +throttle and its neighbour -throttle; return the change of the mean throttle."""
    m = make_method("copo", device="cpu", seed=seed, **PPO_SMALL, initial_lcf_mean=lcf, initial_lcf_std=1e-4,
                    lcf_lr=0.0, lcf_num_iters=0)
    rng = np.random.default_rng(seed)
    probe = rng.uniform(0, 1, (64, 91)).astype(np.float32)
    probe_ids = [f"p{i}" for i in range(64)]

    def mean_throttle() -> float:
        return float(m.act(probe, probe_ids, deterministic=True)[:, 1].mean())

    before = mean_throttle()
    k = 0
    for _ in range(updates):
        for _ in range(PPO_SMALL["batch_size"]):
            obs = rng.uniform(0, 1, (2, 91)).astype(np.float32)
            ids = [f"a{k}", f"b{k}"]
            a = m.act(obs, ids)
            thr = a[:, 1]
            m.observe(pair_frame(k, obs, a, distance, rewards=thr - thr[::-1]))
            k += 1
        m.update()
    return mean_throttle() - before


def test_copo_lcf_angle_turns_the_policy_from_selfish_to_altruistic():
    selfish = copo_throttle_change(0.0, 20.0)
    altruistic = copo_throttle_change(0.999, 20.0)  # phi = 89.9 degrees: the neighbour's reward only
    assert selfish > 0.1, selfish
    assert altruistic < -0.1, altruistic
    # beyond 40 m there is no neighbour reward to serve: A = cos(phi) A_i, and standardising it over the batch
    # (as CoPO does) gives back A_i's direction, so the lone agent turns selfish again, not altruistic
    lonely = copo_throttle_change(0.999, 60.0)
    assert lonely > 0.1, (lonely, altruistic)


# ---- COIN: the centralised critic's gradient reaching the actor follows the neighbour ----------------------
COIN_SMALL = dict(hidden=64, batch_size=64, buffer_size=20_000, warmup_transitions=0, learning_starts=64,
                  policy_delay=2, actor_lr=1e-3, critic_lr=1e-3, local_hidden=32, gat_dim=64, gat_mlp_hidden=32,
                  node_feat_dim=128)


def coin_ego_gradients(seed: int = 0, frames: int = 800) -> tuple[np.ndarray, np.ndarray]:
    """Train COIN on r^G = throttle_a x throttle_b, r^I = 0; dL/da_ego[throttle] with the neighbour at +0.8 / -0.8."""
    m = make_method("coin", device="cpu", seed=seed, **COIN_SMALL)
    rng = np.random.default_rng(seed)
    for k in range(frames):
        obs = rng.uniform(0, 1, (2, 91)).astype(np.float32)
        a = rng.uniform(-1, 1, (2, 2)).astype(np.float32)
        m.observe(pair_frame(k, obs, a, 10.0, rewards=np.zeros(2), global_reward=float(a[0, 1] * a[1, 1])))
        if m.update_due(k + 1):
            m.update()

    def ego_action_grad(neighbour_throttle: float) -> np.ndarray:
        """dL/da of Eq. 12 at the ego's rows of 32 fresh frames whose neighbour drives ``neighbour_throttle``."""
        mm = copy.deepcopy(m)
        start = mm.replay.write_row
        for k in range(32):
            obs = rng.uniform(0, 1, (2, 91)).astype(np.float32)
            a = rng.uniform(-1, 1, (2, 2)).astype(np.float32)
            a[1, 1] = neighbour_throttle
            mm.observe(pair_frame(10_000 + k, obs, a, 10.0, rewards=np.zeros(2)))
        batch = mm.replay.gather(np.arange(start, mm.replay.write_row, 2), "cpu", others=True)
        out: list[torch.Tensor] = []

        def keep(_mod, _inp, a):
            a.retain_grad()
            out.append(a)

        mm.actor.register_forward_hook(keep)
        loss, _ = mm.actor_loss(batch)
        loss.backward()
        return out[0].grad[:, 1].numpy() * len(batch.obs)

    return ego_action_grad(0.8), ego_action_grad(-0.8)


def test_coin_actor_gradient_follows_the_neighbours_action():
    """r^G = throttle_a x throttle_b, r^I = 0: dQ^G/da_ego = a_neighbour, which only the central critic can see."""
    g_plus, g_minus = coin_ego_gradients()
    # minimising L = -(Q^I + Q^G - V^b): dL/da_ego = -a_neighbour where the critic is right
    assert np.mean(g_plus < 0) > 0.9 and np.mean(g_minus > 0) > 0.9, (g_plus.mean(), g_minus.mean())
    assert np.mean(g_minus - g_plus) > 0.4, (g_plus.mean(), g_minus.mean())  # 1.6 for an exact critic
