"""The env's lifecycle edges (two envs in one process: tests/test_multi_env.py): step out of order, close, render(mode),
state(), the opt-in to drop actions of just-ended agents, SUMO's FCD output, the subprocess vector."""
from __future__ import annotations

import gc
import math
import os
import xml.etree.ElementTree as ET

import numpy as np
import pytest

import coin_sumo
from coin_sumo.env import STATE_DIM, ActionError, EnvUsageError
from coin_sumo.env.vehicle import LENGTH


def _drive(env, n: int, throttle: float = 1.0) -> list:
    """n steps (or until the episode ends) of straight full throttle; the step results."""
    out = []
    for _ in range(n):
        if not env.agents:
            break
        out.append(env.step({a: np.array([0.0, throttle]) for a in env.agents}))
    return out


def test_step_out_of_order_says_to_reset(make):
    env = make("straight", num_agents=1, allow_respawn=False, max_agent_steps=5)
    with pytest.raises(EnvUsageError, match=r"reset\(\) before"):
        env.step({})
    env.reset(seed=0)
    assert len(_drive(env, 10)) == 5 and env.agents == []  # truncated after 5 steps: the episode is over
    with pytest.raises(EnvUsageError, match=r"episode has ended.*call reset\(\)"):
        env.step({})
    env.reset(seed=0)  # a new episode steps again
    assert len(_drive(env, 2)) == 2
    env.close()
    env.close()  # twice is harmless
    with pytest.raises(EnvUsageError, match="closed"):
        env.step({"agent_0": np.zeros(2)})
    env.reset(seed=0)  # reset after close reopens the simulation
    assert env.agents == ["agent_0"]


def test_an_env_dropped_without_close_does_not_block_the_next():
    env = coin_sumo.make_env("straight", num_agents=1)
    env.reset(seed=0)
    del env
    gc.collect()
    other = coin_sumo.make_env("straight", num_agents=1)
    try:
        other.reset(seed=1)
        assert len(_drive(other, 2)) == 2
    finally:
        other.close()


def test_render_takes_the_mode_rllib_passes(make):
    env = make("straight", num_agents=1)
    env.reset(seed=0)
    assert env.render() is None and env.render(None) is None  # render_mode None
    frame = env.render("rgb_array")
    assert frame.ndim == 3 and frame.shape[2] == 3
    with pytest.raises(ValueError, match="render mode must be None, 'rgb_array' or 'human'"):
        env.render("ansi")


def test_render_human_opens_a_window_or_says_there_is_no_display(make, monkeypatch):
    from coin_sumo.env.render import DisplayError

    if os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"):  # a real window, shown twice, then closed
        env = make("straight", num_agents=1, render_mode="human")
        env.reset(seed=0)
        assert env.render() is None
        _drive(env, 1)
        assert env.render() is None and env._window is not None
        env.close()
        assert env._window is None
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    with pytest.raises(DisplayError, match="render mode 'human' needs a display.*DISPLAY.*rgb_array"):
        make("straight", num_agents=1, render_mode="human")  # refused when made, not at the first render
    env = make("straight", num_agents=1)
    env.reset(seed=0)
    with pytest.raises(DisplayError, match="needs a display"):
        env.render("human")
    assert env.render("rgb_array").ndim == 3 and len(_drive(env, 2)) == 2  # the env goes on


def test_state_is_the_live_agents_infos_states_padded_to_num_agents(make):
    env = make("bottleneck", horizon=40)
    _, infos = env.reset(seed=3)
    n = env.num_agents_initial
    for t in range(60):
        st = env.state()
        assert st.shape == env.state_space.shape and st.dtype == np.float32 and env.state_space.contains(st)
        rows = st.reshape(n, 1 + STATE_DIM)
        k = len(env.agents)
        assert np.all(rows[:k, 0] == 1.0) and np.all(rows[k:] == 0.0)
        for row, a in zip(rows, env.agents):
            np.testing.assert_allclose(row[1:], infos[a]["state"], rtol=1e-6, atol=1e-5)
        if not env.agents:
            break
        _, _, _, _, infos = env.step({a: np.array([0.0, 0.6]) for a in env.agents})


def test_actions_for_just_ended_agents_are_refused_unless_opted_in(make):
    def run(ignore: bool):
        env = make("straight", num_agents=1, allow_respawn=False, max_agent_steps=3, ignore_ended_actions=ignore)
        env.reset(seed=0)
        _drive(env, 3)
        assert env.agents == []
        return env

    env = run(True)
    with pytest.raises(EnvUsageError):  # episode over: the opt-in does not revive it
        env.step({"agent_0": np.zeros(2)})
    env.close()
    # an agent ends while another goes on: its action in the next step
    for ignore in (False, True):
        env = make("straight", num_agents=2, allow_respawn=False, ignore_ended_actions=ignore)
        env.reset(seed=0, options={"spawns": [(0, 0, None), (0, 1, None)]})
        a, b = env.agents
        env.config = type(env.config)(**{**env.config.__dict__, "max_agent_steps": 2})
        env.steps[env.slot_of[b]] = -10**6  # b never times out
        _, _, _, trunc, _ = env.step({a: np.zeros(2), b: np.zeros(2)})
        _, _, _, trunc, _ = env.step({a: np.zeros(2), b: np.zeros(2)})
        assert trunc[a] and env.agents == [b]
        act = {a: np.zeros(2), b: np.zeros(2)}
        if ignore:
            env.step(act)  # a's action is dropped
            with pytest.raises(ActionError, match="not alive"):  # only for the previous step's ended agents
                env.step(act)
        else:
            with pytest.raises(ActionError, match="not alive"):
                env.step(act)
        env.close()


def test_fcd_output_is_sumos_front_bumper_trace_of_the_episode(make, tmp_path):
    fcd = tmp_path / "sub" / "episode.fcd.xml"
    env = make("straight", num_agents=2, allow_respawn=False, max_agent_steps=30, fcd_output=str(fcd))
    _, infos = env.reset(seed=5)
    states = []  # after each step: agent -> (x, y, cos h, sin h, speed)
    while env.agents:
        obs, _, _, _, infos = env.step({a: np.array([0.05, 1.0]) for a in env.agents})
        states.append({a: (i["state"][0], i["state"][1], i["state"][2], i["state"][3], math.hypot(*i["state"][4:6]))
                       for a, i in infos.items()})
    env.close()  # SUMO completes the file on close
    root = ET.parse(fcd).getroot()
    assert root.tag == "fcd-export"
    steps = root.findall("timestep")
    assert len(steps) == len(states) == 30
    ids = set()
    for k, (ts, want) in enumerate(zip(steps, states)):
        assert float(ts.get("time")) == pytest.approx(0.1 * k)  # env step k + 1 is SUMO time 0.1 k
        got = {v.get("id"): v for v in ts.findall("vehicle")}
        ids |= set(got)
        assert set(got) == set(want)
        for a, (x, y, c, s, v) in want.items():
            veh = got[a]  # front bumper = centre + half a length along the heading, 2 decimals
            assert float(veh.get("x")) == pytest.approx(x + LENGTH / 2 * c, abs=0.006)
            assert float(veh.get("y")) == pytest.approx(y + LENGTH / 2 * s, abs=0.006)
            diff = (float(veh.get("angle")) - (90.0 - math.degrees(math.atan2(s, c))) + 180.0) % 360.0 - 180.0
            assert diff == pytest.approx(0.0, abs=0.01)  # SUMO's navigational angle: 0 north, clockwise
            if k > 0:  # in its first step SUMO inserts the vehicle at its depart speed, 0
                assert float(veh.get("speed")) == pytest.approx(v, abs=0.006)
    assert ids == {"agent_0", "agent_1"}


def test_subprocess_vector_runs_envs_side_by_side_as_each_runs_alone(make):
    from coin_sumo.vector import SubprocVectorEnv

    def policy(agents, t):
        return {a: np.array([0.1 * math.sin(t + int(a.split("_")[1])), 0.8]) for a in agents}

    kw = dict(num_agents=6, horizon=15, max_agent_steps=25)
    alone = []
    for seed in (4, 9):
        env = make("intersection", **kw)
        obs, _ = env.reset(seed=seed)
        trace = [sorted(obs)]
        for t in range(20):
            if not env.agents:
                break
            obs, rew, *_ = env.step(policy(env.agents, t))
            trace.append((sorted(obs), [float(np.sum(obs[a])) for a in sorted(obs)], [rew[a] for a in sorted(rew)]))
        alone.append(trace)
        env.close()
    with SubprocVectorEnv.of("intersection", 2, **kw) as vec:
        res = vec.reset(seed=[4, 9])
        traces = [[sorted(o)] for o, _ in res]
        for t in range(20):
            out = vec.step([policy(ag, t) for ag in vec.agents])
            for tr, (obs, rew, *_ ) in zip(traces, out):
                if obs:
                    tr.append((sorted(obs), [float(np.sum(obs[a])) for a in sorted(obs)], [rew[a] for a in sorted(rew)]))
        assert vec.call("num_agents_initial") == [6, 6]
        with pytest.raises(RuntimeError, match="env 1: ValueError"):
            vec.reset(seed=[0, -1])
    for a, v in zip(alone, traces):
        assert len(a) == len(v) and a[0] == v[0]
        for (ia, oa, ra), (iv, ov, rv) in zip(a[1:], v[1:]):
            assert ia == iv
            np.testing.assert_allclose(oa, ov, rtol=0, atol=1e-4)
            np.testing.assert_allclose(ra, rv, rtol=0, atol=1e-9)
