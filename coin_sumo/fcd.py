"""SUMO's own tools on our episodes: FCD files and a `.sumocfg` that replays one in sumo-gui.

`make_env(..., fcd_output=FILE)` has SUMO write its floating-car data (FCD) XML of each episode:
one `<timestep>` per SUMO step, one `<vehicle>` per agent or wreck with id = the agent id, x/y = the front
bumper and angle = SUMO's navigational angle (0 north, clockwise). SUMO steps once per env step, so SUMO
time 0.1 (k - 1) holds the poses after `env.env_step` reached k; the one exception is a `step()` that leaves
no agent alive while the episode goes on: the world then runs on (wrecks clear) until an agent respawns, one
SUMO step and one `env.env_step` each, all inside that one call. A vehicle that spawns in a step is added to
SUMO after that step's SUMO step, so it is in the file from the next timestep on.
`coin-bench replay <job folder>` re-runs a recorded test episode of a
`coin-bench run` job from its checkpoint with that output on and writes, beside the FCD, a
`.sumocfg` that opens it in `sumo-gui` (or runs it headless in `sumo`) over the scenario's network
with SUMO's fcd-replay device (a job without its checkpoint, like the committed reference run, gets an
approximate FCD rebuilt from trajectories.json instead). The device keeps a vehicle driving on
SUMO's own model after its last FCD record, so the replay file adds one record per vehicle that puts
it at the end of its last lane, where SUMO lets it arrive (leave): an ended agent disappears within two
frames of its end. The `.sumocfg` turns SUMO's insertion checks off, so each vehicle enters at its
first record's time even beside another one (with them SUMO would hold it back until there is room, and
the device would play all its records late).
"""
from __future__ import annotations

import csv
import json
import math
import warnings
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Any

from coin_sumo.env.vehicle import DT, LENGTH, WIDTH

# sumolib's lane search works without rtree (brute force over a small network); its warning is noise here
warnings.filterwarnings("ignore", message="Module 'rtree' not available")

VTYPE_XML = """<additional>
    <!-- the env's vehicle: {length} m x {width} m (the vType the env registers in SUMO) -->
    <vType id="coin_agent" length="{length}" width="{width}" minGap="0" maxSpeed="30" decel="20" emergencyDecel="20" color="0,0.4,1"/>
    <!-- mixed traffic's SUMO-driven vehicles (make_env(..., background=N)); the replay device moves them too -->
    <vType id="coin_background" length="{length}" width="{width}" color="0.6,0.6,0.6"/>
</additional>
"""

SUMOCFG_XML = """<?xml version="1.0" encoding="UTF-8"?>
<!-- {comment} -->
<configuration>
    <input>
        <net-file value="{net}"/>
        <additional-files value="{add}"/>
    </input>
    <time>
        <begin value="0"/>
        <end value="{end:.2f}"/>
        <step-length value="{dt}"/>
    </time>
    <processing>
        <!-- no insertion checks: SUMO inserts each vehicle at its first record's time even beside another one
             (with them it waits for room and the device then replays that vehicle late) -->
        <insertion-checks value="none"/>
        <collision.action value="none"/>
        <time-to-teleport value="-1"/>
    </processing>
    <report>
        <no-warnings value="true"/>
        <no-step-log value="true"/>
    </report>
    <fcd_replay_device>
        <device.fcd-replay.probability value="1"/>
        <device.fcd-replay.files value="{fcd}"/>
    </fcd_replay_device>
</configuration>
"""


class ReplayError(ValueError):
    """A job folder or test seed that cannot be replayed."""


def read_fcd(path: str | Path) -> dict[float, dict[str, dict[str, str]]]:
    """{time: {vehicle id: attributes}} of an FCD file."""
    out: dict[float, dict[str, dict[str, str]]] = {}
    for ts in ET.parse(path).getroot().iter("timestep"):
        out[round(float(ts.get("time")), 3)] = {v.get("id"): dict(v.attrib) for v in ts.iter("vehicle")}
    return out


def replay_fcd(fcd_in: str | Path, net_file: str | Path, fcd_out: str | Path) -> int:
    """Copy an FCD file adding, one step after each vehicle's last record, a record at the end of the
    last lane it was on (SUMO's fcd-replay device then lets it arrive). Returns the vehicles seen."""
    import sumolib

    tree = ET.parse(fcd_in)
    root = tree.getroot()
    steps = list(root.iter("timestep"))
    last: dict[str, tuple[int, ET.Element]] = {}
    last_lane: dict[str, str] = {}
    for k, ts in enumerate(steps):
        for v in ts.iter("vehicle"):
            last[v.get("id")] = (k, v)
            if v.get("lane"):
                last_lane[v.get("id")] = v.get("lane")
    net = sumolib.net.readNet(str(net_file), withInternal=True)
    exits: dict[int, list[ET.Element]] = {}
    for vid, (k, v) in last.items():
        lane_id = last_lane.get(vid)
        if lane_id is None:  # no lane recorded (an FCD from trajectories): the nearest one
            near = net.getNeighboringLanes(float(v.get("x")), float(v.get("y")), 10.0, includeJunctions=True)
            if not near:
                continue
            lane_id = min(near, key=lambda ld: ld[1])[0].getID()
        lane = net.getLane(lane_id)
        (x0, y0), (x1, y1) = lane.getShape()[-2:]
        e = ET.Element("vehicle", dict(v.attrib))
        e.set("x", f"{x1:.2f}")
        e.set("y", f"{y1:.2f}")
        e.set("angle", f"{(90.0 - math.degrees(math.atan2(y1 - y0, x1 - x0))) % 360.0:.2f}")
        e.set("lane", lane_id)
        e.set("pos", f"{max(lane.getLength() - 0.01, 0.0):.2f}")
        exits.setdefault(k + 1, []).append(e)
    for k in sorted(exits):
        if k < len(steps):
            ts = steps[k]
        else:
            ts = ET.SubElement(root, "timestep", {"time": f"{k * DT:.2f}"})
            steps.append(ts)
        for e in exits[k]:
            ts.append(e)
    ET.indent(tree, space="    ")
    tree.write(fcd_out, encoding="UTF-8", xml_declaration=True)
    return len(last)


def write_sumocfg(out_dir: Path, name: str, fcd_file: Path, net_file: Path, comment: str) -> Path:
    """`<name>.sumocfg` + its vType file + the replay FCD in out_dir; the config's path."""
    replay = out_dir / f"{name}.replay.fcd.xml"
    replay_fcd(fcd_file, net_file, replay)
    add = out_dir / "coin_agent.add.xml"
    add.write_text(VTYPE_XML.format(length=LENGTH, width=WIDTH))
    times = list(read_fcd(replay))
    cfg = out_dir / f"{name}.sumocfg"
    cfg.write_text(SUMOCFG_XML.format(comment=comment.replace("--", "-"), net=Path(net_file).resolve(),
                                      add=add.name, fcd=replay.name, end=(max(times) if times else 0.0) + 3 * DT,
                                      dt=DT))
    return cfg


def fcd_from_trajectories(traj: dict[str, list], out: Path, net_file: Path) -> int:
    """An approximate FCD from trajectories.json's centre positions ((step, x, y) per agent): the heading is
    the direction of motion (the last one while standing), the speed the distance moved per step, the lane
    the nearest one (SUMO's fcd-replay device places a vehicle by lane and position). Wrecks are not in
    trajectories.json, so they vanish at their agent's last step. Returns the steps written."""
    import sumolib
    from sumolib.geomhelper import polygonOffsetWithMinimumDistanceToPoint

    net = sumolib.net.readNet(str(net_file), withInternal=True)

    def lane_at(x: float, y: float) -> str:
        near = net.getNeighboringLanes(x, y, 5.0, includeJunctions=True)
        if not near:
            return ""
        lane = min(near, key=lambda ld: ld[1])[0]
        pos = polygonOffsetWithMinimumDistanceToPoint((x, y), lane.getShape())
        return f' pos="{pos:.2f}" lane="{lane.getID()}"'

    by_time: dict[int, list[str]] = {}
    for agent, rows in traj.items():
        pts = [(int(t), float(x), float(y)) for t, x, y in rows]
        moves = [math.atan2(y1 - y0, x1 - x0) for (_, x0, y0), (_, x1, y1) in zip(pts, pts[1:])
                 if math.hypot(x1 - x0, y1 - y0) > 0.01]
        heading = moves[0] if moves else 0.0
        for (t0, x0, y0), (t, x, y) in zip(pts, pts[1:]):
            d = math.hypot(x - x0, y - y0)
            if d > 0.01:
                heading = math.atan2(y - y0, x - x0)
            fx, fy = x + LENGTH / 2 * math.cos(heading), y + LENGTH / 2 * math.sin(heading)
            by_time.setdefault(t, []).append(
                f'        <vehicle id="{agent}" x="{fx:.2f}" y="{fy:.2f}" '
                f'angle="{(90.0 - math.degrees(heading)) % 360.0:.2f}" type="coin_agent" speed="{d / DT:.2f}"'
                f'{lane_at(fx, fy)}/>')
    lines = ['<?xml version="1.0" encoding="UTF-8"?>',
             "<!-- approximate: rebuilt from trajectories.json (centre positions), not written by SUMO -->",
             "<fcd-export>"]
    steps = range(1, max(by_time) + 1) if by_time else range(0)
    for t in steps:
        lines.append(f'    <timestep time="{(t - 1) * DT:.2f}">')
        lines += by_time.get(t, [])
        lines.append("    </timestep>")
    out.write_text("\n".join(lines + ["</fcd-export>", ""]))
    return len(steps)


def _recorded_row(job: Path, test_seed: int) -> dict[str, str] | None:
    path = job / "test_episodes.csv"
    if not path.exists():
        return None
    with open(path, newline="") as fh:
        for row in csv.DictReader(fh):
            if int(row["test_seed"]) == test_seed:
                return row
    return None


def replay_job(job_dir: str | Path, test_seed: int | None = None, out: str | Path | None = None) -> dict[str, Any]:
    """Re-run test episode (train seed k, test seed j) of a job from its checkpoint with SUMO's FCD output
    on; write the FCD and a `.sumocfg` that replays it. Returns the paths and whether the re-run gave the
    recorded episode (same length and outcome counts as test_episodes.csv)."""
    from coin_sumo import make_env
    from coin_sumo.bench.jobs import paired_env_seed
    from coin_sumo.evaluate import run_episode
    from coin_sumo.methods.registry import load_plugin
    from coin_sumo.scenarios import get_scenario
    from coin_sumo.train import CHECKPOINT_NAME, load_trained

    job = Path(job_dir)
    if not (job / "config.json").is_file():
        raise ReplayError(f"{job} is not a job folder of `coin-bench run` (it has no config.json)")
    spec = json.loads((job / "config.json").read_text())
    seeds = [int(s) for s in spec.get("test_seeds", [])]
    j = seeds[0] if test_seed is None and seeds else test_seed
    if j not in seeds:
        raise ReplayError(f"test seed {test_seed} was not recorded by this job (its test seeds: "
                          f"{', '.join(map(str, seeds)) or 'none'})")
    ckpt = job / CHECKPOINT_NAME
    k = int(spec["train_seed"])
    name = f"{spec['method']}__{spec['scenario']}__seed{k}__test{j}"
    if spec.get("scenario_file"):  # a user's scenario file (docs/scenarios.md)
        from coin_sumo.scenarios import register_scenario_file

        register_scenario_file(spec["scenario_file"], spec["scenario"])
    net_file = Path(get_scenario(spec["scenario"]).net_file)
    comment = f"test episode (train seed {k}, test seed {j}) of {spec['method']} on {spec['scenario']}"
    out_dir = Path(out) if out is not None else job / "replay" / f"test_seed_{j}"
    if not ckpt.is_file():  # no policy to re-run: the recorded centre positions, approximately
        traj_file = job / "trajectories.json"
        traj = json.loads(traj_file.read_text()).get(str(j)) if traj_file.is_file() else None
        if not traj:
            raise ReplayError(f"{job} has neither {CHECKPOINT_NAME} (to re-run the episode) nor the test "
                              f"seed's trajectories in trajectories.json")
        out_dir.mkdir(parents=True, exist_ok=True)
        fcd = out_dir / f"{name}.fcd.xml"
        steps = fcd_from_trajectories(traj, fcd, net_file)
        cfg = write_sumocfg(out_dir, name, fcd, net_file, comment + " (approximate, from trajectories.json)")
        return {"fcd": str(fcd), "sumocfg": str(cfg), "steps": steps, "env_seed": paired_env_seed(k, j),
                "matches_recorded": None, "approximate": True}
    out_dir.mkdir(parents=True, exist_ok=True)
    for path in spec.get("plugins", []):
        load_plugin(path)
    method = load_trained(ckpt, device="cpu")
    seed = paired_env_seed(k, j)
    fcd = out_dir / f"{name}.fcd.xml"
    env = make_env(spec["scenario"], fcd_output=str(fcd), **spec.get("test_env", {}))
    try:
        ep = run_episode(method, env, seed, record_trajectories=False)
    finally:
        env.close()  # completes the FCD file
    row = _recorded_row(job, j)
    keys = ("steps", "num_success", "num_collision", "num_off_road", "num_timeout")
    matches = None if row is None else all(float(row[key]) == float(ep["row"][key]) for key in keys if key in row)
    cfg = write_sumocfg(out_dir, name, fcd, net_file, comment)
    return {"fcd": str(fcd), "sumocfg": str(cfg), "steps": ep["row"]["steps"], "env_seed": seed,
            "matches_recorded": matches, "approximate": False}
