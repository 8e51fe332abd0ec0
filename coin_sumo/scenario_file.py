"""A scenario of the user's own: a TOML file naming a SUMO network, its spawn lanes and slots, and routes.

The file is read with tomllib and checked key by key against the network (read with sumolib), so a
typo, a missing file, an edge the network lacks or a route whose edges do not follow one another stops
here with one line naming the key and the value (docs/scenarios.md). What it gives back is the
keyword arguments of ``coin_sumo.scenarios.ScenarioSpec``; this module imports nothing of coin_sumo
(the scenario layer builds the spec from them), so the two modules import one way.
"""
from __future__ import annotations

import math
import re
import tomllib
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Any

#: a safe scenario name: it is part of job ids and store paths (``method__scenario__seedK``)
NAME_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_-]{0,62}$")
#: the keys a scenario file may hold, with a word on each (unknown keys are refused with this list)
KEYS = ("name", "net_file", "agents", "horizon", "slots", "routes_file", "spawn")
SPAWN_KEYS = ("lanes", "routes")
#: SUMO's vehicle class of the agents (DEFAULT_VEHTYPE): every lane they use must allow it
VCLASS = "passenger"
#: the narrowest lane accepted (m): the agents are 1.85 m wide and need room to steer
MIN_LANE_WIDTH = 2.5
#: spawn slots: the first at least this far from the lane's start, each this far from the next (the env's
#: 8 m respawn box), and the lane this much longer than the last slot (half a car and the heading sample)
MIN_FIRST_SLOT = 2.5
MIN_SLOT_GAP = 8.0
SLOT_TAIL = 3.0
# The sizes of an episode, bounded here (the lowest layer that reads one: a scenario file's horizon) for the
# env's arguments and the run profiles too; each bound's reason is part of its refusal (docs/limits.md).
MAX_HORIZON = 1_000_000  #: env steps of respawning in an episode (the perf tool's dense-traffic setting)
HORIZON_WHY = ("the env names one agent per possible spawn, horizon x spawn places: at 1000000 steps, 28 h of "
               "simulated traffic and 1000 times the paper's episode, that is already seconds and hundreds of MB")
MAX_AGENT_STEPS = 1_000_000  #: steps before an agent is truncated
AGENT_STEPS_WHY = "an agent that stands still keeps its episode going this long: 1000000 steps are 28 h of driving"
MAX_BACKGROUND = 1000  #: SUMO-driven vehicles of mixed traffic
BACKGROUND_WHY = ("SUMO keeps every one in its books, running or waiting for room; the benchmark's roads hold "
                  "about 160 cars nose to tail, so more only queue for insertion at a cost every step")
MAX_SLOTS = 1000  #: spawn slots per spawn lane (each 8 m from the next: 8 km of lane)


class UnknownScenarioError(ValueError):
    """A scenario name that is neither built in nor a scenario file (the message lists the valid ones)."""


class ScenarioFileError(UnknownScenarioError):
    """A scenario file that cannot be used: the message names the file, the key and the value."""


def is_scenario_file(name: str) -> bool:
    """Whether ``name`` is a path to a scenario file (ends with .toml) rather than a scenario's name."""
    return str(name).lower().endswith(".toml")


def read_scenario_file(path: str | Path, reserved: tuple[str, ...] = ()) -> dict[str, Any]:
    """ScenarioSpec keyword arguments from the TOML file at ``path``; ScenarioFileError on anything wrong.

    :param reserved: names the file's scenario may not take (the built-in scenarios').
    """
    path = Path(path).resolve()
    where = str(path)
    if not path.is_file():
        raise ScenarioFileError(f"scenario file {where} does not exist")
    try:
        data = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioFileError(f"scenario file {where} is not valid TOML: {exc}") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ScenarioFileError(f"cannot read scenario file {where}: {getattr(exc, 'strerror', None) or exc}") from None
    unknown = [k for k in data if k not in KEYS]
    if unknown:
        raise ScenarioFileError(f"{where}: unknown key {unknown[0]!r} (valid: {', '.join(KEYS)})")
    name = _name(data, path, reserved)
    net_path = _file_key(data, "net_file", path, required=True)
    net = _read_net(net_path, where)
    agents = _int_key(data, "agents", where, required=True)
    horizon = _int_key(data, "horizon", where, required=False)
    if horizon is not None and horizon > MAX_HORIZON:
        raise ScenarioFileError(f"{where}: horizon = {horizon} is more than {MAX_HORIZON} ({HORIZON_WHY})")
    slots = _slots(data, where)
    routes = _routes(data, path, net, where)
    spawn_lanes = _spawn_lanes(data, routes, net, where)
    for edge, lanes in spawn_lanes.items():
        _check_spawn_lanes(net, edge, lanes, slots, where)
    n_slots = sum(len(lanes) for lanes in spawn_lanes.values()) * len(slots)
    if agents > n_slots:
        raise ScenarioFileError(f"{where}: agents = {agents} is more than the {n_slots} spawn slots "
                                f"({len(slots)} slots on each of {n_slots // len(slots)} spawn lanes)")
    return {"name": name, "default_agents": agents, "spawn_edges": tuple(routes),
            "routes": {e: tuple(rs) for e, rs in routes.items()}, "sweep": (agents,), "net_path": net_path,
            "source": path, "spawn_lanes": spawn_lanes, "slot_offsets": slots, "horizon": horizon}


def _name(data: dict[str, Any], path: Path, reserved: tuple[str, ...]) -> str:
    name = data.get("name", path.stem.removesuffix(".scenario"))
    if not isinstance(name, str) or not NAME_RE.match(name) or "__" in name:
        what = f"name = {name!r}" if "name" in data else f"the file name {path.stem!r} (no name key)"
        raise ScenarioFileError(f"{path}: {what} is not a usable scenario name (accepted: letters, digits, "
                                f"'-' and single '_', at most 63, starting with a letter or digit)")
    if name in reserved:
        raise ScenarioFileError(f"{path}: name = {name!r} is a built-in scenario's; choose another name")
    return name


def _file_key(data: dict[str, Any], key: str, path: Path, required: bool) -> Path | None:
    """A file named by ``key``, resolved against the scenario file's folder; it must exist."""
    if key not in data:
        if required:
            raise ScenarioFileError(f"{path}: missing key {key!r}")
        return None
    value = data[key]
    if not isinstance(value, str) or not value:
        raise ScenarioFileError(f"{path}: {key} must be a file path (a string), got {value!r}")
    target = (path.parent / value).resolve()
    if not target.is_file():
        raise ScenarioFileError(f"{path}: {key} = {value!r}: no such file ({target})")
    return target


def _int_key(data: dict[str, Any], key: str, where: str, required: bool) -> int | None:
    if key not in data:
        if required:
            raise ScenarioFileError(f"{where}: missing key {key!r}")
        return None
    v = data[key]
    if not isinstance(v, int) or isinstance(v, bool) or v < 1:
        raise ScenarioFileError(f"{where}: {key} must be an integer of at least 1, got {v!r}")
    return v


def _slots(data: dict[str, Any], where: str) -> tuple[float, ...]:
    """Slot offsets (m from each spawn lane's start): the env's six 4..44 m unless the file gives them."""
    v = data.get("slots", [4.0, 12.0, 20.0, 28.0, 36.0, 44.0])
    ok = isinstance(v, list) and v and all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in v)
    if not ok:
        raise ScenarioFileError(f"{where}: slots must be a non-empty list of distances in m, got {v!r}")
    if len(v) > MAX_SLOTS:
        raise ScenarioFileError(f"{where}: slots holds {len(v)} distances, more than {MAX_SLOTS} (each 8 m from "
                                "the next: no spawn lane is that long)")
    slots = tuple(float(x) for x in v)
    bad = next((x for x in slots if not math.isfinite(x)), None)
    if bad is not None:
        raise ScenarioFileError(f"{where}: slots = {v!r} holds {bad!r}: each slot is a finite distance in m")
    if slots[0] < MIN_FIRST_SLOT:
        raise ScenarioFileError(f"{where}: slots = {v!r}: the first slot must be at least {MIN_FIRST_SLOT} m "
                                "from the lane's start")
    gaps = [b - a for a, b in zip(slots, slots[1:])]
    if any(g < MIN_SLOT_GAP for g in gaps):
        raise ScenarioFileError(f"{where}: slots = {v!r} must ascend in steps of at least {MIN_SLOT_GAP} m "
                                "(the respawn box; closer slots would start agents in a collision)")
    return slots


def _read_net(net_path: Path, where: str):
    """The network (sumolib, without internal lanes: the edge-level checks need none); right-hand only."""
    import sumolib

    try:
        root = ET.parse(net_path).getroot()
    except ET.ParseError as exc:
        raise ScenarioFileError(f"{where}: net_file {net_path} is not valid XML: {exc}") from None
    if root.tag != "net":
        raise ScenarioFileError(f"{where}: net_file {net_path} is not a SUMO network (root <{root.tag}>)")
    if root.get("lefthand", "false").lower() in ("true", "1"):
        raise ScenarioFileError(f"{where}: net_file {net_path} is a left-hand traffic network (lefthand=\"true\"); "
                                "only right-hand traffic is supported")
    try:
        return sumolib.net.readNet(str(net_path))
    except Exception as exc:  # noqa: BLE001 - sumolib raises assorted errors on files it cannot read
        raise ScenarioFileError(f"{where}: could not read net_file {net_path}: {exc}") from None


def _spawn_tables(data: dict[str, Any], where: str) -> dict[str, dict[str, Any]]:
    spawn = data.get("spawn", {})
    if not isinstance(spawn, dict) or not all(isinstance(t, dict) for t in spawn.values()):
        raise ScenarioFileError(f"{where}: spawn must hold one table per spawn edge, [spawn.\"EDGE\"]")
    for edge, table in spawn.items():
        bad = [k for k in table if k not in SPAWN_KEYS]
        if bad:
            raise ScenarioFileError(f"{where}: unknown key spawn.{edge}.{bad[0]} (valid: {', '.join(SPAWN_KEYS)})")
    return spawn


def _routes(data: dict[str, Any], path: Path, net, where: str) -> dict[str, list[tuple[str, ...]]]:
    """Spawn edge -> its routes: each [spawn.EDGE] table's routes, else the routes file's that start there."""
    spawn = _spawn_tables(data, where)
    rou = _file_key(data, "routes_file", path, required=False)
    from_file = _routes_file(rou, net, where) if rou is not None else {}
    if not spawn and not from_file:
        raise ScenarioFileError(f"{where}: no routes: give [spawn.\"EDGE\"] tables with routes, or routes_file")
    out: dict[str, list[tuple[str, ...]]] = {}
    for edge in spawn or from_file:
        if not net.hasEdge(edge):
            raise ScenarioFileError(f"{where}: spawn edge {edge!r} is not an edge of net_file {data['net_file']!r}")
        given = spawn.get(edge, {}).get("routes")
        if given is None:
            routes = from_file.get(edge, [])
            if not routes:
                why = f"no route of {rou.name} starts on it" if rou else "there is no routes_file"
                raise ScenarioFileError(f"{where}: spawn.{edge} has no routes, and {why}")
        else:
            if not isinstance(given, list) or not given or not all(
                    isinstance(r, list) and r and all(isinstance(e, str) for e in r) for r in given):
                raise ScenarioFileError(f"{where}: spawn.{edge}.routes must be a non-empty list of edge lists, "
                                        f"got {given!r}")
            routes = [tuple(r) for r in given]
        for r in routes:
            _check_route(net, edge, r, f"{where}: spawn.{edge}.routes" if given is not None else f"{where}: {rou}")
        out[edge] = list(dict.fromkeys(routes))
    return out


def _check_route(net, spawn_edge: str, route: tuple[str, ...], where: str) -> None:
    """A route starts on its spawn edge, names edges of the net that agents may use, each leading to the next."""
    if route[0] != spawn_edge:
        raise ScenarioFileError(f"{where}: route {list(route)} does not start on its spawn edge {spawn_edge!r}")
    for eid in route:
        if not net.hasEdge(eid):
            raise ScenarioFileError(f"{where}: route {list(route)}: edge {eid!r} is not in the network")
        e = net.getEdge(eid)
        if e.getFunction() == "internal":
            raise ScenarioFileError(f"{where}: route {list(route)}: {eid!r} is a junction's internal edge; "
                                    "name normal edges only")
        if not e.allows(VCLASS):
            raise ScenarioFileError(f"{where}: route {list(route)}: edge {eid!r} does not allow {VCLASS} vehicles")
        narrow = [ln.getID() for ln in e.getLanes() if ln.allows(VCLASS) and ln.getWidth() < MIN_LANE_WIDTH]
        if narrow:
            raise ScenarioFileError(f"{where}: route {list(route)}: lane {narrow[0]} is narrower than "
                                    f"{MIN_LANE_WIDTH} m")
    for a, b in zip(route, route[1:]):
        ea, eb = net.getEdge(a), net.getEdge(b)
        if eb not in ea.getOutgoing():
            raise ScenarioFileError(f"{where}: route {list(route)} is not connected: no connection from "
                                    f"{a!r} to {b!r}")
        node = ea.getToNode()
        if node.getType() == "unregulated":
            raise ScenarioFileError(f"{where}: route {list(route)} passes junction {node.getID()!r}, which is "
                                    "'unregulated' (no right of way, no internal lanes); rebuild the network "
                                    "with another junction type (netconvert --default.junctions.type priority)")


def _routes_file(rou: Path, net, where: str) -> dict[str, list[tuple[str, ...]]]:
    """The routes of a ``.rou.xml``, grouped by first edge in file order: every <route edges="...">
    (alone, inside a vehicle, flow or routeDistribution) and every <trip>/<flow> from/via/to, routed on
    the network's shortest path as duarouter would route it for a passenger car."""
    try:
        root = ET.parse(rou).getroot()
    except ET.ParseError as exc:
        raise ScenarioFileError(f"{where}: routes_file {rou} is not valid XML: {exc}") from None
    out: dict[str, list[tuple[str, ...]]] = {}
    for el in root.iter():
        if el.tag == "route" and el.get("edges"):
            edges = tuple(el.get("edges").split())
        elif el.tag in ("trip", "flow") and el.get("from") and el.get("to"):
            edges = _shortest(net, [el.get("from"), *(el.get("via") or "").split(), el.get("to")], rou, where)
        else:
            continue
        out.setdefault(edges[0], []).append(edges)
    if not out:
        raise ScenarioFileError(f"{where}: routes_file {rou} holds no <route edges=...> and no <trip from= to=>")
    return out


def _shortest(net, stops: list[str], rou: Path, where: str) -> tuple[str, ...]:
    edges: list[str] = []
    for a, b in zip(stops, stops[1:]):
        for eid in (a, b):
            if not net.hasEdge(eid):
                raise ScenarioFileError(f"{where}: routes_file {rou}: trip edge {eid!r} is not in the network")
        path, _ = net.getShortestPath(net.getEdge(a), net.getEdge(b), vClass=VCLASS)
        if not path:
            raise ScenarioFileError(f"{where}: routes_file {rou}: no path from {a!r} to {b!r}")
        ids = [e.getID() for e in path]
        edges += ids[1:] if edges else ids
    return tuple(edges)


def _spawn_lanes(data: dict[str, Any], routes: dict[str, list], net, where: str) -> dict[str, tuple[int, ...]]:
    """Spawn edge -> the lane indices that hold slots: the table's lanes, else every lane that allows cars."""
    spawn = data.get("spawn", {})
    out = {}
    for edge in routes:
        e = net.getEdge(edge)
        allowed = [ln.getIndex() for ln in e.getLanes() if ln.allows(VCLASS)]
        lanes = spawn.get(edge, {}).get("lanes", allowed)
        if not isinstance(lanes, list) or not lanes or not all(isinstance(x, int) and not isinstance(x, bool)
                                                               for x in lanes):
            raise ScenarioFileError(f"{where}: spawn.{edge}.lanes must be a non-empty list of lane indices, "
                                    f"got {lanes!r}")
        for x in lanes:
            if x not in allowed:
                raise ScenarioFileError(f"{where}: spawn.{edge}.lanes: lane {x} is not a lane of {edge!r} that "
                                        f"allows {VCLASS} vehicles (accepted: {allowed})")
        out[edge] = tuple(dict.fromkeys(lanes))
    return out


def _check_spawn_lanes(net, edge: str, lanes: tuple[int, ...], slots: tuple[float, ...], where: str) -> None:
    for idx in lanes:
        ln = net.getEdge(edge).getLane(idx)
        if ln.getLength() < slots[-1] + SLOT_TAIL:
            raise ScenarioFileError(f"{where}: spawn lane {ln.getID()} is {ln.getLength():.1f} m long; the slots "
                                    f"need {slots[-1] + SLOT_TAIL:.1f} m (the last at {slots[-1]:g} m): give "
                                    "fewer slots or a longer spawn edge")
