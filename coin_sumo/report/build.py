"""``coin-bench report``: everything the report writes, from a results store (and optionally a reference CSV).

Order: read the store (unfinished jobs listed, the report goes on with the finished ones), summary.csv,
stats.csv/.tex, table1.tex, ablation/appendix tables, figures, index.html. Reference rows are typeset
beside the run's rows and never enter the statistics.
"""
from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import pandas as pd

from coin_sumo import stats
from coin_sumo.report import figures as figs
from coin_sumo.report.data import METRIC_KEYS, SSM_KEYS, ReportError, StoreData, load_store, read_reference
from coin_sumo.report.tables import (RUN, Block, Row, fmt_num, frame_to_latex, html_table, latex_document,
                                     latex_table, rules_caption, tex_escape)

#: the paper's ablation table (Table 2) and its appendix comparisons (A.1-A.3): (file, title, where COIN's
#: own row goes). A table's other rows are the methods whose ``table_group`` is its file name (methods.json).
COMPARISONS: tuple[tuple[str, str, str], ...] = (
    ("ablation", "COIN's ablation study", "last"),
    ("appendix_local", "COIN's local interaction module: CVAE vs attention", "first"),
    ("appendix_graph", "COIN's graph: fully connected vs 40 m radius", "first"),
    ("appendix_encoder", "COIN's graph encoder: GAT, GCN, GraphSAGE", "first"),
)
COMPARED_WITH = "coin"  #: the method every comparison table compares its variants with


@dataclass
class Report:
    out: Path
    files: list[Path] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    figures: list[figs.FigureFile] = field(default_factory=list)
    tables: dict[str, str] = field(default_factory=dict)  #: name -> HTML of the table
    schedule_note: str = ""  #: Table 1's TD3-family update schedule in words (data.schedule_label)
    stats: pd.DataFrame | None = None
    summary: pd.DataFrame | None = None


def parse_against(value: str, methods: Sequence[str], reference: str) -> list[str]:
    """``--against``: "all" = every other method of the run, else a comma list."""
    if value.strip() == "all":
        return [m for m in methods if m != reference]
    return [m.strip() for m in value.split(",") if m.strip()]


def scenario_title(data: StoreData, scenario: str) -> str:
    n = data.initial_agents(scenario)
    return f"{scenario.capitalize()} environment" + (f" with {n} initialized agents" if n else "")


def comparison_members(data: StoreData, name: str, where: str) -> list[str]:
    """The rows of comparison table ``name``: its group's methods in rank order, COIN first or last."""
    variants = data.table.in_group(name)
    return [*variants, COMPARED_WITH] if where == "last" else [COMPARED_WITH, *variants]


def build_report(store: str | Path, out: str | Path | None = None, reference_csv: str | Path | None = None,
                 reference_label: str = "paper", method: str = "coin", against: str = "copo,traco",
                 alpha: float = stats.DEFAULT_ALPHA, seed: int = 0, n_resamples: int = 10_000,
                 with_figures: bool = True, tsne_pairs: int = 1500,
                 say: Callable[[str], None] = print, stage: Callable[[str], None] | None = None) -> Report:
    """Write the report of ``store`` into ``out`` (default STORE/report); warnings go to ``say``, and a line
    per stage done (what it read or wrote, and its seconds) to ``stage`` when given.

    Raises ReportError (one line) for input it cannot use: not a store, a bad reference CSV, an
    unwritable output folder. Outputs of an earlier report that this one does not rewrite are removed,
    so the folder never mixes two reports. One function per output, in this order: summary.csv,
    stats.csv/.tex, table1.tex and the comparison tables, figures, index.html.
    """
    clock = Stages(stage)
    data = load_store(store)
    rep = Report(prepare_out(Path(out) if out else data.root / "report"))
    ref = None  # read before the first stage line, so that a bad reference file is the only line printed
    if reference_csv is not None:  # plugins of the run and methods known at run time count too
        ref = read_reference(reference_csv, known_methods=set(data.methods) | set(data.table.info))
        other = sorted(set(ref["scenario"]) - set(data.scenarios))
        if other:
            rep.warnings.append(f"reference rows for {', '.join(other)} not typeset: scenario(s) not in this run")
    finished = len(data.done())
    clock(f"read the store {data.root}: {len(data.jobs)} jobs, {finished} finished"
          + (f", {len(data.jobs) - finished} not (left out)" if finished < len(data.jobs) else "")
          + f"; {len(data.episodes)} test episodes")
    note_missing_jobs(rep, data)
    typeset = write_summary(rep, data, ref, reference_label, n_resamples, seed)
    clock(f"summary: {len(rep.summary)} rows (means, IQM and {n_resamples:,} bootstrap resamples) -> summary.csv")
    baselines = write_stats(rep, data, method, against, alpha)
    made = int(rep.stats["p"].notna().sum()) if rep.stats is not None and "p" in rep.stats else 0
    clock(f"statistics: {len(rep.stats)} paired t-tests of {method} against {', '.join(baselines) or 'no baseline'}, "
          f"{made} with a p-value -> stats.csv, stats.tex")
    main_methods = write_tables(rep, data, typeset, ref, reference_label, reference_csv)
    write_ssm_table(rep, data, typeset, main_methods)
    clock("LaTeX tables: " + ", ".join(f.name for f in rep.files if f.suffix == ".tex" and f.name != "stats.tex"))
    if with_figures and not data.episodes.empty:
        write_figures(rep, data, main_methods, method, seed, tsne_pairs)
        clock(f"figures: {len(rep.figures)} (PNG and PDF) -> {rep.out / 'figures'}")
    from coin_sumo.report.html import write_index

    rep.files.append(write_index(rep, data, method, baselines, alpha, ref is not None, reference_label))
    clock(f"page: {rep.out / 'index.html'}")
    for w in rep.warnings:
        say(f"warning: {w}")
    return rep


class Stages:
    """The report's account of itself: each call says one stage done, with the seconds since the last one."""

    def __init__(self, say: Callable[[str], None] | None):
        self.say = say
        self.t = time.perf_counter()

    def __call__(self, text: str) -> None:
        now = time.perf_counter()
        if self.say is not None:
            self.say(f"report: {text} ({now - self.t:.1f} s)")
        self.t = now


def prepare_out(out: Path) -> Path:
    """Create the report folder and remove what an earlier report wrote that this one may not rewrite."""
    try:
        out.mkdir(parents=True, exist_ok=True)
        stale = [out / f"{name}.tex" for name, _, _ in COMPARISONS] + [out / "latent_clusters.csv", out / "ssm_table.tex"]
        stale += list((out / "figures").glob("*.png")) + list((out / "figures").glob("*.pdf"))
        for path in stale:
            path.unlink(missing_ok=True)
    except OSError as exc:
        raise ReportError(f"cannot write the report to {out}: {exc.strerror or exc}") from None
    return out


def note_missing_jobs(rep: Report, data: StoreData) -> None:
    """A warning per unfinished job (its rows are marked *), then the store's own warnings."""
    for j in data.unfinished():
        rep.warnings.append(f"job {j.id} is {j.state}" + (f": {j.error}" if j.error else "") +
                            " (left out; its rows are marked *)")
    rep.warnings += data.warnings
    if data.episodes.empty:
        rep.warnings.append("no finished jobs: tables and figures are empty")


def write_summary(rep: Report, data: StoreData, ref: pd.DataFrame | None, reference_label: str,
                  n_resamples: int, seed: int) -> pd.DataFrame:
    """summary.csv (the run's rows only); returns the rows to typeset: the run's and the reference's."""
    metrics = [m for m in METRIC_KEYS if data.episodes.empty or m in data.episodes.columns]
    metrics += [m for m in SSM_KEYS if m in data.episodes.columns]  # runs with test_env.ssm = true only
    summary = (stats.summarise(data.episodes, metrics, n_resamples=n_resamples, seed=seed)
               if not data.episodes.empty else pd.DataFrame(columns=["method", "scenario", "metric", "mean", "std"]))
    summary.insert(0, "source", RUN)
    rep.summary = summary
    _write(rep, "summary.csv", summary.to_csv(index=False, float_format="%.6g"))
    typeset = summary[["source", "method", "scenario", "metric", "mean", "std"]]
    if ref is not None:
        typeset = pd.concat([typeset, ref.assign(source=reference_label)[typeset.columns]], ignore_index=True)
    return typeset


def write_stats(rep: Report, data: StoreData, method: str, against: str, alpha: float) -> list[str]:
    """stats.csv and stats.tex: the paired tests of ``method`` against each baseline; returns the baselines."""
    baselines = parse_against(against, data.methods, method)
    for b in baselines:
        if b not in data.methods:
            rep.warnings.append(f"--against {b}: not a method of this run (its tests are listed as not made)")
    if method not in data.methods:
        rep.warnings.append(f"--method {method}: not a method of this run; no tests made")
    tests = stats.paired_tests(data.episodes if not data.episodes.empty else _empty_episodes(), method, baselines,
                               data.scenarios, stats.TEST_METRICS, alpha)
    rep.stats = tests
    _write(rep, "stats.csv", tests.to_csv(index=False, float_format="%.6g"))
    _write(rep, "stats.tex", latex_document(stats_latex(tests, method, alpha, data.display_name), "stats.tex"))
    rep.tables["stats"] = stats_html(tests, method, alpha)
    return baselines


def table_blocks(data: StoreData, methods: Sequence[str], ref: pd.DataFrame | None, reference_label: str,
                 ref_methods: Sequence[str]) -> list[Block]:
    """One block per scenario: the run's rows of ``methods`` (* = unfinished jobs), then the reference's."""
    incomplete = data.incomplete_cells()
    blocks = []
    for s in data.scenarios:
        rows = [Row(m, label=data.display_name(m), flag="*" if (m, s) in incomplete else "")
                for m in methods if m in data.methods]
        if ref is not None:
            have = ref[ref["scenario"] == s]["method"].unique()
            rows += [Row(m, reference_label, label=data.display_name(m)) for m in data.table.order(list(have))
                     if m in ref_methods]
        if rows:
            blocks.append(Block(s, scenario_title(data, s), rows))
    return blocks


def write_tables(rep: Report, data: StoreData, typeset: pd.DataFrame, ref: pd.DataFrame | None,
                 reference_label: str, reference_csv: str | Path | None) -> list[str]:
    """table1.tex and each comparison table the run has rows for; returns Table 1's methods."""
    notes = table_notes(data, data.incomplete_cells(), ref is not None, reference_label, reference_csv)
    comparisons = [(name, title, comparison_members(data, name, where)) for name, title, where in COMPARISONS]
    compared = {m for _, _, ms in comparisons for m in ms} - {COMPARED_WITH}
    main_methods = [m for m in data.methods if m not in compared] or data.methods
    b1 = table_blocks(data, main_methods, ref, reference_label,
                      [m for m in _known_methods() + list(data.methods) if m not in compared])
    mixed = f"; {tex_escape(data.mixed_label)}, not the paper's protocol" if data.mixed_label else ""
    label = data.schedule_label(main_methods)
    schedule = f" {tex_escape(label)}." if label else ""
    rep.schedule_note = label
    caption = ("Comparative results of the methods in each traffic environment (coin-bench run "
               f"{tex_escape(data.root.name)}{mixed}).{schedule} " + rules_caption("Reference rows are ranked among themselves."
                                                                  if ref is not None else ""))
    _write(rep, "table1.tex", latex_document(latex_table(typeset, b1, caption, "tab:coin-bench-table1",
                                                         notes=notes), "table1.tex"))
    rep.tables["table1"] = html_table(typeset, b1)
    for name, title, members in comparisons:
        present = [m for m in members if m in data.methods]
        if len(present) < 2 or not any(m != COMPARED_WITH for m in present):
            continue
        bl = table_blocks(data, present, ref, reference_label, members)
        label = data.schedule_label(present)
        _write(rep, f"{name}.tex", latex_document(latex_table(typeset, bl, f"{title}. " + (f"{tex_escape(label)}. "
                                                              if label else "") + rules_caption(),
                                                              f"tab:coin-bench-{name}", notes=notes), f"{name}.tex"))
        rep.tables[name] = html_table(typeset, bl)
    return main_methods


def ssm_caption(run_name: str) -> str:
    """The surrogate safety table's caption: what each measure is, where it comes from, the ranking rules."""
    return ("Surrogate safety measures of the test episodes (coin-bench run " + tex_escape(run_name) + "), from "
            "SUMO's SSM device on every agent: per episode the least time-to-collision (TTC, s), the conflicts "
            "with TTC under 3 s (each agent's own, so a conflict of two agents counts twice), the greatest "
            "deceleration rate to avoid a crash (DRAC, m/s$^2$) and the least post-encroachment time (PET, s); "
            "an episode without such a value is left out of that column's mean. Mean (standard deviation) over "
            "all test episodes of each method; best in bold, second best underlined, by each measure's direction "
            "(TTC and PET up, conflicts and DRAC down), comparing the values as shown (ties share the mark; a "
            "column where all values are equal is not marked), as in Table 1.")


def write_ssm_table(rep: Report, data: StoreData, typeset: pd.DataFrame, main_methods: list[str]) -> None:
    """ssm_table.tex (and its HTML) beside Table 1, when the store's test episodes carry SUMO's SSM measures."""
    metrics = [m for m in SSM_KEYS if m in data.episodes.columns]
    if not metrics:
        return
    blocks = table_blocks(data, main_methods, None, "", [])
    _write(rep, "ssm_table.tex", latex_document(latex_table(typeset, blocks, ssm_caption(data.root.name),
                                                            "tab:coin-bench-ssm", metrics=metrics), "ssm_table.tex"))
    rep.tables["ssm"] = html_table(typeset, blocks, metrics=metrics)


def write_figures(rep: Report, data: StoreData, main_methods: list[str], method: str, seed: int,
                  tsne_pairs: int) -> None:
    """Every figure; one that fails costs that figure only (a warning), never the rest of the report."""
    fig_dir = rep.out / "figures"

    def figure(what: str, fn: Callable, *fargs):
        try:
            return fn(*fargs)
        except (OSError, ValueError, KeyError, IndexError, TypeError, RuntimeError) as exc:
            msg = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
            rep.warnings.append(f"no {what}: {type(exc).__name__}" + (f": {msg}" if msg else ""))
            return None

    summary = rep.summary if rep.summary is not None else pd.DataFrame(columns=["source"])
    made = [figure("training curves", figs.training_curves, data, fig_dir),
            figure("radar chart", figs.radar, summary[summary["source"] == RUN], data.scenarios, main_methods,
                   fig_dir, data.methods, data.display_name),
            figure("generalisation figure", figs.generalisation, data, fig_dir)]
    for s in data.scenarios:
        made.append(figure(f"trajectory plot for {s}", figs.trajectories, data, s, fig_dir))
    made.append(write_tsne(rep, data, fig_dir, method if method in data.methods else COMPARED_WITH, seed,
                           tsne_pairs))
    for f in made:
        if f is not None:
            rep.figures.append(f)
            rep.files += [f.png, f.pdf]
    if not rep.figures:
        rep.warnings.append("no figures: nothing to draw")


def write_tsne(rep: Report, data: StoreData, fig_dir: Path, tsne_method: str, seed: int,
               tsne_pairs: int) -> figs.FigureFile | None:
    """The t-SNE figure of the method's latents.npz and latent_clusters.csv; None (with a warning) if none."""
    from coin_sumo.report.latents import tsne_figure

    try:
        res = tsne_figure(data, fig_dir, tsne_method, per_scenario=tsne_pairs, seed=seed)
    except ImportError as exc:
        rep.warnings.append(f"no t-SNE figure: {exc} (pip install scikit-learn)")
        return None
    except (OSError, ValueError, KeyError, IndexError, TypeError, RuntimeError) as exc:
        rep.warnings.append(f"no t-SNE figure: {type(exc).__name__}")
        return None
    if res is None:
        rep.warnings.append(f"no t-SNE figure: no latents.npz in the finished {tsne_method} jobs")
        return None
    _write(rep, "latent_clusters.csv", res[1].to_csv(index=False, float_format="%.4g"))
    rep.tables["latent_clusters"] = res[1][["scenario", "cluster", "pairs", "description"]].to_html(
        index=False, classes="plain")
    return res[0]


def _known_methods() -> list[str]:
    from coin_sumo.report.data import known_method_names

    return known_method_names()


def _empty_episodes() -> pd.DataFrame:
    return pd.DataFrame(columns=["method", "scenario", "train_seed", "test_seed", *METRIC_KEYS])


def _write(rep: Report, name: str, text: str) -> None:
    from coin_sumo.atomic import atomic_write_text

    path = rep.out / name
    try:
        atomic_write_text(path, text)
    except OSError as exc:  # a full disk: no temporary file left, one line naming the file
        raise ReportError(f"cannot write {path}: {exc.strerror or exc}") from None
    rep.files.append(path)


def table_notes(data: StoreData, incomplete: dict, has_ref: bool, label: str, ref_file) -> list[str]:
    notes = []
    if incomplete:
        parts = [f"{tex_escape(data.display_name(m))} in {s}: {d} of {n} jobs" for (m, s), (d, n) in incomplete.items()]
        notes.append("* Not every job finished; the row uses the finished ones (" + "; ".join(parts) + ").")
    if has_ref:
        notes.append(f"$^\\dagger$ Published numbers ({tex_escape(label)}, from {tex_escape(Path(ref_file).name)}), "
                     "not produced by this run, shown for reference and excluded from the statistics.")
    return notes


def _decision(v) -> str:
    return "" if v == "" or v is None or (isinstance(v, float) and math.isnan(v)) else ("reject" if v else "keep")


def test_note(t) -> str:
    """Why a test was not made, and which pairs (train seed/test seed) either side lacks."""
    parts = [t.note] if t.note else []
    if t.missing_in_baseline:
        parts.append(f"{t.baseline} lacks {t.missing_in_baseline}")
    if t.missing_in_reference:
        parts.append(f"{t.reference} lacks {t.missing_in_reference}")
    return "; ".join(parts)


def stats_latex(tests: pd.DataFrame, method: str, alpha: float, label: Callable[[str], str] = str) -> str:
    """stats.tex's table; ``label`` gives a method's shown name (the store's display name)."""
    m = int(tests["m"].iloc[0]) if len(tests) else 0
    rows = []
    for _, t in tests.iterrows():
        ci = f"[{fmt_num(t.ci_low, 2)}, {fmt_num(t.ci_high, 2)}]"
        rows.append({"Scenario": t.scenario, "Metric": tex_escape(t.metric),
                     "Baseline": tex_escape(label(t.baseline)),
                     "Pairs": int(t.n_pairs), "Mean diff.": fmt_num(t.mean_diff, 2), "95\\% CI": ci,
                     "$t$": fmt_num(t.t, 2), "df": fmt_num(t.df, 0), "$p$": fmt_num(t.p, 4),
                     "Bonferroni": _decision(t.bonferroni_reject), "Holm": _decision(t.holm_reject),
                     "Note": tex_escape(test_note(t))})
    df = pd.DataFrame(rows, columns=["Scenario", "Metric", "Baseline", "Pairs", "Mean diff.", "95\\% CI", "$t$",
                                     "df", "$p$", "Bonferroni", "Holm", "Note"])
    thr = f"{alpha / m:.3g}" if m else "--"
    caption = (f"Paired t-tests (scipy ttest\\_rel, two-sided) of {tex_escape(label(method))} against each "
               "baseline, test episodes paired by (train seed, test seed); mean difference = "
               f"{tex_escape(label(method))} $-$ baseline. Family of $m={m}$ tests made; Bonferroni threshold "
               f"$\\alpha/m = {alpha:g}/{m} = {thr}$ (statsmodels multipletests method='bonferroni'), Holm's step-down "
               "procedure at the same $\\alpha$ (method='holm'). 'reject' = the difference is significant.")
    return frame_to_latex(df, caption, "tab:coin-bench-stats", "lllrrlrrrlll")


def stats_html(tests: pd.DataFrame, method: str, alpha: float) -> str:
    """The columns a reader needs (the decision and why a test was not made); stats.csv has every column."""
    if tests.empty:
        return "<p>No tests.</p>"
    rows = [{"scenario": t.scenario, "metric": t.metric, "baseline": t.baseline, "pairs": int(t.n_pairs),
             "mean diff. [95% CI]": (f"{fmt_num(t.mean_diff, 2)} [{fmt_num(t.ci_low, 2)}, {fmt_num(t.ci_high, 2)}]"),
             "p": fmt_num(t.p, 4), "Bonferroni": _decision(t.bonferroni_reject), "Holm": _decision(t.holm_reject),
             "note": test_note(t)} for _, t in tests.iterrows()]
    return pd.DataFrame(rows).to_html(index=False, na_rep="–", classes="plain")


__all__ = ["COMPARED_WITH", "COMPARISONS", "Report", "build_report", "comparison_members", "parse_against",
           "stats_html", "stats_latex"]
