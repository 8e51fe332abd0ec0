"""SUMO's surrogate safety measures (make_env(..., ssm=True)): checked against hand calculations on constructed
approaches, off by default without a trace, and carried from the profile key into test_episodes.csv and the
report's surrogate safety table."""
from __future__ import annotations

import math
import shutil
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest

from coin_sumo.bench.config import ConfigError, validate
from coin_sumo.env.vehicle import LENGTH, WIDTH
from coin_sumo.metrics import METRIC_KEYS, SSM_KEYS
from coin_sumo.report.build import build_report
from coin_sumo.report.data import SSM_KEYS as REPORT_SSM_KEYS
from coin_sumo.report.tables import RUN, Block, Row, latex_table
from coin_sumo.sim.ssm import SsmFileError, read_conflicts, summarise_conflicts
from coin_sumo.sim.sumo import sumo_options

LANE_Y = -5.25  # the straight road's lane 0 (networks/straight)


def _approach(env, rear_v: float, front_v: float, brake_at: int | None) -> tuple[list[float], list[float]]:
    """Two agents on lane 0, 30 m apart centre to centre (25.49 m bumper to bumper), the rear one at rear_v
    and the front one at front_v, coasting (the rear one braking fully from step ``brake_at``) until both time
    out. Returns, per step after which both are present and closing, the hand TTC = gap / closing speed and
    DRAC = closing speed^2 / (2 gap), from the env's own poses and speeds (gap = bumper to bumper)."""
    env.reset(seed=0, options={"spawns": [(0, 0, None), (0, 3, None)]})
    rear, front = env.agents
    env.place_agent(rear, 10.0, LANE_Y, 0.0, rear_v)
    env.place_agent(front, 40.0, LANE_Y, 0.0, front_v)
    ttc, drac, k = [], [], 0
    while env.agents:
        brake = brake_at is not None and k >= brake_at
        env.step({a: np.array([0.0, -1.0 if (a == rear and brake) else 0.0]) for a in env.agents})
        k += 1
        t = env.vehicle_table()
        names = list(t["name"])
        if rear in names and front in names:
            i, j = names.index(rear), names.index(front)
            gap, closing = t["x"][j] - t["x"][i] - LENGTH, t["speed"][i] - t["speed"][j]
            if closing > 0:
                ttc.append(gap / closing)
                drac.append(closing ** 2 / (2 * gap))
        if k == 5:  # mid-episode: SUMO has not written its SSM file yet, so the measures are not known
            mid = env.episode_metrics()
            assert all(math.isnan(mid[key]) for key in SSM_KEYS)
    return ttc, drac


def test_ssm_ttc_and_drac_match_the_hand_values_of_a_constructed_approach(make):
    """15 m/s closing on 5 m/s from 25.49 m, braking after 12 steps: SUMO's least TTC and greatest DRAC are the
    hand values from the env's poses (TTC 1.37 s, DRAC 3.59 m/s^2). SUMO writes them with 2 decimals, hence
    the 0.006 tolerance; a measure taken one 0.1 s step early or late would be ~0.1 s (0.2 m/s^2) off."""
    env = make("straight", num_agents=2, ssm=True, allow_respawn=False, max_agent_steps=40)
    ttc, drac = _approach(env, 15.0, 5.0, brake_at=12)
    m = env.episode_metrics()
    assert m["num_collision"] == 0 and m["num_timeout"] == 2  # they never touch
    assert 1.3 < min(ttc) < 1.45 and abs(m["min_ttc"] - min(ttc)) <= 0.006, (m["min_ttc"], min(ttc))
    assert abs(m["max_drac"] - max(drac)) <= 0.006, (m["max_drac"], max(drac))
    assert m["ttc_conflicts"] == 2  # the one conflict, logged by each agent's device
    assert math.isnan(m["min_pet"])  # no crossing on one lane: SUMO gives no PET

    # the same env, next episode: the rear agent slower than the front one never closes in: no conflict
    ttc, _ = _approach(env, 5.0, 15.0, brake_at=None)
    m = env.episode_metrics()
    assert not ttc and m["ttc_conflicts"] == 0 and math.isnan(m["min_ttc"]) and math.isnan(m["max_drac"])


def _time_past(rows: list[tuple[int, float]], edge: float) -> float:
    """SUMO time (s) at which a coordinate that grows step by step passes ``edge``, interpolated in the step."""
    for (k0, v0), (k1, v1) in zip(rows, rows[1:]):
        if v0 < edge <= v1:
            return 0.1 * (k0 + (edge - v0) / (v1 - v0))
    raise AssertionError(f"never passed {edge}")


@pytest.mark.parametrize("north_y, hand_pet", [(34.55, 1.22), (29.55, 0.70)])
def test_ssm_pet_matches_the_hand_value_of_a_constructed_crossing(make, north_y, hand_pet):
    """Two agents through the intersection on crossing straight routes at 10 m/s, coasting: A eastbound on
    y = -1.75 (W_in -> E_out), then B southbound on x = -1.75 (N_in -> S_out), which cross at (-1.75, -1.75).
    Hand PET = B's front entering the conflict area - A's rear leaving it, from the env's own poses; SUMO's
    conflict area here is where the two paths, each as wide as the vehicle (1.852 m), overlap: +-0.926 m
    around the crossing point (taking the 3.5 m lanes instead would be 0.17 s off). No collision course: no TTC."""
    env = make("intersection", num_agents=2, ssm=True, allow_respawn=False, max_agent_steps=60)
    env.reset(seed=0, options={"spawns": [(7, 0, 29), (1, 0, 6)]})
    a, b = env.agents
    env.place_agent(a, -20.0, -1.75, 0.0, 10.0)
    env.place_agent(b, -1.75, north_y, -math.pi / 2, 10.0)
    rear_a, front_b, k = [], [], 0  # A's rear x, and minus B's front y (both grow as they drive)
    while env.agents:
        env.step({x: np.zeros(2) for x in env.agents})
        k += 1
        t = env.vehicle_table()
        names = list(t["name"])
        if a in names:
            rear_a.append((k, t["x"][names.index(a)] - LENGTH / 2))
        if b in names:
            front_b.append((k, -(t["y"][names.index(b)] - LENGTH / 2)))
    area_far_x = area_near_y = -1.75 + WIDTH / 2  # A leaves the area eastwards past x, B enters it southwards past y
    pet = _time_past(front_b, -area_near_y) - _time_past(rear_a, area_far_x)
    m = env.episode_metrics()
    assert m["num_collision"] == 0 and abs(pet - hand_pet) < 0.01  # the constructed value, as the hand sees it
    assert abs(m["min_pet"] - pet) <= 0.01, (m["min_pet"], pet)
    assert math.isnan(m["min_ttc"]) and m["ttc_conflicts"] == 0


def test_ssm_off_by_default_leaves_options_keys_and_results_unchanged(make):
    """Off: no SSM option reaches SUMO and the metric keys are the old ones; on: the same seeded episode
    moves every vehicle identically and gives the same metrics, plus the four SSM keys."""
    assert not [o for o in sumo_options("net.xml", 0) if "ssm" in o]
    runs = {}
    for ssm in (False, True):
        env = make("straight", num_agents=4, horizon=60, max_agent_steps=80, **({"ssm": True} if ssm else {}))
        rng = np.random.default_rng(3)
        env.reset(seed=7)
        poses = []
        while env.agents:
            env.step(dict(zip(env.agents, rng.uniform(-1, 1, (len(env.agents), 2)) * (0.1, 1.0))))
            t = env.vehicle_table()
            poses.append(np.stack([t["x"], t["y"], t["speed"]]))
        runs[ssm] = (env.episode_metrics(), poses)
        env.close()
    off, on = runs[False][0], runs[True][0]
    assert not set(SSM_KEYS) & set(off) and set(on) == set(off) | set(SSM_KEYS)
    assert set(METRIC_KEYS) <= set(off)
    assert all(off[k] == on[k] or (math.isnan(off[k]) and math.isnan(on[k])) for k in off)
    assert len(runs[False][1]) == len(runs[True][1])
    assert all(np.array_equal(a, b) for a, b in zip(runs[False][1], runs[True][1]))


def test_ssm_counts_conflicts_under_the_ttc_threshold_only(tmp_path):
    """A constructed SSM log: a DRAC-only conflict (TTC NA or 3.2 s) is no TTC conflict; NA is no value."""
    log = tmp_path / "ssm.xml"
    rows = [("a", "b", "1.20", "4.10", "NA"), ("b", "a", "1.20", "4.10", "NA"), ("a", "c", "NA", "3.50", "0.80"),
            ("c", "d", "3.20", "19.0", "NA")]
    log.write_text("<SSMLog>\n" + "".join(
        f'<conflict begin="0.0" end="1.0" ego="{e}" foe="{f}"><minTTC value="{t}"/><maxDRAC value="{d}"/>'
        f'<PET value="{p}"/></conflict>\n' for e, f, t, d, p in rows) + "</SSMLog>\n")
    conflicts = read_conflicts(log)
    assert [c["ego"] for c in conflicts] == ["a", "b", "a", "c"]
    assert summarise_conflicts(conflicts) == {"min_ttc": 1.2, "ttc_conflicts": 2.0, "max_drac": 19.0, "min_pet": 0.8}
    assert math.isnan(summarise_conflicts([])["min_ttc"]) and summarise_conflicts([])["ttc_conflicts"] == 0
    log.write_text(log.read_text()[:60])  # cut short, as a simulation that is still open leaves it
    with pytest.raises(SsmFileError, match="does not parse"):
        read_conflicts(log)


def test_ssm_option_is_checked_like_every_override(make):
    with pytest.raises(TypeError, match="ssm must be True or False"):
        make("straight", ssm=1)
    validate({"protocol": {"train_env_steps": 1, "train_seeds": [0], "test_seeds": [0]}, "test_env": {"ssm": True}}, "p")
    with pytest.raises(ConfigError, match="test_env.ssm must be bool"):
        validate({"protocol": {"train_env_steps": 1, "train_seeds": [0], "test_seeds": [0]},
                  "test_env": {"ssm": "yes"}}, "p")


def test_ssm_table_marks_by_each_measures_direction():
    """TTC and PET: higher is better; conflicts and DRAC: lower is better; a missing mean is never marked."""
    assert REPORT_SSM_KEYS == SSM_KEYS
    vals = {"coin": [1.5, 4.0, 3.0, float("nan")], "itd3": [0.9, 2.0, 5.0, 0.4], "traco": [1.2, 9.0, 4.0, 0.7]}
    s = pd.DataFrame([{"source": RUN, "method": m, "scenario": "intersection", "metric": k, "mean": v[i], "std": 0.5}
                      for m, v in vals.items() for i, k in enumerate(SSM_KEYS)])
    tex = latex_table(s, [Block("intersection", "Intersection", [Row("coin"), Row("itd3"), Row("traco")])],
                      "cap", "tab:s", metrics=SSM_KEYS)
    kind = lambda c: "b" if c.startswith("\\textbf") else "u" if c.startswith("\\underline") else "-"  # noqa: E731
    cells = {m: [kind(c.strip().rstrip("\\").strip()) for c in
                 next(ln for ln in tex.splitlines() if ln.startswith(m + " &")).split(" & ")[1:]] for m in vals}
    assert cells == {"coin": ["b", "u", "b", "-"], "itd3": ["-", "b", "-", "u"], "traco": ["u", "-", "u", "b"]}


def test_ssm_profile_key_reaches_the_test_episodes_and_the_report(tmp_path):
    """`--set test_env.ssm=true` on a real tiny run: test_episodes.csv carries the four columns (a run without it
    does not: the other tests and profiles), and the report writes the surrogate safety table beside Table 1."""
    out = tmp_path / "store"
    run = [sys.executable, "-m", "coin_sumo.cli", "run", "--methods", "itd3", "--scenarios", "bottleneck",
           "--profile", "smoke", "--out", str(out), "--workers", "1"]
    for kv in ("protocol.train_env_steps=40", "protocol.checkpoint_every=40", "protocol.train_seeds=[0]",
               "protocol.test_seeds=[0, 1]", "train_env.horizon=20", "train_env.max_agent_steps=30",
               "test_env.horizon=30", "test_env.max_agent_steps=40", "sweep.enabled=false",
               "method_config.learning_starts=32", "method_config.warmup_transitions=32", "test_env.ssm=true"):
        run += ["--set", kv]
    res = subprocess.run(run, capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr
    ep = pd.read_csv(out / "jobs" / "itd3__bottleneck__seed0" / "test_episodes.csv")
    assert list(ep.columns[-4:]) == list(SSM_KEYS) and len(ep) == 2
    assert (ep["ttc_conflicts"] >= 0).all()
    build_report(out, method="itd3", against="itd3", n_resamples=100, with_figures=False, say=lambda _: None)
    tex = (out / "report" / "ssm_table.tex").read_text()
    assert "Min TTC (s)" in tex and "TTC Conflicts (under 3 s)" in tex and "\\label{tab:coin-bench-ssm}" in tex
    assert "Surrogate safety" in (out / "report" / "index.html").read_text()
    summary = pd.read_csv(out / "report" / "summary.csv")
    assert set(SSM_KEYS) <= set(summary["metric"])
    if shutil.which("pdflatex"):  # where the report's LaTeX tests run (README "Tests"), the table compiles too
        res = subprocess.run(["pdflatex", "-interaction=nonstopmode", "-halt-on-error", "ssm_table.tex"],
                             cwd=out / "report", capture_output=True, text=True, timeout=120)
        assert res.returncode == 0, res.stdout[-1500:]


def test_ssm_perf_rows_have_both_figures_and_their_ratio():
    """The benchmark's structure (its figures live in docs/ssm.md, never asserted as times here)."""
    from coin_sumo.bench.perf.ssm import format_ssm_rows, ssm_perf

    rows = ssm_perf(("straight",), steps=20, rounds=1)
    r = rows[0]
    assert r["scenario"] == "straight" and r["env_steps"] == 20
    assert r["ssm_on_over_off"] == pytest.approx(r["env_ms_per_step_ssm_on"] / r["env_ms_per_step_ssm_off"])
    assert all(r[k] > 0 for k in ("raw_libsumo_ms_per_step", "episode_end_ms_ssm_off", "episode_end_ms_ssm_on"))
    assert "straight" in format_ssm_rows(rows)
