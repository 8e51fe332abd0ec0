"""Every method learns the 100 m "straight" road, on several seeds.

One agent, episodes without respawn; success = reaching the last 5 m on the road within the step limit.
Each method trains the seeds ``LEARN_SEEDS`` (the seed is both the method's and the train seed) with its
``LEARN_CASES`` settings (the package's ``straight`` preset) and is tested deterministically on twelve
episodes (``LEARN_EVAL_SEEDS``, six starting in each lane): seeds and episodes the settings were not tuned on. Every seed must start at <= 20% success untrained, and
``LEARN_RULES[name]`` says how many must reach >= 80% after training, and the floor every one must reach:
one seed would test one CPU's rounding path, not the method.

docs/learning-tests.md is the record behind the settings and the rules: every seed measured at the
current settings, the failures found on the way (a dead critic, an actor parked in tanh's saturation, a
late flip to braking, a policy still moving at the end of a PPO run, a car that could not tell the lanes
apart) and what was tried and not kept.
"""
from __future__ import annotations

import multiprocessing
from concurrent.futures import Future, ProcessPoolExecutor

import numpy as np
import pytest
import torch
from method_harness import LEARN_CASES, LEARN_EVAL_SEEDS, LEARN_SEEDS, learn_straight

#: name -> (seeds of LEARN_SEEDS that must reach >= 80%, the floor every seed must reach), and why
LEARN_RULES: dict[str, tuple[int, float]] = {
    # what was measured (docs/learning-tests.md): ITD3 at its 5,000 env steps 18 of 18 train seeds 0-17 at 100%
    # (fresh seed 23 at 0%, 25 at 100%);
    # COIN and TraCo 6 of 6 fresh train seeds (20-25, twelve fresh test episodes) at 100% in their 2,500 (at 5,000
    # also 9 of 9 and 12 of 12); the PPO family all at >= 80%. Every method: 2 of 3 seeds must reach 80% and all 3
    # must reach 50%, a margin for another CPU's rounding that still fails a method that learns on one seed only
    # or leaves a seed untrained
    **{name: (2, 50.0) for name in ("traco", "coin", "ippo", "cppo", "mfpo", "copo")},
    # ITD3 leaves about one seed in 24 untrained at either budget (seed 23: 0% at 2,500 and 5,000), a property of
    # the method, not of a bug: with the floor, another CPU's rounding would fail its test about one run in
    # eight; 2 of 3 at >= 80% alone fails about one in 200 and still fails an ITD3 that learns on one seed only
    "itd3": (2, 0.0),
}


#: process CPU seconds of one seed, one torch thread, on a core of the 2-core AMD EPYC (docs/learning-tests.md,
#: "What the pool costs"): COIN and TraCo at their 2,500 env steps and ITD3 at its 5,000 at load 4-5, the PPO
#: family at load 14-22. The pool starts the longest jobs first so the two workers finish together;
#: only the order depends on these
SECONDS_PER_SEED = {"coin": 100, "itd3": 95, "traco": 68, "copo": 68, "cppo": 59, "mfpo": 43, "ippo": 41}


@pytest.fixture(scope="module")
def learning_runs(request) -> dict[str, dict[int, Future]]:
    """The finished run of every method and seed of ``LEARN_SEEDS`` whose test is selected, each future holding
    (success before, after) or the run's exception, so that one method's crash fails its own test only.

    All the selected methods' seeds go to ONE pool of two workers, longest first: with a pool per method,
    3 seeds on 2 workers left one core idle for a third of every method's time (about 3 of the suite's minutes)."""
    names = [item.callspec.params["name"] for item in request.session.items
             if item.module is request.module and "name" in getattr(getattr(item, "callspec", None), "params", {})]
    jobs = sorted(((name, seed) for name in dict.fromkeys(names) for seed in LEARN_SEEDS),
                  key=lambda job: -SECONDS_PER_SEED.get(job[0], 60))
    with ProcessPoolExecutor(2, mp_context=multiprocessing.get_context("spawn")) as pool:
        runs: dict[str, dict[int, Future]] = {}
        for name, seed in jobs:
            runs.setdefault(name, {})[seed] = pool.submit(learn_straight, name, seed, *LEARN_CASES[name],
                                                          eval_seeds=LEARN_EVAL_SEEDS)
    return runs  # the pool's exit waited for every run


@pytest.mark.parametrize("name", list(LEARN_CASES))
def test_learns_the_straight_road_on_several_seeds(name, learning_runs):
    per_seed = {seed: run.result() for seed, run in sorted(learning_runs[name].items())}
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


@pytest.mark.parametrize("method_name", ["itd3", "traco", "coin"])
def test_actor_preact_l2_pulls_a_saturated_actor_off_its_bound(method_name):
    """``actor_preact_l2`` (the learning settings' cure for the car parked at full brake): with a critic that
    ignores the action, TD3's plain actor loss has no gradient, so an actor saturated at full brake stays
    there; the penalty brings its pre-activation back towards 0, where the exploration noise reaches positive
    throttle. The term added is c x the mean square of the tanh's input (for ITD3 against a hand computation)."""
    from method_harness import feed_random_frames

    from coin_sumo.methods.registry import make_method
    from coin_sumo.methods.td3 import last_module

    cfg, _, _ = LEARN_CASES[method_name]
    small = {k: v for k, v in cfg.items() if k != "actor_preact_l2"}

    def saturated(c: float):
        m = make_method(method_name, device="cpu", seed=0, **{**small, "actor_preact_l2": c, "actor_lr": 1e-2})
        feed_random_frames(m, n_frames=30, n_agents=4)
        with torch.no_grad():
            for p in m.critic.parameters():  # Q = 0 whatever the action: no gradient for the actor
                p.zero_()
            head = last_module(m.actor, torch.nn.Linear)
            head.bias[1] = -8.0  # throttle at full brake, deep in tanh's saturation
        return m

    def throttle_preact(m) -> float:
        seen: list[torch.Tensor] = []
        handle = last_module(m.actor, torch.nn.Tanh).register_forward_pre_hook(lambda _mod, args: seen.append(args[0]))
        with torch.no_grad():
            m.actor_loss(batch)
        handle.remove()
        return float(seen[0][:, 1].mean())

    for c in (0.0, 0.01):
        m = saturated(c)
        batch = m.replay.sample(64, m.device, others=m.sample_others, others_next_obs=m.sample_others_next_obs)
        before = [p.detach().clone() for p in m.actor.parameters()]
        start = throttle_preact(m)
        for _ in range(100):
            loss, stats = m.regularised_actor_loss(batch)
            m.actor_opt.zero_grad(set_to_none=True)
            loss.backward()
            m.actor_opt.step()
        end = throttle_preact(m)
        assert start < -7.0
        if c == 0:
            assert "actor_preact_sq" not in stats
            assert all(torch.equal(p, q) for p, q in zip(before, m.actor.parameters(), strict=True))  # parked
        else:
            assert stats["actor_preact_sq"] > 0
            assert end > start / 2, (start, end)  # more than halfway back to 0
    if method_name == "itd3":
        m = saturated(0.01)
        plain, _ = m.actor_loss(batch)
        penalised, stats = m.regularised_actor_loss(batch)
        with torch.no_grad():
            hand = 0.01 * m.actor.net[:-1](batch.obs).pow(2).mean()
        assert torch.allclose(penalised - plain, hand, rtol=1e-5), (penalised - plain, hand)
