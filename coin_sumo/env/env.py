"""The multi-agent driving environment: a PettingZoo ParallelEnv over SUMO.

Every vehicle is an agent. The env integrates the vehicle model itself (numba-compiled, all agents at once),
pushes every pose into SUMO each step, and computes outcomes, observations and rewards from the
network geometry with compiled kernels (docs/design.md sections 2-4).

Agents appear and leave: a vehicle that ends (success, collision, off-road, timeout) ends its agent
on that step; a crashed or off-road vehicle stays as a static wreck for 25 steps; new agents respawn
with fresh, never-reused ids while live + wrecked vehicles < num_agents and the env step < horizon.
"""
from __future__ import annotations

import math
import shutil
import tempfile
import weakref
from dataclasses import dataclass, fields, replace
from pathlib import Path
from typing import Any

import gymnasium
import numpy as np
from pettingzoo import ParallelEnv

from coin_sumo.env import kernels
from coin_sumo.env.background import BACKGROUND, BackgroundTraffic
from coin_sumo.env.vehicle import DT, LENGTH, MAX_SPEED, WIDTH, step_vehicles
from coin_sumo.names import nearest
from coin_sumo.scenario_file import (AGENT_STEPS_WHY, BACKGROUND_WHY, HORIZON_WHY, MAX_AGENT_STEPS, MAX_BACKGROUND,
                                     MAX_HORIZON)
from coin_sumo.scenarios import get_scenario
from coin_sumo.sim.geometry import load_geometry
from coin_sumo.sim.ssm import ssm_metrics, unknown_ssm_metrics
from coin_sumo.sim.sumo import KEEP_ROUTE_EXACT, KEEP_ROUTE_ON_ROUTE, SumoSimulation

OBS_DIM = 91
STATE_DIM = 10
N_BEAMS = 72
LIDAR_RANGE = 40.0
NAVI_DIST = 50.0
EDGE_NORM = 18.0  # (3 + 1) lanes x 4.5 m, MetaDrive's normaliser for road-edge distances
BEND_NORM = 60.0 + 2 * 3.5
#: the observation kernel's scales and lidar settings
OBS_CONSTANTS = kernels.ObsConstants(MAX_SPEED, DT, EDGE_NORM, NAVI_DIST, BEND_NORM, N_BEAMS, LIDAR_RANGE)
RESPAWN_BOX = (8.0, 3.0)  # m, the free box needed at a respawn place
OUTCOMES = ("success", "collision", "off_road", "timeout")
NONE, SUCCESS, COLLISION, OFF_ROAD, TIMEOUT = 0, 1, 2, 3, 4  # outcome codes: OUTCOMES[code - 1]

FREE, AGENT, WRECK, LEAVING = 0, 1, 2, 3  # LEAVING: ended this step, removed after observing
# BACKGROUND (4, coin_sumo.env.background): a SUMO-driven vehicle (mixed traffic); SUMO moves it, the env reads it


@dataclass(frozen=True)
class EnvConfig:
    """Overridable settings of an episode (pass as keyword overrides to make_env)."""

    horizon: int = 1000  #: env step after which no agent respawns (MetaDrive's horizon)
    max_agent_steps: int = 1000  #: steps after which an agent is truncated
    wreck_steps: int = 25  #: steps a crashed or off-road vehicle stays as an obstacle
    driving_reward: float = 1.0  #: reward per metre advanced along the route
    speed_reward: float = 0.1  #: reward for speed, times speed / 80 km/h
    success_reward: float = 10.0  #: terminal reward on success (replaces the dense reward)
    off_road_penalty: float = -5.0  #: terminal reward on going off-road
    collision_penalty: float = -5.0  #: terminal reward on a collision
    success_distance: float = 5.0  #: distance from the route's end counted as arrival (m)
    allow_respawn: bool = True  #: whether agents respawn
    jitter_long: float = 1.0  #: initial jitter along the lane (m)
    jitter_lat: float = 0.25  #: initial jitter across the lane (m)
    ignore_ended_actions: bool = False  #: drop (instead of refusing) actions for agents that ended the step before (docs/env.md, MARL libraries)
    ssm: bool = False  #: SUMO's SSM device on every agent, its measures in episode_metrics() (docs/ssm.md); off: none
    background: int = 0  #: SUMO-driven vehicles kept in the scene among the agents (mixed traffic; 0: none, the benchmark's setting)
    background_model: str = "Krauss"  #: the background vehicles' car-following model (SUMO's carFollowModel name)


class ActionError(ValueError):
    """An action dict that does not match the agents alive, or holds bad values."""


class EnvUsageError(RuntimeError):
    """The env used out of order: step() before reset(), after the episode ended, or after close()."""


#: accepted ranges of the numeric EnvConfig fields, (low, high) with None = unbounded; others: any finite number
_FIELD_RANGES: dict[str, tuple[float | None, float | None]] = {
    "horizon": (1, MAX_HORIZON), "max_agent_steps": (1, MAX_AGENT_STEPS), "wreck_steps": (0, None),
    "success_distance": (1e-9, None), "jitter_long": (0, None), "jitter_lat": (0, None),
    "background": (0, MAX_BACKGROUND)}
#: why an upper bound above is there (said in the refusal)
_BOUND_WHY = {"horizon": HORIZON_WHY, "max_agent_steps": AGENT_STEPS_WHY, "background": BACKGROUND_WHY}




def _is_int(v: Any) -> bool:
    return isinstance(v, (int, np.integer)) and not isinstance(v, (bool, np.bool_))


def _check_background_model(v: Any) -> None:
    from coin_sumo.sim.sumo import CAR_FOLLOWING_MODELS

    if v not in CAR_FOLLOWING_MODELS:
        raise ValueError(f"env override background_model = {v!r} is not a SUMO car-following model "
                         f"(accepted: {', '.join(CAR_FOLLOWING_MODELS)})")


def check_env_args(scenario: str, num_agents: Any = None, overrides: dict[str, Any] | None = None,
                   net_file: str | None = None) -> EnvConfig:
    """Validate make_env's arguments before anything starts; the EnvConfig they give.

    Unknown overrides and wrong types raise TypeError, values out of range ValueError; each message
    names the argument, the value and what is accepted (a bool is not an int, 2.5 agents is refused).
    """
    spec = get_scenario(scenario)
    overrides = dict(overrides or {})
    valid = [f.name for f in fields(EnvConfig)]
    for key in overrides:
        if key not in valid:
            raise TypeError(f"unknown env override {key!r}{nearest(key, valid)}; valid: {', '.join(valid)}")
    # a scenario file may set the horizon (docs/scenarios.md); an explicit override still wins
    defaults = EnvConfig() if spec.horizon is None else EnvConfig(horizon=spec.horizon)
    for key, v in overrides.items():
        default = getattr(defaults, key)
        if key == "background_model":
            _check_background_model(v)
            continue
        if isinstance(default, bool):
            if not isinstance(v, (bool, np.bool_)):
                raise TypeError(f"env override {key} must be True or False, got {v!r}")
            continue
        if isinstance(default, int) and not _is_int(v):
            raise TypeError(f"env override {key} must be an integer, got {v!r}")
        if isinstance(default, float) and not (_is_int(v) or isinstance(v, (float, np.floating))):
            raise TypeError(f"env override {key} must be a number, got {v!r}")
        if not math.isfinite(float(v)):
            raise ValueError(f"env override {key} must be finite, got {v!r}")
        lo, hi = _FIELD_RANGES.get(key, (None, None))
        if (lo is not None and v < lo) or (hi is not None and v > hi):
            rng = "> 0" if key == "success_distance" else f">= {lo}" if hi is None else f"{lo}..{hi}"
            why = f"; {_BOUND_WHY[key]}" if hi is not None and v > hi and key in _BOUND_WHY else ""
            raise ValueError(f"env override {key} = {v!r} is out of range (accepted: {rng}{why})")
    if num_agents is not None:
        if not _is_int(num_agents):
            raise TypeError(f"num_agents must be an integer or None, got {num_agents!r}")
        n_slots = sum(len(sl.slot_xy) for sl in load_geometry(spec, net_file).spawn_lanes)
        if not 1 <= num_agents <= n_slots:
            raise ValueError(f"num_agents = {num_agents} is out of range for {scenario} (accepted: 1..{n_slots})")
    return replace(defaults, **overrides)


def check_seed(seed: Any, name: str = "seed") -> None:
    """None or a non-negative integer (a bool or a float is refused, not truncated)."""
    if seed is None:
        return
    if not _is_int(seed):
        raise TypeError(f"{name} must be a non-negative integer or None, got {seed!r}")
    if seed < 0:
        raise ValueError(f"{name} = {seed} is out of range (accepted: 0 or more)")


class CoinDrivingEnv(BackgroundTraffic, ParallelEnv):
    """PettingZoo ParallelEnv of one scenario (intersection, roundabout, bottleneck, straight, or a scenario
    file's: the path of a ``.toml``, or the name of one read before in this process).

    Actions are Box(-1, 1, (2,)) per agent: steering (x 40 deg) and throttle (>= 0) / brake (< 0).
    Finite out-of-range values are clipped; NaN or infinite values, wrong shapes, and actions for
    agents that are not alive (or missing actions for alive ones) raise ActionError.
    """

    metadata = {"name": "coin_sumo_v0", "render_modes": ["rgb_array", "human"], "render_fps": 10}

    def __init__(self, scenario: str, num_agents: int | None = None, seed: int | None = None,
                 render_mode: str | None = None, net_file: str | None = None, fcd_output: str | None = None,
                 **overrides: Any):
        self.spec_ = get_scenario(scenario)
        self.scenario = scenario
        self.config = check_env_args(scenario, num_agents, overrides, net_file)
        check_seed(seed)
        self.geo = load_geometry(self.spec_, net_file)
        self.kernel_geo = kernels.route_geometry(self.geo)  #: the kernels' view of ``geo``, built once
        self.n_init = self.spec_.default_agents if num_agents is None else int(num_agents)
        if render_mode not in (None, "rgb_array", "human"):
            raise ValueError(f"render_mode must be None, 'rgb_array' or 'human', got {render_mode!r}")
        if render_mode == "human":
            from coin_sumo.env.render import check_display

            check_display()  # no display: say so now, not at the first render()
        self.render_mode = render_mode
        self._window = None  # render mode "human": its window, opened by the first render()
        self._seed = seed
        n_places = len(self.geo.spawn_lanes)
        self.possible_agents = [f"agent_{i}" for i in range(self.n_init + n_places * self.config.horizon)]
        self.agents: list[str] = []
        self._obs_space = gymnasium.spaces.Box(0.0, 1.0, (OBS_DIM,), np.float32)
        self._act_space = gymnasium.spaces.Box(-1.0, 1.0, (2,), np.float32)
        self._places = np.array([(sl.slot_xy[0, 0], sl.slot_xy[0, 1], sl.slot_heading[0]) for sl in self.geo.spawn_lanes])
        self._route_ids = {f"r{i}": edges for i, edges in enumerate(self.geo.route_edges)}
        self._ssm_dir = self._ssm_result = None
        if self.config.ssm:  # a private folder for SUMO's SSM file, removed at close (or when the env is dropped)
            self._ssm_dir = tempfile.mkdtemp(prefix="coin_ssm_")
            weakref.finalize(self, shutil.rmtree, self._ssm_dir, ignore_errors=True)
        self.sim = SumoSimulation(self.spec_.net_file if net_file is None else net_file, self._route_ids, LENGTH, WIDTH,
                                  fcd_output=fcd_output,
                                  ssm_output=None if self._ssm_dir is None else Path(self._ssm_dir) / "ssm.xml",
                                  background_file=self._background_type_file(),
                                  keep_route=KEEP_ROUTE_ON_ROUTE if self.config.background else KEEP_ROUTE_EXACT)
        self._alloc()
        #: env.state(): [alive, state (10)] per row, num_agents rows (live agents never exceed num_agents), then
        #: with background > 0 one row per background vehicle ([1, state] of a running one, zeros otherwise)
        self.state_space = gymnasium.spaces.Box(-np.inf, np.inf, ((self.n_init + self.config.background) *
                                                                 (1 + STATE_DIM),), np.float32)
        self._state_of: dict[str, np.ndarray] = {}  # agent -> its state as of the last reset or step
        self._just_ended: set[str] = set()  # agents that ended in the last step
        self._phase = "new"  # new -> running -> ended (no agent left) -> (reset) running; closed

    # -- spaces --------------------------------------------------------------------------------
    # one space object for every agent; no lru_cache: a cache on a method keeps every env alive forever
    def observation_space(self, agent: str) -> gymnasium.spaces.Box:
        return self._obs_space

    def action_space(self, agent: str) -> gymnasium.spaces.Box:
        return self._act_space

    # -- storage -------------------------------------------------------------------------------
    def _alloc(self) -> None:
        # leaving vehicles hold their slot during a step; background vehicles have slots of their own
        c = self.n_init + len(self.geo.spawn_lanes) + self.config.background
        self.kind = np.zeros(c, np.int8)
        self.name: list[str | None] = [None] * c
        self.x = np.zeros(c)
        self.y = np.zeros(c)
        self.h = np.zeros(c)
        self.v = np.zeros(c)
        self.prev_h = np.zeros(c)
        self.steer = np.zeros(c)
        self.last_action = np.zeros((c, 2))
        self.route = np.zeros(c, np.int64)
        self.hint = np.zeros(c, np.int64)
        self.s = np.zeros(c)
        self.steps = np.zeros(c, np.int64)
        self.wreck_timer = np.zeros(c, np.int64)
        self.wreck_outcome: list[str | None] = [None] * c
        self.hl = np.full(c, LENGTH / 2)
        self.hw = np.full(c, WIDTH / 2)
        self.slot_of: dict[str, int] = {}

    # -- episode -------------------------------------------------------------------------------
    def _check_options(self, options: Any) -> list[tuple[int, int, int | None]] | None:
        """reset's options: only "spawns", a list of distinct (spawn lane, slot, route or None) in range."""
        if options is None:
            return None
        if not isinstance(options, dict):
            raise TypeError(f"options must be a dict or None, got {type(options).__name__}")
        for key in options:
            if key != "spawns":
                near = nearest(key, ["spawns"])
                if near:  # a typo of "spawns" would silently lose the layout: refuse it
                    raise ValueError(f"unknown reset option {key!r}{near}; valid: spawns")
                # other keys are ignored, as PettingZoo's parallel_api_test requires (it resets with
                # options={"options": 1}); a warning says so
                import warnings

                warnings.warn(f"reset option {key!r} ignored (this env reads only 'spawns')", stacklevel=3)
        if "spawns" not in options:
            return None
        try:
            layout = [tuple(e) for e in options["spawns"]]
        except TypeError:
            raise TypeError(f"options['spawns'] must be a list of (spawn lane, slot, route) triples, "
                            f"got {options['spawns']!r}") from None
        if len(layout) > self.n_init:
            raise ValueError(f"{len(layout)} spawns given but num_agents is {self.n_init}")
        lanes = self.geo.spawn_lanes
        seen = set()
        out = []
        for e in layout:
            if len(e) != 3:
                raise ValueError(f"spawn {e!r} must be (spawn lane, slot, route or None)")
            li, k, route = e
            if not _is_int(li) or not 0 <= li < len(lanes):
                raise ValueError(f"spawn {e!r}: spawn lane {li!r} is out of range (accepted: 0..{len(lanes) - 1})")
            n = len(lanes[li].slot_xy)
            if not _is_int(k) or not 0 <= k < n:
                raise ValueError(f"spawn {e!r}: slot {k!r} is out of range on spawn lane {li} (accepted: 0..{n - 1})")
            routes = [int(r) for r in lanes[li].routes]
            if route is not None and (not _is_int(route) or int(route) not in routes):
                raise ValueError(f"spawn {e!r}: route {route!r} does not start on spawn lane {li} "
                                 f"(accepted: {routes} or None)")
            if (li, k) in seen:
                raise ValueError(f"spawn {e!r}: slot {k} of spawn lane {li} is given twice")
            seen.add((li, k))
            out.append((int(li), int(k), None if route is None else int(route)))
        return out

    def reset(self, seed: int | None = None, options: dict | None = None):
        check_seed(seed)
        layout = self._check_options(options)  # before the simulation is touched
        if seed is None:
            seed = self._seed if self._seed is not None else int(np.random.SeedSequence().entropy % (2**31))
            self._seed = None if self._seed is None else self._seed + 1
        self.rng = np.random.default_rng(seed)
        self.sim.reset(seed)
        self._ssm_result = None
        self._alloc()
        self.agents = []
        self.env_step = 0
        self.next_id = 0
        self.finished: dict[str, tuple[str, int]] = {}  # agent -> (outcome, steps)

        n_per_lane = [len(sl.slot_xy) for sl in self.geo.spawn_lanes]
        all_slots = [(li, k) for li, n in enumerate(n_per_lane) for k in range(n)]
        chosen = self.rng.choice(len(all_slots), size=self.n_init, replace=False)
        if layout is not None:  # a constructed layout: [(spawn lane, slot, route or None)], checked above
            for li, k, route in layout:
                self._spawn(li, k, jitter=False, route=route)
        else:
            for c in chosen:
                li, k = all_slots[int(c)]
                self._spawn(li, k, jitter=True)
        if self.config.background:
            self._background_reset(seed)
        obs = self._observe(np.array([self.slot_of[a] for a in self.agents], np.int64))
        infos = {a: {"state": st, "spawned": True} for a, st in zip(self.agents, obs[1])}
        self._state_of = dict(zip(self.agents, obs[1]))
        self._just_ended = set()
        self._phase = "running" if self.agents else "ended"
        return dict(zip(self.agents, obs[0])), infos

    def _spawn(self, lane_idx: int, slot: int, jitter: bool, route: int | None = None) -> str:
        sl = self.geo.spawn_lanes[lane_idx]
        free = np.flatnonzero(self.kind == FREE)
        i = int(free[0])
        name = f"agent_{self.next_id}"
        self.next_id += 1
        pick = int(self.rng.integers(len(sl.routes)))
        if route is None:
            route = int(sl.routes[pick])
        elif route not in sl.routes:
            raise ValueError(f"route {route} does not start on spawn lane {lane_idx} (its routes: {sl.routes})")
        along = self.rng.uniform(-self.config.jitter_long, self.config.jitter_long) if jitter else 0.0
        across = self.rng.uniform(-self.config.jitter_lat, self.config.jitter_lat) if jitter else 0.0
        hd = sl.slot_heading[slot]
        px = sl.slot_xy[slot, 0] + along * math.cos(hd) + across * sl.slot_normal[slot, 0]
        py = sl.slot_xy[slot, 1] + along * math.sin(hd) + across * sl.slot_normal[slot, 1]
        self.kind[i] = AGENT
        self.name[i] = name
        self.x[i], self.y[i], self.h[i], self.prev_h[i] = px, py, hd, hd
        self.v[i] = 0.0
        self.steer[i] = 0.0
        self.last_action[i] = 0.0
        self.route[i] = route
        self.steps[i] = 0
        self._locate_on_route(i)
        self.slot_of[name] = i
        self.agents.append(name)
        self.sim.add(name, f"r{route}")
        return name

    # -- step ----------------------------------------------------------------------------------
    def _parse_actions(self, actions: dict) -> np.ndarray:
        if not isinstance(actions, dict):
            raise ActionError(f"actions must be a dict agent -> array of shape (2,), got {type(actions).__name__}")
        if len(actions) != len(self.agents) or not all(a in actions for a in self.agents):
            alive = set(self.agents)
            extra = [a for a in actions if a not in alive]
            if extra:
                raise ActionError(f"actions given for agents that are not alive: {sorted(map(str, extra))[:5]}")
            missing = [a for a in self.agents if a not in actions]
            raise ActionError(f"no action given for alive agents: {missing[:5]}")
        try:
            raw = np.array([actions[a] for a in self.agents])
            out = None
            if raw.dtype.kind not in "iuf":  # strings, complex numbers, objects: refused, not cast
                self._check_action_dtypes(actions)
            if raw.shape == (len(self.agents), 2):  # exactly (2,) each: (1, 2) and (2, 1) are not reshaped
                out = raw.astype(np.float64)
        except (ValueError, TypeError) as exc:  # ragged: numpy cannot stack them
            if isinstance(exc, ActionError):
                raise
            out = None
        if out is None:
            self._check_action_dtypes(actions)
            for a in self.agents:
                try:
                    shape = np.shape(actions[a])
                except (ValueError, TypeError):  # ragged within one action, e.g. [0.1, [0.2, 0.3]]
                    raise ActionError(f"action for {a} must have shape (2,), got a ragged sequence "
                                      f"{actions[a]!r}") from None
                if shape != (2,):
                    raise ActionError(f"action for {a} must have shape (2,), got {shape}")
            raise ActionError("actions must be arrays of shape (2,)")
        if not np.isfinite(out).all():
            bad = [a for a, row in zip(self.agents, out) if not np.isfinite(row).all()]
            raise ActionError(f"action for {bad[0]} is not finite: {out[self.agents.index(bad[0])].tolist()}")
        return np.clip(out, -1.0, 1.0)

    def _check_action_dtypes(self, actions: dict) -> None:
        """ActionError naming the first agent whose action is not real numbers (the error path only)."""
        for a in self.agents:
            try:
                dtype = np.asarray(actions[a]).dtype
            except (ValueError, TypeError):  # a ragged list: the shape check names it
                continue
            if dtype.kind not in "iuf":
                raise ActionError(f"action for {a} must hold real numbers, got {dtype} {actions[a]!r}")

    def _check_can_step(self) -> None:
        if self._phase == "running":
            return
        if self._phase == "ended":
            raise EnvUsageError("the episode has ended (no agent is left to act): call reset() to start a new one")
        if self._phase == "closed":
            raise EnvUsageError("this env is closed (close() released its SUMO simulation): call reset() to "
                                "start a new episode, or make a new env")
        raise EnvUsageError("call reset() before the first step()")

    def step(self, actions: dict):
        """One env step: move, judge, retire the ended agents, respawn, observe, answer in PettingZoo's dicts."""
        self._check_can_step()
        if self.config.ignore_ended_actions and self._just_ended and isinstance(actions, dict):
            actions = {a: v for a, v in actions.items() if a not in self._just_ended}
        acts = self._parse_actions(actions)
        acting = list(self.agents)
        idx = np.array([self.slot_of[a] for a in acting], np.int64)
        self._advance(idx, acts)
        code, rewards = self._outcomes_and_rewards(idx)
        ended_rows, leaving = self._retire(acting, idx, code)
        if self.config.background:
            self._background_settle()
        self.env_step += 1
        obs_arr, state_arr, new_agents = self._respawn_and_observe(idx, leaving)
        for row in ended_rows:
            del self.slot_of[acting[row]]
        return self._answer(acting, new_agents, code, rewards, obs_arr, state_arr, ended_rows)

    def _advance(self, idx: np.ndarray, acts: np.ndarray) -> None:
        """The vehicle model on the acting agents, then SUMO: every present vehicle is commanded every step."""
        self.prev_h[idx] = self.h[idx]
        nx, ny, nh, nv, steer = step_vehicles(self.x[idx], self.y[idx], self.h[idx], self.v[idx], acts)
        self.x[idx], self.y[idx], self.h[idx], self.v[idx], self.steer[idx] = nx, ny, nh, nv, steer
        self.last_action[idx] = acts
        present_idx = np.flatnonzero((self.kind != FREE) & (self.kind != BACKGROUND))
        self.sim.move([self.name[i] for i in present_idx], self.x[present_idx], self.y[present_idx],
                      self.h[present_idx], self.v[present_idx])
        if self.config.background:
            self._background_read()

    def _outcomes_and_rewards(self, idx: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Progress, collisions, off-road and success of the acting agents: their outcome codes and rewards."""
        cfg = self.config
        s, vidx, hit, off, succ = kernels.assess(idx, self._vehicles(present=self.kind != FREE),
                                                 self.kernel_geo, cfg.success_distance)
        progress = s - self.s[idx]
        self.s[idx] = s
        self.hint[idx] = vidx
        self.steps[idx] += 1
        # outcome codes, later ones win: timeout < off-road < collision < success
        code = np.where(self.steps[idx] >= cfg.max_agent_steps, TIMEOUT, NONE).astype(np.int8)
        code[off] = OFF_ROAD
        code[hit] = COLLISION
        code[succ] = SUCCESS
        dense = cfg.driving_reward * progress + cfg.speed_reward * self.v[idx] / MAX_SPEED
        rewards = np.choose(code, (dense, np.full_like(dense, cfg.success_reward), np.full_like(dense, cfg.collision_penalty),
                                   np.full_like(dense, cfg.off_road_penalty), dense))
        return code, rewards

    def _retire(self, acting: list[str], idx: np.ndarray, code: np.ndarray) -> tuple[list[int], list[int]]:
        """Wrecks age; ended agents leave (successes and timeouts at once, others as wrecks).

        Returns the rows of ``acting`` that ended and the slots to free once they have been observed."""
        cfg = self.config
        for i in np.flatnonzero(self.kind == WRECK):
            self.wreck_timer[i] -= 1
            if self.wreck_timer[i] <= 0:
                self._free(i)
        ended_rows = np.flatnonzero(code).tolist()
        leaving = []
        for row in ended_rows:
            a, i, outcome = acting[row], int(idx[row]), OUTCOMES[code[row] - 1]
            self.finished[a] = (outcome, int(self.steps[i]))
            if outcome in ("collision", "off_road"):
                self.kind[i] = WRECK
                self.wreck_timer[i] = cfg.wreck_steps
                self.wreck_outcome[i] = outcome
                self.v[i] = 0.0
            else:
                self.kind[i] = LEAVING  # out of the obstacle set now, removed from SUMO after observing
                leaving.append(i)
        if ended_rows:
            self.agents = [a for a, c in zip(acting, code.tolist()) if c == NONE]
        return ended_rows, leaving

    def _respawn_and_observe(self, idx: np.ndarray, leaving: list[int]) -> tuple[np.ndarray, np.ndarray, list[str]]:
        """Respawn, then observe the acting agents (last observations of the ended ones) and the new ones."""
        cfg = self.config
        new_agents = self._respawn() if cfg.allow_respawn and self.env_step < cfg.horizon else []
        if not self.agents and not new_agents and cfg.allow_respawn:
            # nobody is left to act but the episode is not over: the world runs on (wrecks age and
            # clear) until an agent respawns or the horizon ends respawning; the caller sees one step
            obs_arr, state_arr = self._observe(idx)
            for i in leaving:
                self._free(i)
            while not new_agents and self.env_step < cfg.horizon and np.any(self.kind == WRECK):
                self._idle_step()
                new_agents = self._respawn() if self.env_step < cfg.horizon else []
            if new_agents:
                new_obs, new_state = self._observe(np.array([self.slot_of[a] for a in new_agents], np.int64))
                obs_arr, state_arr = np.concatenate([obs_arr, new_obs]), np.concatenate([state_arr, new_state])
        else:
            obs_idx = np.concatenate([idx, np.array([self.slot_of[a] for a in new_agents], np.int64)]) if new_agents else idx
            obs_arr, state_arr = self._observe(obs_idx)
            for i in leaving:
                self._free(i)
        return obs_arr, state_arr, new_agents

    def _answer(self, acting: list[str], new_agents: list[str], code: np.ndarray, rewards: np.ndarray,
                obs_arr: np.ndarray, state_arr: np.ndarray, ended_rows: list[int]):
        """PettingZoo's five dicts: the acting agents' results, then the new agents' first observations."""
        global_reward = float(rewards.mean()) if len(acting) else 0.0
        names = acting + new_agents
        obs = dict(zip(names, obs_arr))
        rew = dict(zip(acting, rewards.tolist()))
        term = dict(zip(acting, ((code >= SUCCESS) & (code <= OFF_ROAD)).tolist()))
        trunc = dict(zip(acting, (code == TIMEOUT).tolist()))
        infos = {a: {"state": st, "global_reward": global_reward} for a, st in zip(acting, state_arr)}
        for row in ended_rows:
            infos[acting[row]]["outcome"] = OUTCOMES[code[row] - 1]
        for k, a in enumerate(new_agents):
            rew[a] = 0.0
            term[a] = False
            trunc[a] = False
            infos[a] = {"state": state_arr[len(acting) + k], "spawned": True}
        self._state_of = {a: infos[a]["state"] for a in self.agents}
        self._just_ended = {acting[row] for row in ended_rows}
        if not self.agents:
            self._phase = "ended"
            self._finish_ssm()
        return obs, rew, term, trunc, infos

    def _idle_step(self) -> None:
        """One env step with no agent alive: wrecks age (and clear), SUMO steps."""
        for i in np.flatnonzero(self.kind == WRECK):
            self.wreck_timer[i] -= 1
            if self.wreck_timer[i] <= 0:
                self._free(i)
        present = np.flatnonzero(self.kind == WRECK)
        self.sim.move([self.name[i] for i in present], self.x[present], self.y[present], self.h[present],
                      self.v[present])
        if self.config.background:
            self._background_read()
            self._background_settle()
        self.env_step += 1

    def _free(self, i: int) -> None:
        self.sim.remove(self.name[i])
        self.kind[i] = FREE
        self.name[i] = None
        self.wreck_outcome[i] = None

    def _respawn(self) -> list[str]:
        """New agents on the free respawn places, in a fixed order, up to num_agents vehicles."""
        present = (self.kind == AGENT) | (self.kind == WRECK)
        room = self.n_init - int(np.count_nonzero(present))
        if room <= 0:
            return []
        places = self._places
        free = kernels.boxes_free(places[:, 0], places[:, 1], places[:, 2], RESPAWN_BOX[0] / 2, RESPAWN_BOX[1] / 2,
                                  self.x, self.y, self.h, self.hl, self.hw, present | (self.kind == BACKGROUND))
        new = []
        for li in np.flatnonzero(free)[:room]:
            new.append(self._spawn(int(li), 0, jitter=False))
        return new

    # -- observation ---------------------------------------------------------------------------
    def _observe(self, idx: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """[n, 91] observations and [n, 10] world-frame states of the vehicles in slots idx."""
        seen = (self.kind == AGENT) | (self.kind == WRECK) | (self.kind == BACKGROUND)
        return kernels.observe(idx, self._vehicles(present=seen), self.kernel_geo, OBS_CONSTANTS)

    def _vehicles(self, present: np.ndarray) -> kernels.Vehicles:
        """The kernels' view of the vehicle slots, with ``present`` the boxes that count for this call."""
        return kernels.Vehicles(self.x, self.y, self.h, self.v, self.prev_h, self.steer, self.last_action, self.route,
                                self.hint, present, self.hl, self.hw)

    # -- queries -------------------------------------------------------------------------------
    def route_points_ahead(self, agents: list[str], distances: np.ndarray) -> np.ndarray:
        """[n, k, 2] points of each agent's route at the given distances ahead of its projection, in
        the agent's frame (x forward, y left). The navigation preview a rule-based driver uses."""
        g = self.geo
        idx = np.array([self.slot_of[a] for a in agents], np.int64)
        return kernels.points_ahead(self.x[idx], self.y[idx], self.h[idx], self.route[idx], self.s[idx],
                                    np.asarray(distances, np.float64), g.pts, g.cum, g.route_start, g.route_end)

    def vehicle_table(self) -> dict[str, np.ndarray]:
        """Poses of all vehicles now in the scene (agents and wrecks), for rendering and tests."""
        p = np.flatnonzero((self.kind == AGENT) | (self.kind == WRECK))
        return {"x": self.x[p].copy(), "y": self.y[p].copy(), "heading": self.h[p].copy(),
                "speed": self.v[p].copy(), "kind": self.kind[p].copy(),
                "name": np.array([self.name[i] for i in p], dtype=object),
                "wreck_outcome": np.array([self.wreck_outcome[i] for i in p], dtype=object)}

    def place_agent(self, agent: str, x: float, y: float, heading: float, speed: float = 0.0) -> None:
        """Put an alive agent at a pose (constructed test situations, scripted starts)."""
        i = self.slot_of[agent]
        self.x[i], self.y[i], self.h[i], self.prev_h[i], self.v[i] = x, y, heading, heading, speed
        self._locate_on_route(i)

    def _locate_on_route(self, i: int) -> None:
        """Progress and projection hint of slot i from a search over its whole route (spawns, placements)."""
        g, r = self.geo, self.route[i]
        s, _, vidx, _, _ = kernels.project_on_routes(
            self.x[i:i + 1], self.y[i:i + 1], self.route[i:i + 1], g.route_start[r:r + 1], g.pts, g.cum,
            g.route_start, g.route_end, 0, int(g.route_end[r] - g.route_start[r]))
        self.s[i], self.hint[i] = s[0], vidx[0]

    @property
    def num_agents_initial(self) -> int:
        """Agents at the start of an episode (also the cap on live + wrecked vehicles)."""
        return self.n_init

    def route_of(self, agent: str) -> tuple[str, ...]:
        return self.geo.route_edges[self.route[self.slot_of[agent]]]

    def episode_metrics(self) -> dict[str, float]:
        """The six metrics of docs/design.md section 4.7 over the agents that finished so far."""
        outcomes = [o for o, _ in self.finished.values()]
        n = len(outcomes)
        succ = outcomes.count("success")
        coll = outcomes.count("collision")
        off = outcomes.count("off_road")
        steps = [st for o, st in self.finished.values() if o == "success"]
        pct = (lambda k: 100.0 * k / n) if n else (lambda k: 0.0)
        return {
            "success_rate": pct(succ), "collision_rate": pct(coll), "off_road_rate": pct(off),
            # the COIN paper's scale: its footnote omits CoPO's division by the 1000-step horizon
            "safety": float(-(coll + off)), "efficiency": float(succ - coll - off),
            "avg_travel_steps": float(np.mean(steps)) if steps else float("nan"),
            "num_finished": n, "num_success": succ, "num_collision": coll, "num_off_road": off,
            "num_timeout": outcomes.count("timeout"), "env_steps": self.env_step,
            **self._ssm_metrics(),
            **self._background_metrics(),
        }

    def _ssm_metrics(self) -> dict[str, float]:
        """The SSM keys with ssm on (NaN until the episode has ended), none with it off."""
        if not self.config.ssm:
            return {}
        return dict(self._ssm_result) if self._ssm_result is not None else unknown_ssm_metrics()

    def _finish_ssm(self) -> None:
        """With ssm on, at the episode's end: close SUMO so it writes the SSM file, and read it once.

        SUMO buffers that file until the simulation closes (and its per-vehicle TraCI values cover only
        encounters still open), so the episode's measures exist only now; the next reset starts SUMO again.
        """
        if self.config.ssm and self._ssm_result is None and self.sim.started:
            self.sim.close()
            self._ssm_result = ssm_metrics(self.sim.ssm_output)

    def state(self) -> np.ndarray:
        """The joint world state (PettingZoo's convention for centralised critics) as of the last reset or
        step: row k is [1, infos[a]["state"]] of env.agents[k], rows past the live agents are zeros, and the
        num_agents x 11 rows are flattened (float32, env.state_space)."""
        out = np.zeros((self.n_init + self.config.background, 1 + STATE_DIM), np.float32)
        for k, a in enumerate(self.agents):
            out[k, 0] = 1.0
            out[k, 1:] = self._state_of[a]
        if self.config.background:
            self._background_state(out[self.n_init:])
        return out.reshape(-1)

    def render(self, mode: str | None = None):
        """An RGB frame when render_mode (or mode, the argument RLlib passes) is "rgb_array"; with "human" the
        frame is shown in a window (opened by the first call) and None returned; else None."""
        if mode is not None and mode not in ("rgb_array", "human"):
            raise ValueError(f"render mode must be None, 'rgb_array' or 'human', got {mode!r}")
        mode = mode or self.render_mode
        if mode is None:
            return None
        from coin_sumo.env.render import HumanWindow, render_frame

        frame = render_frame(self)
        if mode == "rgb_array":
            return frame
        if self._window is None:
            self._window = HumanWindow(f"coin_sumo: {self.scenario}")
        self._window.show(frame)
        return None

    def close(self) -> None:
        """Release the SUMO simulation (another env may then start in this process); closing twice is fine."""
        self._finish_ssm()  # an episode closed while running still gets its SSM measures
        self.sim.close()
        if self._ssm_dir is not None:
            shutil.rmtree(self._ssm_dir, ignore_errors=True)  # a later reset makes it again
        if self._window is not None:
            self._window.close()
            self._window = None
        self._phase = "closed"
        self.agents = []
