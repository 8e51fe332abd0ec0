"""The only module that talks to SUMO: start/load, add, move and remove vehicles.

libsumo (SUMO linked into this process, the fast way in) holds one simulation per process, and a second
`start` would silently replace the first. So the first open `SumoSimulation` of a process runs on libsumo
and any other one opened while it runs goes over TraCI: its own SUMO process, reached through a labelled
TraCI connection (`traci.start(cmd, label=...)`). The same options and seed give the same simulation either
way; TraCI is slower (a socket round trip per command; docs/ecosystem.md has the measured cost). The env
never sees which backend it has: `backend` says it ("libsumo" or "traci").
Every agent is moved every step with `moveToXY` (front-bumper position, navigational degrees,
keepRoute=2: the exact position, anywhere on or off the network), then `setSpeed`; speed mode 32
and lane-change mode 0 stop SUMO's own models from moving it (docs/background.md section 8).
"""
from __future__ import annotations

import itertools
import subprocess
import weakref
from pathlib import Path

import numpy as np

# libsumo prints its own banner lines at import; keep the import here, in one place.
import libsumo

VEHICLE_TYPE = "coin_agent"
KEEP_ROUTE_EXACT = 2  # bit1: exact position; bit0 clear: any lane, off-network allowed
#: bit0 set as well: lanes of the vehicle's own route only, so SUMO keeps its route; with mixed traffic SUMO's
#: drivers then yield to an agent approaching a junction (with 2 its route shrinks to the edge it is on, and
#: they see it only once it is inside the junction: docs/mixed-traffic.md)
KEEP_ROUTE_ON_ROUTE = 3
# the SWIG functions themselves: the env and the raw baseline both skip libsumo's Python wrappers
_MOVE_TO_XY = getattr(libsumo, "_libsumo").vehicle_moveToXY
_SET_SPEED = getattr(libsumo, "_libsumo").vehicle_setSpeed
MATCH_THRESHOLD = 5.0  # m: lanes searched around the position; 100 (the default) costs ~4x more
#: the SUMO-driven vehicles' type (mixed traffic, ``make_env(..., background=N)``)
BACKGROUND_TYPE = "coin_background"
#: the car-following models a vType may name (SUMO's carFollowModel attribute), for the option's check
CAR_FOLLOWING_MODELS = ("Krauss", "KraussOrig1", "KraussPS", "EIDM", "IDM", "IDMM", "ACC", "CACC", "W99",
                        "Wiedemann", "SmartSK", "Daniel1", "PWagner2009", "PWagner2010", "BKerner")
_BG_VARS = (libsumo.constants.VAR_POSITION, libsumo.constants.VAR_ANGLE, libsumo.constants.VAR_SPEED)
_INVALID = -1e9  # libsumo reports -2^30 for the position of a vehicle still waiting to be inserted


class SimulationInUseError(RuntimeError):
    """libsumo was asked for (the raw perf baseline) while a simulation of this process holds it."""


ONE_PER_PROCESS = (
    "libsumo runs one SUMO simulation per process and a second one would silently take over the first; "
    "close() the open env first, or run each env in its own process (coin_sumo.vector.SubprocVectorEnv)")
_LABELS = itertools.count()  # TraCI connection labels of this process: coin_sumo_0, coin_sumo_1, ...


def _sumo_binary() -> str:
    """The sumo executable of the installed SUMO (the one libsumo comes with)."""
    import sumolib

    return sumolib.checkBinary("sumo")


def _start_traci(opts: list[str], timeout: float = 60.0):
    """A SUMO process with `opts` and its labelled TraCI connection. As `traci.start(cmd, label=...)` does, but
    polling the port every 10 ms (traci.start sleeps 1 s before its first retry, and prints each retry)."""
    import time

    import sumolib
    import traci

    label = f"coin_sumo_{next(_LABELS)}"
    port = sumolib.miscutils.getFreeSocketPort()
    proc = subprocess.Popen([_sumo_binary(), *opts, "--remote-port", str(port)], stdout=subprocess.DEVNULL)
    t0 = time.monotonic()
    while True:
        try:
            traci.connect(port, numRetries=0, proc=proc, label=label)
            return traci.getConnection(label)
        except (traci.FatalTraCIError, traci.TraCIException) as exc:
            if proc.poll() is not None or time.monotonic() - t0 > timeout:
                proc.kill()
                raise RuntimeError(f"SUMO over TraCI did not start (exit code {proc.poll()}): {exc}") from None
            time.sleep(0.01)


def _close_traci(conn) -> None:
    """Close a TraCI connection (and its SUMO process) an env left open when it was dropped."""
    try:
        conn.close()
    except Exception:  # already closed, or SUMO already gone
        pass


#: SUMO's SSM device on the agents: the measures logged and their thresholds (SUMO's own defaults, stated so a
#: SUMO upgrade cannot move them): a conflict is logged when TTC < 3 s, DRAC > 3 m/s^2 or PET < 2 s
SSM_MEASURES = ("TTC", "DRAC", "PET")
SSM_THRESHOLDS = (3.0, 3.0, 2.0)
SSM_RANGE = 50.0  # m: vehicles nearer than this to an equipped one are traced (SUMO's default)
SSM_EXTRATIME = 5.0  # s logged after an encounter ends (SUMO's default; PET needs it > 0)


def ssm_options(ssm_output: Path) -> list[str]:
    """SUMO's SSM device options; the device itself is given to the agents' vType only (see `reset`)."""
    return ["--device.ssm.measures", " ".join(SSM_MEASURES),
            "--device.ssm.thresholds", " ".join(str(t) for t in SSM_THRESHOLDS),
            "--device.ssm.range", str(SSM_RANGE), "--device.ssm.extratime", str(SSM_EXTRATIME),
            "--device.ssm.file", str(ssm_output)]


def sumo_options(net_file: Path, seed: int, fcd_output: Path | None = None,
                 ssm_output: Path | None = None, additional: Path | None = None) -> list[str]:
    """The SUMO options of docs/design.md section 3 (plus SUMO's FCD and SSM outputs and an additional file when
    asked for)."""
    fcd = ["--fcd-output", str(fcd_output)] if fcd_output is not None else []
    fcd += ["-a", str(additional)] if additional is not None else []
    ssm = ssm_options(ssm_output) if ssm_output is not None else []
    return [*fcd, *ssm,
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
    """A thin, vectorised face on SUMO (libsumo, or TraCI for a second simulation in a process) for agents
    whose pose the env integrates itself."""

    #: a weak reference to the simulation that holds libsumo now (None: none does)
    _active_owner: weakref.ref | None = None

    def __init__(self, net_file: Path, routes: dict[str, tuple[str, ...]], length: float, width: float,
                 fcd_output: str | Path | None = None, ssm_output: str | Path | None = None,
                 background_file: Path | None = None, keep_route: int = KEEP_ROUTE_EXACT):
        self.net_file = Path(net_file)
        #: SUMO's own floating-car-data XML of each episode (rewritten at every reset), or None
        self.fcd_output = None if fcd_output is None else Path(fcd_output)
        #: SUMO's SSM conflict log of each episode (rewritten at every reset, complete at close), or None
        self.ssm_output = None if ssm_output is None else Path(ssm_output)
        self.routes = routes
        self.length = length
        self.width = width
        self.started = False
        self.vehicles: set[str] = set()
        #: the additional file holding the background vType (written by `write_background_type`), or None
        self.background_file = background_file
        #: moveToXY's keepRoute for the agents
        self.keep_route = keep_route
        #: SUMO-driven vehicles added and not yet removed by us (waiting to be inserted, or running)
        self.background: set[str] = set()
        #: when a list, every libsumo command is appended to it (for `replay_raw`, the perf baseline)
        self.trace: list | None = None
        #: "libsumo" or "traci" while started (chosen at each start: libsumo unless another simulation holds it)
        self.backend: str | None = None
        self._api = libsumo  # the libsumo module or a traci Connection: the same domains (vehicle, route, ...)
        self._move, self._set_speed = _MOVE_TO_XY, _SET_SPEED
        self._finalizer: weakref.finalize | None = None

    # -- lifecycle ---------------------------------------------------------------------------
    @staticmethod
    def active() -> SumoSimulation | None:
        """The simulation that holds libsumo in this process (started, not closed, still referenced); the
        others of the process run over TraCI."""
        ref = SumoSimulation._active_owner
        sim = ref() if ref is not None else None
        return sim if sim is not None and sim.started else None

    @staticmethod
    def check_free(me: SumoSimulation | None = None) -> None:
        """Raise SimulationInUseError if another simulation holds libsumo (for bare-libsumo users: replay_raw)."""
        other = SumoSimulation.active()
        if other is not None and other is not me:
            raise SimulationInUseError(f"another coin_sumo env is open in this process: {ONE_PER_PROCESS}")

    def reset(self, seed: int) -> None:
        """Start the simulation, or reload it (about 3 ms with libsumo) when it runs already."""
        for out in (self.fcd_output, self.ssm_output):
            if out is not None:
                out.parent.mkdir(parents=True, exist_ok=True)
        opts = sumo_options(self.net_file, seed, self.fcd_output, self.ssm_output, self.background_file)
        if self.started:
            self._api.load(opts)
        elif SumoSimulation.active() is None:  # libsumo is free: this simulation takes it
            if libsumo.simulation.isLoaded():  # left by an env that was dropped without close()
                libsumo.close()
            libsumo.start(["sumo", *opts])
            SumoSimulation._active_owner = weakref.ref(self)
            self.backend, self._api = "libsumo", libsumo
            self._move, self._set_speed = _MOVE_TO_XY, _SET_SPEED
        else:  # another simulation of this process holds libsumo: a SUMO process of its own, over TraCI
            conn = _start_traci(opts)
            self.backend, self._api = "traci", conn
            self._move, self._set_speed = conn.vehicle.moveToXY, conn.vehicle.setSpeed
            self._finalizer = weakref.finalize(self, _close_traci, conn)
        self.started = True
        api = self._api
        api.vehicletype.copy("DEFAULT_VEHTYPE", VEHICLE_TYPE)
        api.vehicletype.setLength(VEHICLE_TYPE, self.length)
        api.vehicletype.setWidth(VEHICLE_TYPE, self.width)
        api.vehicletype.setMinGap(VEHICLE_TYPE, 0.0)
        api.vehicletype.setMaxSpeed(VEHICLE_TYPE, 30.0)
        api.vehicletype.setDecel(VEHICLE_TYPE, 20.0)
        api.vehicletype.setEmergencyDecel(VEHICLE_TYPE, 20.0)
        if self.ssm_output is not None:  # every agent (this vType) carries an SSM device; other vehicles are its foes
            api.vehicletype.setParameter(VEHICLE_TYPE, "has.ssm.device", "true")
        for rid, edges in self.routes.items():
            api.route.add(rid, list(edges))
        self.vehicles = set()
        self.background = set()

    def close(self) -> None:
        """Close the simulation (which also completes the FCD and SSM files); closing twice is harmless."""
        if self.backend == "libsumo" and SumoSimulation.active() is self:
            libsumo.close()
            SumoSimulation._active_owner = None
        elif self.backend == "traci" and self._finalizer is not None:
            self._finalizer()  # closes the connection and waits for its SUMO process to end
            self._finalizer = None
        self.started = False
        self.backend = None

    # -- vehicles ----------------------------------------------------------------------------
    def add(self, vid: str, route_id: str) -> None:
        veh = self._api.vehicle
        veh.add(vid, route_id, typeID=VEHICLE_TYPE, departSpeed="0")
        veh.setSpeedMode(vid, 32)
        veh.setLaneChangeMode(vid, 0)
        self.vehicles.add(vid)
        if self.trace is not None:
            self.trace.append(("add", vid, route_id))

    def remove(self, vid: str) -> None:
        if vid in self.vehicles:
            self._api.vehicle.remove(vid)
            self.vehicles.discard(vid)
            if self.trace is not None:
                self.trace.append(("remove", vid))

    def move(self, ids: list[str], x: np.ndarray, y: np.ndarray, heading: np.ndarray, speed: np.ndarray) -> None:
        """Place every vehicle at its pose (centre x, y; math heading) and speed, then step SUMO."""
        half = self.length / 2
        fx = (x + half * np.cos(heading)).tolist()
        fy = (y + half * np.sin(heading)).tolist()
        ang = (90.0 - np.degrees(heading)).tolist()
        spd = speed.tolist()
        move, set_speed, keep = self._move, self._set_speed, self.keep_route
        for i, vid in enumerate(ids):
            move(vid, "", -1, fx[i], fy[i], ang[i], keep, MATCH_THRESHOLD)
            set_speed(vid, spd[i])
        self._api.simulationStep()
        if self.trace is not None:
            self.trace.append(("move", list(ids), fx, fy, ang, spd))

    def poses(self, ids: list[str]) -> np.ndarray:
        """[N, 3] front-bumper x, y and navigational angle as SUMO reports them (for tests)."""
        out = np.empty((len(ids), 3))
        veh = self._api.vehicle
        for i, vid in enumerate(ids):
            out[i, :2] = veh.getPosition(vid)
            out[i, 2] = veh.getAngle(vid)
        return out

    # -- SUMO-driven (background) vehicles ----------------------------------------------------
    def add_background(self, vid: str, route_id: str) -> None:
        """Hand SUMO a vehicle of its own to drive: inserted where and when its own insertion finds room
        (best lane, the highest safe speed), driven by the vType's models, removed by SUMO on arrival."""
        self._api.vehicle.add(vid, route_id, typeID=BACKGROUND_TYPE, departLane="best", departSpeed="max")
        self._api.vehicle.subscribe(vid, _BG_VARS)
        self.background.add(vid)

    def remove_background(self, vid: str) -> None:
        if vid in self.background:
            self._api.vehicle.unsubscribe(vid)  # a removed vehicle's subscription would fail the next step
            self._api.vehicle.remove(vid)
            self.background.discard(vid)

    def read_background(self) -> tuple[dict[str, tuple[float, float, float, float]], list[str]]:
        """Poses of the running background vehicles, from one subscription call: {id: (front x, y,
        navigational angle, speed)}, and the ids SUMO has removed since the last call (arrivals).
        Vehicles still waiting to be inserted are in neither."""
        res = self._api.vehicle.getAllSubscriptionResults()
        pos_k, ang_k, spd_k = _BG_VARS
        running = {}
        for vid, r in res.items():
            p = r[pos_k]
            if p[0] > _INVALID:
                running[vid] = (p[0], p[1], r[ang_k], r[spd_k])
        gone = [vid for vid in self.background if vid not in res]
        self.background.difference_update(gone)
        return running, gone

    def id_list(self) -> list[str]:
        return list(self._api.vehicle.getIDList())


def write_background_type(path: Path, model: str, length: float, width: float) -> Path:
    """The additional file that defines the background vType: SUMO's defaults (minGap 2.5 m, accel 2.6,
    decel 4.5, sigma 0.5 for Krauss, LC2013 lane changing) except the car-following model and the agents'
    length and width. vType setters cannot change a type's car-following model, so it is loaded with `-a`."""
    if model not in CAR_FOLLOWING_MODELS:
        raise ValueError(f"car-following model {model!r} is not one of SUMO's: {', '.join(CAR_FOLLOWING_MODELS)}")
    Path(path).write_text(f'<additional>\n    <vType id="{BACKGROUND_TYPE}" carFollowModel="{model}" '
                          f'length="{length}" width="{width}"/>\n</additional>\n')
    return Path(path)


def replay_raw(net_file: Path, routes: dict[str, tuple[str, ...]], trace: list, seed: int = 0) -> tuple[float, int]:
    """Replay a recorded trace with bare libsumo calls; return (seconds, steps).

    The baseline `coin-bench perf` compares the env against: the same vehicle.add / remove,
    moveToXY + setSpeed and simulationStep calls the env made, with none of the env's own work.
    """
    import time

    SumoSimulation.check_free()
    libsumo.start(["sumo", *sumo_options(net_file, seed)])
    SumoSimulation._active_owner = None
    libsumo.vehicletype.copy("DEFAULT_VEHTYPE", VEHICLE_TYPE)
    for rid, edges in routes.items():
        libsumo.route.add(rid, list(edges))
    add, remove = libsumo.vehicle.add, libsumo.vehicle.remove
    speed_mode, lc_mode = libsumo.vehicle.setSpeedMode, libsumo.vehicle.setLaneChangeMode
    move, set_speed, step = _MOVE_TO_XY, _SET_SPEED, libsumo.simulationStep
    steps = 0
    t0 = time.perf_counter()
    for item in trace:
        if item[0] == "move":
            _, ids, fx, fy, ang, spd = item
            for i, vid in enumerate(ids):
                move(vid, "", -1, fx[i], fy[i], ang[i], KEEP_ROUTE_EXACT, MATCH_THRESHOLD)
                set_speed(vid, spd[i])
            step()
            steps += 1
        elif item[0] == "add":
            add(item[1], item[2], typeID=VEHICLE_TYPE, departSpeed="0")
            speed_mode(item[1], 32)
            lc_mode(item[1], 0)
        else:
            remove(item[1])
    elapsed = time.perf_counter() - t0
    libsumo.close()
    return elapsed, steps
