"""The scenario specs: network file, spawn lanes, routes, agent counts (docs/design.md section 2).

A route is named by (spawn edge, exit edge) and given as its list of normal edges; the lane-level
path through junctions is resolved from the network's connections by `coin_sumo.sim.geometry`.
The scenario layer is the first of the package: it imports nothing of coin_sumo but its own
`scenario_file` (a user's TOML scenario, docs/scenarios.md), and the simulator layer
(`sim.netgen`, which writes the networks, `sim.geometry`) reads the names it needs from here.

Besides the built-in names, `get_scenario` takes the path of a scenario file (``*.toml``); once read, the
file's scenario is also known by its name in this process and in the processes it spawns (the name and
path travel in the environment variable ``COIN_SUMO_SCENARIO_FILES``), so jobs, vector-env workers and
stores can carry the safe name while each process finds the file again.
"""
from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path

from coin_sumo.scenario_file import ScenarioFileError, UnknownScenarioError, is_scenario_file, read_scenario_file

#: the roundabout's arms in ring order: counter-clockwise (right-hand traffic); its edge names and
#: routes follow it (``sim.netgen`` builds the ring from it, :func:`_roundabout` routes along it)
RING_ORDER = ("E", "N", "W", "S")

BENCHMARK_SCENARIOS = ("intersection", "roundabout", "bottleneck")
TEST_SCENARIOS = ("straight",)
ALL_SCENARIOS = BENCHMARK_SCENARIOS + TEST_SCENARIOS


def networks_dir() -> Path:
    """The repository's `networks/` folder (the package is installed editable from the repo)."""
    return Path(__file__).resolve().parents[1] / "networks"


@dataclass(frozen=True)
class ScenarioSpec:
    """Everything the simulator layer and the env need to know about one scenario."""

    name: str
    #: agents alive at the start of an episode (and the cap on live + wrecked vehicles)
    default_agents: int
    #: inbound edges whose lanes hold the spawn slots
    spawn_edges: tuple[str, ...]
    #: for each spawn edge, the list of routes (normal edges from spawn to exit) it may be given
    routes: dict[str, tuple[tuple[str, ...], ...]]
    #: initial agent counts of the generalisation sweep
    sweep: tuple[int, ...] = field(default=())
    #: a scenario file's network (None for the built-ins: networks/<name>/<name>.net.xml)
    net_path: Path | None = None
    #: the scenario file this spec was read from (None for the built-ins)
    source: Path | None = None
    #: spawn edge -> the lane indices holding slots (None: every lane of every spawn edge)
    spawn_lanes: dict[str, tuple[int, ...]] | None = None
    #: slot centres in m from each spawn lane's start (None: the env's six, sim.geometry.SLOT_OFFSETS)
    slot_offsets: tuple[float, ...] | None = None
    #: the env's default horizon on this scenario (None: EnvConfig's); an explicit override still wins
    horizon: int | None = None

    @property
    def net_file(self) -> Path:
        if self.net_path is not None:
            return self.net_path
        return networks_dir() / self.name / f"{self.name}.net.xml"


def _intersection() -> ScenarioSpec:
    arms = ("N", "E", "S", "W")
    routes = {f"{a}_in": tuple((f"{a}_in", f"{b}_out") for b in arms) for a in arms}
    return ScenarioSpec("intersection", 30, tuple(routes), routes, sweep=(6, 12, 18, 24, 30, 36))


def _roundabout() -> ScenarioSpec:
    routes = {}
    n = len(RING_ORDER)
    for i, a in enumerate(RING_ORDER):
        per_exit = []
        for hops in range(1, n + 1):  # hops ring edges; the own arm (hops = n) is a full circle
            ring = [f"r{RING_ORDER[(i + h) % n]}2r{RING_ORDER[(i + h + 1) % n]}" for h in range(hops)]
            exit_arm = RING_ORDER[(i + hops) % n]
            per_exit.append((f"{a}_in", *ring, f"{exit_arm}_out"))
        routes[f"{a}_in"] = tuple(per_exit)
    return ScenarioSpec("roundabout", 40, tuple(routes), routes, sweep=(8, 16, 24, 32, 40, 48))


def _bottleneck() -> ScenarioSpec:
    routes = {"EB_in": (("EB_in", "EB_neck", "EB_out"),), "WB_in": (("WB_in", "WB_neck", "WB_out"),)}
    return ScenarioSpec("bottleneck", 20, tuple(routes), routes, sweep=(8, 12, 16, 20, 24, 28, 32))


def _straight() -> ScenarioSpec:
    return ScenarioSpec("straight", 1, ("road",), {"road": (("road",),)}, sweep=(1,))


_SPECS = {"intersection": _intersection, "roundabout": _roundabout, "bottleneck": _bottleneck, "straight": _straight}


#: the environment variable that carries {name: scenario file} to spawned processes
FILES_ENV = "COIN_SUMO_SCENARIO_FILES"
#: scenario file path -> (its and its network's mtimes, the spec read from it)
_FILE_CACHE: dict[str, tuple[tuple[int, int], ScenarioSpec]] = {}


def registered_files() -> dict[str, str]:
    """Name -> scenario file of every scenario file read (or registered) in this process or its parent."""
    try:
        data = json.loads(os.environ.get(FILES_ENV, "{}"))
    except ValueError:
        return {}
    return {str(k): str(v) for k, v in data.items()} if isinstance(data, dict) else {}


def register_scenario_file(path: str | Path, name: str | None = None) -> ScenarioSpec:
    """Read a scenario file and make its name known here and in spawned processes; ScenarioFileError if
    it cannot be used or (with ``name``) it is not the scenario of that name any more."""
    spec = _read_file(str(path))
    if name is not None and spec.name != name:
        raise ScenarioFileError(f"scenario file {path} now names scenario {spec.name!r}, not {name!r}")
    files = registered_files()
    if files.get(spec.name) != str(spec.source):
        files[spec.name] = str(spec.source)
        os.environ[FILES_ENV] = json.dumps(files)
    return spec


def _read_file(path: str) -> ScenarioSpec:
    """The spec of a scenario file, read again only when the file or its network changed."""
    key = str(Path(path).resolve())
    hit = _FILE_CACHE.get(key)
    if hit is not None:
        spec = hit[1]
        try:
            if (Path(key).stat().st_mtime_ns, spec.net_file.stat().st_mtime_ns) == hit[0]:
                return spec
        except OSError:
            pass
    spec = ScenarioSpec(**read_scenario_file(key, reserved=ALL_SCENARIOS))
    _FILE_CACHE[key] = ((Path(key).stat().st_mtime_ns, spec.net_file.stat().st_mtime_ns), spec)
    return spec


def get_scenario(name: str) -> ScenarioSpec:
    """A built-in scenario by name, a scenario file by path (``*.toml``), or a scenario file read before by its name."""
    if name in _SPECS:
        return _SPECS[name]()
    if isinstance(name, (str, Path)) and is_scenario_file(str(name)):
        return register_scenario_file(name)
    files = registered_files()
    if name in files:
        return register_scenario_file(files[name], name)
    import difflib

    close = difflib.get_close_matches(str(name), [*ALL_SCENARIOS, *TEST_SCENARIOS, *files], n=1)
    hint = f"; did you mean {close[0]!r}?" if close else ";"
    raise UnknownScenarioError(f"unknown scenario {name!r}{hint} valid scenarios: {', '.join(ALL_SCENARIOS)}, "
                               "or the path of a scenario file (.toml)")
