"""FixedSlots against the bare env: the same episode seen through slots, checked vehicle by vehicle."""
from __future__ import annotations

import zlib

import numpy as np
import pytest

from coin_sumo.env import OUTCOMES, STATE_DIM, ActionError, EnvUsageError
from coin_sumo.wrappers import OUTCOME_CODES, FixedSlots

KW = dict(horizon=80, max_agent_steps=70)
INFO_KEYS = {"active", "alive", "spawned", "ended", "outcome", "vehicle", "global_reward", "state",
             "final_observation", "terminal_observation", "TimeLimit.truncated"}


def action(vehicle: str, t: int) -> np.ndarray:
    """A fixed action per (vehicle, step), the same whichever slot the vehicle is in."""
    r = np.random.default_rng(zlib.crc32(f"{vehicle}/{t}".encode()))
    return np.array([r.uniform(-0.4, 0.4), r.uniform(-0.2, 1.0)])


def bare_episode(make, seed: int, **kw) -> list[dict]:
    env = make("bottleneck", **{**KW, **kw})
    obs, infos = env.reset(seed=seed)
    steps = [{"obs": obs, "rew": {}, "term": {}, "trunc": {}, "done": set(), "outcome": {},
              "agents": list(env.agents), "state": {a: i["state"] for a, i in infos.items()}}]
    t = 0
    while env.agents:
        obs, rew, term, trunc, infos = env.step({a: action(a, t) for a in env.agents})
        t += 1
        steps.append({"obs": obs, "rew": rew, "term": term, "trunc": trunc,
                      "done": {a for a in rew if term[a] or trunc[a]},
                      "outcome": {a: i["outcome"] for a, i in infos.items() if "outcome" in i},
                      "agents": list(env.agents), "state": {a: i["state"] for a, i in infos.items()}})
    env.close()
    return steps


def test_fixed_slots_report_every_vehicle_of_the_bare_episode(make):
    """Each slot's step against the bare env's: the reward and done of the vehicle that acted in it, that
    vehicle's last observation in the infos when it ended, and the observation of the vehicle in it next."""
    seed = 12
    ref = bare_episode(make, seed)
    env = FixedSlots(make("bottleneck", **KW))
    assert env.possible_agents == [f"slot_{k}" for k in range(env.capacity)]
    assert env.capacity == env.env.num_agents_initial + min(len(env.env.geo.spawn_lanes), env.env.num_agents_initial)
    obs, infos = env.reset(seed=seed)
    respawned = handovers = ended_alone = 0
    zeros = np.zeros(91, np.float32)
    for t, want in enumerate(ref):
        last = t == len(ref) - 1
        if t > 0:
            actor = {s: env.holder(s) for s in env.agents}
            acts = {s: action(actor[s], t - 1) if actor[s] else np.full(2, 7.0) for s in env.agents}
            obs, rew, term, trunc, infos = env.step(acts)  # empty slots' actions (out of range here) are ignored
            assert set(rew) == set(term) == set(trunc) == set(env.possible_agents)
            finals = {}
            for s in env.possible_agents:
                a = actor[s]
                if a is None or a not in want["done"]:  # an empty slot, or its vehicle drives on
                    assert rew[s] == want["rew"].get(a, 0.0) and not term[s] and trunc[s] == last
                    assert infos[s]["ended"] == 0 and infos[s]["outcome"] == 0
                    np.testing.assert_array_equal(infos[s]["final_observation"], zeros)
                    continue
                assert rew[s] == want["rew"][a] and infos[s]["ended"] == 1  # the vehicle's end is the slot's done
                assert (term[s], trunc[s]) == (want["term"][a], want["trunc"][a] or last)  # the end truncates all
                assert infos[s]["TimeLimit.truncated"] == want["trunc"][a]
                assert infos[s]["outcome"] == OUTCOME_CODES[want["outcome"][a]]
                np.testing.assert_array_equal(infos[s]["final_observation"], want["obs"][a])
                np.testing.assert_array_equal(infos[s]["terminal_observation"], want["obs"][a])
                finals[a] = s
                if infos[s]["spawned"]:
                    handovers += 1  # the slot's next observation is the next vehicle's first
                else:
                    ended_alone += 1
            assert last or not any(all(d.values()) for d in (term, trunc))  # never all done before the end
            assert not last or all(trunc.values())
        assert set(obs) == set(infos) == set(env.possible_agents)
        by_vehicle = {f"agent_{int(i['vehicle'])}": s for s, i in infos.items() if i["active"]}
        if t == 0:
            assert set(by_vehicle) == set(want["obs"])
        else:  # every vehicle the bare env reported: shown in a slot, or in its slot's final_observation
            assert set(by_vehicle) | set(finals) == set(want["obs"])
            assert set(by_vehicle) - set(finals) >= set(want["agents"])
        for s, i in infos.items():
            assert set(i) == INFO_KEYS and all(np.isscalar(v) for k, v in i.items() if np.ndim(v) == 0)
            assert i["state"].shape == (STATE_DIM,) and i["final_observation"].shape == (91,)
            if not i["active"]:
                assert i["vehicle"] == -1 and not obs[s].any() and not i["state"].any()
        for a, s in by_vehicle.items():
            np.testing.assert_array_equal(obs[s], want["obs"][a])
            np.testing.assert_allclose(infos[s]["state"], want["state"][a], rtol=1e-6)
            respawned += int(t > 0 and infos[s]["spawned"])
            assert infos[s]["alive"] == (a in want["agents"])
        st = env.state().reshape(env.capacity, 1 + STATE_DIM)
        for k, s in enumerate(env.possible_agents):
            assert st[k, 0] == infos[s]["alive"]
            if st[k, 0]:
                np.testing.assert_array_equal(st[k, 1:], infos[s]["state"])
    assert respawned > 0 and handovers > 0 and ended_alone > 0
    assert env.agents == []
    with pytest.raises(EnvUsageError, match="reset"):
        env.step({})
    env.close()


def crash_or_cruise(vehicle: str | None) -> np.ndarray:
    """Every third vehicle steers off hard (it crashes or leaves the road), the others cruise to their timeout."""
    n = int(vehicle.rsplit("_", 1)[1]) if vehicle else 0
    return np.array([1.0, 1.0]) if n % 3 == 0 else np.array([0.0, 0.6])


def discounted(rewards: list[float], gamma: float) -> list[float]:
    out, g = [], 0.0
    for r in reversed(rewards):
        g = r + gamma * g
        out.append(g)
    return out[::-1]


def gae_sb3(rew, val, episode_start, last_val, last_done, gamma, lam):
    """SB3's RolloutBuffer.compute_returns_and_advantage, per env column (episode_start[t]: done at t - 1)."""
    adv, last = np.zeros_like(rew), 0.0
    for t in reversed(range(len(rew))):
        nonterm, nxt = (1.0 - last_done, last_val) if t == len(rew) - 1 else (1.0 - episode_start[t + 1], val[t + 1])
        delta = rew[t] + gamma * nxt * nonterm - val[t]
        last = delta + gamma * lam * nonterm * last
        adv[t] = last
    return adv


def gae_torchrl(rew, val, next_val, done, terminated, gamma, lam):
    """TorchRL's generalized_advantage_estimate, per agent column: bootstrap cut by terminated, recursion by done."""
    adv, last = np.zeros_like(rew), 0.0
    for t in reversed(range(len(rew))):
        delta = rew[t] + gamma * next_val[t] * (1.0 - terminated[t]) - val[t]
        last = delta + gamma * lam * (1.0 - done[t]) * last
        adv[t] = last
    return adv


def test_gae_over_the_slots_stops_at_each_vehicles_end(make):
    """SB3's and TorchRL's GAE (lambda 1, a constant value C) over the wrapper's real output: the advantage of a
    vehicle's step is its own discounted rewards to its end, minus C, plus C bootstrapped only at a timeout,
    computed apart by grouping the steps by the vehicle that acted; across a vehicle's end the next vehicle's C
    would leak in."""
    gamma, c = 0.9, 50.0
    env = FixedSlots(make("bottleneck", num_agents=6, horizon=40, max_agent_steps=30))
    env.reset(seed=3)
    rows = []  # per step: per slot (vehicle that acted, reward, terminated, truncated)
    t = 0
    while env.agents:
        actor = [env.holder(s) for s in env.possible_agents]
        _, rew, term, trunc, infos = env.step({s: crash_or_cruise(a) for s, a in zip(env.possible_agents, actor)})
        rows.append([(a, rew[s], term[s], trunc[s], bool(infos[s]["TimeLimit.truncated"]))
                     for s, a in zip(env.possible_agents, actor)])
        t += 1
    steps, k = len(rows), env.capacity
    rew = np.array([[r[1] for r in row] for row in rows])
    term = np.array([[r[2] for r in row] for row in rows], float)
    trunc = np.array([[r[3] for r in row] for row in rows], float)
    done = np.maximum(term, trunc)
    # the independent reference: each vehicle's own rewards, discounted to its end (+ C at a timeout)
    want = np.full((steps, k), np.nan)
    timeouts = reused = 0
    for j in range(k):
        runs: dict[str, list[int]] = {}
        for t in range(steps):
            if rows[t][j][0] is not None:
                runs.setdefault(rows[t][j][0], []).append(t)
        reused += len(runs) > 1
        for ts in runs.values():
            assert ts == list(range(ts[0], ts[-1] + 1))  # a vehicle keeps its slot for its whole life
            boot = c if rows[ts[-1]][j][4] else 0.0  # a timeout (TimeLimit.truncated): bootstrapped
            timeouts += bool(boot)
            g = discounted([rew[t, j] for t in ts[:-1]] + [rew[ts[-1], j] + gamma * boot], gamma)
            want[ts, j] = np.array(g) - c
    assert timeouts > 0 and term[:-1].sum() > 0 and reused > 0  # both kinds of end, slots reused
    acted = ~np.isnan(want)
    val = np.full((steps, k), c)
    # SB3: a timeout's reward gets gamma * V(terminal_observation) added (infos["TimeLimit.truncated"])
    sb3_rew = rew + gamma * c * np.array([[r[4] for r in row] for row in rows], float)
    starts = np.vstack([np.ones((1, k)), done[:-1]])
    for j in range(k):
        sb3 = gae_sb3(sb3_rew[:, j], val[:, j], starts[:, j], c, done[-1, j], gamma, 1.0)
        trl = gae_torchrl(rew[:, j], val[:, j], val[:, j], done[:, j], term[:, j], gamma, 1.0)
        np.testing.assert_allclose(sb3[acted[:, j]], want[acted[:, j], j], atol=1e-9)
        np.testing.assert_allclose(trl[acted[:, j]], want[acted[:, j], j], atol=1e-9)


def test_fixed_slots_refuse_a_missing_action_for_an_occupied_slot(make):
    env = FixedSlots(make("straight", num_agents=2))
    env.reset(seed=0)
    held = [s for s in env.agents if env.holder(s)]
    with pytest.raises(ActionError, match=f"no action given for {held[0]}"):
        env.step({s: np.zeros(2) for s in held[1:]})


def test_outcome_codes_follow_the_env_outcomes():
    assert [OUTCOME_CODES[o] for o in OUTCOMES] == [1, 2, 3, 4]


def test_fixed_slots_without_autoreset_end_all_slots_together_and_pass_pettingzoos_parallel_api_test(make):
    """PettingZoo's parallel API forbids an agent acting after its done: autoreset=False keeps it."""
    from pettingzoo.test import parallel_api_test

    api = FixedSlots(make("bottleneck", horizon=60), autoreset=False)
    parallel_api_test(api, num_cycles=300)
    api.close()
    env = FixedSlots(make("bottleneck", horizon=30, max_agent_steps=20), autoreset=False)
    env.reset(seed=0)
    ended = 0
    while env.agents:
        _, _, term, trunc, infos = env.step({s: np.array([0.0, 0.8]) for s in env.agents})
        ended += sum(int(i["ended"]) for i in infos.values())
        assert len(set(term.values())) == 1 and not any(trunc.values())
        assert all(i["spawned"] == 0 for i in infos.values() if i["ended"])  # no handover in the ending step
    assert ended > 0 and all(term.values())


def test_fixed_slots_state_holds_the_background_vehicles(make):
    """With mixed traffic the slots' state ends with the bare env's background rows: [1, x, y, cos h, sin h, vx,
    vy, 0...] per running SUMO-driven vehicle, checked against the env's table of them."""
    env = FixedSlots(make("bottleneck", num_agents=4, horizon=30, background=3))
    assert env.state_space.shape == ((env.capacity + 3) * (1 + STATE_DIM),)
    env.reset(seed=1)
    seen = 0
    for _ in range(40):
        if not env.agents:
            break
        env.step({s: np.array([0.0, 0.5]) for s in env.agents})
        st = env.state()
        assert st.shape == env.state_space.shape and env.state_space.contains(st)
        bg_rows = st.reshape(-1, 1 + STATE_DIM)[env.capacity:]
        bg = env.env.background_table()
        want = np.zeros((3, 1 + STATE_DIM), np.float32)
        for k, (x, y, h, v) in enumerate(zip(bg["x"], bg["y"], bg["heading"], bg["speed"])):
            want[k, :7] = (1.0, x, y, np.cos(h), np.sin(h), v * np.cos(h), v * np.sin(h))
        np.testing.assert_allclose(bg_rows, want, rtol=1e-5, atol=1e-4)
        seen += len(bg["x"])
    assert seen > 0
