"""A SUMO network the suite did not design, as a scenario file: a netgenerate grid (docs/scenarios.md).

The grid (3 x 3 junctions, 100 m streets, 2 lanes each way, `priority` junctions, no U-turns) is built by
the netgenerate of the pinned eclipse-sumo wheel into a temporary folder. Its 24 edges and 9 junctions
are more regions than the drivable raster holds (32), so it also checks that only the routes' own
regions are rasterised. Expected positions and routes come from the network file read with sumolib
and from hand calculation, not from the env.
"""
from __future__ import annotations

import json
import math
import subprocess
from pathlib import Path

import numpy as np
import pytest

from coin_sumo.scenarios import FILES_ENV, ScenarioFileError, UnknownScenarioError, get_scenario
from coin_sumo.scripted import ScriptedDriver
from coin_sumo.sim.geometry import load_geometry

GRID = ["--grid", "--grid.number", "3", "--grid.length", "100", "--default.lanenumber", "2", "--no-turnarounds",
        "--no-warnings"]
#: A0A1 runs north on the west side (x = 0) into A1; C2C1 south on the east side into C1
SCENARIO = '''name = "grid3"
net_file = "grid.net.xml"
agents = 8
horizon = 300

[spawn.A0A1]
routes = [["A0A1", "A1A2"], ["A0A1", "A1B1", "B1C1"]]

[spawn.C2C1]
lanes = [1]
routes = [["C2C1", "C1C0"], ["C2C1", "C1B1", "B1A1"]]
'''


def netgenerate(out: Path, junctions: str = "priority", *extra: str) -> Path:
    import sumolib

    subprocess.run([sumolib.checkBinary("netgenerate"), *GRID, "--default.junctions.type", junctions, *extra,
                    "-o", str(out)], check=True, capture_output=True)
    return out


@pytest.fixture(scope="module")
def grid_dir(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("grid")
    netgenerate(d / "grid.net.xml")
    (d / "grid.toml").write_text(SCENARIO)
    return d


@pytest.fixture(autouse=True)
def _own_registry(monkeypatch):
    """Scenario files registered by a test stay in that test (the registry lives in os.environ)."""
    monkeypatch.delenv(FILES_ENV, raising=False)


def lane_shape(net_file: Path, lane_id: str) -> np.ndarray:
    import sumolib

    return np.asarray(sumolib.net.readNet(str(net_file)).getLane(lane_id).getShape())


def scripted_outcome(env, spawn: tuple[int, int, int], max_steps: int = 1500) -> str | None:
    """The outcome of one scripted agent started at ``spawn`` (spawn lane, slot, route), None if none in time."""
    obs, _ = env.reset(seed=0, options={"spawns": [spawn]})
    driver = ScriptedDriver()
    for _ in range(max_steps):
        obs, _, _, _, infos = env.step(driver.act(env, obs))
        outcome = next((i["outcome"] for i in infos.values() if "outcome" in i), None)
        if outcome:
            return outcome
    return None


def test_scenario_file_passes_pettingzoos_parallel_api_test(make, grid_dir):
    from pettingzoo.test import parallel_api_test

    env = make(str(grid_dir / "grid.toml"), max_agent_steps=60, horizon=40)
    parallel_api_test(env, num_cycles=80)


def test_keys_reach_the_env(make, grid_dir):
    path = str(grid_dir / "grid.toml")
    env = make(path)
    assert env.config.horizon == 300  # the file's horizon is the env's default ...
    assert make(path, horizon=50).config.horizon == 50  # ... and an explicit override wins
    geo = env.geo
    # A0A1 holds slots on both lanes, C2C1 on lane 1 only (its `lanes` key): 3 spawn lanes x 6 slots
    assert [(sl.edge, sl.lane) for sl in geo.spawn_lanes] == [("A0A1", 0), ("A0A1", 1), ("C2C1", 1)]
    assert env.n_init == 8
    with pytest.raises(ValueError, match=r"accepted: 1\.\.18"):
        make(path, num_agents=19)
    # only the routes' 8 edges and 3 junctions are regions (the whole grid has 24 + 9 > 32)
    assert sorted(geo.region_names) == sorted(["A0A1", "A1A2", "A1B1", "B1C1", "C2C1", "C1C0", "C1B1", "B1A1",
                                               ":A1", ":B1", ":C1"])
    assert get_scenario("grid3").source == Path(path).resolve()  # known by name once read


def test_agents_spawn_on_the_named_lanes_and_drive_the_route(make, grid_dir):
    """A lone scripted agent on slot 0 of A0A1 lane 0, straight route A0A1 -> A1A2: it starts 4 m along the
    lane (hand calculation on the lane's shape from the .net.xml) and arrives at the end of A1A2."""
    net = grid_dir / "grid.net.xml"
    env = make(str(grid_dir / "grid.toml"), num_agents=1, allow_respawn=False)
    route = env.geo.spawn_lanes[0].routes[0]
    assert env.geo.route_edges[route] == ("A0A1", "A1A2")
    obs, _ = env.reset(seed=0, options={"spawns": [(0, 0, route)]})
    shape = lane_shape(net, "A0A1_0")
    direction = (shape[1] - shape[0]) / np.linalg.norm(shape[1] - shape[0])
    expect = shape[0] + 4.0 * direction
    tab = env.vehicle_table()
    assert np.hypot(tab["x"][0] - expect[0], tab["y"][0] - expect[1]) < 1e-6
    assert math.isclose(tab["heading"][0], math.atan2(direction[1], direction[0]), abs_tol=1e-9)
    driver, outcome = ScriptedDriver(), None
    for _ in range(1500):
        obs, _, _, _, infos = env.step(driver.act(env, obs))
        last = env.vehicle_table()
        outcome = next((i["outcome"] for i in infos.values() if "outcome" in i), None)
        if outcome or not env.agents:
            break
        end_xy = (last["x"][0], last["y"][0])
    assert outcome == "success"
    end = lane_shape(net, "A1A2_0")[-1]
    assert np.hypot(end_xy[0] - end[0], end_xy[1] - end[1]) < 5.0 + 1.0  # success_distance, one step of travel


def test_route_lanes_are_chosen_so_the_whole_route_is_drivable(tmp_path, grid_dir):
    """A1B1 -> B1C1 -> C1C2: straight through B1, then left at C1, which only B1C1's lane 1 may do, and
    straight connections keep the lane, so even from A1B1 lane 0 the reference path must run on lane 1."""
    (tmp_path / "left.toml").write_text(f'net_file = "{grid_dir / "grid.net.xml"}"\nagents = 2\n'
                                        '[spawn.A1B1]\nroutes = [["A1B1", "B1C1", "C1C2"]]\n')
    geo = load_geometry(get_scenario(str(tmp_path / "left.toml")))
    lanes = {sl.lane: geo.route_lanes[sl.routes[0]] for sl in geo.spawn_lanes}
    for spawn_lane in (0, 1):
        normal = [ln for ln in lanes[spawn_lane] if not ln.startswith(":")]
        assert normal == ["A1B1_1", "B1C1_1", "C1C2_1"], spawn_lane


def test_routes_from_a_rou_xml(tmp_path, grid_dir):
    """<route> alone and inside a vehicle, and a <trip> routed on the shortest path (C2C1 -> C1B1 -> B1A1,
    three 100 m blocks; any other path is at least five), grouped by first edge in file order."""
    (tmp_path / "grid.rou.xml").write_text(
        '<routes>\n  <route id="r0" edges="A0A1 A1A2"/>\n'
        '  <vehicle id="v0" depart="0"><route edges="C2C1 C1C0"/></vehicle>\n'
        '  <trip id="t0" depart="0" from="C2C1" to="B1A1"/>\n  <route id="dup" edges="A0A1 A1A2"/>\n</routes>\n')
    (tmp_path / "rou.toml").write_text(f'name = "from-routes"\nnet_file = "{grid_dir / "grid.net.xml"}"\n'
                                       'agents = 4\nroutes_file = "grid.rou.xml"\n')
    spec = get_scenario(str(tmp_path / "rou.toml"))
    assert spec.name == "from-routes"
    assert spec.spawn_edges == ("A0A1", "C2C1")
    assert spec.routes == {"A0A1": (("A0A1", "A1A2"),), "C2C1": (("C2C1", "C1C0"), ("C2C1", "C1B1", "B1A1"))}


NET, AGENTS = 'net_file = "grid.net.xml"\n', "agents = 4\n"
SPAWN = '[spawn.A0A1]\nroutes = [["A0A1", "A1A2"]]\n'
BAD = [
    (NET + AGENTS + "agent = 3\n" + SPAWN, "unknown key 'agent'"),
    (AGENTS + SPAWN, "missing key 'net_file'"),
    (NET + SPAWN, "missing key 'agents'"),
    (NET + "agents = 2.5\n" + SPAWN, "agents must be an integer of at least 1, got 2.5"),
    ('net_file = "nope.net.xml"\n' + AGENTS + SPAWN, "net_file = 'nope.net.xml': no such file"),
    ('name = "my grid"\n' + NET + AGENTS + SPAWN, "name = 'my grid' is not a usable scenario name"),
    ('name = "intersection"\n' + NET + AGENTS + SPAWN, "is a built-in scenario's"),
    (NET + "agents = 100\n" + SPAWN, "agents = 100 is more than the 12 spawn slots"),
    (NET + AGENTS + "slots = [4.0, 8.0]\n" + SPAWN, "must ascend in steps of at least 8"),
    (NET + AGENTS + "slots = [4.0, 84.0]\n" + SPAWN, "spawn lane A0A1_0 is 83.2 m long"),
    (NET + AGENTS, "no routes"),
    (NET + AGENTS + '[spawn.X9Y9]\nroutes = [["X9Y9"]]\n', "spawn edge 'X9Y9' is not an edge"),
    (NET + AGENTS + '[spawn.A1B1]\nroutes = [["A1B1", "C1C2"]]\n',
     "not connected: no connection from 'A1B1' to 'C1C2'"),
    (NET + AGENTS + '[spawn.A1B1]\nroutes = [["A1B1", "Q"]]\n', "edge 'Q' is not in the network"),
    (NET + AGENTS + '[spawn.A1B1]\nroutes = [["B1C1"]]\n', "does not start on its spawn edge 'A1B1'"),
    (NET + AGENTS + '[spawn.A1B1]\nlanes = [2]\nroutes = [["A1B1"]]\n', "lane 2 is not a lane of 'A1B1'"),
    (NET + AGENTS + '[spawn.A1B1]\nroute = [["A1B1"]]\n', "unknown key spawn.A1B1.route"),
    (NET + AGENTS + 'routes_file = "none.rou.xml"\n', "routes_file = 'none.rou.xml': no such file"),
    (NET + "agents = [\n", "not valid TOML"),
]


@pytest.mark.parametrize("text, message", BAD)
def test_bad_scenario_files_give_one_clear_error(tmp_path, grid_dir, text, message):
    import re

    (tmp_path / "grid.net.xml").symlink_to(grid_dir / "grid.net.xml")
    (tmp_path / "bad.toml").write_text(text)
    with pytest.raises(ScenarioFileError, match=re.escape(message)) as err:
        get_scenario(str(tmp_path / "bad.toml"))
    assert isinstance(err.value, UnknownScenarioError) and "\n" not in str(err.value).strip()
    assert str(tmp_path / "bad.toml") in str(err.value)  # the message names the file


@pytest.mark.parametrize("option, message", [(["unregulated"], "'unregulated'"),
                                             (["priority", "--lefthand"], "left-hand traffic")])
def test_networks_that_cannot_work_are_refused(tmp_path, option, message):
    netgenerate(tmp_path / "grid.net.xml", *option)
    (tmp_path / "g.toml").write_text(SCENARIO)
    with pytest.raises(ScenarioFileError, match=message):
        get_scenario(str(tmp_path / "g.toml"))


def test_name_reaches_spawned_processes(grid_dir):
    """A vector-env worker is a fresh ("spawn") process: it finds the file by the scenario's name."""
    from coin_sumo.vector import SubprocVectorEnv

    get_scenario(str(grid_dir / "grid.toml"))
    vec = SubprocVectorEnv.of("grid3", 1, horizon=5)
    try:
        (obs, _), = vec.reset(seed=[0])
        assert len(obs) == 8
    finally:
        vec.close()


def test_run_trains_tests_and_reports_on_a_scenario_file(tmp_path, grid_dir, capsys):
    """`coin-bench run` then `coin-bench report` (in this process; the run's job in its own worker process,
    which finds the file again by the scenario's name)."""
    from coin_sumo.cli import main

    out = tmp_path / "store"
    small = ["--profile", "smoke", "--set", "protocol.train_env_steps=200", "--set", "protocol.checkpoint_every=100",
             "--set", "protocol.train_seeds=[0]", "--set", "protocol.test_seeds=[0]", "--set", "train_env.horizon=20",
             "--set", "train_env.max_agent_steps=40", "--set", "test_env.horizon=30", "--set",
             "test_env.max_agent_steps=40", "--set", "method_config.learning_starts=64",
             "--set", "method_config.warmup_transitions=64", "--out", str(out), "--workers", "1"]
    assert main(["run", "--methods", "itd3", "--scenarios", str(grid_dir / "grid.toml"), *small]) == 0, \
        capsys.readouterr().err
    job = out / "jobs" / "itd3__grid3__seed0"
    assert json.loads((job / "result.json").read_text())["env_steps"] == 200
    rows = (job / "test_episodes.csv").read_text().splitlines()
    assert len(rows) == 2 and rows[1].startswith("itd3,grid3,0,0,8,")
    assert json.loads((out / "run.json").read_text())["scenario_files"] == {"grid3": str(grid_dir / "grid.toml")}
    import os

    os.environ.pop(FILES_ENV, None)  # the report finds the file from the store alone
    assert main(["report", str(out), "--out", str(tmp_path / "report")]) == 0, capsys.readouterr().err
    assert (tmp_path / "report" / "figures" / "trajectories_grid3.png").is_file()
    assert "grid3" in (tmp_path / "report" / "summary.csv").read_text()


def test_run_refuses_a_bad_scenario_file_in_one_line(tmp_path, grid_dir, capsys):
    from coin_sumo.cli import main

    (tmp_path / "bad.toml").write_text('net_file = "grid.net.xml"\nagents = 4\n')
    code = main(["run", "--methods", "itd3", "--scenarios", str(tmp_path / "bad.toml"), "--profile", "smoke",
                 "--out", str(tmp_path / "store")])
    err = capsys.readouterr().err
    assert code != 0 and "no such file" in err and "Traceback" not in err
    assert len(err.strip().splitlines()) == 1
    assert not (tmp_path / "store").exists()  # refused before anything was written


@pytest.fixture(scope="module")
def braunschweig(tmp_path_factory) -> Path:
    """A real city network the pinned eclipse-sumo wheel ships (its bs3d game: Braunschweig, with the
    routes of its .rou.xml): joints where a node only splits a road at a bend, lanes set a little wider
    apart than their widths, a cluster junction joined by netconvert, left turns through internal junctions."""
    import sumo

    src = Path(sumo.__file__).parent / "tools" / "game" / "bs3d"
    if not (src / "bs.net.xml").is_file():
        pytest.skip(f"{src} is not in this eclipse-sumo wheel")
    tmp_path = tmp_path_factory.mktemp("bs")
    (tmp_path / "bs.toml").write_text(f'name = "braunschweig"\nnet_file = "{src / "bs.net.xml"}"\n'
                                      f'routes_file = "{src / "bs3d.rou.xml"}"\nagents = 8\n'
                                      "slots = [4.0, 12.0, 20.0, 28.0]\n")  # the shortest spawn edge is 45.9 m
    return tmp_path / "bs.toml"


@pytest.mark.parametrize("spawn_edge, route_end", [
    ("166445412", "23204862"),  # lane 0 spawn, a left turn that only lane 1 makes: the strip between the lanes
    ("61734682#3", "30425847#0"),  # through a joint at a bend (node 1778997188, a 0.1 m internal lane)
    ("166445406", "23204862"),  # the same at node 1778997184, 46 m after the spawn slots
])
def test_a_lone_scripted_driver_succeeds_on_a_real_city_network(make, braunschweig, spawn_edge, route_end):
    env = make(str(braunschweig), num_agents=1, allow_respawn=False)
    li = next(k for k, sl in enumerate(env.geo.spawn_lanes) if sl.edge == spawn_edge and sl.lane == 0)
    route = next(r for r in env.geo.spawn_lanes[li].routes if env.geo.route_edges[r][-1] == route_end)
    assert scripted_outcome(env, (li, 0, route)) == "success"


@pytest.mark.parametrize("joint", ["1778997184", "1778997188"])
def test_a_joint_at_a_bend_is_road_all_round(braunschweig, joint):
    """Where a node only joins two edges at a bend, the lanes' rectangles leave a wedge open on the outer
    side; every point within half a lane width of the joint (on each of its lanes) must be road."""
    import sumolib

    spec = get_scenario(str(braunschweig))
    geo = load_geometry(spec)
    net = sumolib.net.readNet(str(spec.net_file), withInternal=True)
    for ln in net.getEdge(f":{joint}_0").getLanes():
        centre, r = np.asarray(ln.getShape()[0]), ln.getWidth() / 2 - 0.05
        for t in np.linspace(0, 2 * math.pi, 72, endpoint=False):
            x, y = centre + r * np.array([math.cos(t), math.sin(t)])
            cell = geo.raster[int((y - geo.origin[1]) / geo.cell), int((x - geo.origin[0]) / geo.cell)]
            assert cell != 0, (ln.getID(), round(math.degrees(t)))


#: two streets crossing, as OpenStreetMap data (a 4-lane secondary road with a geometry node, a residential
#: street, a footway that the import must drop); 200 m arms
OSM = """<?xml version="1.0" encoding="UTF-8"?>
<osm version="0.6" generator="test_custom_scenario">
  <bounds minlat="52.2600" minlon="10.5200" maxlat="52.2645" maxlon="10.5260"/>
  <node id="1" lat="52.2620" lon="10.5200"/><node id="2" lat="52.2620" lon="10.5230"/>
  <node id="3" lat="52.2620" lon="10.5260"/><node id="4" lat="52.2600" lon="10.5230"/>
  <node id="5" lat="52.2640" lon="10.5230"/><node id="6" lat="52.2621" lon="10.5215"/>
  <node id="7" lat="52.2645" lon="10.5235"/>
  <way id="10"><nd ref="1"/><nd ref="6"/><nd ref="2"/><nd ref="3"/>
    <tag k="highway" v="secondary"/><tag k="lanes" v="4"/></way>
  <way id="20"><nd ref="4"/><nd ref="2"/><nd ref="5"/><tag k="highway" v="residential"/></way>
  <way id="30"><nd ref="5"/><nd ref="7"/><tag k="highway" v="footway"/></way>
</osm>
"""
#: the netconvert import of an OSM file in docs/scenarios.md ("Building a network")
OSM_IMPORT = ["--geometry.remove", "--ramps.guess", "--junctions.join", "--tls.guess-signals", "--tls.discard-simple",
              "--tls.join", "--no-turnarounds", "--keep-edges.by-vclass", "passenger", "--remove-edges.isolated",
              "--default.lanewidth", "3.5"]


def test_an_osm_import_by_the_readme_recipe_is_a_scenario(make, tmp_path):
    """netconvert --osm-files with the options of docs/scenarios.md: the ways become edges 10#0 ... (the way id, '-' for
    the opposite direction, '#k' the piece), the footway is gone, and a right turn from the 2-lane road
    into the 1-lane street is drivable (with SUMO's default 3.2 m lanes the scripted car grazes the edge)."""
    import sumolib

    (tmp_path / "map.osm").write_text(OSM)
    subprocess.run([sumolib.checkBinary("netconvert"), "--osm-files", str(tmp_path / "map.osm"), *OSM_IMPORT,
                    "--no-warnings", "-o", str(tmp_path / "map.net.xml")], check=True, capture_output=True)
    edges = {e.getID() for e in sumolib.net.readNet(str(tmp_path / "map.net.xml")).getEdges()}
    assert edges == {"10#0", "10#1", "-10#0", "-10#1", "20#0", "20#1", "-20#0", "-20#1"}
    (tmp_path / "map.toml").write_text('net_file = "map.net.xml"\nagents = 4\n'
                                       '[spawn."10#0"]\nroutes = [["10#0", "10#1"], ["10#0", "-20#0"]]\n')
    env = make(str(tmp_path / "map.toml"), num_agents=1, allow_respawn=False)
    assert env.spec_.name == "map"
    right = env.geo.spawn_lanes[0].routes[1]
    assert env.geo.route_edges[right] == ("10#0", "-20#0")
    assert scripted_outcome(env, (0, 0, right)) == "success"


def test_a_file_restating_the_intersection_gives_its_episode(tmp_path):
    """A scenario file naming the built-in intersection's network, spawn edges and routes (in its order)
    is the same scenario: the same geometry, and the same episode from the same seed, step for step."""
    import coin_sumo
    from coin_sumo.scenarios import networks_dir

    arms = ("N", "E", "S", "W")
    spawn = "".join(f"[spawn.{a}_in]\nroutes = {[[f'{a}_in', f'{b}_out'] for b in arms]}\n" for a in arms)
    (tmp_path / "ix.toml").write_text(f'net_file = "{networks_dir() / "intersection" / "intersection.net.xml"}"\n'
                                      f"agents = 30\n{spawn}".replace("'", '"'))
    runs = []
    for scenario in ("intersection", str(tmp_path / "ix.toml")):
        env = coin_sumo.make_env(scenario, horizon=30, max_agent_steps=40)
        rng = np.random.default_rng(0)
        obs, _ = env.reset(seed=3)
        trace = [sorted((a, o.tobytes()) for a, o in obs.items())]
        while env.agents:
            obs, rew, *_ = env.step(dict(zip(env.agents, rng.uniform(-1, 1, (len(env.agents), 2)))))
            trace.append(sorted((a, o.tobytes(), rew.get(a)) for a, o in obs.items()))
        env.close()
        runs.append(trace)
    assert len(runs[0]) > 30 and runs[0] == runs[1]


def road_holes(geo) -> list[tuple[int, float]]:
    """(route, s) of every point within a lane width less 0.3 m of a route's reference line, every 0.05 m
    (its first and last 0.5 m left out), whose raster cell holds no region."""
    holes = []
    for r in range(len(geo.route_edges)):
        pts, cum = geo.pts[geo.route_start[r]:geo.route_end[r] + 1], geo.cum[geo.route_start[r]:geo.route_end[r] + 1]
        s = np.arange(0.5, cum[-1] - 0.5, 0.05)
        xy = np.stack([np.interp(s, cum, pts[:, 0]), np.interp(s, cum, pts[:, 1])], axis=1)
        tangent = np.stack([np.interp(s + 0.1, cum, pts[:, k]) - xy[:, k] for k in (0, 1)], axis=1)
        normal = np.stack([-tangent[:, 1], tangent[:, 0]], axis=1) / np.linalg.norm(tangent, axis=1, keepdims=True)
        for off in np.linspace(-(geo.lane_width / 2 - 0.15), geo.lane_width / 2 - 0.15, 15):
            q = xy + off * normal
            cells = geo.raster[((q[:, 1] - geo.origin[1]) / geo.cell).astype(int),
                               ((q[:, 0] - geo.origin[0]) / geo.cell).astype(int)]
            holes += [(r, float(x)) for x in s[cells == 0]]
    return holes


def test_every_route_is_road_across_its_lane(braunschweig, grid_dir):
    """No hole in the road along any route: where a lane's end and a junction's outline do not quite meet
    (Braunschweig's cluster junction), the sliver between them is road too."""
    for path in (braunschweig, grid_dir / "grid.toml"):
        assert road_holes(load_geometry(get_scenario(str(path)))) == [], path


def test_a_route_no_lane_can_follow_is_refused(tmp_path, grid_dir, capsys):
    """B2B1 -> B1C1 -> C1C0: the edges connect, but the left turn into B1C1 arrives on its lane 1 and only
    lane 0 turns right at C1 (the .net.xml's connections): no lane leads along the whole route."""
    from coin_sumo.cli import main
    from coin_sumo.sim.geometry import NetworkFileError

    (tmp_path / "lanes.toml").write_text(f'net_file = "{grid_dir / "grid.net.xml"}"\nagents = 2\n'
                                         '[spawn.B2B1]\nroutes = [["B2B1", "B1C1", "C1C0"]]\n')
    with pytest.raises(NetworkFileError, match=r"no lane of B2B1 leads along the route"):
        load_geometry(get_scenario(str(tmp_path / "lanes.toml")))
    code = main(["run", "--methods", "itd3", "--scenarios", str(tmp_path / "lanes.toml"), "--profile", "smoke",
                 "--out", str(tmp_path / "store")])
    err = capsys.readouterr().err
    assert code != 0 and "no lane of B2B1 leads along the route" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "store").exists()
