"""The env driven by MARL libraries nobody here wrote (the optional extra: pip install -e ".[ecosystem]").

Each test skips, saying why, when its library is not installed; `.ci/run` installs the extra into a
venv and runs this file there.
"""
from __future__ import annotations

import numpy as np
import pytest

import coin_sumo
from coin_sumo.wrappers import FixedSlots

CONST = np.array([0.0, 0.8])  # every vehicle: straight ahead, 80 % throttle


def bare_rewards(seed: int, **kw) -> list[float]:
    """Per-step reward sums of one bare-env episode under CONST (the reference for the wrapped runs)."""
    env = coin_sumo.make_env("straight", **kw)
    env.reset(seed=seed)
    out = []
    try:
        while env.agents:
            _, rew, *_ = env.step({a: CONST for a in env.agents})
            out.append(sum(rew.values()))
    finally:
        env.close()
    return out


KW = dict(num_agents=3, horizon=15, max_agent_steps=25)


def test_torchrl_pettingzoo_wrapper_with_masks_runs_fixed_slots():
    pytest.importorskip("torchrl", reason="TorchRL is not installed (pip install -e '.[ecosystem]')")
    import torch
    from torchrl.envs.libs.pettingzoo import PettingZooWrapper

    ref = bare_rewards(5, **KW)
    env = PettingZooWrapper(env=FixedSlots(coin_sumo.make_env("straight", **KW)), use_mask=True, done_on_any=False)
    try:
        assert list(env.group_map) == ["slot"]
        env.set_seed(5)

        def policy(td):
            td["slot", "action"] = torch.tensor(CONST, dtype=torch.float32).expand(*td["slot", "observation"].shape[:-1], 2)
            return td

        td = env.rollout(max_steps=200, policy=policy, break_when_any_done=True)
    finally:
        env.close()
    nxt = td["next"]
    assert td.batch_size[0] == len(ref)  # the episode's length
    assert nxt["done"][:-1].sum() == 0 and nxt["done"][-1].all()
    np.testing.assert_allclose(nxt["slot", "reward"].sum(dim=(1, 2)).numpy(), ref, rtol=1e-5, atol=1e-4)
    active = nxt["slot", "info", "active"]
    assert active.shape == (len(ref), len(env.group_map["slot"])) and active[0].sum() == KW["num_agents"]


def test_supersuit_vector_env_of_fixed_slots_in_two_processes():
    ss = pytest.importorskip("supersuit", reason="SuperSuit is not installed (pip install -e '.[ecosystem]')")

    refs = sorted(sum(bare_rewards(s, **KW)) for s in (0, 1))
    slots = FixedSlots(coin_sumo.make_env("straight", **KW))
    k = slots.capacity
    vec = ss.concat_vec_envs_v1(ss.pettingzoo_env_to_vec_env_v1(slots), 2, num_cpus=2, base_class="gymnasium")
    try:  # one env per worker process: libsumo's one simulation each
        assert vec.num_envs == 2 * k and vec.observation_space.shape == (91,)
        obs, _ = vec.reset(seed=0)
        assert obs.shape == (2 * k, 91)
        totals, ended = np.zeros(2), np.zeros(2, bool)
        for _ in range(200):
            obs, rew, term, trunc, infos = vec.step(np.tile(CONST, (vec.num_envs, 1)))
            totals += np.where(ended, 0.0, rew.reshape(2, k).sum(axis=1))
            done = term.reshape(2, k).all(axis=1)
            assert (term.reshape(2, k).any(axis=1) == done).all()  # slots end together, with their env
            ended |= done
            if ended.all():
                break
    finally:
        vec.close()
    assert ended.all()
    np.testing.assert_allclose(sorted(totals), refs, rtol=1e-5)


def test_rllib_parallel_pettingzoo_env_runs_fixed_slots_and_renders():
    pytest.importorskip("ray.rllib", reason="RLlib is not installed (pip install -e '.[ecosystem]')")
    pytest.importorskip("tree", reason="RLlib needs dm-tree (pip install -e '.[ecosystem]')")
    from ray.rllib.env.wrappers.pettingzoo_env import ParallelPettingZooEnv

    env = ParallelPettingZooEnv(FixedSlots(coin_sumo.make_env("straight", render_mode="rgb_array", **KW)))
    try:
        obs, _ = env.reset(seed=5)
        assert set(obs) == set(env.get_agent_ids()) and env.render().ndim == 3  # render(self.render_mode)
        total, steps = 0.0, 0
        while True:
            obs, rew, term, trunc, _ = env.step({a: CONST for a in obs})
            total += sum(rew.values())
            steps += 1
            if term["__all__"]:
                break
    finally:
        env.close()
    ref = bare_rewards(5, **KW)
    assert steps == len(ref) and total == pytest.approx(sum(ref), rel=1e-5)


def test_rllib_ppo_trains_one_shared_policy_over_the_dynamic_agents():
    pytest.importorskip("ray.rllib", reason="RLlib is not installed (pip install -e '.[ecosystem]')")
    pytest.importorskip("tree", reason="RLlib needs dm-tree (pip install -e '.[ecosystem]')")
    import ray
    import torch
    from ray.rllib.algorithms.ppo import PPOConfig
    from ray.rllib.core.rl_module.default_model_config import DefaultModelConfig

    from coin_sumo.wrappers.rllib import RLlibCoinEnv

    ray.init(num_cpus=1, include_dashboard=False, log_to_driver=False)
    try:
        config = (
            PPOConfig()
            .environment(RLlibCoinEnv, env_config={"scenario": "bottleneck", "num_agents": 6, "horizon": 40,
                                                   "max_agent_steps": 60, "seed": 0})
            .multi_agent(policies={"shared"}, policy_mapping_fn=lambda agent_id, *a, **k: "shared")
            .env_runners(num_env_runners=0, rollout_fragment_length=50)
            .training(train_batch_size_per_learner=200, minibatch_size=100, num_epochs=1, lr=3e-4)
            .rl_module(model_config=DefaultModelConfig(fcnet_hiddens=[32, 32])))
        algo = config.build_algo()
        before = {k: v.clone() for k, v in algo.get_module("shared").state_dict().items()}
        results = [algo.train() for _ in range(2)]
        after = algo.get_module("shared").state_dict()
        algo.stop()
    finally:
        ray.shutdown()
    assert results[-1]["num_env_steps_sampled_lifetime"] == 400
    assert results[-1]["env_runners"]["num_episodes_lifetime"] >= 1
    loss = results[-1]["learners"]["shared"]["total_loss"]
    assert np.isfinite(float(loss))
    assert any(not torch.equal(before[k], after[k]) for k in before)  # the shared policy was updated


def _fixed_slots_straight():
    """Module-level (picklable) env factory for AgileRL's subprocess vector env."""
    return FixedSlots(coin_sumo.make_env("straight", **KW))


def test_agilerl_ippo_trains_one_shared_policy_on_fixed_slots_in_subprocesses():
    pytest.importorskip("agilerl", reason="AgileRL is not installed (pip install -e '.[agilerl]', its own venv)")
    import torch
    from agilerl.algorithms import IPPO
    from agilerl.training.train_multi_agent_on_policy import train_multi_agent_on_policy
    from agilerl.vector.pz_async_vec_env import AsyncPettingZooVecEnv

    env = AsyncPettingZooVecEnv([_fixed_slots_straight, _fixed_slots_straight])  # one env per process
    try:
        env.reset(seed=0)
        ids = env.possible_agents
        agent = IPPO(observation_spaces=[env.single_observation_space(a) for a in ids],
                     action_spaces=[env.single_action_space(a) for a in ids], agent_ids=ids, learn_step=32,
                     batch_size=32, update_epochs=1, net_config={"encoder_config": {"hidden_size": [32]}}, device="cpu")
        assert agent.shared_agent_ids == ["slot"]  # AgileRL groups slot_0..slot_K-1 into one shared policy
        before = {k: v.clone() for k, v in agent.actors.state_dict().items()}
        pop, fitness = train_multi_agent_on_policy(env, "coin_straight", "IPPO", [agent], max_steps=128,
                                                   evo_steps=64, eval_loop=1, verbose=False)
    finally:
        env.close()
    after = pop[0].actors.state_dict()
    assert all(np.isfinite(f) for f in fitness)
    assert all(torch.isfinite(v).all() for v in after.values())  # no NaN placeholder reached the loss
    assert any(not torch.equal(before[k], after[k]) for k in before)


def test_rllib_env_keeps_agents_that_spawn_as_all_known_agents_end():
    """The case RLlib's ParallelPettingZooEnv drops: the only agent ends and its successor spawns in one step."""
    pytest.importorskip("ray.rllib", reason="RLlib is not installed (pip install -e '.[ecosystem]')")
    pytest.importorskip("tree", reason="RLlib needs dm-tree (pip install -e '.[ecosystem]')")
    from coin_sumo.wrappers.rllib import RLlibCoinEnv

    env = RLlibCoinEnv({"scenario": "straight", "num_agents": 1, "horizon": 60, "max_agent_steps": 30})
    try:
        obs, _ = env.reset(seed=0)
        assert list(obs) == ["agent_0"] and env.get_observation_space("agent_99").shape == (91,)
        handover = None
        started, ended = {"agent_0"}, set()
        for t in range(1, 400):
            obs, rew, term, trunc, _ = env.step({a: CONST for a in env.agents})
            done = {a for a in rew if term.get(a) or trunc.get(a)}
            for a in obs:
                if a not in started:  # a new agent: its first observation, no reward, not done
                    started.add(a)
                    assert a not in rew and a not in term and a not in trunc
            assert not done & ended and done <= set(obs)  # each agent ends once, with its final observation
            ended |= done
            if done and set(env.agents) - done and handover is None:
                handover = (t, sorted(done), sorted(env.agents))
            if term["__all__"]:
                break
            assert env.agents  # the episode goes on while anyone is left
    finally:
        env.close()
    assert handover is not None and handover[1] == ["agent_0"] and handover[2] == ["agent_1"], handover
    assert term["__all__"] and ended == started == {"agent_0", "agent_1"}
