"""Table 1-style tables (LaTeX and HTML) from a summary frame: mean (std), best bold, second underlined.

Input is a long frame with one row per (source, method, scenario, metric) and its ``mean`` and ``std``;
``source`` is ``"run"`` for the store's own rows or the label of a reference file (published numbers).
The same code typesets both. Marking rules (stated in every caption):

- each metric has its direction (up: success, efficiency, safety; down: off-road, collision, travel steps);
- values are compared as displayed (rounded to ``decimals``), so two cells that read the same are tied;
- every row holding the best displayed value is bold, every row holding the next distinct value is
  underlined (dense ranking: a tie for best still leaves a second best);
- a column where all rows are equal, or with fewer than two values, is not marked; missing values never are;
- rows are ranked within their source: the run's rows among themselves, reference rows among themselves.

The .tex files compile on their own (``pdflatex table1.tex``) and also work as ``\\input{table1}`` in a
document (they detect which, and fall back to plain rules if booktabs is not loaded).
"""
from __future__ import annotations

import html
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pandas as pd

from coin_sumo.report.data import DIRECTION, METRIC_KEYS, TITLE

RUN = "run"


def marks(values: Sequence[float], direction: str, decimals: int = 2) -> list[str | None]:
    """Per value: "best", "second" or None, by the rules in the module docstring."""
    if direction not in ("up", "down"):
        raise ValueError(f"direction must be 'up' or 'down', not {direction!r}")
    shown = [None if v is None or (isinstance(v, float) and math.isnan(v)) else round(float(v), decimals)
             for v in values]
    distinct = sorted({v for v in shown if v is not None}, reverse=direction == "up")
    if len(distinct) < 2:
        return [None] * len(values)
    best, second = distinct[0], distinct[1]
    return ["best" if v == best else "second" if v == second else None for v in shown]


def _num(v: float, decimals: int, latex: bool) -> str:
    if v is None or math.isnan(v):
        return "--" if latex else "&ndash;"
    s = f"{v:.{decimals}f}"
    if s.startswith("-"):
        s = ("$-$" if latex else "&minus;") + s[1:]
    return s


def cell_text(mean: float, std: float, mark: str | None, decimals: int = 2, latex: bool = True) -> str:
    """``mean (std)``, bold when best, underlined when second; a missing mean is a dash."""
    if mean is None or math.isnan(mean):
        return "--" if latex else "&ndash;"
    body = f"{_num(mean, decimals, latex)} ({_num(std, decimals, latex)})"
    if latex:
        return {"best": f"\\textbf{{{body}}}", "second": f"\\underline{{{body}}}"}.get(mark or "", body)
    return {"best": f"<b>{body}</b>", "second": f"<u>{body}</u>"}.get(mark or "", body)


@dataclass
class Row:
    method: str
    source: str = RUN
    label: str = ""  #: shown name (the store's display name of the method); "" = the method's registry name
    flag: str = ""  #: appended marker (e.g. "*" for a method with unfinished jobs)

    def shown(self, latex: bool) -> str:
        name = self.label or self.method
        if self.source != RUN:
            name += f" ({self.source})"
        name = tex_escape(name) if latex else html.escape(name)
        if self.source != RUN:
            name += "$^{\\dagger}$" if latex else "<sup>&dagger;</sup>"
        return name + self.flag


@dataclass
class Block:
    scenario: str
    title: str  #: e.g. "Intersection environment with 30 initialized agents"
    rows: list[Row]


def tex_escape(s: str) -> str:
    out = str(s)
    for a, b in (("\\", "\\textbackslash{}"), ("&", "\\&"), ("%", "\\%"), ("$", "\\$"), ("#", "\\#"),
                 ("_", "\\_"), ("{", "\\{"), ("}", "\\}"), ("~", "\\textasciitilde{}"), ("^", "\\^{}")):
        out = out.replace(a, b)
    return out


def block_cells(summary: pd.DataFrame, block: Block, metrics: Sequence[str], decimals: int = 2,
                latex: bool = True) -> list[list[str]]:
    """The block's cell strings, row by row, with the marks ranked within each source."""
    idx = summary.set_index(["source", "method", "scenario", "metric"]) if len(summary) else None

    def get(row: Row, metric: str, what: str) -> float:
        key = (row.source, row.method, block.scenario, metric)
        if idx is None or key not in idx.index:
            return math.nan
        v = idx.loc[key, what]
        return float(v.iloc[0] if isinstance(v, pd.Series) else v)

    cells = [[""] * len(metrics) for _ in block.rows]
    for c, metric in enumerate(metrics):
        for source in dict.fromkeys(r.source for r in block.rows):
            members = [i for i, r in enumerate(block.rows) if r.source == source]
            means = [get(block.rows[i], metric, "mean") for i in members]
            for i, mk in zip(members, marks(means, DIRECTION[metric], decimals)):
                cells[i][c] = cell_text(get(block.rows[i], metric, "mean"), get(block.rows[i], metric, "std"), mk,
                                        decimals, latex)
    return cells


_GUARD_HEAD = r"""% Written by coin-bench report. Compile on its own (pdflatex {name}) or \input{{{stem}}} in a document
% (ideally one that loads booktabs and graphicx; plain rules and no scaling are used otherwise).
\makeatletter
\ifx\documentclass\@twoclasseserror
  \makeatother
  \providecommand\coinbenchbegin{{}}\providecommand\coinbenchend{{}}
\else
  \makeatother
  \def\coinbenchbegin{{\documentclass{{article}}\usepackage[margin=1.5cm,landscape]{{geometry}}%
    \usepackage{{booktabs}}\usepackage{{graphicx}}\begin{{document}}}}
  \def\coinbenchend{{\end{{document}}}}
\fi
\coinbenchbegin
\providecommand\toprule{{\hline}}\providecommand\midrule{{\hline}}\providecommand\bottomrule{{\hline}}
\providecommand\resizebox[3]{{#3}}
"""


def latex_document(body: str, name: str) -> str:
    """Wrap a table environment so the file works standalone and as an \\input."""
    stem = name[:-4] if name.endswith(".tex") else name
    return _GUARD_HEAD.format(name=name, stem=stem) + body + "\n\\coinbenchend\n"


def rules_caption(extra: str = "") -> str:
    return ("Mean (standard deviation) over all test episodes of each method; best in bold, second best "
            "underlined, by each metric's direction, comparing the values as shown (ties share the mark; "
            "a column where all values are equal is not marked). Efficiency = successes $-$ collisions $-$ "
            "off-roads per episode, on the paper's scale (no division by the 1000-step horizon)."
            + (" " + extra if extra else ""))


def latex_table(summary: pd.DataFrame, blocks: Sequence[Block], caption: str, label: str,
                metrics: Sequence[str] = METRIC_KEYS, notes: Sequence[str] = (), decimals: int = 2) -> str:
    """A ``table`` environment: one block per scenario (a spanning title row), rows = methods."""
    ncol = len(metrics) + 1
    head = " & ".join(["Method"] + [f"{TITLE[m]} $\\{'uparrow' if DIRECTION[m] == 'up' else 'downarrow'}$"
                                    for m in metrics])
    lines = ["\\begin{table}[ht]", "\\centering", f"\\caption{{{caption}}}", f"\\label{{{label}}}",
             "\\resizebox{\\linewidth}{!}{%", f"\\begin{{tabular}}{{l{'c' * len(metrics)}}}", "\\toprule",
             head + " \\\\"]
    for block in blocks:
        lines += ["\\midrule", f"\\multicolumn{{{ncol}}}{{c}}{{{tex_escape(block.title)}}} \\\\", "\\midrule"]
        cells = block_cells(summary, block, metrics, decimals, latex=True)
        prev = None
        for row, cs in zip(block.rows, cells):
            if prev is not None and row.source != prev:
                lines.append("\\midrule")
            prev = row.source
            lines.append(" & ".join([row.shown(latex=True)] + cs) + " \\\\")
    lines += ["\\bottomrule", "\\end{tabular}}"]
    for note in notes:
        lines.append(f"\\par\\smallskip{{\\footnotesize {note}}}")
    lines.append("\\end{table}")
    return "\n".join(lines)


def html_table(summary: pd.DataFrame, blocks: Sequence[Block], metrics: Sequence[str] = METRIC_KEYS,
               decimals: int = 2) -> str:
    """The same table as HTML (for index.html)."""
    arrows = {"up": "&uarr;", "down": "&darr;"}
    out = ["<table class='t1'><thead><tr><th>Method</th>" +
           "".join(f"<th>{TITLE[m]} {arrows[DIRECTION[m]]}</th>" for m in metrics) + "</tr></thead><tbody>"]
    for block in blocks:
        out.append(f"<tr class='block'><td colspan='{len(metrics) + 1}'>{html.escape(block.title)}</td></tr>")
        for row, cs in zip(block.rows, block_cells(summary, block, metrics, decimals, latex=False)):
            cls = " class='ref'" if row.source != RUN else ""
            out.append(f"<tr{cls}><td>{row.shown(latex=False)}</td>" + "".join(f"<td>{c}</td>" for c in cs) + "</tr>")
    out.append("</tbody></table>")
    return "\n".join(out)


def frame_to_latex(df: pd.DataFrame, caption: str, label: str, column_format: str | None = None) -> str:
    """A plain booktabs table of already formatted LaTeX cells and column titles (the stats table)."""
    cols = list(df.columns)
    lines = ["\\begin{table}[ht]", "\\centering", f"\\caption{{{caption}}}", f"\\label{{{label}}}",
             "\\resizebox{\\linewidth}{!}{%", f"\\begin{{tabular}}{{{column_format or 'l' * len(cols)}}}",
             "\\toprule", " & ".join(cols) + " \\\\", "\\midrule"]
    for _, r in df.iterrows():
        lines.append(" & ".join(str(v) for v in r.tolist()) + " \\\\")
    lines += ["\\bottomrule", "\\end{tabular}}", "\\end{table}"]
    return "\n".join(lines)


def fmt_num(v: float, digits: int = 3) -> str:
    """Compact number for the stats table (scientific below 1e-3)."""
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "--"
    if isinstance(v, float) and math.isinf(v):
        return "$\\infty$" if v > 0 else "$-\\infty$"
    if v != 0 and abs(v) < 1e-3:
        m, e = f"{v:.2e}".split("e")
        return f"${m}\\times 10^{{{int(e)}}}$"
    return f"{v:.{digits}f}" if isinstance(v, float | np.floating) else str(v)


__all__ = ["RUN", "Block", "Row", "block_cells", "cell_text", "fmt_num", "frame_to_latex", "html_table",
           "latex_document", "latex_table", "marks", "rules_caption", "tex_escape"]
