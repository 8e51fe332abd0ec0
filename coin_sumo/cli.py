"""`coin-bench`: the command line of the benchmark.

Every subcommand turns bad input into one clear line on stderr and a non-zero exit, never a
traceback (set COIN_BENCH_DEBUG=1 to see the traceback of an unexpected error).
"""
from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path
from typing import Any


def _cmd_networks(args: argparse.Namespace) -> int:
    from coin_sumo.sim import netgen

    out = Path(args.out) if args.out else None
    for path in netgen.build_all(out_root=out, regenerate_sources=args.sources):
        print(f"built {path}")
    return 0


def _cmd_perf(args: argparse.Namespace) -> int:
    from coin_sumo.bench import perf

    parts = set(args.only.split(",")) if args.only else {"env", "methods"}
    unknown = parts - {"env", "methods", "options"}
    if unknown:
        raise ValueError(f"--only takes env, methods and/or options, not {', '.join(sorted(unknown))}")
    if args.steps < 1:
        raise ValueError(f"--steps must be at least 1, got {args.steps}")
    if args.scenarios is not None:
        from coin_sumo.scenarios import get_scenario

        if not [s for s in args.scenarios.split(",") if s.strip()]:
            raise ValueError("--scenarios is empty: give at least one scenario")
        for s in args.scenarios.split(","):
            get_scenario(s.strip())
    result: dict = {}
    scenarios = args.scenarios.split(",") if args.scenarios else None
    if "env" in parts:
        rows = perf.env_perf(**({"scenarios": scenarios} if scenarios else {}), steps=args.steps, seed=args.seed)
        print("Environment throughput (agent-steps per second), beside raw libsumo doing the same moves:")
        print(perf.format_env_rows(rows))
        result["env"] = rows
    if "options" in parts:
        result["options"] = _perf_options(scenarios, args.steps, args.seed)
    if "methods" in parts:
        from coin_sumo.bench import cost

        methods = [m.strip() for m in args.methods.split(",")] if args.methods else None
        result["methods"] = perf.methods_perf(print_fn=print, methods=methods,
                                              **({"scenarios": scenarios} if args.scenarios else {}))
        cal = cost.calibration_from_perf(result["methods"])
        cost.write_calibration(cal, Path(args.calibration))
        print(f"wrote the run-cost calibration ({len(cal['rates'])} rates, {cal['cpu']}) to {args.calibration}")
    if args.json:
        perf.write_json(result, Path(args.json))
        print(f"wrote {args.json}")
    return 0


def _perf_options(scenarios: list[str] | None, steps: int, seed: int) -> dict:
    """The env options' cost per env step beside the option-off env and raw libsumo's mirror: SUMO's SSM device
    and 10 SUMO-driven background vehicles (docs/ssm.md, docs/mixed-traffic.md)."""
    from coin_sumo.bench.perf.mixed import format_mixed_rows, mixed_perf
    from coin_sumo.bench.perf.ssm import format_ssm_rows, ssm_perf

    kw = {"scenarios": tuple(scenarios)} if scenarios else {}
    ssm_rows = ssm_perf(**kw, steps=steps, seed=seed)
    print("SUMO's SSM device (ssm=True), env ms per step off / on, beside raw libsumo's mirror:")
    print(format_ssm_rows(ssm_rows))
    mixed_rows = mixed_perf(**kw, steps=steps, seed=seed)
    print("Mixed traffic (background=10 SUMO-driven vehicles), env ms per step, beside raw libsumo's mirror:")
    print(format_mixed_rows(mixed_rows))
    return {"ssm": ssm_rows, "mixed": mixed_rows}


# ---- coin-bench list ---------------------------------------------------------------------------------------
def _add_list(sub: Any) -> None:
    p = sub.add_parser("list", help="list the registered methods, one line each")
    p.add_argument("--plugin", action="append", default=[], help="also load a method from this .py file")
    p.set_defaults(func=_cmd_list)


def _cmd_list(args: argparse.Namespace) -> int:
    from coin_sumo.methods.registry import list_methods, load_plugin

    for path in getattr(args, "plugin", []) or []:
        load_plugin(path)
    from coin_sumo.methods.registry import get_method

    rows = list_methods()
    width = max((len(n) for n, _ in rows), default=4)
    for name, summary in rows:
        try:
            table1 = getattr(get_method(name), "table_group", "") == "table1"
        except Exception:  # noqa: BLE001 - a broken plugin is listed by its summary, unmarked
            table1 = False
        print(f"{'*' if table1 else ' '} {name:<{width}}  {summary}")
    print("(* marks the methods of the paper's Table 1: what `coin-bench run --all-methods` runs)")
    return 0


# ---- coin-bench train --------------------------------------------------------------------------------------
def _add_train(sub: Any) -> None:
    p = sub.add_parser("train", help="train one method on one scenario and seed, then evaluate it")
    p.add_argument("--method", required=True, help="registered method name (see `coin-bench list`)")
    p.add_argument("--scenario", default=None,
                   help="intersection | roundabout | bottleneck (or straight), or a scenario file (.toml); "
                        "required unless --preset names it")
    p.add_argument("--preset", default=None,
                   help="start from settings measured to learn: the method's config, env overrides, steps and "
                        "scenario of this preset (straight; coin_sumo/methods/presets.py); --set, --env, --steps "
                        "and --scenario override it")
    p.add_argument("--steps", type=int, default=None, help="total env steps (default: the preset's, else 100000)")
    p.add_argument("--seed", type=int, default=0, help="train seed")
    p.add_argument("--out", required=True, help="output folder (resumes if it holds a checkpoint)")
    p.add_argument("--num-agents", type=int, default=None, help="initial agents (default: the scenario's)")
    p.add_argument("--device", default="auto", help="auto | cpu | cuda")
    p.add_argument("--plugin", action="append", default=[], help="load a method from this .py file")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="method config override")
    p.add_argument("--env", action="append", default=[], metavar="KEY=VALUE", help="make_env override")
    p.add_argument("--checkpoint-every", type=int, default=50_000, help="env steps between checkpoints")
    p.add_argument("--test-seeds", default="", help="comma-separated test seeds to evaluate on after training")
    p.add_argument("--no-trajectories", action="store_true", help="do not record test trajectories")
    p.add_argument("--torch-threads", type=int, default=1,
                   help="torch CPU threads (default 1: jobs run as parallel processes; more threads oversubscribe)")
    p.set_defaults(func=_cmd_train)


def _cmd_train(args: argparse.Namespace) -> int:
    """One job (method x scenario x seed): train, checkpoint, then test on ``--test-seeds`` (the env seeds)."""
    import dataclasses
    import json

    from coin_sumo.bench.config import MAX_SEED, check_config_values, check_device, parse_kv, type_ok
    from coin_sumo.bench.run import _int_list
    from coin_sumo.env.env import check_env_args
    from coin_sumo.evaluate import evaluate, write_evaluation
    from coin_sumo.methods.registry import get_method, load_plugin, make_method
    from coin_sumo.names import nearest
    from coin_sumo.scenarios import get_scenario
    from coin_sumo.train import train

    # every argument is checked before anything is built, trained or written
    preset = None
    if args.preset is not None:
        from coin_sumo.methods.presets import get_preset

        preset = get_preset(args.preset, args.method)
    if args.scenario is None:
        if preset is None:
            raise ValueError("--scenario is required (or --preset, whose scenario is used)")
        args.scenario = preset.scenario
    if args.steps is None:
        args.steps = preset.env_steps if preset is not None else 100_000
    if args.steps < 1:
        raise ValueError(f"--steps must be at least 1, got {args.steps} (an untrained checkpoint is no use)")
    if args.checkpoint_every < 1:
        raise ValueError(f"--checkpoint-every must be at least 1, got {args.checkpoint_every}")
    if not 0 <= args.seed <= MAX_SEED:
        raise ValueError(f"--seed {args.seed} is out of range (accepted: 0..{MAX_SEED})")
    get_scenario(args.scenario)
    check_device(args.device)
    from coin_sumo.bench.config import UPPER

    seeds = _int_list(args.test_seeds, "--test-seeds", UPPER["protocol", "test_seeds"]) if args.test_seeds.strip() else []
    env_over = {**(preset.env if preset else {}), **parse_kv(args.env, "--env")}
    check_env_args(args.scenario, args.num_agents, env_over)
    if args.torch_threads and args.torch_threads > 0:
        from coin_sumo.threads import set_threads

        set_threads(args.torch_threads)
    for path in args.plugin:
        load_plugin(path)
    method_set = {**(preset.method_config if preset else {}), **parse_kv(args.set, "--set")}
    config_cls = get_method(args.method).Config
    fields = [f.name for f in dataclasses.fields(config_cls)]
    defaults = config_cls()
    for key, value in method_set.items():  # the key, its type, then every field's range: before anything is built
        if key not in fields:
            raise ValueError(f"--set {key}: {args.method}'s config has no such field{nearest(key, fields)}")
        default = getattr(defaults, key)
        if not type_ok(value, default):
            raise ValueError(f"--set {key}={value!r}: {args.method}'s {key} must be {type(default).__name__}"
                             f" (its default is {default!r})")
    check_config_values(config_cls, method_set, args.method, "--set ")
    method = make_method(args.method, device=args.device, seed=args.seed, **method_set)
    if preset is not None:
        print(f"preset {args.preset}: --scenario {args.scenario} --steps {args.steps} "
              + " ".join([f"--env {k}={v}" for k, v in env_over.items()] + [f"--set {k}={v}" for k, v in method_set.items()]),
              flush=True)

    def show(row: dict[str, Any]) -> None:
        print(f"episode {row['episode']:>4}  steps {row['env_steps']:>8}  return {row['mean_return']:8.2f}  "
              f"success {row['success_rate']:6.2f}%  collision {row['collision_rate']:6.2f}%", flush=True)

    res = train(method, args.scenario, args.steps, args.seed, args.out, num_agents=args.num_agents,
                env_overrides=env_over, checkpoint_every=args.checkpoint_every, progress=show)
    print(json.dumps({k: v for k, v in res.items() if k != "last_stats"}))
    if seeds:
        ev = evaluate(method, args.scenario, seeds, num_agents=args.num_agents, env_overrides=env_over,
                      record_trajectories=not args.no_trajectories)
        write_evaluation(ev, args.out, train_seed=args.seed)
        for r in ev["episodes"]:
            print(json.dumps(r))
    return 0


# ---- coin-bench run ----------------------------------------------------------------------------------------
def _add_run(sub: Any) -> None:
    p = sub.add_parser("run", help="train and test methods x scenarios x seeds into a results store")
    p.add_argument("--all-methods", action="store_true",
                   help="the methods of the paper's Table 1 (table_group \"table1\"), COIN first")
    p.add_argument("--methods", help="comma list of registered method names (ablations and plugins included)")
    p.add_argument("--ablations", action="store_true", help="COIN and its variants")
    p.add_argument("--scenarios",
                   help="comma list of scenarios and scenario files (.toml) (default: intersection,roundabout,bottleneck)")
    p.add_argument("--profile", default="smoke",
                   help="smoke | quick | paper, or a .toml file (default smoke, minutes; quick and paper take hours "
                        "to years of CPU: see --dry-run)")
    p.add_argument("--train-seeds", help="override the profile's train seeds: 0,1,2 or 0-7")
    p.add_argument("--test-seeds", help="override the profile's test seeds")
    p.add_argument("--set", action="append", metavar="SECTION.KEY=VALUE", help="override any profile field")
    p.add_argument("--out", help="results store folder (default results/<profile>)")
    p.add_argument("--workers", type=int, default=2, help="parallel job processes (default 2)")
    p.add_argument("--executor", choices=("local", "ray"), default="local",
                   help="local: --workers processes on this machine (default); ray: jobs as Ray tasks, one core each, "
                        "on a local Ray instance or the cluster at --ray-address")
    p.add_argument("--ray-address", help="address of a running Ray cluster (default: start a local one)")
    p.add_argument("--storage", metavar="URI",
                   help="ray executor: where jobs keep their checkpoints, a path or an fsspec URL (s3://..., "
                        "gs://...) every node can reach; a job retried after a lost node resumes from there "
                        "(see docs/cluster.md)")
    p.add_argument("--device", choices=("auto", "cpu", "cuda"), default="auto",
                   help="where the methods' networks and updates run (the env is always on the CPU); auto = CUDA "
                        "where torch sees a GPU, else the CPU")
    p.add_argument("--plugin", action="append", help="load a method from this .py file")
    p.add_argument("--dry-run", action="store_true", help="print the job plan, its size and estimated cost, run nothing")
    p.add_argument("--calibration", help="training rates for --dry-run's estimate and the run's ETA (default "
                   "results/calibration.json if present, else the built-in one)")
    p.set_defaults(func=_cmd_run)


def _cmd_run(args: argparse.Namespace) -> int:
    """Resolve and plan the run, print the plan; with --dry-run its estimated cost, else execute it."""
    import time

    from coin_sumo.bench.jobs import plan_jobs
    from coin_sumo.bench.run import describe, execute, resolve

    resolved = resolve(args)
    out = Path(args.out) if args.out else Path("results") / f"{resolved['profile']}"
    jobs = plan_jobs(resolved, out.resolve())
    print(describe(resolved, jobs))
    if args.dry_run:
        from coin_sumo.bench.cost import dry_run_cost

        print(dry_run_cost(jobs, resolved["methods"], args.calibration, args.executor, args.workers, args.device))
        return 0
    t0 = time.time()
    manifest = execute(resolved, out, args.executor, args.workers, args.ray_address, storage=args.storage,
                       calibration=args.calibration)
    stopped = manifest.pop("stopped", None)
    failed = {jid: e for jid, e in manifest["jobs"].items() if e["state"] == "failed"}
    done = sum(1 for e in manifest["jobs"].values() if e["state"] == "done")
    print(f"{done}/{len(manifest['jobs'])} jobs done in {time.time() - t0:.0f} s; results in {out}")
    if failed:
        print(f"{len(failed)} jobs failed:", file=sys.stderr)
        for jid, e in failed.items():
            print(f"  {jid}: {e.get('error')}", file=sys.stderr)
    if stopped:
        print(f"coin-bench: {stopped}", file=sys.stderr)
    return 1 if failed or stopped else 0


# ---- coin-bench report -------------------------------------------------------------------------------------
def _add_report(sub: Any) -> None:
    p = sub.add_parser("report", help="tables, paired t-tests and figures of a results store",
                       description="Write STORE/report/: table1.tex, ablation/appendix tables, stats.csv/.tex, "
                                   "summary.csv, figures (PNG+PDF) and index.html.")
    p.add_argument("store", help="results store folder written by coin-bench run (results/<name>)")
    p.add_argument("--out", help="report folder (default STORE/report)")
    p.add_argument("--reference", metavar="FILE",
                   help="CSV of published numbers (method, scenario, metric, mean, std), "
                        "e.g. data/coin_paper_table1.csv; "
                        "typeset beside the run's rows, marked, excluded from the statistics")
    p.add_argument("--reference-label", default="paper", help="how reference rows are labelled (default: paper)")
    p.add_argument("--method", default="coin", help="the method tested against the baselines (default coin)")
    p.add_argument("--against", default="copo,traco",
                   help="comma list of baselines, or 'all' for every other method "
                        "(default copo,traco: the paper's 18 tests)")
    p.add_argument("--alpha", type=float, default=0.01, help="family-wise significance level (default 0.01)")
    p.add_argument("--seed", type=int, default=0, help="seed of the bootstrap, the t-SNE and k-means (default 0)")
    p.add_argument("--bootstrap-resamples", type=int, default=10_000, help="bootstrap resamples (default 10000)")
    p.add_argument("--tsne-pairs", type=int, default=1500, help="latent pairs per scenario in the t-SNE (default 1500)")
    p.add_argument("--no-figures", action="store_true", help="tables and statistics only")
    p.set_defaults(func=_cmd_report)


def _cmd_report(args: argparse.Namespace) -> int:
    import warnings

    from coin_sumo.report.build import build_report
    from coin_sumo.report.data import ReportError

    problem = _check_report_args(args)
    if problem:
        print(f"coin-bench report: error: {problem}", file=sys.stderr)
        return 2
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # numeric warnings of degenerate data; what matters is reported
            rep = build_report(args.store, args.out, args.reference, args.reference_label, args.method, args.against,
                               args.alpha, args.seed, args.bootstrap_resamples, not args.no_figures, args.tsne_pairs,
                               say=lambda s: print(s, file=sys.stderr),
                               stage=lambda s: print(s, file=sys.stderr, flush=True))
    except ReportError as exc:
        print(f"coin-bench report: error: {exc}", file=sys.stderr)
        return 2
    print(f"wrote {rep.out}/index.html ({len(rep.files)} files)")
    return 0


def _check_report_args(args: argparse.Namespace) -> str:
    """The first bad argument as one line ('' when all are fine), before the store is read.

    A --method / --against name that no registered method has is a typo and refused with the closest
    name; a registered method that is not in this run only gets a warning in the report.
    """
    import json
    import math

    from coin_sumo.names import nearest
    from coin_sumo.report.data import known_method_names

    if not (math.isfinite(args.alpha) and 0 < args.alpha < 1):
        return f"--alpha must be in (0, 1), not {args.alpha}"
    if args.bootstrap_resamples < 1:
        return f"--bootstrap-resamples must be at least 1, got {args.bootstrap_resamples}"
    if args.tsne_pairs < 2:
        return f"--tsne-pairs must be at least 2, got {args.tsne_pairs}"
    if args.seed < 0:
        return f"--seed must be 0 or more, got {args.seed}"
    known = set(known_method_names())
    plugins = set()
    try:  # the run's own methods (plugins included) count as known
        plugins = set(json.loads((Path(args.store) / "run.json").read_text()).get("methods", []))
    except (OSError, ValueError, AttributeError):
        pass
    names = [("--method", args.method)]
    if args.against.strip() != "all":
        names += [("--against", m.strip()) for m in args.against.split(",")]
        if not any(m.strip() for m in args.against.split(",")):
            return "--against is empty: give baselines (a,b) or all"
    for flag, name in names:
        if name and name not in known | plugins:
            return f"{flag} {name!r} is not a registered method" + nearest(name, known | plugins)
    return ""


# ---- coin-bench replay -------------------------------------------------------------------------------------
def _add_replay(sub: Any) -> None:
    """`coin-bench replay <job folder> [--test-seed K] [--out DIR]`."""
    p = sub.add_parser("replay", help="write SUMO's FCD of a recorded test episode and a .sumocfg for sumo-gui")
    p.add_argument("job", help="a job folder of `coin-bench run` (results/<name>/jobs/<method>__<scenario>__seed<k>)")
    p.add_argument("--test-seed", type=int, default=None, help="which test episode (default: the job's first test seed)")
    p.add_argument("--out", default=None, help="output folder (default: <job>/replay/test_seed_<K>)")
    p.set_defaults(func=_cmd_replay)


def _cmd_replay(args: argparse.Namespace) -> int:
    from coin_sumo.fcd import replay_job

    res = replay_job(args.job, args.test_seed, args.out)
    if res["approximate"]:
        print(f"wrote {res['fcd']} ({res['steps']} steps, approximate: the job has no checkpoint, so the FCD is "
              "rebuilt from trajectories.json's centre positions, headings from the motion, no wrecks)")
    else:
        print(f"wrote {res['fcd']} (SUMO's FCD of the episode, {res['steps']} steps)")
    print(f"wrote {res['sumocfg']}: sumo-gui -c {os.path.relpath(res['sumocfg'])}")
    if res["matches_recorded"] is False:
        print("warning: the re-run differs from the recorded episode in test_episodes.csv "
              "(another library version or device?)")
    elif res["matches_recorded"]:
        print("the re-run gave the recorded episode (length and outcome counts as in test_episodes.csv)")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="coin-bench", description="The COIN multi-agent driving benchmark on SUMO.")
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("networks", help="rebuild the scenario networks with netconvert")
    nsub = p.add_subparsers(dest="networks_command", required=True)
    b = nsub.add_parser("build", help="run netconvert on networks/<scenario>/*.xml")
    b.add_argument("--sources", action="store_true", help="first regenerate the plain-XML sources from the geometry")
    b.add_argument("--out", help="write the built nets under this folder instead of networks/")
    b.set_defaults(func=_cmd_networks)

    p = sub.add_parser("perf", help="measure env throughput (vs raw libsumo) and method update costs")
    p.add_argument("--only", help="comma list of: env, methods, options (the env options' cost: SSM, mixed "
                   "traffic); default env,methods")
    p.add_argument("--scenarios", help="comma list of scenarios and scenario files (.toml) (default the three benchmark scenarios)")
    p.add_argument("--steps", type=int, default=2000, help="env steps per measurement")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", help="also write the figures to this JSON file")
    p.add_argument("--methods", help="comma list of methods for --only methods (default every TD3-family method "
                   "and the PPO family)")
    p.add_argument("--calibration", default="results/calibration.json",
                   help="where --only methods writes the training rates `coin-bench run --dry-run` estimates from")
    p.set_defaults(func=_cmd_perf)

    _add_list(sub)
    _add_train(sub)
    _add_run(sub)
    _add_report(sub)
    _add_replay(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except KeyboardInterrupt:
        print("coin-bench: interrupted", file=sys.stderr)
        return 130
    except Exception as exc:  # one clear line, never a traceback
        if os.environ.get("COIN_BENCH_DEBUG"):
            raise
        msg = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        print(f"coin-bench: error: {msg}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
