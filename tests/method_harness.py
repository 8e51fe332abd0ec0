"""Shared test harness for methods (SB3-style checks any registered method can be run through).

Helper modules, not a test file. Parametrise a test module over a factory ``make(seed, **cfg) -> Method``:

    from method_harness import check_trains_on_scenario, check_save_load_same_actions, ...

and call the checks. ``ToyRespawnEnv`` is a tiny hand-written PettingZoo-style ParallelEnv with
constructed ids, agents leaving and spawning every few steps and a shuffled agent order, whose
observations encode each agent's identity and own step count, so tests can prove that the loop pairs
every agent's obs with ITS OWN next obs (it is a constructed test env, not a simulator mock).
"""
from __future__ import annotations

import copy
import io
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch

from coin_sumo.bench.perf.frames import feed_synthetic_frames
from coin_sumo.methods.base import OBS_DIM, STATE_DIM, JointFrame, Method

MethodFactory = Callable[..., Method]

#: small-but-real budgets so that every check stays fast on 2 shared cores
FAST_TD3 = dict(hidden=64, batch_size=32, buffer_size=20_000, warmup_transitions=64, learning_starts=64)

#: the small learning task: one agent on the 100 m "straight" road, episodes of <= 100 steps (no respawn).
#: Success needs about full throttle from the first slots (91 m in 10 s) and the lane kept to +-0.8 m, so
#: the policy must steer back, not just hold the wheel: a constant steering of 0.02 of lock leaves the
#: road within 50 m. What made about half the seeds fail with the earlier settings (exploration noise
#: 0.3, actor lr 1e-3, PyTorch's default output init): the untrained actor steers a constant few tenths of
#: lock, every early trajectory ends off the road (-5) while standing still earns 0, so the critic prefers
#: braking, and the actor runs into its tanh's saturation (Adam rescales the vanishing gradient there) and
#: stays: failing seeds gave the SAME action on all six test episodes (e.g. full brake and full lock, or
#: 0.02 of lock at 0.7 throttle), a policy that no longer reads its observation. The fixes: the actor's
#: output layer starts near 0 (``actor_init_scale``, DDPG's 3e-3), so it first drives straight; noise 0.1
#: (0.3 of lock, the old noise, leaves the lane in about 2 s); a slower actor (3e-4) and the paper's
#: target noise (0.1). Per-seed results in tests/test_learning.py.
#: Second round, after feature 8 became MetaDrive's lane-relative offset (the absolute lateral position,
#: which decides when the car leaves the road, is now only in the edge distances / 18 m): at the settings
#: above ITD3 learned on 0 of 4 seeds. A probe of the critic showed why: after 4,000 updates its Q values
#: were 1-4 where successful returns are 80-100 (Polyak tau 0.005 lets about 20 target "iterations" pass
#: in 4,000 updates) and nearly linear in the steering, so the actor's steering wandered to full lock and
#: back; the cars left the road, then stood still. What helped, measured on seeds 0-7: tau 0.05 (values
#: propagate 10x faster), exploration noise of std 0.2 correlated in time (``exploration_noise_rho`` 0.9,
#: a drift of about 1 s as DDPG's Ornstein-Uhlenbeck noise, instead of a jitter that averages out), and
#: for ITD3 four gradient steps per env step.
LEARN_TD3 = dict(hidden=64, batch_size=64, buffer_size=20_000, warmup_transitions=300, learning_starts=300,
                 policy_delay=2, actor_lr=3e-4, critic_lr=1e-3, exploration_noise=0.2, exploration_noise_rho=0.9,
                 target_noise=0.1, tau=0.05, actor_init_scale=3e-3)
#: Third round of settings, ITD3 (tests/test_learning.py, "Why a TD3 seed fails, fourth round": why its seeds
#: still failed, found with a probe of the critic's hidden units and its slope dQ/dthrottle over the replay):
#: three different failures. (1) A dead critic: the inputs barely vary on a
#: lone straight road (72 lidar beams read 1, the route features are constant), so each ReLU unit of the
#: critic's first layer is on for every sample or for none (44% none at init), and at critic lr 1e-3 Adam
#: pushed the rest off within ~800 updates (ITD3 seed 2: 0 of 64 units alive at env step 1,100); a constant
#: critic gives the actor no gradient, and it parked at full brake. The paper's critic lr, 3e-4, keeps about
#: a third alive. (2) A parked actor: even with a live critic, an early noisy critic slope drove the throttle
#: deep into tanh's saturation at full brake (pre-activation 5-10), where neither the critic's gradient nor
#: the exploration noise (std 0.2 after the tanh) can bring it back, and a car that never moves teaches the
#: critic nothing: ``actor_preact_l2`` 0.01 (rlkit's DDPG pre-activation penalty) keeps the pre-activation
#: near the bound instead of far past it. (3) The late decay (ITD3 seed 4: all training episodes successful
#: from env step 1,858, full brake at 5,000): at gamma 0.99 the critic's slope in throttle turned negative at
#: every speed above 30 km/h while its values were still rising towards the returns, and the saturated actor
#: flipped to full brake within ~150 env steps; gamma 0.95 (a 2 s horizon, the PPO settings' too) keeps the
#: slope positive (gamma 0.95 alone, at 10,000 steps: 5 of 6 seeds at 100%, the sixth the dead critic of (1)).
#: Left: seeds 6 and 7 (0% and 17%) drive at full throttle and weave off the road at speed, a steering
#: failure not yet understood. Per-seed results for each change in tests/test_learning.py.
#: ITD3's network is small enough for four gradient steps per env step (4 of 6 seeds learned, against 3 of 8
#: with one); with the third round's three changes it learned on 10 of 12 seeds. TraCo and COIN keep
#: LEARN_TD3: at their one gradient step per env step the same three changes made them worse (TraCo 2 of 6
#: seeds, 0/0/100/100/0/50; COIN 3 of 6, 83/0/100/0/100/17; against 5 of 6 and 3 of 3): with a quarter of
#: ITD3's critic updates, the slower critic (3e-4) does not get there in 5,000 env steps
LEARN_ITD3 = dict(LEARN_TD3, gradient_steps=4, gamma=0.95, critic_lr=3e-4, actor_preact_l2=0.01)
LEARN_STEPS = 5000
LEARN_ENV = {"horizon": 1, "max_agent_steps": 100}
#: COIN's learning test keeps the narrow widths explicitly (the paper's 256 would only slow it down)
LEARN_COIN = dict(LEARN_TD3, local_hidden=32, gat_dim=64, gat_mlp_hidden=32, node_feat_dim=128)
#: the same road for the PPO family, with 15 s instead of 10 s to reach its end (a policy that drives
#: straight but not yet at full throttle still counts; the untrained one does not move). PPO settings for
#: a small budget: 200-step rollouts, 10 epochs at lr 1e-3, no value clip, a smaller initial std (0.37)
#: and a shorter horizon (gamma 0.95, lambda 0.9); CoPO's 1M-step defaults would barely move here.
#: What made seeds fail before: 8000 steps (40 updates) were too few (the policies still steered a
#: constant 0.02-0.08 of lock off the road while their training success was rising), and without the
#: KL penalty (kl_coeff 0) 10 epochs at lr 1e-3 let the policy collapse late in training (MFPO seed 1
#: reached 53% training success, then its mean steering ran to 0.86 of lock: 0% at the end). With
#: RLlib's adaptive KL penalty (CoPO's default, 0.2 towards KL 0.01) kept, those seeds learn.
#: Second round (feature 8 lane-relative): half the runs solved only one of the two lanes. Their last
#: policies wove across both lanes with a growing swing (from the right lane they crossed the left one and
#: left the road), and the training episodes' success jumped between 0 and 100 up to the end: the last
#: policy is a snapshot of one still moving at lr 1e-3. Decaying the learning rate to 0 over the run (CleanRL's anneal_lr,
#: ``lr_anneal_updates`` = the run's 80 updates) gave 11 of 12 runs at >= 80% (t1, AMD EPYC), against 6 of 12;
#: the one left (MFPO seed 1, 50%) still weaves.
#: Tried and not kept (IPPO, seeds 0-2): a smaller initial std (-1.6) 50/100/50; 24,000 steps 100/50/67;
#: both 50/0/50.
LEARN_PPO_STEPS = 16_000
LEARN_PPO = dict(hidden=64, batch_size=200, minibatch_size=50, num_epochs=10, lr=1e-3, init_log_std=-1.0,
                 kl_coeff=0.2, vf_clip=0.0, gamma=0.95, lam=0.9, lr_anneal_updates=LEARN_PPO_STEPS // 200)
LEARN_ENV_PPO = {"horizon": 1, "max_agent_steps": 150}
#: every method's learning test: name -> (config, env steps, env overrides); the seeds each one trains
LEARN_CASES: dict[str, tuple[dict[str, Any], int, dict[str, Any]]] = {
    "itd3": (LEARN_ITD3, LEARN_STEPS, LEARN_ENV),
    # TraCo with the PPO family's 15 s to reach the end: 5 of 6 seeds learned (AMD EPYC, t1), against 1-2 of 3
    # with 10 s (ITD3 did worse with 15 s: 3 of 6, against 4 of 6, so it keeps 10 s)
    "traco": (LEARN_TD3, LEARN_STEPS, LEARN_ENV_PPO),
    "coin": (LEARN_COIN, LEARN_STEPS, LEARN_ENV),
    **{name: (LEARN_PPO, LEARN_PPO_STEPS, LEARN_ENV_PPO) for name in ("ippo", "cppo", "mfpo", "copo")},
}
LEARN_SEEDS = (0, 1, 2)


# ---- a constructed env with respawning agents ---------------------------------------------------
class ToyRespawnEnv:
    """Agents with constructed ids ``toy_<k>``; agent k lives ``3 + k % 4`` steps (terminated, or truncated
    when k % 3 == 0), and each step ``1 + t % 2`` new agents spawn while t < horizon.

    obs[a] = [k / 1000, own step / 1000, last action[0], last action[1], 0...]; state[a] = [k, own step,
    ...]; reward = k (so every per-agent array reveals whose it is). The agent order is shuffled every
    step. ``step`` raises ValueError unless actions are given for exactly ``self.agents`` (as the real env).
    """

    metadata = {"name": "toy_respawn_v0"}

    def __init__(self, horizon: int = 20, initial: int = 3, seed: int = 0) -> None:
        self.horizon, self.initial = horizon, initial
        self.rng = np.random.default_rng(seed)
        self.agents: list[str] = []
        self.possible_agents = [f"toy_{k}" for k in range(10_000)]

    def _obs(self, a: str) -> np.ndarray:
        o = np.zeros(OBS_DIM, np.float32)
        o[0], o[1] = self.kid[a] / 1000.0, self.age[a] / 1000.0
        o[2:4] = self.last_action[a]
        return o

    def _state(self, a: str) -> np.ndarray:
        s = np.zeros(STATE_DIM, np.float32)
        s[0], s[1], s[2] = self.kid[a], self.age[a], 1.0
        return s

    def _spawn(self) -> str:
        k = self.next_k
        self.next_k += 1
        a = f"toy_{k}"
        self.kid[a], self.age[a], self.last_action[a] = k, 0, np.zeros(2, np.float32)
        self.agents.append(a)
        self.seen.append(a)
        return a

    def reset(self, seed: int | None = None, options: Any = None) -> tuple[dict, dict]:
        if seed is not None:
            self.rng = np.random.default_rng(seed)
        self.t, self.next_k = 0, 0
        self.kid, self.age, self.last_action, self.agents, self.seen = {}, {}, {}, [], []
        self.outcomes: dict[str, str] = {}
        for _ in range(self.initial):
            self._spawn()
        return ({a: self._obs(a) for a in self.agents},
                {a: {"state": self._state(a)} for a in self.agents})

    def step(self, actions: dict[str, np.ndarray]) -> tuple[dict, dict, dict, dict, dict]:
        if set(actions) != set(self.agents):
            raise ValueError(f"actions for {sorted(set(actions) ^ set(self.agents))} do not match the agents")
        obs, rew, term, trunc, infos = {}, {}, {}, {}, {}
        acted = list(self.agents)
        remaining = []
        for a in acted:
            self.age[a] += 1
            self.last_action[a] = np.asarray(actions[a], np.float32)[:2]
            k = self.kid[a]
            ended = self.age[a] >= 3 + k % 4
            obs[a], rew[a] = self._obs(a), float(k)
            term[a] = ended and k % 3 != 0
            trunc[a] = ended and k % 3 == 0
            infos[a] = {"state": self._state(a)}
            if ended:
                self.outcomes[a] = infos[a]["outcome"] = "success" if term[a] else "timeout"
            else:
                remaining.append(a)
        g = float(np.mean([rew[a] for a in acted]))
        for a in acted:
            infos[a]["global_reward"] = g
        self.agents = remaining
        self.t += 1
        if self.t < self.horizon:
            for _ in range(1 + self.t % 2):
                a = self._spawn()
                obs[a], rew[a], term[a], trunc[a] = self._obs(a), 0.0, False, False
                infos[a] = {"state": self._state(a), "spawned": True}
        self.rng.shuffle(self.agents)
        return obs, rew, term, trunc, infos

    def episode_metrics(self) -> dict[str, float]:
        n = max(len(self.outcomes), 1)
        succ = sum(o == "success" for o in self.outcomes.values())
        return {"success_rate": 100.0 * succ / n, "collision_rate": 0.0, "off_road_rate": 0.0, "safety": 0.0,
                "efficiency": float(succ), "avg_travel_steps": 0.0}

    def close(self) -> None:
        pass


def check_frame_pairing(frame: JointFrame) -> None:
    """Every row's next obs/state/reward/action echo belong to the same agent as its obs (ToyRespawnEnv)."""
    kid = np.array([int(a.split("_")[1]) for a in frame.ids])
    np.testing.assert_allclose(frame.obs[:, 0], kid / 1000.0, rtol=0, atol=1e-7)
    np.testing.assert_allclose(frame.next_obs[:, 0], kid / 1000.0, rtol=0, atol=1e-7)
    np.testing.assert_allclose(frame.next_obs[:, 1] - frame.obs[:, 1], 1 / 1000.0, atol=1e-6)
    np.testing.assert_array_equal(frame.states[:, 0], kid)
    np.testing.assert_array_equal(frame.next_states[:, 0], kid)
    np.testing.assert_array_equal(frame.next_states[:, 1], frame.states[:, 1] + 1)
    np.testing.assert_array_equal(frame.rewards, kid.astype(np.float32))
    np.testing.assert_allclose(frame.next_obs[:, 2:4], frame.actions, atol=1e-7)


def csv_rows(path: Path, drop: tuple[str, ...] = ("wall_s",)) -> list[dict[str, str]]:
    """The rows of a store CSV as dicts of strings, without the columns that differ between identical runs
    (wall time), so two runs' files compare with ``==``."""
    import csv

    with open(path) as fh:
        out = list(csv.DictReader(fh))
    for r in out:
        for k in drop:
            r.pop(k, None)
    return out


#: the header of every test_episodes.csv / sweep.csv, written out by hand (the job's and ``coin-bench train``'s
#: alike): the one schema the store, the report and ``coin-bench replay`` read
TEST_EPISODE_HEADER = ["method", "scenario", "train_seed", "test_seed", "initial_agents", "seed", "steps",
                       "agents_seen", "wall_s", "success_rate", "collision_rate", "off_road_rate", "safety",
                       "efficiency", "avg_travel_steps", "num_finished", "num_success", "num_collision",
                       "num_off_road", "num_timeout", "env_steps"]
#: the header of every collisions.csv
COLLISION_HEADER = ["test_seed", "seed", "agent", "step", "x", "y"]


def csv_header(path: Path) -> list[str]:
    """The first line of a CSV file, split."""
    return Path(path).read_text().splitlines()[0].split(",")


# ---- SB3-style checks, reusable for any method -----------------------------------------------
def tiny_env_overrides(scenario: str) -> dict[str, Any]:
    """Short episodes for smoke runs on the real scenarios."""
    return {"horizon": 60, "max_agent_steps": 80}


def check_trains_on_scenario(make: MethodFactory, scenario: str, steps: int = 200, num_agents: int | None = None,
                             tmp: Path | None = None) -> dict[str, Any]:
    """A few hundred env steps on a real scenario, with updates happening, and a well-formed log."""
    from coin_sumo.train import read_log, train

    method = make(0)
    tmpdir = tempfile.TemporaryDirectory() if tmp is None else None
    out = Path(tmpdir.name if tmpdir else tmp) / f"{method.name}_{scenario}"
    res = train(method, scenario, steps, seed=0, out_dir=out, num_agents=num_agents,
                env_overrides=tiny_env_overrides(scenario), checkpoint_every=10**9)
    assert res["env_steps"] == steps
    assert res["updates"] > 0, "the method never updated within the smoke budget"
    rows = read_log(out)
    assert rows and all(np.isfinite(float(r["mean_return"])) for r in rows)
    assert (out / "checkpoint.pt").exists()
    torch.load(out / "checkpoint.pt", weights_only=True)
    if tmpdir:
        tmpdir.cleanup()
    return res


def feed_random_frames(method: Method, n_frames: int = 40, n_agents: int = 5, seed: int = 0) -> None:
    """Observe synthetic frames of 1..``n_agents`` agents with plausible states (a constructed stream, for
    unit-level checks): the perf harness's generator, with this harness's spread (30 m) and 10% endings."""
    feed_synthetic_frames(method, n_frames, n_agents, seed, min_agents=1)


def check_save_load_same_actions(make: MethodFactory) -> None:
    """After some updates, state_dict -> torch.save -> torch.load(weights_only) -> a fresh instance acts identically."""
    m = make(0)
    feed_random_frames(m, 60)
    for _ in range(7):
        m.update()
    buf = io.BytesIO()
    torch.save(m.state_dict(), buf)
    buf.seek(0)
    m2 = make(123)  # another seed: every weight must come from the checkpoint
    m2.load_state_dict(torch.load(buf, weights_only=True))
    obs = np.random.default_rng(5).uniform(0, 1, (9, OBS_DIM)).astype(np.float32)
    states = np.zeros((9, STATE_DIM), np.float32)  # for methods that act on the live agents' states (TraCo)
    states[:, :2] = np.random.default_rng(6).uniform(-30, 30, (9, 2))  # some within 40 m of each other
    states[:, 2] = 1.0
    ids = [f"x{i}" for i in range(9)]
    np.testing.assert_array_equal(m.act(obs, ids, states, deterministic=True), m2.act(obs, ids, states, deterministic=True))
    # the exploration stream resumes identically too
    np.testing.assert_array_equal(m.act(obs, ids, states, deterministic=False),
                                  m2.act(obs, ids, states, deterministic=False))


def check_same_seed_same_updates(make: MethodFactory, n_updates: int = 6) -> None:
    """Two instances with one seed, fed the same frames, give identical losses and parameters; another seed differs."""
    def run(seed: int) -> tuple[list[dict[str, float]], list[torch.Tensor]]:
        m = make(seed)
        feed_random_frames(m, 50)
        stats = [m.update() for _ in range(n_updates)]
        params = [p.detach().clone() for mod in _modules(m) for p in mod.parameters()]
        return stats, params

    s1, p1 = run(3)
    s2, p2 = run(3)
    assert s1 == s2
    assert len(p1) == len(p2) and all(torch.equal(a, b) for a, b in zip(p1, p2, strict=True))
    _, p3 = run(4)
    assert not all(torch.equal(a, b) for a, b in zip(p1, p3, strict=True)), "the seed has no effect"


def _modules(m: Method) -> list[torch.nn.Module]:
    return [v for v in vars(m).values() if isinstance(v, torch.nn.Module)]


def untrained_and_trained_success(make: MethodFactory, train_steps: int, eval_seeds: list[int],
                                  tmp: Path, env_overrides: dict[str, Any] | None = None,
                                  seed: int = 0) -> tuple[float, float]:
    """Success rate (%) on "straight" of an untrained policy and of the same policy after ``train_steps``
    (``seed`` is both the method's seed and the train seed)."""
    from coin_sumo.evaluate import evaluate
    from coin_sumo.train import train

    m = make(seed)
    before = evaluate(copy.deepcopy(m), "straight", eval_seeds, env_overrides=env_overrides, record_trajectories=False)
    train(m, "straight", train_steps, seed=seed, out_dir=tmp, env_overrides=env_overrides, checkpoint_every=10**9)
    after = evaluate(m, "straight", eval_seeds, env_overrides=env_overrides, record_trajectories=False)

    def mean_success(ev: dict[str, Any]) -> float:
        return float(np.mean([r["success_rate"] for r in ev["episodes"]]))

    return mean_success(before), mean_success(after)


def learn_straight(name: str, seed: int, config: dict[str, Any], train_steps: int, env_overrides: dict[str, Any],
                   threads: int = 1, eval_seeds: tuple[int, ...] = tuple(range(100, 106))) -> tuple[float, float]:
    """One seed of a learning test, runnable in a worker process: (success before, after) in %.

    ``threads`` sizes torch's pool AND numba's (COIN's parallel GAT kernels): with numba's default of a
    thread per core, two COIN workers on 2 cores ran several times slower."""
    from coin_sumo.methods.registry import make_method
    from coin_sumo.threads import set_threads

    set_threads(threads)
    with tempfile.TemporaryDirectory() as d:
        return untrained_and_trained_success(lambda s: make_method(name, device="cpu", seed=s, **config), train_steps,
                                             list(eval_seeds), Path(d), env_overrides, seed=seed)
