"""``coin-bench report``: tables, statistics and figures from a results store (the README section "The report")."""
from __future__ import annotations

import argparse
import sys
from typing import Any


def add_cli(subparsers: Any) -> None:
    """Add ``coin-bench report STORE``."""
    p = subparsers.add_parser("report", help="tables, paired t-tests and figures of a results store",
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
    p.set_defaults(func=cli_report)


def cli_report(args: argparse.Namespace) -> int:
    import warnings

    from coin_sumo.report.build import build_report
    from coin_sumo.report.data import ReportError

    problem = _check_args(args)
    if problem:
        print(f"coin-bench report: error: {problem}", file=sys.stderr)
        return 2
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # numeric warnings of degenerate data; what matters is reported
            rep = build_report(args.store, args.out, args.reference, args.reference_label, args.method, args.against,
                               args.alpha, args.seed, args.bootstrap_resamples, not args.no_figures, args.tsne_pairs,
                               say=lambda s: print(s, file=sys.stderr))
    except ReportError as exc:
        print(f"coin-bench report: error: {exc}", file=sys.stderr)
        return 2
    print(f"wrote {rep.out}/index.html ({len(rep.files)} files)")
    return 0


def _check_args(args: argparse.Namespace) -> str:
    """The first bad argument as one line ('' when all are fine), before the store is read.

    A --method / --against name that no registered method has is a typo and refused with the closest
    name; a registered method that is not in this run only gets a warning in the report.
    """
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
        import json
        from pathlib import Path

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


__all__ = ["add_cli", "cli_report"]
