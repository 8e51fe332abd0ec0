"""Plant each known-plausible bug in the source, run the tests that guard against it, restore the source.

Not a test module (pytest does not collect it): a maintainer's check that the suite still catches each
bug of docs/testing.md's table. Each plant is one exact text replacement in one file; the file is put
back byte for byte afterwards, even when interrupted. Run from anywhere:

    python tests/plant_bugs.py            # every plant
    python tests/plant_bugs.py NAME ...   # some of them (names as in the table)

A plant is "caught" when its tests fail; the script exits 1 if any plant passed every test. Each run
of a plant in the env's kernels recompiles them (numba), so allow a minute or two per plant.
"""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path
from typing import NamedTuple

ROOT = Path(__file__).resolve().parents[1]


class Plant(NamedTuple):
    """One planted bug: replace ``old`` (exactly once in ``file``) by ``new``; the tests that must then fail."""

    name: str
    file: str
    old: str
    new: str
    tests: tuple[str, ...]


OUT = "tests/test_outcomes.py"
PLANTS = (
    Plant("timeout-wins-over-success", "coin_sumo/env/env.py", "        code[succ] = SUCCESS\n",
          "        code[succ] = SUCCESS\n        code[self.steps[idx] >= cfg.max_agent_steps] = TIMEOUT\n",
          (OUT, "-k", "last_allowed_step")),
    Plant("collision-wins-over-success", "coin_sumo/env/env.py", "        code[hit] = COLLISION\n        code[succ] = SUCCESS\n",
          "        code[succ] = SUCCESS\n        code[hit] = COLLISION\n", (OUT, "-k", "success_line")),
    Plant("success-while-off-road", "coin_sumo/env/kernels.py", " and not off[row]", "", (OUT, "-k", "success_line")),
    Plant("off-road-wins-over-collision", "coin_sumo/env/env.py",
          "        code[off] = OFF_ROAD\n        code[hit] = COLLISION\n",
          "        code[hit] = COLLISION\n        code[off] = OFF_ROAD\n", (OUT, "-k", "collision_off_the_road")),
    Plant("sat-first-box-axes-only", "coin_sumo/env/kernels.py", "axes = ((ci, si), (-si, ci), (cj, sj), (-sj, cj))",
          "axes = ((ci, si), (-si, ci))", (OUT, "-k", "rotated_cars")),
    Plant("sat-second-box-axes-only", "coin_sumo/env/kernels.py", "axes = ((ci, si), (-si, ci), (cj, sj), (-sj, cj))",
          "axes = ((cj, sj), (-sj, cj))", (OUT, "-k", "rotated_cars")),
    Plant("lidar-beams-counter-clockwise", "coin_sumo/env/kernels.py", "beam_s = np.sin(-np.arange(n_beams) * dth)",
          "beam_s = np.sin(np.arange(n_beams) * dth)", (OUT, "-k", "lidar or beam")),
    Plant("lidar-beams-stored-mirrored", "coin_sumo/env/kernels.py",
          "                    if v < out[row, k]:\n                        out[row, k] = v",
          "                    kk = (n_beams - k) % n_beams\n                    if v < out[row, kk]:\n"
          "                        out[row, kk] = v", (OUT, "-k", "lidar or beam")),
    Plant("itd3-actor-minimises-q", "baselines/itd3.py", "        loss = -self.critic.q1_only(",
          "        loss = self.critic.q1_only(", ("tests/test_learning.py", "-k", "itd3")),
    Plant("graph-radius-on-normalised-positions", "coin_sumo/coin/coin.py", "radius_adjacency(node_raw[..., :2]",
          "radius_adjacency(node_s[..., :2]", ("tests/test_coin_equations.py", "-k", "sparse_graph_links")),
    Plant("cvae-reconstructs-the-global-reward", "coin_sumo/coin/coin.py", "batch.rewards[:, None]], dim=-1)",
          "batch.global_rewards[:, None]], dim=-1)", ("tests/test_coin_equations.py", "-k", "own_reward")),
    Plant("copo-old-term-at-the-updated-policy", "baselines/copo.py",
          "old_policy.log_prob(batch.pol_in[idx], batch.actions[idx]).mean(), old_params)",
          "self.policy.log_prob(batch.pol_in[idx], batch.actions[idx]).mean(), params)",
          ("tests/test_copo.py", "-k", "theta_old")),
    Plant("bonferroni-over-every-row", "coin_sumo/stats.py", '"bonferroni_alpha": alpha / m if m else',
          '"bonferroni_alpha": alpha / len(tests) if m else', ("tests/test_stats.py", "-k", "bonferroni_alpha")),
    Plant("cohen-dz-population-std", "coin_sumo/stats.py", "sd = float(d.std(ddof=1))", "sd = float(d.std())",
          ("tests/test_stats.py", "-k", "cohen_dz")),
    Plant("resume-without-the-global-rngs", "coin_sumo/train.py", '        _set_rng_state(ckpt["rng"])\n', "",
          ("tests/test_train_loop.py", "-k", "global_random_streams")),
    Plant("scenario-paths-not-rewritten", "coin_sumo/bench/remote.py",
          "files[src.name] = _rewrite_paths(text, names, str(src)).encode()", "files[src.name] = text.encode()",
          ("tests/test_remote.py", "-k", "travel")),
    Plant("storage-without-the-log", "coin_sumo/bench/remote.py", "RESUME_FILES = (LOG_NAME, CHECKPOINT_NAME)",
          "RESUME_FILES = (CHECKPOINT_NAME,)", ("tests/test_remote.py", "-k", "round_trip")),
    Plant("job-files-outside-their-folder", "coin_sumo/bench/store.py", "if out not in path.parents:", "if False:",
          ("tests/test_remote.py", "-k", "sends_back")),
    Plant("storage-folder-ignores-the-config", "coin_sumo/bench/remote.py",
          "json.dumps(resolved, sort_keys=True, default=str)", "json.dumps({}, sort_keys=True, default=str)",
          ("tests/test_remote.py", "-k", "own")),
    Plant("footprint-replay-at-the-probe-capacity", "coin_sumo/bench/cost.py", '"replay": int(per_row * capacity)',
          '"replay": int(per_row * over.get("buffer_size", 0))', ("tests/test_dry_run.py", "-k", "weighs")),
    Plant("driver-skips-a-returned-file", "coin_sumo/bench/store.py",
          "            path = (out / name).resolve()\n",
          "            if name == \"sweep.csv\":\n                continue\n"
          "            path = (out / name).resolve()\n",
          ("tests/test_run.py", "-k", "ray_executor_matches_local")),
    Plant("retried-task-does-not-resume", "coin_sumo/bench/remote.py",
          "            if storage:\n                fetch_checkpoint(storage, out)",
          "            if False:\n                fetch_checkpoint(storage, out)", ("tests/test_cluster.py",)),
    Plant("ego-readout-source-gradient-with-a-dst", "coin_sumo/coin/networks.py",
          "g_h1[:, 0] += d_src[:, None] * w_att[0]", "g_h1[:, 0] += d_src[:, None] * w_att[1]",
          ("tests/test_coin_networks.py", "-k", "autograds_of_the_plain_readout")),
    Plant("conflicting-settings-not-checked-when-planned", "coin_sumo/bench/config.py",
          "    if callable(validate):\n", "    if False:\n",
          ("tests/test_limits.py", "-k", "conflict")),
    Plant("stop-leaves-a-killed-worker-unreaped", "coin_sumo/bench/executors.py",
          "                proc.join()  # reaped here", "                pass  # reaped here",
          ("tests/test_limits.py", "-k", "stop_kills")),
    Plant("cpu-axis-at-the-first-rise", "examples/coin_vs_itd3.py", "        i = rises[-1]\n", "        i = rises[0]\n",
          ("tests/test_examples.py", "-k", "cpu_hours")),
    Plant("cpu-sampler-reads-the-first-log-row", "examples/cpu_sampler.py",
          'return int(rows[-1]["env_steps"]) if rows else 0', 'return int(rows[0]["env_steps"]) if rows else 0',
          ("tests/test_examples.py", "-k", "sampler")),
    Plant("eta-without-the-overhead", "coin_sumo/bench/progress.py",
          "    overhead = sum(total - train for _, total, train in rows) / len(rows) if rows else 0.0",
          "    overhead = 0.0", ("tests/test_progress.py", "-k", "overhead or heartbeat")),
    Plant("status-line-not-fitted", "coin_sumo/bench/progress.py",
          "    for c in candidates:\n        if len(c) <= width:\n            return c",
          "    return candidates[0]", ("tests/test_progress.py", "-k", "narrow or shorter_lines")),
    Plant("status-line-to-the-last-column", "coin_sumo/bench/progress.py",
          "        width = terminal_width(self.stream) - 1  # the last", "        width = terminal_width(self.stream)  # the last",
          ("tests/test_progress.py", "-k", "narrow")),
    Plant("heartbeat-every-tick", "coin_sumo/bench/progress.py",
          "        elif force or now - self.last_line >= HEARTBEAT_S:", "        elif True:",
          ("tests/test_progress.py", "-k", "heartbeat")),
    Plant("numba-compiles-not-watched", "coin_sumo/bench/progress.py",
          '        event.register("numba:compile", listener)\n', "",
          ("tests/test_progress.py", "-k", "numba_compile")),
)


def run_plant(p: Plant) -> bool:
    """Plant, run its tests, restore; True when the tests failed (the bug was caught)."""
    path = ROOT / p.file
    original = path.read_bytes()
    text = original.decode()
    if text.count(p.old) != 1:
        raise SystemExit(f"plant {p.name}: the text to replace occurs {text.count(p.old)} times in {p.file}, not once")
    try:
        path.write_text(text.replace(p.old, p.new))
        env = {**os.environ, "PYTHONPATH": f"{ROOT}{os.pathsep}{os.environ.get('PYTHONPATH', '')}"}
        res = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-o", "addopts=",
                              *p.tests], cwd=ROOT, env=env, capture_output=True, text=True)
    finally:
        path.write_bytes(original)
    if res.returncode not in (0, 1):  # 2-5: interrupted, a usage error, nothing collected: not an answer
        raise SystemExit(f"plant {p.name}: pytest exited {res.returncode}\n{res.stdout[-2000:]}{res.stderr[-2000:]}")
    return res.returncode == 1


def main(argv: list[str]) -> int:
    chosen = [p for p in PLANTS if not argv or p.name in argv]
    unknown = set(argv) - {p.name for p in PLANTS}
    if unknown:
        print(f"unknown plant(s) {sorted(unknown)}; known: {[p.name for p in PLANTS]}", file=sys.stderr)
        return 2
    survived = []
    for p in chosen:
        caught = run_plant(p)
        print(f"{'caught  ' if caught else 'SURVIVED'} {p.name}  ({' '.join(p.tests)})", flush=True)
        if not caught:
            survived.append(p.name)
    return 1 if survived else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
