"""`coin-bench`: the command line of the benchmark.

Every subcommand turns bad input into one clear line on stderr and a non-zero exit, never a
traceback (set COIN_BENCH_DEBUG=1 to see the traceback of an unexpected error).
"""
from __future__ import annotations

import argparse
import importlib
import os
import sys
from pathlib import Path


def _cmd_networks(args: argparse.Namespace) -> int:
    from coin_sumo.sim import netgen

    out = Path(args.out) if args.out else None
    for path in netgen.build_all(out_root=out, regenerate_sources=args.sources):
        print(f"built {path}")
    return 0


def _cmd_perf(args: argparse.Namespace) -> int:
    from coin_sumo.bench import perf

    parts = set(args.only.split(",")) if args.only else {"env", "methods"}
    unknown = parts - {"env", "methods"}
    if unknown:
        raise ValueError(f"--only takes env and/or methods, not {', '.join(sorted(unknown))}")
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
    p.add_argument("--only", help="comma list of: env, methods (default both)")
    p.add_argument("--scenarios", help="comma list of scenarios (default the three benchmark scenarios)")
    p.add_argument("--steps", type=int, default=2000, help="env steps per measurement")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", help="also write the figures to this JSON file")
    p.add_argument("--methods", help="comma list of methods for --only methods (default every TD3-family method "
                   "and the PPO family)")
    p.add_argument("--calibration", default="results/calibration.json",
                   help="where --only methods writes the training rates `coin-bench run --dry-run` estimates from")
    p.set_defaults(func=_cmd_perf)

    # subcommands contributed by other modules (each has add_cli(subparsers))
    for module in ("coin_sumo.methods.registry", "coin_sumo.train", "coin_sumo.bench.run", "coin_sumo.report",
                   "coin_sumo.fcd"):
        try:
            mod = importlib.import_module(module)
        except ModuleNotFoundError as exc:
            if exc.name and module.startswith(exc.name):
                continue  # not built yet
            raise
        if hasattr(mod, "add_cli"):
            mod.add_cli(sub)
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
