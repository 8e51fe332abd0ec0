"""The training loop: id handling across respawns, logging, checkpoints, resume, refusals; the test protocol.

Two tests use the constructed ``ToyRespawnEnv`` (method_harness.py), where every array reveals whose row it
is and rewards are set by hand: the frame pairing across respawns and the log's per-agent returns. The rest
run the real env (short episodes on the straight road or the intersection)."""
from __future__ import annotations

import csv
import json
from dataclasses import dataclass
from typing import ClassVar

import numpy as np
import pytest
import torch
from method_harness import (COLLISION_HEADER, FAST_TD3, TEST_EPISODE_HEADER, ToyRespawnEnv, check_frame_pairing,
                            csv_header)

from coin_sumo.methods.base import JointFrame, Method
from coin_sumo.methods.registry import make_method
from coin_sumo.rollout import build_frame
from coin_sumo.train import LOG_COLUMNS, CheckpointMismatchError, episode_seed, read_log, train

torch.set_num_threads(1)


@dataclass
class RecorderConfig:
    seed_actions: int = 0  #: unused; the contract wants a documented, defaulted config


class Recorder(Method):
    """A real (trivial) method: random actions, keeps every frame it is given, and every act() call."""

    name: ClassVar[str] = "recorder"
    summary: ClassVar[str] = "test method that records frames"
    Config: ClassVar[type] = RecorderConfig

    def __init__(self, obs_dim=91, state_dim=10, act_dim=2, config=None, device="cpu", seed=0):
        super().__init__(obs_dim, state_dim, act_dim, config, device, seed)
        self.rng = np.random.default_rng(seed)
        self.frames: list[JointFrame] = []
        self.acted: list[list[str]] = []

    def act(self, obs, agent_ids, states=None, deterministic=False):
        self.acted.append(list(agent_ids))
        return self.rng.uniform(-1, 1, (len(obs), 2)).astype(np.float32)

    def observe(self, frame):
        self.frames.append(frame)

    def update_due(self, env_steps):
        return False

    def update(self):
        return {}

    def state_dict(self):
        return {"rng": self.rng.bit_generator.state}

    def load_state_dict(self, state):
        self.rng.bit_generator.state = state["rng"]


def test_loop_never_pairs_one_agents_obs_with_anothers_next_obs(tmp_path):
    rec = Recorder()
    train(rec, "toy", 120, seed=1, out_dir=tmp_path, env_fn=lambda: ToyRespawnEnv(horizon=30))
    assert len(rec.frames) == 120
    ended: set[str] = set()
    spawned_total = ended_total = 0
    for k, f in enumerate(rec.frames):
        check_frame_pairing(f)  # obs/state/reward/action echo of every row belong to that row's id
        assert f.ids == rec.acted[k]  # the frame's rows are exactly the agents acted for
        if f.step == 0:
            ended = set()  # the toy env restarts its ids each episode
        assert not (set(f.ids) & ended), "an agent that ended came back"
        ended |= {a for a, d in zip(f.ids, f.dones, strict=True) if d}
        ended_total += int(f.dones.sum())
        if k + 1 < len(rec.frames) and rec.frames[k + 1].episode == f.episode:
            new = set(rec.frames[k + 1].ids) - set(f.ids)
            spawned_total += len(new)
            # agents that spawn during step k only appear from frame k+1 on, with their first obs
            assert all(rec.frames[k + 1].states[rec.frames[k + 1].ids.index(a), 1] == 0 for a in new)
    assert spawned_total > 50 and ended_total > 50  # the stream really had respawns


def test_pairing_check_can_fail():
    """The pairing check is not vacuous: a frame whose next obs are shuffled across agents is caught."""
    env = ToyRespawnEnv()
    obs_d, info_d = env.reset(seed=0)
    ids = list(env.agents)
    obs = np.stack([obs_d[a] for a in ids])
    states = np.stack([info_d[a]["state"] for a in ids])
    act = np.zeros((len(ids), 2), np.float32)
    out = env.step({a: act[i] for i, a in enumerate(ids)})
    good = build_frame(ids, obs, states, act, out)
    check_frame_pairing(good)
    bad = build_frame(ids, obs, states, act, out)
    bad.next_obs = bad.next_obs[::-1].copy()
    with pytest.raises(AssertionError):
        check_frame_pairing(bad)


def test_missing_agent_in_step_output_is_an_error():
    env = ToyRespawnEnv()
    obs_d, info_d = env.reset(seed=0)
    ids = list(env.agents)
    obs = np.stack([obs_d[a] for a in ids])
    states = np.stack([info_d[a]["state"] for a in ids])
    act = np.zeros((len(ids), 2), np.float32)
    nobs, rew, term, trunc, infos = env.step({a: act[i] for i, a in enumerate(ids)})
    del nobs[ids[1]]
    with pytest.raises(RuntimeError, match=f"no observation for agent '{ids[1]}'"):
        build_frame(ids, obs, states, act, (nobs, rew, term, trunc, infos))


def test_log_rows_and_episode_seeds(tmp_path):
    rec = Recorder()
    res = train(rec, "toy", 100, seed=7, out_dir=tmp_path, env_fn=lambda: ToyRespawnEnv(horizon=20))
    rows = read_log(tmp_path)
    assert list(rows[0]) == list(LOG_COLUMNS)
    assert [int(r["episode"]) for r in rows] == list(range(res["episodes"]))
    assert [int(r["episode_seed"]) for r in rows] == [episode_seed(7, k) for k in range(len(rows))]
    assert len({episode_seed(7, k) for k in range(100)}) == 100 and episode_seed(7, 0) != episode_seed(8, 0)
    # mean per-agent return: reward = agent index k for each step it lives (3 + k % 4 steps)
    first = [f for f in rec.frames if f.episode == 0]
    per_agent: dict[str, float] = {}
    for f in first:
        for a, r in zip(f.ids, f.rewards, strict=True):
            per_agent[a] = per_agent.get(a, 0.0) + float(r)
    assert float(rows[0]["mean_return"]) == pytest.approx(np.mean(list(per_agent.values())), rel=1e-5)
    assert int(rows[0]["complete"]) == 1 and int(rows[-1]["env_steps"]) == 100


def small_itd3(seed: int = 0, **kw) -> Method:
    return make_method("itd3", device="cpu", seed=seed, **{**FAST_TD3, "checkpoint_replay": True, **kw})


#: the real env, kept short: one agent on the straight road, episodes of at most 20 steps
STRAIGHT = {"horizon": 1, "max_agent_steps": 20}


def test_resume_continues_exactly(tmp_path):
    """Train 200 steps at once vs 100 + resume to 200 on the real env: identical parameters and log."""
    a = small_itd3()
    train(a, "straight", 200, seed=3, out_dir=tmp_path / "a", env_overrides=STRAIGHT, checkpoint_every=60)
    b = small_itd3()
    train(b, "straight", 100, seed=3, out_dir=tmp_path / "b", env_overrides=STRAIGHT, checkpoint_every=60)
    ckpt = torch.load(tmp_path / "b" / "checkpoint.pt", weights_only=True)
    assert ckpt["env_steps"] == 100 and ckpt["method"] == "itd3" and ckpt["scenario"] == "straight"
    b2 = small_itd3(seed=99)  # a fresh process would build the method anew: every state comes from the file
    res = train(b2, "straight", 200, seed=3, out_dir=tmp_path / "b", env_overrides=STRAIGHT, checkpoint_every=60)
    assert res["env_steps"] == 200 and res["resumed_from_env_steps"] == 100
    for pa, pb in zip(a.actor.parameters(), b2.actor.parameters(), strict=True):
        assert torch.equal(pa, pb)
    for pa, pb in zip(a.critic.parameters(), b2.critic.parameters(), strict=True):
        assert torch.equal(pa, pb)
    drop = {"wall_s"}  # this process's time; the update count goes on across the resume
    la = [{k: v for k, v in r.items() if k not in drop} for r in read_log(tmp_path / "a")]
    lb = [{k: v for k, v in r.items() if k not in drop} for r in read_log(tmp_path / "b")]
    assert la == lb and len(la) >= 10
    assert len({r["mean_return"] for r in la}) > 1  # the episodes differ: a shifted log would show


def test_checkpoint_from_another_method_or_scenario_is_refused(tmp_path):
    train(small_itd3(), "straight", 30, seed=0, out_dir=tmp_path, env_overrides={"horizon": 1, "max_agent_steps": 5})
    traco = make_method("traco", device="cpu", seed=0, **FAST_TD3)
    with pytest.raises(CheckpointMismatchError, match="written by method 'itd3', not 'traco'"):
        train(traco, "straight", 60, seed=0, out_dir=tmp_path)
    with pytest.raises(CheckpointMismatchError, match="on scenario 'straight', not 'bottleneck'"):
        train(small_itd3(), "bottleneck", 60, seed=0, out_dir=tmp_path)
    assert torch.load(tmp_path / "checkpoint.pt", weights_only=True)["env_steps"] == 30  # left as it was


def test_interrupted_log_rows_are_dropped_on_resume(tmp_path):
    train(Recorder(), "straight", 50, seed=0, out_dir=tmp_path, env_overrides=STRAIGHT)
    with open(tmp_path / "train_log.csv", "a", newline="") as fh:  # a row written after the last checkpoint
        csv.writer(fh).writerow([5] + [0] * (len(LOG_COLUMNS) - 1))
    train(Recorder(), "straight", 100, seed=0, out_dir=tmp_path, env_overrides=STRAIGHT)
    rows = read_log(tmp_path)
    assert [int(r["episode"]) for r in rows] == list(range(len(rows))) and int(rows[-1]["env_steps"]) == 100


def test_every_log_row_names_the_device_and_a_log_without_that_column_keeps_its_rows_on_resume(tmp_path):
    """Each row says where the networks ran (a job resumed on another node may run on another device);
    a log written before the column existed is resumed with its rows kept, their device left empty."""
    train(Recorder(), "straight", 50, seed=0, out_dir=tmp_path, env_overrides=STRAIGHT)
    rows = read_log(tmp_path)
    assert rows and {r["device"] for r in rows} == {"cpu"}
    with open(tmp_path / "train_log.csv", newline="") as fh:  # the same log as an older version wrote it
        old = [r[:-1] for r in csv.reader(fh)]
    assert old[0][-1] == "wall_s"
    with open(tmp_path / "train_log.csv", "w", newline="") as fh:
        csv.writer(fh).writerows(old)
    train(Recorder(), "straight", 100, seed=0, out_dir=tmp_path, env_overrides=STRAIGHT)
    after = read_log(tmp_path)
    assert [int(r["episode"]) for r in after] == list(range(len(after)))
    assert [r["device"] for r in after[:len(rows)]] == [""] * len(rows) and after[-1]["device"] == "cpu"
    assert int(after[-1]["env_steps"]) == 100


# ---- the real environment ----------------------------------------------------------------------
def test_real_env_frames_pair_each_agent_with_itself(tmp_path):
    """On the intersection with respawns: every row's next state is within one step's travel of its state."""
    rec = Recorder()
    train(rec, "intersection", 150, seed=0, out_dir=tmp_path, num_agents=12,
          env_overrides={"horizon": 120, "max_agent_steps": 60})
    all_ids = [a for f in rec.frames for a in f.ids]
    assert len(set(all_ids)) > 12  # agents ended and new ones spawned
    for f in rec.frames:
        speed = np.hypot(f.states[:, 4], f.states[:, 5])
        jump = np.hypot(*(f.next_states[:, :2] - f.states[:, :2]).T)
        assert (jump <= 0.1 * 23.0 + 0.5).all(), f"an agent jumped {jump.max():.1f} m in one step"
        assert (speed < 23.0).all()
        np.testing.assert_array_equal(f.obs.shape, (len(f), 91))


def test_evaluate_is_deterministic_and_records_trajectories():
    from coin_sumo.evaluate import evaluate

    m = small_itd3()
    over = {"horizon": 40, "max_agent_steps": 80}
    ev1 = evaluate(m, "intersection", [11, 12], num_agents=10, env_overrides=over)
    ev2 = evaluate(m, "intersection", [11, 12], num_agents=10, env_overrides=over)
    strip = lambda rows: [{k: repr(v) for k, v in r.items() if k != "wall_s"} for r in rows]  # noqa: E731
    assert strip(ev1["episodes"]) == strip(ev2["episodes"]) and ev1["trajectories"] == ev2["trajectories"]
    assert [r["seed"] for r in ev1["episodes"]] == [11, 12]
    for r in ev1["episodes"]:
        for k in ("success_rate", "collision_rate", "off_road_rate", "safety", "efficiency", "avg_travel_steps"):
            assert k in r
        assert r["agents_seen"] >= 10 and r["initial_agents"] == 10 and r["method"] == "itd3"


class FullThrottle(Recorder):
    """Drives straight ahead at full throttle: on a busy intersection this collides."""

    name: ClassVar[str] = "full-throttle"

    def act(self, obs, agent_ids, states=None, deterministic=False):
        return np.tile(np.array([0.0, 1.0], np.float32), (len(obs), 1))


def test_evaluate_trajectories_and_collision_points():
    from coin_sumo.evaluate import evaluate

    ev = evaluate(FullThrottle(), "intersection", [3], env_overrides={"horizon": 60, "max_agent_steps": 120})
    row = ev["episodes"][0]
    assert row["initial_agents"] == 30  # the intersection's default
    traj = ev["trajectories"][3]
    assert len(traj) == row["agents_seen"]
    for pts in traj.values():
        steps = [p[0] for p in pts]
        assert steps == list(range(steps[0], steps[0] + len(steps)))  # one point per step, no gaps
    assert len(ev["collisions"]) == row["num_collision"] > 0
    for c in ev["collisions"]:  # a collision point is the agent's position on its collision step (its last)
        assert traj[c["agent"]][-1] == (c["step"], c["x"], c["y"])


class FullLock(Recorder):
    """Steers to full lock at full throttle: every car leaves the road within a few seconds."""

    name: ClassVar[str] = "full-lock"

    def act(self, obs, agent_ids, states=None, deterministic=False):
        return np.tile(np.array([1.0, 1.0], np.float32), (len(obs), 1))


def test_evaluate_records_where_cars_left_the_road(tmp_path):
    """off_roads.csv beside collisions.csv: one point per car the env counted off the road, its last position."""
    from coin_sumo.evaluate import evaluate, write_evaluation

    ev = evaluate(FullLock(), "bottleneck", [4], env_overrides={"horizon": 1, "max_agent_steps": 80})
    row, traj = ev["episodes"][0], ev["trajectories"][4]
    assert row["num_off_road"] > 0 and len(ev["off_roads"]) == row["num_off_road"]
    for c in ev["off_roads"]:
        assert traj[c["agent"]][-1] == (c["step"], c["x"], c["y"])
    write_evaluation(ev, tmp_path, train_seed=0, test_seeds=[7])
    with open(tmp_path / "off_roads.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert csv_header(tmp_path / "off_roads.csv") == COLLISION_HEADER and len(rows) == row["num_off_road"]
    assert {r["test_seed"] for r in rows} == {"7"}


def test_cli_helpers_list_and_single_job_train(tmp_path, capsys):
    from coin_sumo.cli import build_parser

    parser = build_parser()
    args = parser.parse_args(["list"])
    assert args.func(args) == 0
    out = capsys.readouterr().out
    assert "itd3" in out and "traco" in out
    args = parser.parse_args(["train", "--method", "itd3", "--scenario", "straight", "--steps", "60", "--seed", "1",
                              "--out", str(tmp_path), "--device", "cpu", "--set", "buffer_size=5000",
                              "--set", "learning_starts=20", "--set", "batch_size=16", "--set", "hidden=32",
                              "--env", "horizon=10", "--env", "max_agent_steps=40", "--test-seeds", "5,6"])
    assert args.func(args) == 0
    assert (tmp_path / "checkpoint.pt").exists() and (tmp_path / "train_log.csv").exists()
    with open(tmp_path / "test_episodes.csv") as fh:
        rows = list(csv.DictReader(fh))
    # the job's schema: the train seed, and the test seeds, which coin-bench train resets with directly
    assert csv_header(tmp_path / "test_episodes.csv") == TEST_EPISODE_HEADER
    assert [(r["train_seed"], r["test_seed"], r["seed"]) for r in rows] == [("1", "5", "5"), ("1", "6", "6")]
    assert csv_header(tmp_path / "collisions.csv") == COLLISION_HEADER
    assert set(json.loads((tmp_path / "trajectories.json").read_text())) == {"5", "6"}



def test_load_trained_rebuilds_the_method_from_its_checkpoint(tmp_path):
    from coin_sumo.train import load_trained

    m = small_itd3(hidden=32)
    train(m, "straight", 80, seed=0, out_dir=tmp_path, env_overrides=STRAIGHT)
    m2 = load_trained(tmp_path / "checkpoint.pt", device="cpu")
    assert type(m2) is type(m) and m2.config == m.config
    obs = np.random.default_rng(0).uniform(0, 1, (4, 91)).astype(np.float32)
    np.testing.assert_array_equal(m.act(obs, list("abcd"), None, True), m2.act(obs, list("abcd"), None, True))


class GlobalDraws(Recorder):
    """A real (trivial) method that acts from the GLOBAL generators (python, numpy, torch) and keeps every draw."""

    name: ClassVar[str] = "global-draws"

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.draws: list[tuple[float, float, float]] = []

    def act(self, obs, agent_ids, states=None, deterministic=False):
        import random

        self.draws.append((random.random(), float(np.random.random()), float(torch.rand(1))))
        return np.random.uniform(-1, 1, (len(obs), 2)).astype(np.float32)


def test_resume_continues_the_global_random_streams(tmp_path):
    """A method drawing from python's, numpy's and torch's global generators: 100 steps + resume to 200 makes
    the same draws from step 101 on as one uninterrupted run of 200 (not the seed's first draws again)."""
    whole = GlobalDraws()
    train(whole, "straight", 200, seed=5, out_dir=tmp_path / "a", env_overrides=STRAIGHT)
    first = GlobalDraws()
    train(first, "straight", 100, seed=5, out_dir=tmp_path / "b", env_overrides=STRAIGHT)
    resumed = GlobalDraws()
    res = train(resumed, "straight", 200, seed=5, out_dir=tmp_path / "b", env_overrides=STRAIGHT)
    assert res["resumed_from_env_steps"] == 100 and len(first.draws) == 100 and len(resumed.draws) == 100
    assert first.draws == whole.draws[:100]
    assert resumed.draws == whole.draws[100:]
    assert resumed.draws[:5] != whole.draws[:5]  # a reseeded (not restored) stream would repeat these
