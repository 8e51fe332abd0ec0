"""Shared test harness for methods (SB3-style checks any registered method can be run through).

Helper modules, not a test file. Parametrise a test module over a factory ``make(seed, **cfg) -> Method``:

    from method_harness import check_runs_on_scenario, check_save_load_same_actions, ...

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
from coin_sumo.methods.presets import PRESETS

MethodFactory = Callable[..., Method]

#: small-but-real budgets so that every check stays fast on 2 shared cores
FAST_TD3 = dict(hidden=64, batch_size=32, buffer_size=20_000, warmup_transitions=64, learning_starts=64)

#: every method's learning test (``learn_straight``): name -> (config, env steps, env overrides), read from the
#: package's "straight" preset (coin_sumo/methods/presets.py; why each setting: docs/learning-tests.md)
LEARN_CASES: dict[str, tuple[dict[str, Any], int, dict[str, Any]]] = {
    name: (dict(p.method_config), p.env_steps, dict(p.env)) for name, p in PRESETS["straight"].items()}
#: train seeds the settings were not tuned on (they were tuned on 0-2), and twelve test episodes none of the
#: tuning used (204-215: six starting in each lane, the start from 3.5 m to 36 m along the road)
LEARN_SEEDS = (20, 21, 22)
LEARN_EVAL_SEEDS = tuple(range(204, 216))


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


def _acting_net(method: Method) -> torch.nn.Module:
    """The network that chooses the actions: TD3's ``actor`` or PPO's ``policy``."""
    net = getattr(method, "actor", None) or getattr(method, "policy", None)
    assert isinstance(net, torch.nn.Module), f"{method.name} has neither an actor nor a policy network"
    return net


def check_runs_on_scenario(make: MethodFactory, scenario: str, steps: int = 200, num_agents: int | None = None,
                           tmp: Path | None = None) -> dict[str, Any]:
    """A few hundred env steps on a real scenario: updates happen, they move the acting network and every
    trained parameter stays finite, and the log and checkpoint are well formed. A smoke run: it shows the
    method runs on the scenario, not that it learns (tests/test_learning.py does that)."""
    from coin_sumo.train import read_log, train

    method = make(0)
    acting = _acting_net(method)
    before = [p.detach().clone() for p in acting.parameters()]
    tmpdir = tempfile.TemporaryDirectory() if tmp is None else None
    out = Path(tmpdir.name if tmpdir else tmp) / f"{method.name}_{scenario}"
    res = train(method, scenario, steps, seed=0, out_dir=out, num_agents=num_agents,
                env_overrides=tiny_env_overrides(scenario), checkpoint_every=10**9)
    assert res["env_steps"] == steps
    assert res["updates"] > 0, "the method never updated within the smoke budget"
    after = list(acting.parameters())
    assert any(not torch.equal(a, b) for a, b in zip(before, after, strict=True)), "the updates left the acting network as built"
    modules = [m for m in vars(method).values() if isinstance(m, torch.nn.Module)]
    assert all(torch.isfinite(p).all() for m in modules for p in m.parameters()), "a trained parameter is not finite"
    rows = read_log(out)
    assert rows and all(np.isfinite(float(r["mean_return"])) for r in rows)
    assert (out / "checkpoint.pt").exists()
    torch.load(out / "checkpoint.pt", weights_only=True)
    if tmpdir:
        tmpdir.cleanup()
    return res


def check_losses_fall_on_a_fixed_batch(make: MethodFactory, updates: int = 100) -> dict[str, float]:
    """What training must do, on one batch held fixed: the critic's loss falls (TD3 family: the critic loss
    of a replay batch before and after ``updates`` updates; PPO family: each value head's squared error to
    the returns of the update's own batch), and for PPO the clipped surrogate of that batch falls below
    its value at the behaviour policy (0: the standardised advantages have mean 0)."""
    m = make(0)
    feed_random_frames(m, 60, n_agents=5, seed=1)
    if hasattr(m, "replay"):  # the TD3 family
        torch.manual_seed(0)
        batch = m.sample_batch()
        before = [float(m.critic_loss(batch)[0].detach()) for _ in range(3)]  # the target's noise varies it
        for _ in range(updates):
            m.update()
        after = float(m.critic_loss(batch)[0].detach())
        assert after < 0.9 * min(before), (before, after)  # measured falls: 13-62%
        return {"critic_before": min(before), "critic_after": after}
    m = make(0, num_epochs=10, lr=1e-3)  # the PPO family: ten passes over the one batch of the update, at the learning tests' lr
    feed_random_frames(m, 60, n_agents=5, seed=1)
    seen = []
    after_ppo = m.after_ppo
    m.after_ppo = lambda b, old: (seen.append(b), after_ppo(b, old))[1]  # keep the update's own batch
    old = copy.deepcopy(m)
    m.update()
    (batch,) = seen
    idx = torch.arange(len(batch))
    out = {}
    with torch.no_grad():
        for h in m.value_heads:
            out[f"{h}_before"] = float(((old.values[h](batch.crit_in) - batch.returns[h]) ** 2).mean())
            out[f"{h}_after"] = float(((m.values[h](batch.crit_in) - batch.returns[h]) ** 2).mean())
        out["surrogate_before"] = float(old.policy_loss(batch, idx)[0])
        out["surrogate_after"] = float(m.policy_loss(batch, idx)[0])
        for h in m.value_heads:  # measured falls at lr 1e-3: 2.4-4.3% with RLlib's normc init (value output layer at 0.01), 6-16% with the orthogonal one (synthetic rewards are mostly noise)
            assert out[f"{h}_after"] < 0.99 * out[f"{h}_before"], (h, out)
    assert abs(out["surrogate_before"]) < 1e-6 and out["surrogate_after"] < -1e-3, out
    return out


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
