"""Plain-XML sources of the scenario networks, and their netconvert build.

The sources under `networks/<scenario>/` are committed; `write_sources` regenerates them from the
geometry below (docs/design.md section 2) and `build` turns them into `<scenario>.net.xml` with the
netconvert that ships in the pinned `eclipse-sumo` wheel. A test rebuilds every network and checks
the result equals the committed file, so the two can never drift apart.

Geometry (all lanes 3.5 m, right-hand traffic, no signals, never `unregulated` junctions):
- intersection: a `priority` node, 4 arms of 60 m with 2 lanes each way; node radius 8.25 m gives a
  30.5 m through path as in MetaDrive. Every inbound lane connects to the same lane of every exit;
  the U-turn connects the outer lanes only (the inner U-turn radius, 1.75 m, is not drivable).
- roundabout: ring lanes centred at r = 37.0 and 40.5 m (inner edge 35.25 m), 4 arms of 60 m with
  2 lanes each way, node radius 10 m for the entry/exit bends.
- bottleneck: each direction on its own nodes (so a junction never spans the centre line):
  60 m x 4 lanes -> 20 m taper -> 20 m x 1 lane -> 20 m taper -> 60 m x 4 lanes.
- straight: a 100 m one-way road with 2 lanes, the small learning task for method tests.
"""
from __future__ import annotations

import math
import shutil
import subprocess
from pathlib import Path

from coin_sumo.scenarios import RING_ORDER, networks_dir  # the scenario layer names the arms and the folder

LANE_WIDTH = 3.5
SPEED = 22.22  # m/s, 80 km/h: only a label for SUMO, agents are moved by the env
ARM_LENGTH = 60.0
INTERSECTION_RADIUS = 8.25
INTERSECTION_CUT = 15.25  # junction half extent: 2 lanes x 3.5 m + radius 8.25 m
RING_RADIUS = 38.75  # centre line of the 2-lane ring: lane centres at 37.0 and 40.5 m
ROUNDABOUT_RADIUS = 10.0
ROUNDABOUT_ARM_OFFSET = 72.91  # ring node -> outer node, gives 60 m arms after netconvert's cut
ARMS = {"E": 0.0, "N": 90.0, "W": 180.0, "S": 270.0}

NETCONVERT_OPTIONS = ["--offset.disable-normalization", "--no-turnarounds", "--no-warnings"]


def _xml(root: str, lines: list[str]) -> str:
    return "\n".join([f"<{root}>", *lines, f"</{root}>", ""])


def _edge(eid: str, src: str, dst: str, lanes: int, extra: str = "") -> str:
    return (f'  <edge id="{eid}" from="{src}" to="{dst}" numLanes="{lanes}" speed="{SPEED}" '
            f'width="{LANE_WIDTH}"{extra}/>')


def _con(src: str, dst: str, from_lane: int, to_lane: int) -> str:
    return f'  <connection from="{src}" to="{dst}" fromLane="{from_lane}" toLane="{to_lane}"/>'


def intersection_sources() -> dict[str, str]:
    half = INTERSECTION_CUT + ARM_LENGTH
    pos = {"N": (0.0, half), "S": (0.0, -half), "E": (half, 0.0), "W": (-half, 0.0)}
    nodes = [f'  <node id="C" x="0" y="0" type="priority" radius="{INTERSECTION_RADIUS}"/>']
    nodes += [f'  <node id="{a}" x="{x:g}" y="{y:g}" type="dead_end"/>' for a, (x, y) in pos.items()]
    edges, cons = [], []
    for a in pos:
        edges.append(_edge(f"{a}_in", a, "C", 2))
        edges.append(_edge(f"{a}_out", "C", a, 2))
    for a in pos:
        for b in pos:
            lanes = (0,) if a == b else (0, 1)
            cons += [_con(f"{a}_in", f"{b}_out", lane, lane) for lane in lanes]
    return {"nod": _xml("nodes", nodes), "edg": _xml("edges", edges), "con": _xml("connections", cons)}


def roundabout_sources() -> dict[str, str]:
    nodes, edges, cons, ring = [], [], [], []
    for k, deg in ARMS.items():
        t = math.radians(deg)
        r_out = RING_RADIUS + ROUNDABOUT_ARM_OFFSET
        nodes.append(f'  <node id="r{k}" x="{RING_RADIUS * math.cos(t):.3f}" y="{RING_RADIUS * math.sin(t):.3f}" '
                     f'type="priority" radius="{ROUNDABOUT_RADIUS}"/>')
        nodes.append(f'  <node id="o{k}" x="{r_out * math.cos(t):.3f}" y="{r_out * math.sin(t):.3f}" type="dead_end"/>')
    for i, k in enumerate(RING_ORDER):
        k2 = RING_ORDER[(i + 1) % 4]
        a0 = ARMS[k]
        shape = " ".join(f"{RING_RADIUS * math.cos(math.radians(a0 + d)):.3f},"
                         f"{RING_RADIUS * math.sin(math.radians(a0 + d)):.3f}" for d in range(0, 91, 3))
        edges.append(_edge(f"r{k}2r{k2}", f"r{k}", f"r{k2}", 2, f' priority="2" spreadType="center" shape="{shape}"'))
        ring.append(f"r{k}2r{k2}")
    for k in RING_ORDER:
        edges.append(_edge(f"{k}_in", f"o{k}", f"r{k}", 2, ' priority="1"'))
        edges.append(_edge(f"{k}_out", f"r{k}", f"o{k}", 2, ' priority="1"'))
    edges.append(f'  <roundabout edges="{" ".join(ring)}"/>')
    for i, k in enumerate(RING_ORDER):
        prev, nxt = RING_ORDER[(i - 1) % 4], RING_ORDER[(i + 1) % 4]
        for lane in (0, 1):
            cons.append(_con(f"{k}_in", f"r{k}2r{nxt}", lane, lane))
            cons.append(_con(f"r{prev}2r{k}", f"r{k}2r{nxt}", lane, lane))
            cons.append(_con(f"r{prev}2r{k}", f"{k}_out", lane, lane))
    return {"nod": _xml("nodes", nodes), "edg": _xml("edges", edges), "con": _xml("connections", cons)}


def bottleneck_sources() -> dict[str, str]:
    # x stations: entry 0-60, taper 60-80, neck 80-100, taper 100-120, exit 120-180
    nodes = [
        '  <node id="EBs" x="0" y="-7" type="dead_end"/>',
        '  <node id="EBm" x="70" y="-7" type="priority"/>',
        '  <node id="EBx" x="110" y="-7" type="priority"/>',
        '  <node id="EBe" x="180" y="-7" type="dead_end"/>',
        '  <node id="WBs" x="180" y="7" type="dead_end"/>',
        '  <node id="WBm" x="110" y="7" type="priority"/>',
        '  <node id="WBx" x="70" y="7" type="priority"/>',
        '  <node id="WBe" x="0" y="7" type="dead_end"/>',
    ]
    edges = [
        _edge("EB_in", "EBs", "EBm", 4, ' shape="0,0 60,0"'),
        _edge("EB_neck", "EBm", "EBx", 1, ' shape="80,0 100,0"'),
        _edge("EB_out", "EBx", "EBe", 4, ' shape="120,0 180,0"'),
        _edge("WB_in", "WBs", "WBm", 4, ' shape="180,0 120,0"'),
        _edge("WB_neck", "WBm", "WBx", 1, ' shape="100,0 80,0"'),
        _edge("WB_out", "WBx", "WBe", 4, ' shape="60,0 0,0"'),
    ]
    cons = []
    for d in ("EB", "WB"):
        cons += [_con(f"{d}_in", f"{d}_neck", lane, 0) for lane in range(4)]
        cons += [_con(f"{d}_neck", f"{d}_out", 0, lane) for lane in range(4)]
    return {"nod": _xml("nodes", nodes), "edg": _xml("edges", edges), "con": _xml("connections", cons)}


def straight_sources() -> dict[str, str]:
    nodes = ['  <node id="A" x="0" y="0" type="dead_end"/>', '  <node id="B" x="100" y="0" type="dead_end"/>']
    return {"nod": _xml("nodes", nodes), "edg": _xml("edges", [_edge("road", "A", "B", 2)]), "con": _xml("connections", [])}


SOURCES = {
    "intersection": intersection_sources,
    "roundabout": roundabout_sources,
    "bottleneck": bottleneck_sources,
    "straight": straight_sources,
}


def write_sources(scenario: str, out_dir: Path) -> None:
    out_dir.mkdir(parents=True, exist_ok=True)
    for kind, text in SOURCES[scenario]().items():
        (out_dir / f"{scenario}.{kind}.xml").write_text(text)


def netconvert_binary() -> str:
    import sumolib

    exe = sumolib.checkBinary("netconvert")
    if shutil.which(exe) is None and not Path(exe).exists():
        raise RuntimeError("netconvert not found: install the pinned eclipse-sumo wheel (pip install -e .)")
    return exe


def build(scenario: str, src_dir: Path, out_file: Path) -> Path:
    """Run netconvert on the plain-XML sources of `scenario` in `src_dir`, writing `out_file`."""
    cmd = [netconvert_binary(), "-n", str(src_dir / f"{scenario}.nod.xml"), "-e", str(src_dir / f"{scenario}.edg.xml"),
           "-x", str(src_dir / f"{scenario}.con.xml"), *NETCONVERT_OPTIONS,
           "-o", str(out_file)]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise RuntimeError(f"netconvert failed for {scenario}: {proc.stderr.strip() or proc.stdout.strip()}")
    _strip_volatile(out_file)
    return out_file


def _strip_volatile(net_file: Path) -> None:
    """Drop the header comment netconvert writes (it holds absolute input paths), so builds compare equal."""
    text = net_file.read_text()
    start = text.find("<!-- generated on")
    if start >= 0:
        end = text.find("-->", start)
        text = text[:start] + text[end + 3:].lstrip("\n")
    net_file.write_text(text)


def build_all(out_root: Path | None = None, regenerate_sources: bool = False) -> list[Path]:
    """Rebuild every scenario network (optionally rewriting the plain-XML sources first)."""
    root = networks_dir()
    built = []
    for scenario in SOURCES:
        src = root / scenario
        if regenerate_sources:
            write_sources(scenario, src)
        dst_dir = (out_root / scenario) if out_root else src
        dst_dir.mkdir(parents=True, exist_ok=True)
        built.append(build(scenario, src, dst_dir / f"{scenario}.net.xml"))
    return built
