"""Mixed traffic: SUMO-driven vehicles among the agents (``make_env(..., background=N)``).

The agents are SUMO vehicles on lanes (moved by moveToXY), so SUMO's own drivers see them: car-following
brakes behind them, junction right-of-way counts them. The background vehicles are the other half:
SUMO inserts them on the scenario's routes at the spawn edges' starts when its own insertion finds room,
drives them with the vType's models (the car-following model named by ``background_model``, Krauss by
default) and removes them when they arrive. The env never moves them; it reads their poses back after
each SUMO step with one subscription call, and they take env slots of kind BACKGROUND, so the agents'
box collisions, lidar and respawn boxes include them with no kernel change.

A background vehicle whose box overlaps another vehicle's (the env's collision rule, as for agents) is
counted in ``background_collided`` and removed at once (SUMO's ``--collision.action remove``); an agent in
that collision ends with "collision" as in any other. Every vehicle that leaves is replaced, so N are
always in SUMO's books (running, or waiting for room to be inserted). Their outcomes are counted apart
from the agents' metrics, which stay the same six over the agents only.
"""
from __future__ import annotations

import math
import tempfile
from pathlib import Path

import numpy as np

from coin_sumo.env import kernels
from coin_sumo.sim.sumo import write_background_type

BACKGROUND = 4  #: the slot kind of a running SUMO-driven vehicle (the env's other kinds are 0..3)
_FREE = 0  #: the env's FREE kind
BG_PREFIX = "bg_"  #: background vehicle ids: bg_0, bg_1, ... (never reused within an episode)


class BackgroundTraffic:
    """The env's background-traffic part (a mixin of CoinDrivingEnv: it uses the env's slot arrays)."""

    _bg_dir: tempfile.TemporaryDirectory | None = None
    #: the counts of the episode so far (reset by reset(); zero without background traffic)
    background_arrived: int = 0
    background_collided: int = 0
    background_taken_back: int = 0

    def _background_type_file(self) -> Path | None:
        """The additional file with the background vType, None with background 0. It lives in a temporary folder
        of this env's that goes with the env (not at close(): a closed env may be reset again)."""
        if not self.config.background:
            return None
        from coin_sumo.env.vehicle import LENGTH, WIDTH

        self._bg_dir = tempfile.TemporaryDirectory(prefix="coin_bg_")
        return write_background_type(Path(self._bg_dir.name) / "background.add.xml", self.config.background_model,
                                     LENGTH, WIDTH)

    def _background_reset(self, seed: int) -> None:
        """Counters to zero (the N vehicles are handed to SUMO after the first step); their routes from a generator of their own, so the
        agents' spawns in a seeded episode are the same with and without background traffic."""
        self._bg_rng = np.random.default_rng([int(seed), 0x6267])
        self._bg_slot: dict[str, int] = {}
        self._bg_next = 0
        self.background_arrived = 0
        self.background_collided = 0
        self.background_taken_back = 0
        self._bg_entered = 0
        first_of: dict[tuple[str, ...], str] = {}
        for rid, edges in self._route_ids.items():
            first_of.setdefault(tuple(edges), rid)
        self._bg_routes = list(first_of.values())  # one route id per distinct edge list
        # none is handed to SUMO before the first step: SUMO's insertion is blind to an agent in the step in
        # which moveToXY first places it, and would insert a vehicle at full speed just behind a resting one

    def _background_top_up(self) -> None:
        while len(self.sim.background) < self.config.background:
            rid = self._bg_routes[int(self._bg_rng.integers(len(self._bg_routes)))]
            self.sim.add_background(f"{BG_PREFIX}{self._bg_next}", rid)
            self._bg_next += 1

    def _background_read(self) -> None:
        """After SUMO's step: the running vehicles' poses into their slots (new ones take a free slot),
        the arrived ones' slots freed, and any vehicle inserted onto another one taken back (see below)."""
        running, gone = self.sim.read_background()
        for vid in gone:
            self.background_arrived += 1
            self._background_free(vid)
        half = self.hl[0]
        entered = []
        for vid, (fx, fy, angle, speed) in running.items():
            i = self._bg_slot.get(vid)
            if i is None:
                i = int(np.flatnonzero(self.kind == _FREE)[0])
                self._bg_slot[vid] = i
                self.kind[i] = BACKGROUND
                self.name[i] = vid
                entered.append(i)
            h = math.radians(90.0 - angle)
            h = (h + math.pi) % (2 * math.pi) - math.pi
            self.x[i] = fx - half * math.cos(h)
            self.y[i] = fy - half * math.sin(h)
            self.h[i] = self.prev_h[i] = h
            self.v[i] = speed
        for i in entered:
            self._background_check_insertion(i)

    def _background_check_insertion(self, i: int) -> None:
        """SUMO's insertion does not see an agent in the step in which moveToXY first places it (a vehicle
        added at a lane's start is inserted onto an agent spawned there in the same step; one step later
        it waits behind it), so a vehicle inserted overlapping another is taken back, uncounted, and a
        new one queued in its place: it was never on the road."""
        others = self.kind != _FREE
        others[i] = False
        if kernels.box_free(self.x[i], self.y[i], self.h[i], self.hl[i], self.hw[i], self.x, self.y, self.h,
                            self.hl, self.hw, others):
            self._bg_entered += 1
            return
        vid = self.name[i]
        self.sim.remove_background(vid)
        self._background_free(vid)
        self.background_taken_back += 1

    def _background_free(self, vid: str) -> None:
        i = self._bg_slot.pop(vid, None)
        if i is not None:
            self.kind[i] = _FREE
            self.name[i] = None

    def _background_settle(self) -> None:
        """Background vehicles in a box collision are counted and removed; the missing ones are replaced."""
        bg = np.flatnonzero(self.kind == BACKGROUND)
        if len(bg):
            hit = kernels.box_collisions(self.x, self.y, self.h, self.hl, self.hw, self.kind != _FREE)
            for i in bg[hit[bg]]:
                vid = self.name[i]
                self.background_collided += 1
                self.sim.remove_background(vid)
                self._background_free(vid)
        self._background_top_up()

    def _background_state(self, rows: np.ndarray) -> None:
        """Fill env.state()'s background rows: [1, x, y, cos h, sin h, vx, vy, 0, 0, 0, 0] per running vehicle,
        in slot order (a vehicle keeps its row while it runs); the checkpoint columns stay zero."""
        for k, i in enumerate(np.flatnonzero(self.kind == BACKGROUND)[:len(rows)]):
            c, s = math.cos(self.h[i]), math.sin(self.h[i])
            rows[k, :7] = (1.0, self.x[i], self.y[i], c, s, self.v[i] * c, self.v[i] * s)

    def _background_metrics(self) -> dict[str, float]:
        """The background vehicles' own outcomes (only with background > 0: the key set is unchanged when off)."""
        if not self.config.background:
            return {}
        return {"background_arrived": self.background_arrived, "background_collided": self.background_collided,
                "background_entered": self._bg_entered}

    def background_table(self) -> dict[str, np.ndarray]:
        """Ids, centre poses and speeds of the running background vehicles (for tests and analysis)."""
        p = np.flatnonzero(self.kind == BACKGROUND)
        return {"name": np.array([self.name[i] for i in p], dtype=object), "x": self.x[p].copy(),
                "y": self.y[p].copy(), "heading": self.h[p].copy(), "speed": self.v[p].copy()}

    @property
    def background_waiting(self) -> int:
        """Background vehicles handed to SUMO and not yet inserted (waiting for room at their route's start)."""
        return len(self.sim.background) - len(self._bg_slot) if self.config.background else 0
