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


def bare_acting(seed: int, **kw) -> list[int]:
    """How many vehicles act in each step of the bare-env episode under CONST."""
    env = coin_sumo.make_env("straight", **kw)
    env.reset(seed=seed)
    out = []
    try:
        while env.agents:
            out.append(len(env.agents))
            env.step({a: CONST for a in env.agents})
    finally:
        env.close()
    return out


def test_torchrl_pettingzoo_wrapper_runs_fixed_slots_and_alive_is_the_mask():
    pytest.importorskip("torchrl", reason="TorchRL is not installed (pip install -e '.[ecosystem]')")
    import torch
    from torchrl.envs.libs.pettingzoo import PettingZooWrapper

    ref, acting = bare_rewards(5, **KW), bare_acting(5, **KW)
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
    assert td.batch_size[0] == len(ref)  # the episode's length: a vehicle's done does not stop the rollout
    assert nxt["done"][:-1].sum() == 0 and nxt["done"][-1].all()
    np.testing.assert_allclose(nxt["slot", "reward"].sum(dim=(1, 2)).numpy(), ref, rtol=1e-5, atol=1e-4)
    # TorchRL's own mask marks the agents in env.agents: every slot, always (the slots never leave) ...
    assert td["slot", "mask"].all()
    # ... the mask of a step's transition is infos' alive at its root: the slots whose vehicle acted in it
    alive = td["slot", "info", "alive"]
    assert alive.shape == (len(ref), len(env.group_map["slot"])) and alive.sum(-1).tolist() == acting
    assert (nxt["slot", "reward"][..., 0][alive == 0] == 0).all()


def test_supersuit_vector_env_of_fixed_slots_in_two_processes():
    ss = pytest.importorskip("supersuit", reason="SuperSuit is not installed (pip install -e '.[ecosystem]')")

    kw = dict(KW, max_agent_steps=10)  # vehicles time out before the horizon: their slots' successors respawn
    refs = sorted(sum(bare_rewards(s, **kw)) for s in (0, 1))
    slots = FixedSlots(coin_sumo.make_env("straight", **kw))
    k = slots.capacity
    vec = ss.concat_vec_envs_v1(ss.pettingzoo_env_to_vec_env_v1(slots), 2, num_cpus=2, base_class="gymnasium")
    try:  # one env per worker process: libsumo's one simulation each
        assert vec.num_envs == 2 * k and vec.observation_space.shape == (91,)
        obs, _ = vec.reset(seed=0)
        assert obs.shape == (2 * k, 91)
        totals, ended, vehicle_ends = np.zeros(2), np.zeros(2, bool), 0
        for _ in range(200):
            obs, rew, term, trunc, infos = vec.step(np.tile(CONST, (vec.num_envs, 1)))
            totals += np.where(ended, 0.0, rew.reshape(2, k).sum(axis=1))
            slot_done = (term | trunc).reshape(2, k)
            done = slot_done.all(axis=1)  # every slot is done only at its env's end
            vehicle_ends += int((slot_done.any(axis=1) & ~done & ~ended).sum())  # a vehicle's end: its slot's done
            ended |= done
            if ended.all():
                break
    finally:
        vec.close()
    assert ended.all() and vehicle_ends > 0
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
            if term["__all__"] or trunc["__all__"]:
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
        started, ended, sums = {"agent_0"}, set(), {}
        for t in range(1, 400):
            obs, rew, term, trunc, infos = env.step({a: CONST for a in env.agents})
            done = {a for a in rew if term.get(a) or trunc.get(a)}
            for a, r in rew.items():
                sums[a] = sums.get(a, 0.0) + r
            for a in done:  # the vehicle's own return, for logging before the whole episode ends
                assert infos[a]["vehicle_return"] == pytest.approx(sums[a], rel=1e-9)
            assert not any("vehicle_return" in infos[a] for a in set(infos) - done)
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


# -- GAE across a vehicle's end -------------------------------------------------------------------------
GAE_KW = dict(num_agents=6, horizon=40, max_agent_steps=12)  # bottleneck: collisions, off-road and timeouts


def _runs(actor: np.ndarray) -> list[tuple[int, list[int]]]:
    """(slot, steps) of each vehicle's stay in a slot, from actor[t, slot] = the vehicle acting (-1: none)."""
    out = []
    for j in range(actor.shape[1]):
        t = 0
        while t < actor.shape[0]:
            if actor[t, j] < 0:
                t += 1
                continue
            ts = [t]
            while ts[-1] + 1 < actor.shape[0] and actor[ts[-1] + 1, j] == actor[t, j]:
                ts.append(ts[-1] + 1)
            out.append((j, ts))
            t = ts[-1] + 1
    return out


def _own_advantages(rew, val, boot, gamma) -> np.ndarray:
    """lambda = 1: a vehicle's own rewards discounted to its end plus gamma x the bootstrap there, minus V."""
    g, out = boot, np.zeros(len(rew))
    for i in reversed(range(len(rew))):
        g = rew[i] + gamma * g
        out[i] = g - val[i]
    return out


def test_sb3_ppo_gae_stops_at_each_vehicles_end():
    """SB3's own rollout collection (PPO, SuperSuit's vector env over the slots): each advantage equals the acting
    vehicle's own discounted rewards (a timeout bootstrapped from its terminal_observation), computed apart."""
    ss = pytest.importorskip("supersuit", reason="SuperSuit is not installed (pip install -e '.[ecosystem]')")
    pytest.importorskip("stable_baselines3", reason="Stable-Baselines3 is not installed (pip install -e '.[ecosystem]')")
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import BaseCallback

    class Record(BaseCallback):
        def _on_step(self) -> bool:
            self.steps.append((self.locals["rewards"].copy(), self.locals["dones"].copy(), self.locals["infos"]))
            return True

    gamma, n_steps = 0.9, 45
    slots = FixedSlots(coin_sumo.make_env("bottleneck", seed=4, **GAE_KW))  # SuperSuit's vector env has no seed()
    vec = ss.concat_vec_envs_v1(ss.pettingzoo_env_to_vec_env_v1(slots), 1, num_cpus=0, base_class="stable_baselines3")
    try:
        torch.manual_seed(0)
        model = PPO("MlpPolicy", vec, n_steps=n_steps, batch_size=60, gamma=gamma, gae_lambda=1.0,
                    device="cpu")
        rec = Record()
        rec.steps = []
        _, callback = model._setup_learn(n_steps * vec.num_envs, rec)
        first_infos = [dict(i) for i in vec.reset_infos]
        assert model.collect_rollouts(model.env, callback, model.rollout_buffer, n_steps)
    finally:
        vec.close()
    buf = model.rollout_buffer
    infos = [first_infos] + [r[2] for r in rec.steps]
    actor = np.array([[int(i["vehicle"]) if i["alive"] else -1 for i in row] for row in infos[:-1]])
    checked = ends = timeouts = 0
    for j, ts in _runs(actor):
        last = rec.steps[ts[-1]]
        if not last[1][j]:
            continue  # still driving when the buffer ends
        info = last[2][j]
        boot = 0.0
        if info["TimeLimit.truncated"]:
            timeouts += 1
            with torch.no_grad():
                boot = float(model.policy.predict_values(model.policy.obs_to_tensor(info["terminal_observation"])[0]))
        want = _own_advantages([rec.steps[t][0][j] for t in ts], buf.values[ts, j], boot, gamma)
        np.testing.assert_allclose(buf.advantages[ts, j], want, rtol=1e-4, atol=1e-4)
        checked += len(ts)
        ends += 1
    reused = max(len([r for r in _runs(actor) if r[0] == j]) for j in range(actor.shape[1]))
    assert ends > 3 and timeouts > 0 and reused > 1, (ends, timeouts, reused)


def test_torchrl_gae_stops_at_each_vehicles_end():
    """TorchRL's generalized_advantage_estimate over a PettingZooWrapper rollout of the slots, per slot, with a
    value that depends on the observation: each vehicle's advantages are its own (a timeout bootstrapped from
    infos' final_observation, where TorchRL's next observation is already the next vehicle's first)."""
    pytest.importorskip("torchrl", reason="TorchRL is not installed (pip install -e '.[ecosystem]')")
    import torch
    from torchrl.envs.libs.pettingzoo import PettingZooWrapper
    from torchrl.objectives.value.functional import generalized_advantage_estimate

    gamma = 0.9
    env = PettingZooWrapper(env=FixedSlots(coin_sumo.make_env("bottleneck", **GAE_KW)), use_mask=True,
                            done_on_any=False)
    try:
        env.set_seed(4)
        gen = torch.Generator().manual_seed(0)

        def policy(td):
            shape = (*td["slot", "observation"].shape[:-1], 2)
            td["slot", "action"] = torch.rand(shape, generator=gen) * 2 - 1
            return td

        td = env.rollout(max_steps=500, policy=policy, break_when_any_done=True)
    finally:
        env.close()

    def value(obs):
        return 3.0 + obs.sum(-1, keepdim=True)

    nxt = td["next", "slot"]
    trunc, term, done = nxt["truncated"], nxt["terminated"], nxt["done"]
    next_obs = torch.where(trunc, nxt["info", "final_observation"], nxt["observation"])  # a timeout's own last
    v, nv = value(td["slot", "observation"]), value(next_obs)
    # time on dim -2: [slot, T, 1]
    adv, _ = generalized_advantage_estimate(gamma, 1.0, v.transpose(0, 1), nv.transpose(0, 1),
                                            nxt["reward"].transpose(0, 1), done.transpose(0, 1),
                                            term.transpose(0, 1), time_dim=-2)
    adv = adv.transpose(0, 1)[..., 0].double().numpy()
    info = td["slot", "info"]
    actor = torch.where(info["alive"] > 0, info["vehicle"], -1).numpy()
    ends = timeouts = 0
    for j, ts in _runs(actor):
        timeout = bool(trunc[ts[-1], j]) and not bool(term[ts[-1], j])  # the episode's end truncates all slots
        boot = float(nv[ts[-1], j]) if timeout else 0.0
        timeouts += timeout
        ends += bool(done[ts[-1], j])
        want = _own_advantages(nxt["reward"][ts, j, 0].double().numpy(), v[ts, j, 0].double().numpy(), boot, gamma)
        np.testing.assert_allclose(adv[ts, j], want, rtol=1e-4, atol=1e-3)
    assert ends > 3 and timeouts > 0


def test_benchmarl_mappo_trains_on_a_coin_sumo_task(tmp_path):
    """BenchMARL (its own venv: it pins torchrl < 0.12) runs MAPPO for 2 iterations on the straight-road task, two
    envs per worker in one process (libsumo and TraCI), and updates the policy."""
    pytest.importorskip("benchmarl", reason="BenchMARL is not installed (pip install -e '.[benchmarl]', its own venv)")
    import torch
    from benchmarl.algorithms import MappoConfig
    from benchmarl.experiment import Experiment, ExperimentConfig
    from benchmarl.models.mlp import MlpConfig

    from coin_sumo.wrappers.benchmarl import CoinSumoTask

    task = CoinSumoTask.STRAIGHT.get_task(config={"num_agents": 2, "horizon": 20, "max_agent_steps": 15})
    cfg = ExperimentConfig.get_from_yaml()
    cfg.max_n_frames, cfg.on_policy_collected_frames_per_batch, cfg.on_policy_n_envs_per_worker = 120, 60, 2
    cfg.on_policy_n_minibatch_iters, cfg.on_policy_minibatch_size = 1, 30
    cfg.evaluation, cfg.loggers, cfg.checkpoint_interval, cfg.create_json, cfg.render = False, [], 0, False, False
    cfg.sampling_device = cfg.train_device = cfg.buffer_device = "cpu"
    cfg.save_folder = str(tmp_path)
    exp = Experiment(task=task, algorithm_config=MappoConfig.get_from_yaml(), model_config=MlpConfig.get_from_yaml(),
                     critic_model_config=MlpConfig.get_from_yaml(), seed=0, config=cfg)
    before = {k: v.clone() for k, v in exp.policy.state_dict().items() if isinstance(v, torch.Tensor)}
    exp.run()
    after = exp.policy.state_dict()
    assert exp.n_iters_performed == 2 and exp.total_frames == 120
    assert all(torch.isfinite(after[k]).all() for k, v in before.items() if v.is_floating_point())
    assert any(not torch.equal(before[k], after[k]) for k in before)


def test_rllib_example_prints_the_ended_vehicles_returns_from_its_first_iteration():
    pytest.importorskip("ray.rllib", reason="RLlib is not installed (pip install -e '.[ecosystem]')")
    pytest.importorskip("tree", reason="RLlib needs dm-tree (pip install -e '.[ecosystem]')")
    import re
    import subprocess
    import sys
    from pathlib import Path

    example = Path(__file__).resolve().parents[1] / "examples" / "rllib_ppo.py"
    out = subprocess.run([sys.executable, str(example), "--iterations", "1", "--horizon", "40", "--num-agents", "6",
                          "--max-agent-steps", "60", "--batch", "200"], capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-2000:]
    m = re.search(r"iteration 1: .*vehicles ended (\d+), their mean return (\S+),", out.stdout)
    assert m and int(m[1]) > 0 and np.isfinite(float(m[2])), out.stdout
