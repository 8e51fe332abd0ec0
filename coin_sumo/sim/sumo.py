"""The only module that imports libsumo: start/load, add, move and remove vehicles.

libsumo holds one simulation per process (a second `start` silently replaces the first), so this
module keeps one `SumoSimulation` per process and parallel environments must be processes.
Every agent is moved every step with `moveToXY` (front-bumper position, navigational degrees,
keepRoute=2: the exact position, anywhere on or off the network), then `setSpeed`; speed mode 32
and lane-change mode 0 stop SUMO's own models from moving it (reference/sumo_libsumo.md section 2).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

# libsumo prints its own banner lines at import; keep the import here, in one place.
import libsumo

VEHICLE_TYPE = "coin_agent"
KEEP_ROUTE_EXACT = 2  # bit1: exact position; bit0 clear: any lane, off-network allowed
MATCH_THRESHOLD = 5.0  # m: lanes searched around the position; 100 (the default) costs ~4x more


def sumo_options(net_file: Path, seed: int) -> list[str]:
    """The SUMO options of DESIGN.md section 3."""
    return [
        "-n", str(net_file),
        "--step-length", "0.1",
        "--collision.action", "warn",
        "--collision.check-junctions", "true",
        "--collision.mingap-factor", "0",
        "--time-to-teleport", "-1",
        "--seed", str(int(seed) % (2**31 - 1)),
        "--no-step-log", "true",
        "--no-warnings", "true",
        "--duration-log.disable", "true",
    ]


class SumoSimulation:
    """A thin, vectorised face on libsumo for agents whose pose the env integrates itself."""

    _active_owner: object | None = None

    def __init__(self, net_file: Path, routes: dict[str, tuple[str, ...]], length: float, width: float):
        self.net_file = Path(net_file)
        self.routes = routes
        self.length = length
        self.width = width
        self.started = False
        self.vehicles: set[str] = set()

    # -- lifecycle ---------------------------------------------------------------------------
    def reset(self, seed: int) -> None:
        """Start the simulation, or reload it (about 3 ms) when this process already runs one."""
        opts = sumo_options(self.net_file, seed)
        if SumoSimulation._active_owner is self and self.started:
            libsumo.load(opts)
        else:
            if SumoSimulation._active_owner is not None and SumoSimulation._active_owner is not self:
                SumoSimulation._active_owner.started = False  # libsumo replaces it
            libsumo.start(["sumo", *opts])
            SumoSimulation._active_owner = self
            self.started = True
        libsumo.vehicletype.copy("DEFAULT_VEHTYPE", VEHICLE_TYPE)
        libsumo.vehicletype.setLength(VEHICLE_TYPE, self.length)
        libsumo.vehicletype.setWidth(VEHICLE_TYPE, self.width)
        libsumo.vehicletype.setMinGap(VEHICLE_TYPE, 0.0)
        libsumo.vehicletype.setMaxSpeed(VEHICLE_TYPE, 30.0)
        libsumo.vehicletype.setDecel(VEHICLE_TYPE, 20.0)
        libsumo.vehicletype.setEmergencyDecel(VEHICLE_TYPE, 20.0)
        for rid, edges in self.routes.items():
            libsumo.route.add(rid, list(edges))
        self.vehicles = set()

    def close(self) -> None:
        if self.started and SumoSimulation._active_owner is self:
            libsumo.close()
            SumoSimulation._active_owner = None
        self.started = False

    # -- vehicles ----------------------------------------------------------------------------
    def add(self, vid: str, route_id: str) -> None:
        libsumo.vehicle.add(vid, route_id, typeID=VEHICLE_TYPE, departSpeed="0")
        libsumo.vehicle.setSpeedMode(vid, 32)
        libsumo.vehicle.setLaneChangeMode(vid, 0)
        self.vehicles.add(vid)

    def remove(self, vid: str) -> None:
        if vid in self.vehicles:
            libsumo.vehicle.remove(vid)
            self.vehicles.discard(vid)

    def move(self, ids: list[str], x: np.ndarray, y: np.ndarray, heading: np.ndarray, speed: np.ndarray) -> None:
        """Place every vehicle at its pose (centre x, y; math heading) and speed, then step SUMO."""
        half = self.length / 2
        fx = (x + half * np.cos(heading)).tolist()
        fy = (y + half * np.sin(heading)).tolist()
        ang = (90.0 - np.degrees(heading)).tolist()
        spd = speed.tolist()
        move, set_speed = libsumo.vehicle.moveToXY, libsumo.vehicle.setSpeed
        for i, vid in enumerate(ids):
            move(vid, "", -1, fx[i], fy[i], ang[i], KEEP_ROUTE_EXACT, MATCH_THRESHOLD)
            set_speed(vid, spd[i])
        libsumo.simulationStep()

    def poses(self, ids: list[str]) -> np.ndarray:
        """[N, 3] front-bumper x, y and navigational angle as SUMO reports them (for tests)."""
        out = np.empty((len(ids), 3))
        for i, vid in enumerate(ids):
            out[i, :2] = libsumo.vehicle.getPosition(vid)
            out[i, 2] = libsumo.vehicle.getAngle(vid)
        return out

    def id_list(self) -> list[str]:
        return list(libsumo.vehicle.getIDList())

    def pending_list(self) -> list[str]:
        """Vehicles added but not yet inserted (they enter at the next step's moveToXY)."""
        return list(libsumo.simulation.getPendingVehicles())

    def collisions(self) -> list[tuple[str, str]]:
        """SUMO's own collision reports of the last step (a second signal only)."""
        return [(c.collider, c.victim) for c in libsumo.simulation.getCollisions()]

    def time(self) -> float:
        return libsumo.simulation.getTime()


def raw_libsumo_step_cost(net_file: Path, route: tuple[str, ...], n_vehicles: int, steps: int) -> float:
    """Seconds per step of raw libsumo: n moveToXY + setSpeed calls and one simulationStep.

    The baseline `coin-bench perf` compares the env against, measured in the same process.
    """
    import time

    libsumo.start(["sumo", *sumo_options(net_file, 0)])
    SumoSimulation._active_owner = None
    libsumo.route.add("r", list(route))
    ids = [f"v{i}" for i in range(n_vehicles)]
    for vid in ids:
        libsumo.vehicle.add(vid, "r", departSpeed="0")
        libsumo.vehicle.setSpeedMode(vid, 32)
        libsumo.vehicle.setLaneChangeMode(vid, 0)
    xs = np.linspace(-50, 50, n_vehicles)
    move, set_speed = libsumo.vehicle.moveToXY, libsumo.vehicle.setSpeed
    t0 = 0.0
    for k in range(steps + 20):
        if k == 20:
            t0 = time.perf_counter()
        for i, vid in enumerate(ids):
            move(vid, "", -1, float(xs[i]), float(i % 7) * 0.5, 90.0, KEEP_ROUTE_EXACT, MATCH_THRESHOLD)
            set_speed(vid, 5.0)
        libsumo.simulationStep()
    dt = (time.perf_counter() - t0) / steps
    libsumo.close()
    return dt

