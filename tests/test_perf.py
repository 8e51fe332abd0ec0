"""`coin-bench perf`'s parts (coin_sumo/bench/perf/): the synthetic frames, the reports' structure and
units in both precisions, the alternation of fp32 and bf16. Timings are benchmarks: no test compares one
with a bound; they check what was measured, in which setting, and that derived figures follow."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from coin_sumo.bench.perf import alternate, methods_perf, ratios
from coin_sumo.bench.perf.frames import BENCH_FRAMES, synthetic_frames
from coin_sumo.coin import VARIANTS
from coin_sumo.methods.registry import get_method

TINY_COIN = dict(hidden=32, local_hidden=8, node_feat_dim=16, gat_dim=8, gat_mlp_hidden=8)


def test_synthetic_frames_are_valid_reproducible_and_sized_as_asked():
    """Every frame passes the contract's own check; a seed gives the same stream; a fixed count unless a
    minimum is given; next states are one 0.1 s step of the velocity; headings are unit vectors."""
    fixed = list(synthetic_frames(6, 7, seed=3, **BENCH_FRAMES))
    assert [len(f) for f in fixed] == [7] * 6
    varied = list(synthetic_frames(40, 5, seed=3, min_agents=1))
    counts = {len(f) for f in varied}
    assert counts <= set(range(1, 6)) and len(counts) > 2
    again = list(synthetic_frames(6, 7, seed=3, **BENCH_FRAMES))
    other = list(synthetic_frames(6, 7, seed=4, **BENCH_FRAMES))
    for a, b, c in zip(fixed, again, other, strict=True):
        a.check()
        np.testing.assert_array_equal(a.obs, b.obs)
        np.testing.assert_array_equal(a.states, b.states)
        assert not np.array_equal(a.obs, c.obs)
        np.testing.assert_allclose(a.next_states[:, :2], a.states[:, :2] + 0.1 * a.states[:, 4:6], atol=1e-5)
        np.testing.assert_allclose(np.hypot(a.states[:, 2], a.states[:, 3]), 1.0, atol=1e-6)
        assert np.abs(a.states[:, :2]).max() <= BENCH_FRAMES["spread_m"]
    # the termination probability is what it says (0.02 over 2000 rows: about 40)
    ends = sum(int(f.terminated.sum()) for f in synthetic_frames(100, 20, seed=0, **BENCH_FRAMES))
    assert 15 <= ends <= 70


def test_alternate_interleaves_the_precisions_and_keeps_the_least_ms():
    """fp32, bf16, fp32, bf16; per precision each *_ms figure is its least over the rounds, the rest from the
    first round; the ratios are bf16 / fp32 of the ms figures only."""
    calls = []
    values = {"fp32": [10.0, 8.0], "bf16": [3.0, 5.0]}

    def measure(p: str) -> dict:
        k = sum(c == p for c in calls)
        calls.append(p)
        return {"update_ms": values[p][k], "threads": 2 + k, "inner": {"x_ms": values[p][k] + 1.0}}

    out = alternate(measure, rounds=2)
    assert calls == ["fp32", "bf16", "fp32", "bf16"]
    assert out["fp32"] == {"update_ms": 8.0, "threads": 2, "inner": {"x_ms": 9.0}}
    assert out["bf16"] == {"update_ms": 3.0, "threads": 2, "inner": {"x_ms": 4.0}}
    assert ratios(out["fp32"], out["bf16"]) == {"update_ms": pytest.approx(3.0 / 8.0)}


def test_update_timing_report_structure_and_units():
    """The COIN update timing (tiny sizes): the setting it ran, every part in milliseconds, the mean over the
    delay cycle consistent with its two kinds of step, and the replay bytes per transition as the replay
    itself counts them."""
    from coin_sumo.bench.perf.coin_update import coin_update_timing, format_timing

    res = coin_update_timing(batch_size=16, n_agents=4, threads=None, repeats=1, warmup=1, config=TINY_COIN)
    assert (res["method"], res["batch_size"], res["n_agents"], res["device"]) == ("coin", 16, 4, "cpu")
    assert res["widths"] == {"local_hidden": 8, "gat_dim": 8, "gat_mlp_hidden": 8} and res["precision"] == "fp32"
    parts = ("sample", "targets", "local_critic_fwd_bwd", "critic_loss_fwd_bwd", "critic_optimizer_step", "actor_step",
             "soft_target_update")
    for key in ("update_ms_critic_only", "update_ms_with_actor", *(p + "_ms" for p in parts)):
        assert isinstance(res[key], float) and res[key] >= res[key + "_min"] >= 0, key
    d = VARIANTS["coin"].Config().policy_delay
    assert res["update_ms_mean_over_delay_cycle"] == pytest.approx(
        ((d - 1) * res["update_ms_critic_only"] + res["update_ms_with_actor"]) / d)
    assert res["central_critic_fwd_bwd_ms"] == pytest.approx(res["critic_loss_fwd_bwd_ms"] - res["local_critic_fwd_bwd_ms"])
    # the default (target-policy a'_-i) stores no next actions: bytes are the joint-frame replay's alone
    m = VARIANTS["coin"](config=VARIANTS["coin"].Config(buffer_size=1000, **TINY_COIN), device="cpu")
    assert res["replay_bytes_per_transition"] == pytest.approx(m.replay.bytes_per_agent_transition())
    text = format_timing(res)
    assert text.startswith("COIN update (coin, batch 16, N=4") and "B/transition" in text and ", fp32, " in text
    for p in parts:
        assert f"  {p}_ms " in text and " ms  (min " in text


def test_td3_update_times_report_structure_and_replay_bytes():
    """Per method the precision it ran in, the mean and median of ``repeats`` updates, split into critic-only
    and delayed-actor updates (both kinds occur in 6 calls), bytes per agent transition and the GB per 1M
    that follows from it; a method that fails is reported, not raised."""
    from coin_sumo.bench.perf.td3_updates import (
        format_update_times,
        td3_family_update_times,
    )

    res = td3_family_update_times(methods=["itd3", "traco", "no-such-method"], batch_size=32, num_agents=8,
                                  repeats=6, n_frames=20, precision="bf16")
    assert (res["batch_size"], res["num_agents"], res["torch_threads"]) == (32, 8, torch.get_num_threads())
    for name in ("itd3", "traco"):
        r = res["methods"][name]
        assert set(r) == {"precision", "mean_ms", "median_ms", "repeats", "critic_only_ms", "with_actor_ms",
                          "critic_only_calls", "with_actor_calls", "replay_bytes_per_agent_transition",
                          "replay_bytes_per_1m_transitions_gb"}, r
        assert r["precision"] == "bf16"
        assert r["repeats"] == 6 and all(np.isfinite(v) for k, v in r.items() if k != "precision")
        # after 2 warm-up calls the timed calls are critic steps 3..8; those divisible by the policy delay run
        # the actor step, and only those count as "with actor"
        d = get_method(name).Config().policy_delay
        due = sum(n % d == 0 for n in range(3, 9))
        assert 0 < due < 6 and (r["critic_only_calls"], r["with_actor_calls"]) == (6 - due, due), r
        assert r["replay_bytes_per_1m_transitions_gb"] == pytest.approx(r["replay_bytes_per_agent_transition"] / 1e3)
        # an agent transition stores at least its own obs and next obs as float32 (2 x 91 x 4 B)
        assert 2 * 91 * 4 <= r["replay_bytes_per_agent_transition"] <= 1000
    assert "unknown method" in res["methods"]["no-such-method"]["error"]
    text = format_update_times(res)
    assert "batch 32, N = 8" in text and "no-such-method" in text and "ERROR" in text
    line = next(ln for ln in text.splitlines() if ln.strip().startswith("itd3"))
    assert line.split()[1] == "bf16" and "critic-only" in line and "with actor" in line and "B/agent transition" in line


def test_ppo_perf_reports_env_steps_per_second_per_method_and_scenario():
    """{method: {scenario: env steps/s}}, one formatted line per method; a failing method is reported, not raised."""
    from coin_sumo.bench.perf.training import (
        format_ppo_perf,
        ppo_training_steps_per_second,
    )

    res = ppo_training_steps_per_second(["ippo", "copo"], ["straight"], steps=40, batch_size=20, hidden=8,
                                        env_overrides={"max_agent_steps": 30})
    assert list(res) == ["ippo", "copo"] and all(list(r) == ["straight", "per_cpu_s"] for r in res.values())
    assert all(isinstance(r["straight"], float) and np.isfinite(r["straight"]) for r in res.values())
    # one thread on a core shared with others: the CPU-time rate is the higher one (less time is CPU time)
    assert all(list(r["per_cpu_s"]) == ["straight"] and r["per_cpu_s"]["straight"] >= 0.5 * r["straight"]
               for r in res.values())
    bad = ppo_training_steps_per_second(["ippo"], ["straight"], steps=40, batch_size=0, hidden=8,
                                        env_overrides={"max_agent_steps": 30})
    assert np.isnan(bad["ippo"]["straight"]) and "batch_size" in bad["ippo"]["error"]
    lines = format_ppo_perf({**res, "mfpo": bad["ippo"]}).splitlines()
    assert lines[0].startswith("PPO-family training env steps/s")
    assert lines[1].split() == ["ippo", "straight", f"{res['ippo']['straight']:.1f}", "|", "per", "CPU", "second:",
                                "straight", f"{res['ippo']['per_cpu_s']['straight']:.1f}"]
    assert lines[2].split()[:3] == ["copo", "straight", f"{res['copo']['straight']:.1f}"]
    assert lines[3].split()[:3] == ["mfpo", "straight", "nan"] and "ERROR" in lines[3]


def test_methods_perf_reports_both_precisions_and_their_ratios():
    """The whole methods report on tiny settings: the bf16 capability, COIN's update per width preset in fp32
    and bf16 with bf16/fp32 ratios that follow from the two, the TD3-family update per precision, training
    rates per precision (COIN's rows named by width preset) and the PPO family's; printed lines name each
    precision."""
    lines: list[str] = []
    res = methods_perf(print_fn=lines.append, train_steps=12, ppo_steps=20, scenarios=["straight"], rounds=2,
                       coin_repeats=1, batch_size=16, n_agents=4, methods=["coin", "itd3", "ippo"],
                       coin_widths=("narrow",), coin_config=TINY_COIN,
                       train_config={**TINY_COIN, "learning_starts": 8, "warmup_transitions": 8, "batch_size": 8},
                       ppo_config={"batch_size": 10, "hidden": 8})
    assert set(res["bf16_capability"]) >= {"device", "matrix_engine", "found"} and res["precisions"] == ["fp32", "bf16"]
    coin = res["coin_update"]["narrow"]
    assert (coin["fp32"]["precision"], coin["bf16"]["precision"]) == ("fp32", "bf16")
    r = coin["bf16_over_fp32"]["update_ms_mean_over_delay_cycle"]
    assert r == pytest.approx(coin["bf16"]["update_ms_mean_over_delay_cycle"] / coin["fp32"]["update_ms_mean_over_delay_cycle"])
    td3 = res["td3_family_update"]
    assert {p: td3[p]["methods"]["itd3"]["precision"] for p in ("fp32", "bf16")} == {"fp32": "fp32", "bf16": "bf16"}
    assert td3["bf16_over_fp32"]["itd3"] == pytest.approx(td3["bf16"]["methods"]["itd3"]["mean_ms"]
                                                          / td3["fp32"]["methods"]["itd3"]["mean_ms"])
    rates = res["td3_family_training_env_steps_per_s"]
    for p in ("fp32", "bf16"):
        assert set(rates[p]) == {"coin@narrow", "itd3"}
        assert rates[p]["itd3"]["precision"] == p and rates[p]["itd3"]["straight"] > 0
    assert list(res["ppo_family_training_env_steps_per_s"]) == ["ippo"]
    text = "\n".join(lines)
    assert text.startswith("bf16 on cpu: ") and "COIN update at the narrow widths: bf16/fp32 " in text
    assert "TD3-family training env steps/s, bf16 requested" in text and "PPO-family training env steps/s" in text
    assert any(ln.split()[:2] == ["coin@narrow", "bf16"] for ln in lines[-6:] + text.splitlines())


def test_set_threads_sizes_torch_and_numba_in_a_fresh_process():
    """coin_sumo.threads.set_threads(1) at a process's start (as the jobs and the perf harness call it) leaves
    torch AND numba at one thread: when torch was in use before numba was first imported, sizing numba after
    torch reset torch's count to the default (2 here). A fresh interpreter, since that happens only once.
    The old order fails this test (checked by hand: "2 1")."""
    import subprocess
    import sys

    code = ("import torch; torch.get_num_threads(); from coin_sumo.threads import set_threads; set_threads(1); "
            "import numba; print(torch.get_num_threads(), numba.get_num_threads())")  # torch in use, numba not yet
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    assert res.stdout.split() == ["1", "1"]
