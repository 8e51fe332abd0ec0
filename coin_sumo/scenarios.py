"""The scenario specs: network file, spawn lanes, routes, agent counts (docs/design.md section 2).

A route is named by (spawn edge, exit edge) and given as its list of normal edges; the lane-level
path through junctions is resolved from the network's connections by `coin_sumo.sim.geometry`.
The scenario layer is the first of the package: it imports nothing of coin_sumo, and the simulator
layer (`sim.netgen`, which writes the networks, `sim.geometry`) reads the names it needs from here.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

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

    @property
    def net_file(self) -> Path:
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


class UnknownScenarioError(ValueError):
    pass


def get_scenario(name: str) -> ScenarioSpec:
    if name not in _SPECS:
        raise UnknownScenarioError(f"unknown scenario {name!r}; valid scenarios: {', '.join(ALL_SCENARIOS)}")
    return _SPECS[name]()
