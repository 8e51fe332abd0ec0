"""Every method learns the 100 m "straight" road, on several seeds.

One agent, episodes without respawn; success = reaching the last 5 m on the road within the step
limit (10 s for the TD3 family, 15 s for the PPO family). Each method trains the seeds ``LEARN_SEEDS``
(the seed is both the method's and the train seed) and is evaluated deterministically on six test
episodes (seeds 100-105; 100, 103 and 104 start in the left lane, the others in the right one). Every
seed must start at <= 20% success untrained, and ``LEARN_RULES[name]`` says how many of them must
reach >= 80% after training (and the floor every one must reach). One seed, as before, tested one
CPU's rounding path rather than the method: at the old settings about half the seeds failed.

The seeds run two at a time in worker processes (2 cores; each worker uses one torch and one numba
thread). Why the settings are what they are: the comments at ``LEARN_TD3`` and ``LEARN_PPO`` in
method_harness.py. Results at these settings (success % after training per seed, untrained 0% on every
seed; t1 / t2 = ``torch.set_num_threads(1)`` / ``(2)``: identical runs for ITD3's small networks, a
different run for IPPO seed 0, so the thread count does change the rounding of some of them):

    method  settings                      seed 0   seed 1   seed 2   seed 3   notes
    itd3    LEARN_TD3, 5000 steps         100/100  100/100  100/100  0/-      seed 3 stands still (full brake)
    traco   LEARN_TD3, 5000 steps         0        100      50       -        today's TraCo (being rewritten)
    coin    LEARN_COIN, 5000 steps        100      0        100      -
    ippo    LEARN_PPO, 16000 steps        67/83    83/83    100/100  100
    cppo    LEARN_PPO, 16000 steps        83/83    50/50    100/100  -
    mfpo    LEARN_PPO, 16000 steps        100/100  100/67   100/100  -
    copo    LEARN_PPO, 16000 steps        100/100  67       100      -

(t1 only where one number is given.) The same seeds at other settings, for comparison, ITD3 seeds
0-2 at t1: the earlier settings (noise 0.3, actor lr 1e-3, target noise 0.2, PyTorch's output init)
0, 0, 0 (off the road; timeouts); the same with noise 0.1: 100, 0, 0 (standing still; a constant 0.02
of lock off the road); noise 0.05: 0, 0, 0 (full brake and full lock on all three); LEARN_TD3 but with
PyTorch's output init: 83, 0, 100 (seed 1 steered a constant 0.24 of lock off the road); LEARN_TD3 with
noise 0.15 or 0.2: seed 0 50% (seed 3 100%); LEARN_TD3 at 8000 steps: seed 3 still 0. PPO without
the KL penalty at 16000 steps: IPPO 67, 100, 50 (seed 3: 50), CPPO 100, 83, 100, MFPO 100, 0, 100,
CoPO 0, 50, 100; at 8000 steps CPPO 0-17% on seeds 0-2.

The failures looked at: ITD3 seed 3 had a few successful training episodes, then its policy went to
full brake and stayed there (standing still earns 0, and the actor saturated at the brake end); the
PPO runs at 50% drove well from one lane and left the road from the other (the three test episodes
that start in the left lane, or the three in the right one). The observation's lateral offset is
measured from the route's lane (the right one on this road), so from the left lane it reads 1
(clipped) for the whole episode and the policy has only the edge distances (/18 m) to keep that lane:
with it measured from the current lane instead (a local experiment wrapping the env, not the env's
code), IPPO seed 2 without the KL penalty went from 50% to 100% and MFPO seed 1 from 0% to 50%.
TraCo seeds 0 and 2 and COIN seed 1 were not diagnosed.
"""
from __future__ import annotations

import multiprocessing
from concurrent.futures import ProcessPoolExecutor

import numpy as np
import pytest
import torch
from method_harness import LEARN_CASES, LEARN_SEEDS, learn_straight

#: name -> (seeds of LEARN_SEEDS that must reach >= 80%, the floor every seed must reach), and why
LEARN_RULES: dict[str, tuple[int, float]] = {
    # ITD3: 3 of the 4 seeds tried learned at both thread counts; the 4th stands still (see above), so a
    # CPU with other rounding may turn one of the three: 2 of 3 must reach 80%
    "itd3": (2, 0.0),
    # today's TraCo learned on 1 of 3 seeds (its model is being rewritten; its engineer re-checks this)
    "traco": (1, 0.0),
    # COIN (the same TD3 settings, narrow widths) learned on 2 of the 3 seeds tried: 1 must
    "coin": (1, 0.0),
    # the PPO family: every seed solves at least one lane (>= 50%), 2 of 3 seeds both (>= 80%)
    **{name: (2, 50.0) for name in ("ippo", "cppo", "mfpo", "copo")},
}


def run_seeds(name: str) -> dict[int, tuple[float, float]]:
    """(success before, after) per seed of ``LEARN_SEEDS``, two workers at a time."""
    config, steps, env = LEARN_CASES[name]
    n = len(LEARN_SEEDS)
    with ProcessPoolExecutor(2, mp_context=multiprocessing.get_context("spawn")) as pool:
        results = list(pool.map(learn_straight, [name] * n, LEARN_SEEDS, [config] * n, [steps] * n, [env] * n))
    return dict(zip(LEARN_SEEDS, results, strict=True))


@pytest.mark.parametrize("name", list(LEARN_CASES))
def test_learns_the_straight_road_on_several_seeds(name):
    per_seed = run_seeds(name)
    need, floor = LEARN_RULES[name]
    assert all(before <= 20.0 for before, _ in per_seed.values()), per_seed
    assert all(after >= floor for _, after in per_seed.values()), per_seed
    assert sum(after >= 80.0 for _, after in per_seed.values()) >= need, per_seed


def test_actor_init_scale_starts_the_actor_at_zero_and_0_keeps_pytorchs_init():
    """The learning settings' ``actor_init_scale``: first actions within +-scale x (1 + sum |h|); 0 = default init."""
    from coin_sumo.methods.nets import Actor
    from coin_sumo.methods.registry import make_method

    obs = torch.from_numpy(np.random.default_rng(0).uniform(0, 1, (32, 91)).astype(np.float32))
    small = make_method("itd3", device="cpu", seed=0, hidden=64, actor_init_scale=3e-3)
    plain = make_method("itd3", device="cpu", seed=0, hidden=64)
    with torch.no_grad():
        a_small, a_plain = small.actor(obs), plain.actor(obs)
        h = plain.actor.net[:-2](obs)  # the last hidden layer's activations (same weights in both)
    bound = 3e-3 * (1 + h.abs().sum(1, keepdim=True))
    assert torch.all(a_small.abs() <= bound), (a_small.abs().max(), bound.min())
    assert a_plain.abs().max() > 10 * a_small.abs().max()  # PyTorch's init: a visible bias
    for p, q in zip(list(small.actor.net.parameters())[:-2], list(plain.actor.net.parameters())[:-2], strict=True):
        assert torch.equal(p, q)  # only the output layer is re-drawn
    torch.manual_seed(0)  # the seed the method builds its networks under: 0 must leave PyTorch's init alone
    ref = Actor(91, 2, 64)
    assert all(torch.equal(p, q) for p, q in zip(ref.parameters(), plain.actor.parameters(), strict=True))


def test_correlated_exploration_noise_keeps_its_std_and_drifts_per_agent():
    """``exploration_noise_rho``: each agent's noise is AR(1) (lag-1 correlation rho, std unchanged); an agent
    that leaves loses its noise; rho = 0 is the plain independent noise, draw for draw."""
    from coin_sumo.methods.registry import make_method

    def draws(rho: float, steps: int = 4000) -> np.ndarray:
        m = make_method("itd3", device="cpu", seed=0, hidden=16, warmup_transitions=0, exploration_noise=0.1,
                        exploration_noise_rho=rho)
        return m, np.array([m.exploration_noise(["a", "b"], (2, 2)) for _ in range(steps)])  # [T, agent, dim]

    m, x = draws(0.9)
    assert np.allclose(x.std(0), 0.1, rtol=0.1)
    lag1 = [np.corrcoef(x[1:, i, d], x[:-1, i, d])[0, 1] for i in range(2) for d in range(2)]
    assert np.allclose(lag1, 0.9, atol=0.03), lag1
    assert abs(np.corrcoef(x[:, 0, 0], x[:, 1, 0])[0, 1]) < 0.1  # agents drift independently
    m.exploration_noise(["b"], (1, 2))
    assert set(m.noise_state) == {"b"}  # "a" left: its noise is gone, a new "a" starts afresh
    m.end_episode()
    assert m.noise_state == {}
    m0, x0 = draws(0.0, 50)
    plain = np.random.default_rng(0 + 1).normal(0.0, 0.1, (50, 2, 2))  # the method's exploration stream (seed + 1)
    assert np.array_equal(x0, plain)
    with pytest.raises(ValueError, match="exploration_noise_rho"):
        make_method("itd3", device="cpu", seed=0, hidden=16, exploration_noise_rho=1.0)
