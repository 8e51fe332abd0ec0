"""index.html: one self-contained page (figures embedded as data URIs) with every table and figure."""
from __future__ import annotations

import base64
import html
from pathlib import Path
from typing import Any

CSS = """
body{font-family:system-ui,sans-serif;max-width:1200px;margin:2em auto;padding:0 1em;color:#222}
h1{font-size:1.5em}h2{font-size:1.2em;margin-top:2em;border-bottom:1px solid #ccc}
table{border-collapse:collapse;font-size:.85em;margin:.5em 0}td,th{padding:.2em .6em;border-bottom:1px solid #e3e3e3}
th{background:#f3f3f3;text-align:left}tr.block td{background:#fafafa;font-style:italic;text-align:center}
tr.ref td{color:#555;font-style:italic}.warn{background:#fff4e5;border-left:4px solid #f0a020;padding:.5em 1em}
figure{margin:1em 0}figure img{max-width:100%;border:1px solid #eee}figcaption{font-size:.85em;color:#444}
code{background:#f3f3f3;padding:0 .2em}
"""


def _img(path: Path) -> str:
    return "data:image/png;base64," + base64.b64encode(path.read_bytes()).decode("ascii")


def write_index(rep: Any, data: Any, method: str, baselines: list[str], alpha: float, has_ref: bool,
                ref_label: str) -> Path:
    """Write ``index.html`` in the report folder and return its path."""
    display_name = data.display_name  # the store's labels (methods.json), registry names where it has none
    proto = data.config.get("protocol", {})
    done, total = len(data.done()), len(data.jobs)
    parts = [f"<!doctype html><html><head><meta charset='utf-8'><title>coin-bench report: {html.escape(data.root.name)}"
             f"</title><style>{CSS}</style></head><body>",
             f"<h1>coin-bench report: <code>{html.escape(data.root.name)}</code></h1>",
             f"<p>Methods: {', '.join(html.escape(display_name(m)) for m in data.methods)}. Scenarios: "
             f"{', '.join(data.scenarios)}. Profile <code>{html.escape(str(data.config.get('profile', '?')))}</code>, "
             f"{proto.get('train_env_steps', '?')} training env steps per job, train seeds {proto.get('train_seeds')}, "
             f"test seeds {proto.get('test_seeds')}. Jobs finished: {done} of {total}.</p>"]
    if str(data.config.get("profile", "")) == "smoke":
        parts.append("<div class='warn'><b>Smoke profile: these numbers mean nothing.</b> The smoke profile checks "
                     "that the pipeline runs end to end (a few hundred env steps of training, tiny networks); no "
                     "method has learned anything yet, and methods that start from the same actor (ITD3 and COIN "
                     "share TD3's) can give identical rows. Use the quick or paper profile for results.</div>")
    if data.mixed_label:  # every table and figure of such a run comes from episodes with SUMO-driven traffic
        parts.append(f"<div class='warn'><b>{html.escape(data.mixed_label[:1].upper() + data.mixed_label[1:])}</b> (the profile's [mixed] "
                     "section): not the paper's protocol; background vehicles' own outcomes are in the "
                     "episodes' background_* columns.</div>")
    if rep.warnings:
        parts.append("<div class='warn'><b>Warnings</b><ul>" +
                     "".join(f"<li>{html.escape(w)}</li>" for w in rep.warnings) + "</ul></div>")
    per_cell = len(proto.get("train_seeds", [])) * len(proto.get("test_seeds", []))
    parts.append("<h2>Table 1</h2><p>Mean (std) over all test episodes"
                 + (f" ({per_cell} per cell: {len(proto.get('train_seeds', []))} train seeds x "
                    f"{len(proto.get('test_seeds', []))} test seeds)" if per_cell else "")
                 + "; success rate in % of the agents that finished; safety = &minus;(collisions + off-roads) and efficiency = "
                 "successes &minus; collisions &minus; off-roads, counts per episode; <b>bold</b> = best, <u>underlined</u> = "
                 "second best by each metric's direction, values compared as shown; rows marked * have unfinished "
                 "jobs." + (f" Rows marked &dagger; are published numbers ({html.escape(ref_label)}), ranked among "
                            "themselves and excluded from the statistics." if has_ref else "") +
                 (f" {html.escape(rep.schedule_note)}." if getattr(rep, "schedule_note", "") else "") +
                 " LaTeX: <a href='table1.tex'>table1.tex</a>.</p>")
    parts.append(rep.tables.get("table1", ""))
    if "ssm" in rep.tables:
        parts.append("<h2>Surrogate safety</h2><p>SUMO's SSM device on every agent (run with test_env.ssm = true): "
                     "per test episode the least TTC (s), the conflicts with TTC under 3 s (each agent's own), the "
                     "greatest DRAC (m/s&sup2;) and the least PET (s); same marks as Table 1. LaTeX: "
                     "<a href='ssm_table.tex'>ssm_table.tex</a>.</p>" + rep.tables["ssm"])
    for name in ("ablation", "appendix_local", "appendix_graph", "appendix_encoder"):
        if name in rep.tables:
            parts.append(f"<h2>{name.replace('_', ' ').capitalize()}</h2>"
                         f"<p>LaTeX: <a href='{name}.tex'>{name}.tex</a></p>" + rep.tables[name])
    m = int(rep.stats["m"].iloc[0]) if rep.stats is not None and len(rep.stats) else 0
    parts.append(f"<h2>Paired t-tests</h2><p>{html.escape(display_name(method))} vs "
                 f"{', '.join(html.escape(display_name(b)) for b in baselines)} on success rate, safety and "
                 f"efficiency; episodes paired by (train seed, test seed); mean diff = {html.escape(method)} "
                 f"&minus; baseline with its 95% CI. m = {m} tests made; Bonferroni threshold &alpha;/m = "
                 f"{alpha:g}/{m}" + (f" = {alpha / m:.3g}" if m else "") + "; Holm at &alpha; = "
                 f"{alpha:g} (statsmodels multipletests, method='bonferroni' / 'holm'). Missing pairs are listed as "
                 "train seed/test seed. Files: <a href='stats.csv'>stats.csv</a>, "
                 "<a href='stats.tex'>stats.tex</a>.</p>")
    parts.append(rep.tables.get("stats", ""))
    parts.append("<h2>Summary</h2><p>Per method, scenario and metric: mean, std, IQM with a 95% stratified "
                 "bootstrap CI (strata = train seeds): <a href='summary.csv'>summary.csv</a>.</p>")
    if rep.summary is not None and len(rep.summary):
        cols = ["method", "scenario", "metric", "n", "mean", "std", "iqm", "iqm_ci_low", "iqm_ci_high"]
        parts.append(rep.summary[cols].to_html(index=False, float_format=lambda v: f"{v:.3g}", na_rep="–",
                                               classes="plain"))
    parts.append("<h2>Figures</h2>")
    for f in rep.figures:
        parts.append(f"<figure><img alt='{f.name}' src='{_img(f.png)}'><figcaption>{html.escape(f.caption)} "
                     f"(<a href='figures/{f.name}.pdf'>PDF</a>)</figcaption></figure>")
        if f.name == "tsne_latents" and "latent_clusters" in rep.tables:
            parts.append(rep.tables["latent_clusters"])
    parts.append("</body></html>")
    path = rep.out / "index.html"
    from coin_sumo.atomic import atomic_write_text

    atomic_write_text(path, "\n".join(parts))
    return path
