"""Mixed traffic (``make_env(..., background=N)``): SUMO-driven vehicles among the agents, real libsumo.

Constructed cases on the `straight` road (100 m, two lanes, lane centres y = -5.25 and -1.75): two agents
stopped side by side make a wall across both lanes, so a SUMO vehicle has no lane to change to. What the
tests expect comes from the geometry and SUMO's documented defaults (minGap 2.5 m), not from a run.
"""
from __future__ import annotations

import hashlib

import libsumo  # the tests read SUMO's own books to check the env's counts
import numpy as np
import pytest
from pettingzoo.test import parallel_api_test

from coin_sumo.env.vehicle import LENGTH
from coin_sumo.sim.sumo import BACKGROUND_TYPE

LANES_Y = (-5.25, -1.75)
HALF = LENGTH / 2
SUMO_MIN_GAP = 2.5  # SUMO's default vType minGap (m), which the background vType keeps
STOP = np.array([0.0, -1.0])  # full brake: an agent at rest stays at rest


def _wall(make, x_wall: float, extra_agent_x: float | None = None, **kw):
    """straight with one background vehicle and agents stopped at x_wall on both lanes (a third, if asked
    for, parked at extra_agent_x on lane 0)."""
    n = 2 if extra_agent_x is None else 3
    env = make("straight", num_agents=n, background=1, **kw)
    spawns = [(0, 5, None), (1, 5, None)] + ([(0, 4, None)] if n == 3 else [])
    env.reset(seed=0, options={"spawns": spawns})
    for a, y in zip(env.agents, LANES_Y):
        env.place_agent(a, x_wall, y, 0.0)
    if n == 3:
        env.place_agent(env.agents[2], extra_agent_x, LANES_Y[0], 0.0)
    return env


def _run_until_stopped(env, steps: int = 200) -> np.ndarray:
    """Step with every agent braking; the background vehicle's centre x per step."""
    xs = []
    for _ in range(steps):
        env.step({a: STOP for a in env.agents})
        tb = env.background_table()
        xs.append(tb["x"][0] if len(tb["x"]) else np.nan)
    return np.array(xs)


@pytest.mark.parametrize("x_wall", [60.0, 88.0])
def test_sumo_car_following_stops_behind_a_moveToXY_agent(make, x_wall):
    """Krauss brakes for the agents: the SUMO vehicle stops minGap behind the wall's back, wherever the
    wall is (at 60 m it never passes 60 m; with the wall at 88 m it does), and nothing collides."""
    env = _wall(make, x_wall)
    xs = _run_until_stopped(env)
    tb = env.background_table()
    assert len(tb["x"]) == 1 and tb["speed"][0] < 0.05
    front, wall_back = tb["x"][0] + HALF, x_wall - HALF
    assert abs((wall_back - front) - SUMO_MIN_GAP) < 0.5
    assert np.nanmax(xs) + HALF < wall_back  # never ran into the wall
    m = env.episode_metrics()
    assert len(env.agents) == 2 and m["num_collision"] == 0 and m["background_collided"] == 0
    assert (np.nanmax(xs) > 60.0) == (x_wall > 70.0)


def test_car_following_model_is_the_one_named(make):
    """IDM (named by background_model) drives a different approach to the same wall than Krauss, and stops too."""
    runs = {}
    for model in ("Krauss", "IDM"):
        env = _wall(make, 60.0, background_model=model)
        runs[model] = _run_until_stopped(env, 120)
        env.close()
    k, i = runs["Krauss"], runs["IDM"]
    assert np.nanmax(np.abs(k - i)) > 1.0
    assert np.nanmax(i) + HALF < 60.0 - HALF


def test_background_vehicle_appears_in_the_lidar_at_its_distance(make):
    """The agent on the background vehicle's lane sees it in its rear beam (beam 36, 180 deg) at the gap
    from the agent's centre to the vehicle's front face, x_agent - x_bg - half length, over 40 m."""
    env = _wall(make, 60.0)
    seen = 0
    for _ in range(150):
        obs, *_ = env.step({a: STOP for a in env.agents})
        tb = env.background_table()
        if not len(tb["x"]):
            continue
        lane = int(np.argmin([abs(tb["y"][0] - y) for y in LANES_Y]))
        ego = env.agents[lane]
        expect = (60.0 - tb["x"][0] - HALF) / 40.0
        beam = obs[ego][19 + 36]
        if expect < 1.0:
            assert beam == pytest.approx(expect, abs=1e-4)
            seen += 1
        else:
            assert beam == 1.0
    assert seen > 50


def test_agent_driven_into_a_background_vehicle_ends_in_collision(make):
    """A third agent driven at full throttle into the stopped SUMO vehicle ends with "collision"; the SUMO
    vehicle's own collision is counted apart, and it is replaced (one is again in SUMO's books)."""
    env = _wall(make, 60.0, extra_agent_x=90.0)
    _run_until_stopped(env, 120)
    tb = env.background_table()
    bg_x, bg_y = tb["x"][0], tb["y"][0]
    rammer = env.agents[2]
    env.place_agent(rammer, bg_x - 15.0, bg_y, 0.0, speed=8.0)
    outcome = None
    for _ in range(40):
        acts = {a: STOP for a in env.agents}
        acts[rammer] = np.array([0.0, 1.0])
        _, _, term, _, infos = env.step(acts)
        if term.get(rammer):
            outcome = infos[rammer]["outcome"]
            break
    assert outcome == "collision"
    m = env.episode_metrics()
    assert m["num_collision"] == 1 and m["background_collided"] == 1 and len(env.agents) == 2
    assert len(env.sim.background) == 1


def test_n_background_vehicles_are_kept_and_counted(make):
    """Over an episode N vehicles are always in SUMO's books (running or waiting); those SUMO removes at the
    road's end are counted as arrived (checked against SUMO's own arrived list) and replaced, ids never reused."""
    n = 4
    env = make("straight", num_agents=1, background=n)
    assert env.sim.keep_route == 3  # the agents keep their SUMO routes (see the roundabout test below)
    env.reset(seed=3)
    sumo_arrived, ids = 0, set()
    for _ in range(600):
        if not env.agents:
            break
        env.step({a: np.array([0.0, 0.3]) for a in env.agents})
        sumo_arrived += sum(v.startswith("bg_") for v in libsumo.simulation.getArrivedIDList())
        running = set(env.background_table()["name"])
        assert len(env.sim.background) == n and running <= env.sim.background
        assert {libsumo.vehicle.getTypeID(v) for v in running} <= {BACKGROUND_TYPE}
        ids |= running
    m = env.episode_metrics()
    # SUMO's followers keep their gaps behind the slow agent: nothing collides, so every vehicle that left
    # left at the road's end, and SUMO's own arrived list counts the same
    assert m["background_collided"] == 0 and env.background_taken_back == 0 and m["num_collision"] == 0
    assert m["background_arrived"] == sumo_arrived >= 10
    assert m["background_entered"] == m["background_arrived"] + m["background_collided"] + len(env.background_table()["name"])
    assert len(ids) >= m["background_arrived"]
    state = env.state().reshape(-1, 11)
    assert state.shape == (1 + n, 11) and env.state_space.shape == (11 * (1 + n),)
    rows = state[1:][state[1:, 0] == 1.0]
    tb = env.background_table()
    assert sorted(rows[:, 1].tolist()) == pytest.approx(sorted(tb["x"].astype(np.float32).tolist()))


#: sha256 of a seeded 60-step bottleneck episode (observations, states, rewards, metrics) computed with the
#: env before background traffic existed (main at 9486d1e): with background=0 nothing may change
BOTTLENECK_DIGEST = "131a2d407be2190864c31df1071d921c4e02d78bb652b2829447f9cd3137223a"


def _digest(env, steps: int = 60, seed: int = 3) -> str:
    obs, _ = env.reset(seed=seed)
    h = hashlib.sha256()
    rng = np.random.default_rng(seed)
    for _ in range(steps):
        for a in sorted(obs):
            h.update(a.encode())
            h.update(np.asarray(obs[a], np.float32).tobytes())
        h.update(env.state().tobytes())
        if not env.agents:
            break
        obs, rew, *_ = env.step({a: rng.uniform(-1, 1, 2) * (0.2, 1.0) for a in env.agents})
        for a in sorted(rew):
            h.update(a.encode())
            h.update(np.float64(rew[a]).tobytes())
    h.update(repr(sorted(env.episode_metrics().items())).encode())
    return h.hexdigest()


def test_off_by_default_is_byte_identical(make):
    env = make("bottleneck")
    assert env.config.background == 0 and env.sim.background_file is None and env.sim.keep_route == 2
    assert _digest(env) == BOTTLENECK_DIGEST
    assert not [k for k in env.episode_metrics() if k.startswith("background")]  # the key set is unchanged
    env.close()
    env = make("bottleneck", background=0)
    assert _digest(env) == BOTTLENECK_DIGEST
    env.close()


def test_mixed_episodes_are_deterministic_and_survive_close(make):
    """With traffic a seeded episode differs from the agents-only one (the digest sees the traffic) and is the
    same bit for bit when run again, also after close() (a closed env may be reset)."""
    env = make("bottleneck", background=6)
    first = _digest(env)
    assert first != BOTTLENECK_DIGEST and _digest(env) == first
    env.close()
    assert _digest(env) == first


@pytest.mark.filterwarnings("ignore:No agents present but not all possible_agents")
@pytest.mark.filterwarnings("ignore:reset option 'options' ignored")
def test_parallel_api_with_background(make):
    env = make("bottleneck", background=6)
    parallel_api_test(env, num_cycles=200)


@pytest.mark.parametrize("kw, err, text", [
    ({"background": -1}, ValueError, "background = -1"),
    ({"background": 2.0}, TypeError, "background must be an integer"),
    ({"background": True}, TypeError, "background must be an integer"),
    ({"background_model": "Kraus"}, ValueError, "not a SUMO car-following model"),
])
def test_bad_background_options(make, kw, err, text):
    with pytest.raises(err, match=text):
        make("straight", **kw)


# ---- the [mixed] profile section: off in every built-in profile, a run with it, the report's label ----------
def test_builtin_profiles_plan_no_background_and_bad_sections_are_refused(tmp_path):
    from coin_sumo.bench.config import PROFILES, ConfigError, apply_overrides, load_profile, mixed_env
    from coin_sumo.bench.jobs import plan_jobs

    for name in PROFILES:
        data = load_profile(name)
        assert mixed_env(data) == {}
        resolved = {**data, "methods": ["itd3"], "scenarios": ["bottleneck"]}
        for job in plan_jobs(resolved, tmp_path):
            assert "background" not in job["train_env"] and "background" not in job["test_env"]
    on = apply_overrides(load_profile("smoke"), ["mixed.enabled=true", "mixed.background=5", 'mixed.model="IDM"'])
    assert mixed_env(on) == {"background": 5, "background_model": "IDM"}
    job = plan_jobs({**on, "methods": ["itd3"], "scenarios": ["bottleneck"]}, tmp_path)[0]
    assert job["train_env"]["background"] == job["test_env"]["background"] == 5
    assert job["test_env"]["horizon"] == on["test_env"]["horizon"]
    for bad, text in ((["mixed.enabled=true"], "mixed.background is missing or below 1"),
                      (["mixed.enabled=true", "mixed.background=3", 'mixed.model="Kraus"'], "not a SUMO car-following"),
                      (["mixed.background=true"], "mixed.background must be int"),
                      (["mixed.count=3"], "unknown key mixed.count")):
        with pytest.raises(ConfigError, match=text):
            apply_overrides(load_profile("smoke"), bad)


def test_a_mixed_run_records_background_outcomes_and_the_report_labels_it(tmp_path):
    """coin-bench run with [mixed] enabled: the test episodes carry the background_* columns; the report says
    the run is mixed traffic in index.html and in Table 1's caption."""
    import csv
    import subprocess
    import sys

    out = tmp_path / "store"
    tiny = ["--profile", "smoke", "--set", "protocol.train_env_steps=100", "--set", "protocol.checkpoint_every=50",
            "--set", "protocol.train_seeds=[0]", "--set", "protocol.test_seeds=[0]", "--set", "train_env.horizon=10",
            "--set", "train_env.max_agent_steps=20", "--set", "test_env.horizon=40", "--set", "sweep.enabled=false",
            "--set", "method_config.learning_starts=64", "--set", "method_config.warmup_transitions=64",
            "--set", "mixed.enabled=true", "--set", "mixed.background=4"]
    res = subprocess.run([sys.executable, "-m", "coin_sumo.cli", "run", "--methods", "itd3", "--scenarios",
                          "bottleneck", *tiny, "--out", str(out), "--workers", "1"], capture_output=True, text=True,
                         timeout=600)
    assert res.returncode == 0, res.stderr
    rows = list(csv.DictReader((out / "jobs" / "itd3__bottleneck__seed0" / "test_episodes.csv").open()))
    assert rows and {"background_arrived", "background_collided", "background_entered"} <= set(rows[0])
    res = subprocess.run([sys.executable, "-m", "coin_sumo.cli", "report", str(out), "--bootstrap-resamples", "100",
                          "--tsne-pairs", "50"], capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr
    assert "Mixed traffic: 4 SUMO-driven vehicles (Krauss) among the agents" in (out / "report" / "index.html").read_text()
    assert "mixed traffic: 4 SUMO-driven vehicles (Krauss)" in (out / "report" / "table1.tex").read_text()


def test_mixed_perf_rows_say_what_was_measured():
    """The benchmark's rows (a few steps on straight): both settings measured, the derived figures follow."""
    from coin_sumo.bench.perf.mixed import format_mixed_rows, mixed_perf

    (row,) = mixed_perf(("straight",), background=2, steps=40, rounds=1)
    assert row["scenario"] == "straight" and row["background"] == 2 and row["env_steps"] == 40
    assert 0 < row["mean_running_background"] <= 2 and row["mean_live_agents_0"] <= 1
    assert row["n_over_0"] == pytest.approx(row["env_ms_per_step_n"] / row["env_ms_per_step_0"])
    assert row["extra_ms_per_step"] == pytest.approx(row["env_ms_per_step_n"] - row["env_ms_per_step_0"])
    assert row["raw_libsumo_mirror_ms_per_step"] > 0
    assert "straight" in format_mixed_rows([row])


def test_mixed_episode_fcd_replays_in_sumo_and_frames_draw_the_traffic(make, tmp_path):
    """SUMO's FCD of a mixed episode holds the background vehicles, and the replay config runs in sumo
    (its vType file defines coin_background); render() draws them in their own colour."""
    import subprocess

    from coin_sumo.env.render import COLOURS
    from coin_sumo.fcd import write_sumocfg

    fcd = tmp_path / "ep.fcd.xml"
    env = make("straight", num_agents=1, background=3, fcd_output=str(fcd), render_mode="rgb_array")
    env.reset(seed=3)
    drawn = 0
    for t in range(120):
        env.step({a: np.array([0.0, 0.3]) for a in env.agents})
        if t % 20 == 19 and len(env.background_table()["x"]):
            drawn += int(np.all(env.render() == COLOURS["background"], axis=-1).any())
    env.close()
    assert drawn >= 3 and 'type="coin_background"' in fcd.read_text()
    cfg = write_sumocfg(tmp_path, "ep", fcd, env.sim.net_file, "mixed traffic test")
    res = subprocess.run(["sumo", "-c", str(cfg), "--no-step-log"], capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr


def _roundabout_entry(tmp_path, agent_keep_route: int | None, stray: bool = False) -> tuple[float, int]:
    """A SUMO vehicle enters the roundabout from E_in while an agent (moveToXY at 8 m/s along the ring's outer
    lane from the start of rS2rE, route rS2rE -> rE2rN) approaches the same junction, reaching it about when
    the vehicle would enter; with ``stray`` the agent's first placement is on another edge (rW2rS), as an
    agent cutting a corner is for a step. Returns the vehicle's least speed on E_in and the step at which it
    enters the junction (no agent: agent_keep_route None)."""
    from coin_sumo.env.vehicle import WIDTH
    from coin_sumo.scenarios import get_scenario
    from coin_sumo.sim.sumo import SumoSimulation, write_background_type

    add = write_background_type(tmp_path / "bg.add.xml", "Krauss", LENGTH, WIDTH)
    routes = {"ring": ("rS2rE", "rE2rN"), "enter": ("E_in", "rE2rN", "rN2rW", "W_out")}
    sim = SumoSimulation(get_scenario("roundabout").net_file, routes, LENGTH, WIDTH, background_file=add,
                         keep_route=agent_keep_route or 2)
    sim.reset(0)
    lanes = ["rS2rE_0"] + [c for link in libsumo.lane.getLinks("rS2rE_0") if link[0] == "rE2rN_0"
                           for c in (link[4], "rE2rN_0")]
    pts = np.array([p for ln in lanes for p in libsumo.lane.getShape(ln)])
    cum = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(pts, axis=0).T))])
    off_route = np.array(libsumo.lane.getShape("rW2rS_0")[len(libsumo.lane.getShape("rW2rS_0")) // 2])
    sim.add_background("bg_0", "enter")
    if agent_keep_route is not None:
        sim.add("agent_0", "ring")
    min_speed, entered, s = np.inf, -1, 0.0
    try:
        for t in range(100):
            if agent_keep_route is not None:
                k = int(np.searchsorted(cum, s, side="right") - 1)
                d = pts[k + 1] - pts[k]
                p = off_route if stray and t == 0 else pts[k] + (s - cum[k]) / np.hypot(*d) * d
                sim.move(["agent_0"], p[:1], p[1:], np.array([np.arctan2(d[1], d[0])]), np.array([8.0]))
                s += 0.8
            else:
                libsumo.simulationStep()
            running, _ = sim.read_background()
            if "bg_0" in running:
                if libsumo.vehicle.getLaneID("bg_0").startswith("E_in"):
                    min_speed = min(min_speed, running["bg_0"][3])
                elif entered < 0:
                    entered = t
    finally:
        sim.close()
    return min_speed, entered


def test_sumo_yields_to_an_approaching_agent_and_keep_route_3_keeps_it_so(tmp_path):
    """Right of way (the ring has priority): the entering vehicle brakes for the agent approaching on the ring
    and enters after it. An agent placed off its route for one step loses its SUMO route under keepRoute 2
    (the route becomes the edge it was put on) and the vehicle then enters as if the ring were empty; under
    keepRoute 3, mixed traffic's setting, the route is kept and the vehicle still yields (here less: it
    slows down instead of stopping)."""
    free = _roundabout_entry(tmp_path, None)
    yielded = _roundabout_entry(tmp_path, 3)
    assert yielded[0] < free[0] - 1.0 and yielded[1] > free[1]
    assert _roundabout_entry(tmp_path, 2) == yielded  # on its route all along: the same with keepRoute 2
    kept = _roundabout_entry(tmp_path, 3, stray=True)  # still brakes for the agent and enters after it
    assert kept[0] < free[0] - 1.0 and kept[1] > free[1]
    assert _roundabout_entry(tmp_path, 2, stray=True) == free  # does not see it at all
