"""`coin-bench replay`: SUMO's FCD of a recorded test episode, and a .sumocfg that headless sumo runs
to the end with SUMO's fcd-replay device reproducing the recorded positions."""
from __future__ import annotations

import json
import math
import subprocess
from pathlib import Path

import pytest

from coin_sumo.cli import main
from coin_sumo.env.vehicle import LENGTH
from coin_sumo.fcd import read_fcd

ENV = {"horizon": 20, "max_agent_steps": 40}


@pytest.fixture(scope="module")
def job(tmp_path_factory) -> Path:
    """A real (tiny) `coin-bench run` job: ITD3 trained 60 env steps, tested on test seeds 0 and 1."""
    from coin_sumo.bench.jobs import run_job

    d = tmp_path_factory.mktemp("store") / "jobs" / "itd3__intersection__seed0"
    run_job({"id": d.name, "method": "itd3", "scenario": "intersection", "train_seed": 0, "train_env_steps": 60,
             "checkpoint_every": 1000, "test_seeds": [0, 1], "train_env": ENV, "test_env": ENV, "sweep_counts": [],
             "sweep_test_seeds": [], "method_config": {"hidden": 16, "warmup_transitions": 50, "learning_starts": 50},
             "plugins": [], "device": "cpu", "job_dir": str(d)})
    return d


def test_replay_writes_the_recorded_episode_and_sumo_runs_it_to_the_end(job, tmp_path, capsys):
    out = tmp_path / "replay"
    assert main(["replay", str(job), "--test-seed", "1", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "gave the recorded episode" in printed
    fcd = next(out.glob("*__test1.fcd.xml"))
    cfg = next(out.glob("*.sumocfg"))
    recorded = read_fcd(fcd)
    # the FCD is the recorded episode: vehicle ids = agent ids, front bumper = half a length ahead of the
    # centre that trajectories.json recorded (env step t is SUMO time 0.1 (t - 1))
    traj = json.loads((job / "trajectories.json").read_text())["1"]
    assert {v for vs in recorded.values() for v in vs} == set(traj)
    checked = 0
    for agent, rows in traj.items():
        for t, x, y in rows[1:]:
            rec = recorded[round(0.1 * (t - 1), 3)][agent]
            assert math.hypot(float(rec["x"]) - x, float(rec["y"]) - y) == pytest.approx(LENGTH / 2, abs=0.02)
            checked += 1
    assert checked == sum(len(r) - 1 for r in traj.values()) > 100

    # headless sumo runs the written config to its end; from the third frame on (SUMO inserts vehicles on
    # the lane centre) it reproduces every recorded position, and every vehicle has left at the end
    replayed_file = tmp_path / "replayed.fcd.xml"
    res = subprocess.run(["sumo", "-c", str(cfg), "--fcd-output", str(replayed_file)], capture_output=True,
                         text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    replayed = read_fcd(replayed_file)
    last = max(recorded)
    ends = {v: max(t for t, vs in recorded.items() if v in vs) for v in traj}
    assert max(replayed) >= last + 0.1 and replayed[max(replayed)] == {}
    for time, vehicles in recorded.items():
        if time < 0.15:
            continue
        for vid, rec in vehicles.items():
            got = replayed[time][vid]
            assert abs(float(got["x"]) - float(rec["x"])) <= 0.011 and abs(float(got["y"]) - float(rec["y"])) <= 0.011
        leaving = {v for v, t_end in ends.items() if 0 < time - t_end < 0.25}  # one or two exit frames
        assert set(vehicles) <= set(replayed[time]) <= set(vehicles) | leaving  # nobody else on the network


def test_replay_refuses_bad_input_with_one_line(job, tmp_path, capsys):
    assert main(["replay", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "is not a job folder" in err and err.count("\n") == 1 and "Traceback" not in err
    assert main(["replay", str(job), "--test-seed", "7"]) == 2
    assert "test seed 7 was not recorded by this job (its test seeds: 0, 1)" in capsys.readouterr().err


def test_a_vehicle_leaves_the_replay_after_its_last_record(tmp_path):
    """Constructed FCD on the straight road: A ends at 0.3 s, B drives on to 1.0 s."""
    from coin_sumo.fcd import write_sumocfg
    from coin_sumo.scenarios import get_scenario

    rows = []
    for k in range(11):
        rows.append(f'    <timestep time="{0.1 * k:.2f}">')
        for vid, x0, lane, y in (("A", 20.0, "road_0", -5.25), ("B", 30.0, "road_1", -1.75)):
            if vid == "A" and k > 3:
                continue
            rows.append(f'        <vehicle id="{vid}" x="{x0 + 1.5 * k:.2f}" y="{y:.2f}" angle="90.00" type="coin_agent" '
                        f'speed="15.00" pos="{x0 + 1.5 * k:.2f}" lane="{lane}" slope="0.00"/>')
        rows.append("    </timestep>")
    src = tmp_path / "made.fcd.xml"
    src.write_text('<fcd-export>\n' + "\n".join(rows) + "\n</fcd-export>\n")
    cfg = write_sumocfg(tmp_path, "made", src, get_scenario("straight").net_file, "constructed")
    out = tmp_path / "out.fcd.xml"
    res = subprocess.run(["sumo", "-c", str(cfg), "--fcd-output", str(out)], capture_output=True, text=True, timeout=60)
    assert res.returncode == 0, res.stderr
    got = read_fcd(out)
    assert all("A" in got[round(0.1 * k, 3)] for k in range(4))
    assert all("A" not in got[round(0.1 * k, 3)] for k in range(6, 11))  # gone within two frames of its end
    for k in range(2, 11):
        assert float(got[round(0.1 * k, 3)]["B"]["x"]) == pytest.approx(30.0 + 1.5 * k, abs=0.011)


def test_a_job_without_its_checkpoint_replays_approximately_from_trajectories(job, tmp_path, capsys):
    import shutil

    bare = tmp_path / "job"
    shutil.copytree(job, bare, ignore=shutil.ignore_patterns("checkpoint.pt", "replay"))
    assert main(["replay", str(bare), "--test-seed", "0", "--out", str(tmp_path / "out")]) == 0
    assert "approximate" in capsys.readouterr().out
    fcd = read_fcd(next((tmp_path / "out").glob("*__test0.fcd.xml")))
    traj = json.loads((job / "trajectories.json").read_text())["0"]
    assert {v for vs in fcd.values() for v in vs} == set(traj)
    for agent, rows in traj.items():
        for t, x, y in rows[1:]:
            rec = fcd[round(0.1 * (t - 1), 3)][agent]
            assert math.hypot(float(rec["x"]) - x, float(rec["y"]) - y) == pytest.approx(LENGTH / 2, abs=0.01)
    cfg = next((tmp_path / "out").glob("*.sumocfg"))
    out = tmp_path / "replayed.fcd.xml"
    res = subprocess.run(["sumo", "-c", str(cfg), "--fcd-output", str(out)], capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    assert max(read_fcd(out)) > max(fcd)  # ran past the episode's end (positions are approximate here)


def test_a_vehicle_whose_insertion_is_blocked_replays_on_time(tmp_path):
    """Constructed FCD on the straight road: C first appears at 0.3 s right behind B, which stands there (a
    respawn beside a wreck, a SUMO-driven vehicle queued behind an agent). SUMO's insertion checks would hold C
    back until there is room, and the replay device would then play C's records late."""
    from coin_sumo.fcd import write_sumocfg
    from coin_sumo.scenarios import get_scenario

    def c_x(k: int) -> float:
        return 26.0 + 0.3 * (k - 3)

    rows = []
    for k in range(13):
        rows.append(f'    <timestep time="{0.1 * k:.2f}">')
        rows.append('        <vehicle id="B" x="30.00" y="-5.25" angle="90.00" type="coin_agent" speed="0.00" '
                    'pos="30.00" lane="road_0" slope="0.00"/>')
        if k >= 3:
            rows.append(f'        <vehicle id="C" x="{c_x(k):.2f}" y="-5.25" angle="90.00" type="coin_agent" '
                        f'speed="3.00" pos="{c_x(k):.2f}" lane="road_0" slope="0.00"/>')
        rows.append("    </timestep>")
    src = tmp_path / "blocked.fcd.xml"
    src.write_text('<fcd-export>\n' + "\n".join(rows) + "\n</fcd-export>\n")
    cfg = write_sumocfg(tmp_path, "blocked", src, get_scenario("straight").net_file, "constructed")
    out = tmp_path / "out.fcd.xml"
    res = subprocess.run(["sumo", "-c", str(cfg), "--fcd-output", str(out)], capture_output=True, text=True, timeout=60)
    assert res.returncode == 0, res.stderr
    got = read_fcd(out)
    for k in range(3, 13):  # from its first record on, C is where the file puts it
        assert float(got[round(0.1 * k, 3)]["C"]["x"]) == pytest.approx(c_x(k), abs=0.011), k
