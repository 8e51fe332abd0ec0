"""The env as a PettingZoo ParallelEnv: API conformance, determinism, bad input, rendering."""
from __future__ import annotations

import shutil

import numpy as np
import pytest
from pettingzoo.test import parallel_api_test

import coin_sumo
from coin_sumo.env import OBS_DIM, STATE_DIM, ActionError
from coin_sumo.scenarios import UnknownScenarioError
from coin_sumo.sim.geometry import NetworkFileError

BENCH = ["intersection", "roundabout", "bottleneck"]


@pytest.mark.filterwarnings("ignore:No agents present but not all possible_agents")  # ids are reserved ahead
@pytest.mark.filterwarnings("ignore:reset option 'options' ignored")  # the API test's own probe of reset
@pytest.mark.parametrize("scenario", BENCH)
def test_parallel_api(make, scenario):
    env = make(scenario, horizon=150, max_agent_steps=200)
    parallel_api_test(env, num_cycles=400)


@pytest.mark.parametrize("scenario", BENCH)
def test_observation_and_state_layout(make, scenario):
    env = make(scenario)
    obs, infos = env.reset(seed=1)
    assert len(env.agents) == env.spec_.default_agents
    for a in env.agents:
        assert obs[a].shape == (OBS_DIM,) and obs[a].dtype == np.float32
        assert np.all((obs[a] >= 0) & (obs[a] <= 1))
        assert infos[a]["state"].shape == (STATE_DIM,)
    rng = np.random.default_rng(0)
    for _ in range(50):
        obs, rew, term, trunc, infos = env.step({a: rng.uniform(-1, 1, 2) for a in env.agents})
        for a, o in obs.items():
            assert np.all((o >= 0) & (o <= 1)), a
        acted = [a for a in infos if not infos[a].get("spawned")]
        g = {infos[a]["global_reward"] for a in acted}
        assert len(g) <= 1
        if acted:
            assert g.pop() == pytest.approx(np.mean([rew[a] for a in acted]), abs=1e-9)


def _rollout(env, seed, steps=300):
    obs, _ = env.reset(seed=seed)
    rng = np.random.default_rng(123)
    trace = []
    for _ in range(steps):
        acts = {a: rng.uniform(-1, 1, 2) * (0.2, 1.0) for a in env.agents}
        obs, rew, term, trunc, infos = env.step(acts)
        trace.append((sorted(obs), np.concatenate([obs[a] for a in sorted(obs)]) if obs else np.zeros(0),
                      [rew[a] for a in sorted(rew)]))
        if not env.agents:
            break
    return trace


@pytest.mark.parametrize("scenario", BENCH)
def test_reset_is_deterministic_over_300_steps(make, scenario):
    env = make(scenario)
    first, second, other = _rollout(env, 7), _rollout(env, 7), _rollout(env, 8)
    assert len(first) == len(second)
    for (ids1, o1, r1), (ids2, o2, r2) in zip(first, second):
        assert ids1 == ids2 and np.array_equal(o1, o2) and r1 == r2
    assert any(not np.array_equal(o1, o3) for (_, o1, _), (_, o3, _) in zip(first, other))


def test_out_of_range_actions_are_clipped(make):
    env = make("intersection", num_agents=4)
    env.reset(seed=3)
    big = {a: np.array([5.0, 3.0]) for a in env.agents}
    obs_big, *_ = env.step(big)
    env.reset(seed=3)
    obs_one, *_ = env.step({a: np.array([1.0, 1.0]) for a in env.agents})
    for a in obs_one:
        assert np.array_equal(obs_big[a], obs_one[a])


@pytest.mark.parametrize("bad, message", [
    (lambda a: {a[0]: np.array([np.nan, 0.0])}, "not finite"),
    (lambda a: {a[0]: np.array([np.inf, 0.0])}, "not finite"),
    (lambda a: {a[0]: np.zeros(3)}, "shape (2,)"),
    (lambda a: {"agent_9999": np.zeros(2)}, "not alive"),
    (lambda a: {}, "no action given"),
])
def test_bad_actions_raise_clear_errors(make, bad, message):
    env = make("intersection", num_agents=1)
    env.reset(seed=0)
    actions = bad(env.agents)
    if message not in ("not alive", "no action given"):
        actions = {**{a: np.zeros(2) for a in env.agents}, **actions}
    with pytest.raises(ActionError, match=message.replace("(", r"\(").replace(")", r"\)")):
        env.step(actions)
    # nothing was lost: the env still steps
    env.step({a: np.zeros(2) for a in env.agents})


def test_ended_agent_cannot_act(make):
    """While the episode goes on, an action for an agent that has ended is refused, naming it."""
    env = make("straight", num_agents=2, allow_respawn=False)
    env.reset(seed=0, options={"spawns": [(0, 0, None), (1, 0, None)]})
    a, b = env.agents
    env.place_agent(a, 96.0, -5.25, 0.0, 5.0)  # arrives this step
    _, _, term, _, _ = env.step({a: np.zeros(2), b: np.zeros(2)})
    assert term[a] and env.agents == [b]
    with pytest.raises(ActionError, match=f"{a}.*not alive|not alive.*{a}"):
        env.step({a: np.zeros(2), b: np.zeros(2)})
    env.step({b: np.zeros(2)})  # b still steps


def test_unrelated_reset_options_are_ignored_with_a_warning_and_a_typo_is_refused(make):
    env = make("straight", num_agents=1)
    with pytest.warns(UserWarning, match="reset option 'options' ignored"):
        env.reset(seed=0, options={"options": 1})  # what PettingZoo's API test passes
    with pytest.raises(ValueError, match="did you mean spawns"):
        env.reset(seed=0, options={"spawn": [(0, 0, None)]})


def test_unknown_scenario_lists_the_valid_ones():
    with pytest.raises(UnknownScenarioError, match="intersection, roundabout, bottleneck"):
        coin_sumo.make_env("highway")


def test_missing_and_corrupted_network_files(tmp_path):
    with pytest.raises(NetworkFileError, match="not found"):
        coin_sumo.make_env("intersection", net_file=str(tmp_path / "nope.net.xml"))
    broken = tmp_path / "broken.net.xml"
    from coin_sumo.scenarios import get_scenario

    text = get_scenario("intersection").net_file.read_text()
    broken.write_text(text[: len(text) // 2])
    with pytest.raises(NetworkFileError, match="not valid XML"):
        coin_sumo.make_env("intersection", net_file=str(broken))
    other = tmp_path / "other.net.xml"
    shutil.copy(get_scenario("straight").net_file, other)
    with pytest.raises(NetworkFileError, match="lacks edge"):
        coin_sumo.make_env("intersection", net_file=str(other))


def test_respawned_agents_get_fresh_ids(make):
    env = make("bottleneck")
    env.reset(seed=2)
    seen, ended = set(env.agents), set()
    rng = np.random.default_rng(0)
    for _ in range(400):
        _, _, term, trunc, infos = env.step({a: rng.uniform(-1, 1, 2) for a in env.agents})
        for a, info in infos.items():
            if info.get("spawned"):
                assert a not in seen  # never reused
                seen.add(a)
            if term.get(a) or trunc.get(a):
                ended.add(a)
        assert not (set(env.agents) & ended)
    assert len(seen) > env.spec_.default_agents  # respawning happened


def test_render_rgb_array(make):
    env = make("roundabout", render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
    assert min(frame.shape[:2]) > 300
    agent_px = np.all(frame == (40, 90, 200), axis=2).sum()
    assert agent_px > 40 * 20  # 40 cars of roughly 4.5 m x 1.9 m at ~0.4 m per pixel


def test_episode_outlives_a_moment_with_no_agent_alive(make):
    """Everyone crashing before the horizon does not end the episode: wrecks clear, agents respawn."""
    env = make("bottleneck", horizon=300)
    env.reset(seed=0)
    calls, seen = 0, set(env.agents)
    while env.agents:
        _, _, _, _, infos = env.step({a: np.array([1.0, 1.0]) for a in env.agents})  # full lock, full throttle
        seen |= set(infos)
        calls += 1
    assert env.env_step >= 300  # respawning ran to the horizon
    assert env.env_step > calls  # some steps passed with only wrecks on the road
    assert env.episode_metrics()["num_finished"] == len(seen)


def _live_and_wrecks(env) -> tuple[int, int]:
    kinds = env.vehicle_table()["kind"]
    return int((kinds == 1).sum()), int((kinds == 2).sum())  # AGENT, WRECK


def test_respawn_cap_counts_wrecks_and_uses_the_first_slot(make):
    """Straight road, num_agents = 2: an arrival frees a place at once (a new agent on lane 0's first slot,
    x = 4 m, in the same step); a crash does not (its wreck counts for 25 steps); no respawn after the horizon."""
    env = make("straight", num_agents=2, horizon=60)
    env.reset(seed=0, options={"spawns": [(0, 0, None), (1, 0, None)]})
    a, b = env.agents
    env.place_agent(a, 94.5, -5.25, 0.0, 10.0)  # arrives this step
    env.place_agent(b, 30.0, -1.75, 0.0, 0.0)  # stands in lane 1
    _, _, _, _, infos = env.step({a: np.zeros(2), b: np.zeros(2)})
    assert infos[a]["outcome"] == "success"
    new = [x for x, i in infos.items() if i.get("spawned")]
    assert len(new) == 1 and env.agents == [b, new[0]]
    np.testing.assert_allclose(infos[new[0]]["state"][:2], [4.0, -5.25], atol=1e-6)  # lane 0's first slot
    c = new[0]
    env.place_agent(c, 40.0, -6.0, -0.5, 10.0)  # over the right edge: off-road, a wreck for 25 steps
    _, _, _, _, infos = env.step({b: np.zeros(2), c: np.zeros(2)})
    assert infos[c]["outcome"] == "off_road"
    for t in range(25):
        assert _live_and_wrecks(env) == (1, 1)  # b and the wreck: at the cap, nobody respawns
        assert sum(i.get("spawned", False) for i in env.step({b: np.zeros(2)})[4].values()) == (1 if t == 24 else 0)
    assert _live_and_wrecks(env) == (2, 0)  # the wreck cleared and its place went to a new agent
    while env.env_step < 60:  # past the horizon: b leaves, nobody replaces it
        env.step({x: np.zeros(2) for x in env.agents})
    for x in list(env.agents):
        env.place_agent(x, 96.0, env.vehicle_table()["y"][list(env.vehicle_table()["name"]).index(x)], 0.0, 5.0)
    _, _, _, _, infos = env.step({x: np.zeros(2) for x in env.agents})
    assert not any(i.get("spawned") for i in infos.values()) and env.agents == []


def test_live_plus_wrecked_never_exceeds_num_agents(make):
    env = make("bottleneck", num_agents=6, horizon=200, max_agent_steps=100)
    env.reset(seed=3)
    rng = np.random.default_rng(0)
    spawned, peak = 0, 0
    while env.agents:  # full throttle, random steering: agents leave the spawn places, crash or arrive
        _, _, _, _, infos = env.step({x: (rng.uniform(-0.3, 0.3), 1.0) for x in env.agents})
        live, wrecks = _live_and_wrecks(env)
        assert live + wrecks <= 6 and live == len(env.agents)
        peak = max(peak, live + wrecks)
        spawned += sum(bool(i.get("spawned")) for i in infos.values())
        if env.env_step >= 200:
            assert not any(i.get("spawned") for i in infos.values())
    assert spawned > 6 and peak == 6  # respawning filled the cap, never more
