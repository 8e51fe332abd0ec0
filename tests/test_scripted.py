"""The scripted driver proves the scenarios drivable; its episodes check respawn and the metrics."""
from __future__ import annotations

import collections

import numpy as np
import pytest

from coin_sumo.scripted import ScriptedDriver

ALL = ["straight", "intersection", "roundabout", "bottleneck"]


@pytest.mark.parametrize("scenario", ALL)
def test_single_agent_succeeds_on_every_route(make, scenario):
    env = make(scenario, num_agents=1, allow_respawn=False)
    driver = ScriptedDriver()
    n_routes = 0
    for lane, spawn in enumerate(env.geo.spawn_lanes):
        for route in spawn.routes:
            obs, _ = env.reset(seed=0, options={"spawns": [(lane, 0, route)]})
            outcome = None
            while env.agents:
                obs, _, _, _, infos = env.step(driver.act(env, obs))
                outcome = next((i["outcome"] for i in infos.values() if "outcome" in i), outcome)
            assert outcome == "success", (lane, env.geo.route_edges[route])
            n_routes += 1
    expected = {"straight": 2, "intersection": 32, "roundabout": 32, "bottleneck": 8}[scenario]
    assert n_routes == expected


@pytest.mark.parametrize("scenario", ["intersection", "roundabout", "bottleneck"])
def test_dense_episode_with_respawn(make, scenario):
    env = make(scenario)
    driver = ScriptedDriver()
    obs, infos = env.reset(seed=11)
    counted = collections.Counter()
    travel = []
    steps_alive = collections.Counter({a: 0 for a in env.agents})
    appeared = set(env.agents)
    n = 0
    while env.agents:
        obs, rew, term, trunc, infos = env.step(driver.act(env, obs))
        n += 1
        for a, info in infos.items():
            if info.get("spawned"):
                appeared.add(a)
                continue
            steps_alive[a] += 1
            if "outcome" in info:
                counted[info["outcome"]] += 1
                if info["outcome"] == "success":
                    travel.append(steps_alive[a])
        # no vehicle vanished from SUMO: everything the env holds (but this step's new ones) is there
        held = set(env.vehicle_table()["name"]) - {a for a, i in infos.items() if i.get("spawned")}
        assert held == set(env.sim.id_list()), n
    assert n >= 1000  # respawning runs to the horizon, then the last agents finish
    assert len(appeared) > env.spec_.default_agents
    m = env.episode_metrics()
    total = sum(counted.values())
    assert total == len(appeared) == m["num_finished"]
    assert m["success_rate"] == pytest.approx(100 * counted["success"] / total)
    assert m["collision_rate"] == pytest.approx(100 * counted["collision"] / total)
    assert m["off_road_rate"] == pytest.approx(100 * counted["off_road"] / total)
    assert m["safety"] == -(counted["collision"] + counted["off_road"])
    assert m["efficiency"] == pytest.approx(counted["success"] - counted["collision"] - counted["off_road"])  # paper scale: no /1000
    assert m["avg_travel_steps"] == pytest.approx(np.mean(travel))
    assert counted["success"] > 0
