"""coin-bench report: table marking on constructed summaries, LaTeX that compiles, the reference CSV, bad input,
and every output (figures included) from a real tiny run."""
from __future__ import annotations

import json
import re
import shutil
import struct
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from coin_sumo.report.data import METRIC_KEYS, ReportError, read_reference
from coin_sumo.report.tables import RUN, Block, Row, latex_document, latex_table, marks

ROOT = Path(__file__).resolve().parents[1]
PAPER_CSV = ROOT / "data" / "coin_paper_table1.csv"
TINY = ["--profile", "smoke", "--set", "protocol.train_env_steps=120", "--set", "protocol.checkpoint_every=30",
        "--set", "protocol.train_seeds=[0]", "--set", "protocol.test_seeds=[0, 1]", "--set", "train_env.horizon=30",
        "--set", "test_env.horizon=40", "--set", "sweep.test_seeds=[0]", "--set", "sweep.bottleneck=[8]",
        "--set", "method_config.learning_starts=64", "--set", "method_config.warmup_transitions=64"]
APT = "apt-get install texlive-latex-base texlive-latex-recommended poppler-utils"
needs_pdflatex = pytest.mark.skipif(shutil.which("pdflatex") is None, reason=f"pdflatex not installed ({APT})")
needs_pdftotext = pytest.mark.skipif(shutil.which("pdftotext") is None, reason=f"pdftotext not installed ({APT})")


def cli(*args, timeout=900):
    return subprocess.run([sys.executable, "-m", "coin_sumo.cli", *args], capture_output=True, text=True,
                          timeout=timeout)


# ---- marking rules ----------------------------------------------------------------------------------
@pytest.mark.parametrize("values, direction, expected", [
    ([1.0, 3.0, 2.0], "up", [None, "best", "second"]),
    ([1.0, 3.0, 2.0], "down", ["best", None, "second"]),
    ([3.0, 3.0, 2.0, 1.0], "up", ["best", "best", "second", None]),  # tie for best: both bold, next is second
    ([1.0, 2.0, 2.0, 3.0], "down", ["best", "second", "second", None]),  # tie for second: both underlined
    ([5.0, 5.0, 5.0], "up", [None, None, None]),  # all equal: nothing is better
    ([4.0, float("nan"), 2.0], "down", ["second", None, "best"]),  # missing never marked
    ([7.0], "up", [None]),
    ([-6.73, -19.59, -22.87], "up", ["best", "second", None]),  # safety is negative: higher is better
    ([3.004, 3.001, 2.0], "up", ["best", "best", "second"]),  # equal as displayed (2 decimals) = tied
])
def test_marks(values, direction, expected):
    assert marks(values, direction) == expected


def summary_frame(cells: dict[tuple[str, str], float], scenario: str = "intersection", source: str = RUN):
    return pd.DataFrame([{"source": source, "method": m, "scenario": scenario, "metric": k, "mean": v, "std": 1.0}
                         for (m, k), v in cells.items()])


def row_cells(tex: str, label: str) -> list[str]:
    line = next(ln for ln in tex.splitlines() if ln.startswith(label + " &"))
    return [c.strip().rstrip("\\").strip() for c in line.split(" & ")[1:]]


def test_table_marks_the_right_cells_for_every_direction():
    vals = {  # success up, off-road down, collision down (tie for best), efficiency up (tie for second),
        # safety up (negative), travel steps down (one missing)
        "coin": [88.78, 4.13, 3.0, 68.64, -6.73, 509.6],
        "itd3": [72.66, 5.61, 3.0, 59.58, -36.98, 469.18],
        "traco": [73.08, 7.52, 19.21, 59.58, -32.86, float("nan")],
    }
    s = summary_frame({(m, k): v[i] for m, v in vals.items() for i, k in enumerate(METRIC_KEYS)})
    tex = latex_table(s, [Block("intersection", "Intersection environment with 30 initialized agents",
                                [Row("coin", label="COIN"), Row("itd3", label="ITD3"),
                                 Row("traco", label="TraCo")])], "cap", "tab:x")
    coin, itd3, traco = row_cells(tex, "COIN"), row_cells(tex, "ITD3"), row_cells(tex, "TraCo")
    kind = lambda c: "b" if c.startswith("\\textbf") else "u" if c.startswith("\\underline") else "-"  # noqa: E731
    assert [kind(c) for c in coin] == ["b", "b", "b", "b", "b", "u"]
    assert [kind(c) for c in itd3] == ["-", "u", "b", "u", "-", "b"]
    assert [kind(c) for c in traco] == ["u", "-", "u", "u", "u", "-"]
    assert coin[0] == "\\textbf{88.78 (1.00)}" and coin[4] == "\\textbf{$-$6.73 (1.00)}" and traco[5] == "--"
    assert "Intersection environment with 30 initialized agents" in tex


def test_reference_rows_are_marked_as_such_and_ranked_among_themselves():
    run = summary_frame({("coin", "success_rate"): 10.0, ("itd3", "success_rate"): 20.0})
    ref = summary_frame({("coin", "success_rate"): 88.78, ("itd3", "success_rate"): 72.66}, source="paper")
    rows = [Row("coin", label="COIN"), Row("itd3", label="ITD3"), Row("coin", "paper", label="COIN"),
            Row("itd3", "paper", label="ITD3")]
    tex = latex_table(pd.concat([run, ref]), [Block("intersection", "I", rows)], "cap", "tab:x", metrics=["success_rate"])
    assert row_cells(tex, "ITD3") == ["\\textbf{20.00 (1.00)}"]  # the run's best, despite the paper's 88.78
    assert row_cells(tex, "COIN") == ["\\underline{10.00 (1.00)}"]
    assert row_cells(tex, "COIN (paper)$^{\\dagger}$") == ["\\textbf{88.78 (1.00)}"]
    assert row_cells(tex, "ITD3 (paper)$^{\\dagger}$") == ["\\underline{72.66 (1.00)}"]


# ---- LaTeX compiles ---------------------------------------------------------------------------------
#: the paper's row names (a store's methods.json gives them; tables take them as labels)
PAPER_NAMES = {"ippo": "IPPO", "mfpo": "MFPO", "cppo": "CPPO", "copo": "CoPO", "itd3": "ITD3", "traco": "TraCo",
               "coin": "COIN"}


def _paper_table() -> str:
    ref = read_reference(PAPER_CSV).assign(source=RUN)
    blocks = [Block(s, f"{s.capitalize()} environment", [Row(m, label=n) for m, n in PAPER_NAMES.items()])
              for s in ("intersection", "roundabout", "bottleneck")]
    return latex_document(latex_table(ref, blocks, "The paper's Table 1 \\& 100\\% (captions are LaTeX)", "tab:t1",
                                      notes=["* a note"]), "table1.tex")


def _pdflatex(cwd: Path, name: str) -> subprocess.CompletedProcess:
    return subprocess.run(["pdflatex", "-interaction=nonstopmode", "-halt-on-error", name], cwd=cwd,
                          capture_output=True, text=True, timeout=120)


def _paper_with_input(preamble: str) -> str:
    return (f"\\documentclass{{article}}{preamble}\n\\begin{{document}}\nText before.\n"
            "\\input{table1}\nText after, Table~\\ref{tab:t1}.\n\\end{document}\n")


@needs_pdflatex
def test_latex_compiles_standalone_and_as_input(tmp_path):
    (tmp_path / "table1.tex").write_text(_paper_table())
    res = _pdflatex(tmp_path, "table1.tex")
    assert res.returncode == 0, res.stdout[-2000:]
    assert (tmp_path / "table1.pdf").stat().st_size > 1000
    for preamble in ("", "\\usepackage{booktabs}\\usepackage{graphicx}"):  # bare article and a typical one
        (tmp_path / "paper.tex").write_text(_paper_with_input(preamble))
        res = _pdflatex(tmp_path, "paper.tex")
        assert res.returncode == 0, res.stdout[-2000:]
        assert (tmp_path / "paper.pdf").stat().st_size > 1000


@needs_pdflatex
@needs_pdftotext
def test_input_table_is_typeset_with_its_caption_label_and_cells(tmp_path):
    """The \\input table is in the document: caption (with its escaped & and %), cells, and a label \\ref resolves."""
    (tmp_path / "table1.tex").write_text(_paper_table())
    (tmp_path / "paper.tex").write_text(_paper_with_input(""))
    for _ in range(2):  # the second pass resolves \\ref
        res = _pdflatex(tmp_path, "paper.tex")
        assert res.returncode == 0, res.stdout[-2000:]
    text = " ".join(subprocess.run(["pdftotext", "paper.pdf", "-"], cwd=tmp_path, capture_output=True, text=True,
                                   check=True).stdout.split())
    assert "Text before." in text and "Text after, Table 1." in text
    assert "Table 1: The paper\u2019s Table 1 & 100% (captions are LaTeX)" in text
    assert "88.78 (10.09)" in text and "Roundabout" in text  # COIN's intersection success rate, the paper's CSV


def test_paper_csv_marks_follow_the_rules_not_the_printed_bold():
    """The paper bolds COIN's roundabout off-road 5.36 although ITD3 has 4.66; the rules give ITD3 the bold."""
    tex = _paper_table()
    block = tex[tex.index("Roundabout"):tex.index("Bottleneck")]
    assert row_cells(block, "ITD3")[1] == "\\textbf{4.66 (2.95)}"
    assert row_cells(block, "CoPO")[1] == "\\underline{5.16 (2.59)}"
    assert row_cells(block, "COIN")[0] == "\\textbf{90.68 (4.82)}"


# ---- the reference CSV ---------------------------------------------------------------------------------
def test_paper_reference_csv_is_complete():
    ref = read_reference(PAPER_CSV)
    assert len(ref) == 7 * 3 * 6
    assert set(ref["metric"]) == set(METRIC_KEYS)
    one = ref.set_index(["method", "scenario", "metric"])
    assert tuple(one.loc[("coin", "intersection", "success_rate")]) == (88.78, 10.09)
    assert tuple(one.loc[("traco", "roundabout", "collision_rate")]) == (13.94, 7.01)
    assert tuple(one.loc[("itd3", "bottleneck", "safety")]) == (-13.87, 6.58)


@pytest.mark.parametrize("text, message", [
    ("method,scenario,metric,mean,std\ncoin,intersection,sucess_rate,1,2\n", "line 2: unknown metric 'sucess_rate'"),
    ("method,scenario,metric,mean,std\ncoin,intersection,safety,1,2\nmappo,intersection,safety,1,2\n",
     "line 3: unknown method 'mappo'"),
    ("method,scenario,metric,mean,std\ncoin,highway,safety,1,2\n", "unknown scenario 'highway'"),
    ("method,scenario,metric,mean\ncoin,intersection,safety,1\n", "lacks column(s) std"),
    ("method,scenario,metric,mean,std\ncoin,intersection,safety,high,2\n", "line 2: mean 'high' is not a number"),
])
def test_bad_reference_csv_is_one_clear_error(tmp_path, text, message):
    path = tmp_path / "ref.csv"
    path.write_text(text)
    with pytest.raises(ReportError, match=re.escape(message)):
        read_reference(path)


# ---- a real tiny store ---------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def store(tmp_path_factory):
    """A real tiny run (itd3 and coin on the bottleneck, ~1 min of CPU), made by this test session."""
    out = tmp_path_factory.mktemp("report") / "store"
    res = cli("run", "--methods", "itd3,coin", "--scenarios", "bottleneck", *TINY, "--out", str(out), "--workers", "2")
    assert res.returncode == 0, res.stderr
    return out


@pytest.fixture(scope="module")
def report(store):
    res = cli("report", str(store), "--against", "itd3", "--reference", str(PAPER_CSV), "--bootstrap-resamples", "500",
              "--tsne-pairs", "300")
    assert res.returncode == 0, res.stderr
    assert "Traceback" not in res.stderr
    return store / "report", res


def png_size(path: Path) -> tuple[int, int]:
    head = path.read_bytes()[:24]
    assert head[:8] == b"\x89PNG\r\n\x1a\n"
    return struct.unpack(">II", head[16:24])


def test_latents_are_written_by_coin_jobs_only(store):
    with np.load(store / "jobs" / "coin__bottleneck__seed0" / "latents.npz") as f:
        assert f["z"].shape[1] == 20 and 0 < len(f["z"]) <= 1500
        assert len(f["distance"]) == len(f["z"]) and set(f["road_i"]) <= {"EB_in", "WB_in"}
    assert not (store / "jobs" / "itd3__bottleneck__seed0" / "latents.npz").exists()


def test_report_writes_every_output(report):
    out, _ = report
    for name in ("table1.tex", "stats.csv", "stats.tex", "summary.csv", "index.html", "latent_clusters.csv"):
        assert (out / name).stat().st_size > 0, name
    tex = (out / "table1.tex").read_text()
    assert "Bottleneck environment with 20 initialized agents" in tex
    assert "COIN (paper)$^{\\dagger}$" in tex and "Published numbers" in tex
    assert "Roundabout" not in tex  # the paper's rows of scenarios the run does not have are not typeset
    # the TD3 family's update ratio is stated, read from the jobs' own configs (the smoke profile: one per env step)
    assert ("TD3-family updates: ITD3, COIN: one critic step per env step, not Algorithm 1's one per agent "
            "transition") in " ".join(tex.split())
    summary = pd.read_csv(out / "summary.csv")
    assert set(summary["method"]) == {"itd3", "coin"} and set(summary["source"]) == {"run"}  # reference excluded
    assert {"mean", "std", "iqm", "iqm_ci_low", "iqm_ci_high"} <= set(summary.columns)
    stats = pd.read_csv(out / "stats.csv")
    assert len(stats) == 3 and set(stats["baseline"]) == {"itd3"} and (stats["n_pairs"] == 2).all()
    assert set(stats["bonferroni_method"]) == {"bonferroni"} and set(stats["holm_method"]) == {"holm"}
    html = (out / "index.html").read_text()
    assert html.count("data:image/png;base64,") >= 5 and "src='figures/" not in html
    # the page a reader sees: the smoke banner, the units and episodes per cell, the t-tests' reader columns only
    assert "Smoke profile: these numbers mean nothing" in html
    assert "(2 per cell: 1 train seeds x 2 test seeds); success rate in %" in html
    stats_part = html.split("<h2>Paired t-tests</h2>", 1)[1].split("<h2>", 1)[0]
    assert "mean diff. [95% CI]" in stats_part and "Bonferroni" in stats_part
    assert "bonferroni_alpha" not in stats_part and "missing_in_baseline" not in stats_part
    assert "red crosses cars that left the road" in html


def test_report_says_each_stage_on_stderr(report, store):
    _, res = report
    stages = [re.sub(r" \(\d+\.\d s\)$", "", x) for x in res.stderr.splitlines() if x.startswith("report: ")]
    out = store / "report"
    assert stages == [
        f"report: read the store {store}: 2 jobs, 2 finished; 4 test episodes",
        "report: summary: 12 rows (means, IQM and 500 bootstrap resamples) -> summary.csv",
        "report: statistics: 3 paired t-tests of coin against itd3, "
        f"{pd.read_csv(out / 'stats.csv')['p'].notna().sum()} with a p-value -> stats.csv, stats.tex",
        "report: LaTeX tables: table1.tex",
        f"report: figures: {len(list((out / 'figures').glob('*.png')))} (PNG and PDF) -> {out / 'figures'}",
        f"report: page: {out / 'index.html'}"]
    assert all(re.search(r" \(\d+\.\d s\)$", x) for x in res.stderr.splitlines() if x.startswith("report: "))


@needs_pdflatex
def test_every_written_tex_file_compiles(report, tmp_path):
    out, _ = report
    for tex in sorted(out.glob("*.tex")):
        shutil.copy(tex, tmp_path / tex.name)
        res = subprocess.run(["pdflatex", "-interaction=nonstopmode", "-halt-on-error", tex.name], cwd=tmp_path,
                             capture_output=True, text=True, timeout=120)
        assert res.returncode == 0, (tex.name, res.stdout[-1500:])


def test_figures_are_images_of_the_expected_size(report):
    out, _ = report
    from matplotlib.image import imread

    from coin_sumo.report.figures import DPI

    expected = {"training_curves": (6.0, 6.0), "radar": (3.6, 4.2), "generalisation": (4.2, 3.4),
                "trajectories_bottleneck": (7.2, 3.8), "tsne_latents": (7.6, 4.2)}
    for name, (w, h) in expected.items():
        png = out / "figures" / f"{name}.png"
        assert png_size(png) == (round(w * DPI), round(h * DPI)), name
        img = imread(png)
        assert img[..., :3].std() > 0.02, f"{name} is blank"
        assert (out / "figures" / f"{name}.pdf").read_bytes()[:5] == b"%PDF-"


def test_trajectory_lanes_come_from_the_network_file():
    import sumolib
    from matplotlib.figure import Figure

    from coin_sumo.report.figures import draw_network
    from coin_sumo.report.network import lane_outline, read_network
    from coin_sumo.scenarios import get_scenario

    net_file = get_scenario("bottleneck").net_file
    shapes = {ln.getID(): ln.getShape() for e in sumolib.net.readNet(str(net_file), withInternal=True).getEdges(
        withInternal=True) for ln in e.getLanes()}
    ax = Figure().subplots()
    n = draw_network(ax, net_file)
    lanes = next(c for c in ax.collections if c.get_gid() == "lanes")
    assert n == len(shapes) == len(lanes.get_paths())
    net = read_network(net_file)
    for lane, path in zip(net.lanes, lanes.get_paths()):
        np.testing.assert_allclose(lane.shape, np.asarray(shapes[lane.id])[:, :2])
        np.testing.assert_allclose(path.vertices[: len(lane_outline(lane))], lane_outline(lane))
    other = Figure().subplots()
    assert draw_network(other, get_scenario("intersection").net_file) != n


def test_unfinished_and_failed_jobs_are_reported_and_marked(store, tmp_path):
    copy = tmp_path / "store"
    shutil.copytree(store, copy, ignore=shutil.ignore_patterns("checkpoint.pt", "report"))
    (copy / "jobs" / "itd3__bottleneck__seed0" / "result.json").unlink()
    man = json.loads((copy / "manifest.json").read_text())
    man["jobs"]["itd3__bottleneck__seed0"].update(state="failed", error="FloatingPointError: loss is NaN")
    (copy / "manifest.json").write_text(json.dumps(man))
    res = cli("report", str(copy), "--against", "itd3", "--no-figures", "--bootstrap-resamples", "200")
    assert res.returncode == 0, res.stderr
    assert "warning: job itd3__bottleneck__seed0 is failed: FloatingPointError: loss is NaN" in res.stderr
    assert f"report: read the store {copy}: 2 jobs, 1 finished, 1 not (left out); 2 test episodes (" in res.stderr
    assert "report: figures" not in res.stderr  # --no-figures: that stage is not done, and not said
    assert "Traceback" not in res.stderr
    tex = (copy / "report" / "table1.tex").read_text()
    assert "ITD3* &" in tex and "ITD3 in bottleneck: 0 of 1 jobs" in tex
    stats = pd.read_csv(copy / "report" / "stats.csv")
    assert stats["p"].isna().all() and (stats["m"] == 0).all()
    assert stats["note"].str.contains("no finished episodes of itd3").all()


@pytest.mark.parametrize("setup, message", [
    ("missing", "does not exist"),
    ("empty", "is not a results store"),
    ("file", "is not a results store (not a folder)"),
])
def test_not_a_store_is_one_clear_line(tmp_path, setup, message):
    path = tmp_path / "x"
    if setup == "empty":
        path.mkdir()
    elif setup == "file":
        path.write_text("hello")
    res = cli("report", str(path))
    assert res.returncode == 2
    assert res.stderr.strip().count("\n") == 0 and message in res.stderr and "Traceback" not in res.stderr


def test_bad_reference_file_via_cli_is_one_line(store, tmp_path):
    bad = tmp_path / "ref.csv"
    bad.write_text("method,scenario,metric,mean,std\ncoin,bottleneck,speed,1,2\n")
    res = cli("report", str(store), "--reference", str(bad), "--out", str(tmp_path / "r"), "--no-figures")
    assert res.returncode == 2 and "unknown metric 'speed'" in res.stderr and res.stderr.strip().count("\n") == 0


def test_ablation_table_when_coin_variants_are_present(store, tmp_path):
    """A store whose run has COIN and a variant gets ablation.tex (built here by relabelling the COIN job)."""
    copy = tmp_path / "store"
    shutil.copytree(store, copy, ignore=shutil.ignore_patterns("checkpoint.pt", "report"))
    run = json.loads((copy / "run.json").read_text())
    run["methods"] = ["itd3", "coin", "coin-no-vae"]
    (copy / "run.json").write_text(json.dumps(run))
    src, dst = copy / "jobs" / "coin__bottleneck__seed0", copy / "jobs" / "coin-no-vae__bottleneck__seed0"
    shutil.copytree(src, dst)
    ep = pd.read_csv(dst / "test_episodes.csv").assign(method="coin-no-vae")
    ep["success_rate"] = 50.0  # a different value, so the marks have something to rank
    ep.to_csv(dst / "test_episodes.csv", index=False)
    res = cli("report", str(copy), "--no-figures", "--bootstrap-resamples", "200")
    assert res.returncode == 0, res.stderr
    tex = (copy / "report" / "ablation.tex").read_text()
    assert "COIN w/o VAE & \\textbf{50.00 (0.00)}" in tex
    assert "COIN w/o VAE" not in (copy / "report" / "table1.tex").read_text()  # variants stay out of Table 1
    assert not (copy / "report" / "appendix_graph.tex").exists()


def test_store_says_how_methods_are_shown_and_a_plugin_row_gets_its_display_name(store, tmp_path):
    """methods.json (written by the run) labels and places rows; a plugin's display name labels its row;
    a store without the file (older than it) shows registry names, all in Table 1, with a warning."""
    table = json.loads((store / "methods.json").read_text())
    assert table["methods"]["coin"] == {"display_name": "COIN", "table_group": "table1", "table_rank": 6}
    assert table["methods"]["coin-no-vae"]["table_group"] == "ablation" and "traco" in table["methods"]
    from coin_sumo.bench.run import method_table

    template = ROOT / "examples" / "plugin_template.py"
    copy = tmp_path / "store"
    shutil.copytree(store, copy, ignore=shutil.ignore_patterns("checkpoint.pt", "report"))
    (copy / "methods.json").write_text(json.dumps(method_table([str(template)])))
    run = json.loads((copy / "run.json").read_text())
    run["methods"] = ["my-ddpg", "itd3", "coin"]
    (copy / "run.json").write_text(json.dumps(run))
    src, dst = copy / "jobs" / "itd3__bottleneck__seed0", copy / "jobs" / "my-ddpg__bottleneck__seed0"
    shutil.copytree(src, dst)
    pd.read_csv(dst / "test_episodes.csv").assign(method="my-ddpg").to_csv(dst / "test_episodes.csv", index=False)
    res = cli("report", str(copy), "--no-figures", "--bootstrap-resamples", "200", "--against", "my-ddpg")
    assert res.returncode == 0, res.stderr
    tex = (copy / "report" / "table1.tex").read_text()
    labels = [ln.split(" &")[0] for ln in tex.splitlines() if " & " in ln and ln.split(" &")[0] in
              ("ITD3", "COIN", "MyDDPG", "my-ddpg", "itd3", "coin")]
    assert labels == ["ITD3", "COIN", "MyDDPG"]  # the paper's rows in its order, then the plugin's
    assert "MyDDPG" in (copy / "report" / "stats.tex").read_text()
    (copy / "methods.json").unlink()
    res = cli("report", str(copy), "--no-figures", "--bootstrap-resamples", "200", "--against", "my-ddpg")
    assert res.returncode == 0 and "warning: no methods.json" in res.stderr
    tex = (copy / "report" / "table1.tex").read_text()
    assert "my-ddpg &" in tex and "itd3 &" in tex and "MyDDPG" not in tex  # names, in the run's order


@pytest.mark.parametrize("cfg,words", [
    ({"update_schedule": "per_agent", "gradient_steps": 1, "update_every": 1},
     "one critic step per agent transition (Algorithm 1)"),
    ({"update_schedule": "per_env_step", "gradient_steps": 4, "update_every": 1},
     "4 critic steps per env step, not Algorithm 1's one per agent transition"),
    ({"update_schedule": "per_env_step", "gradient_steps": 1, "update_every": 2},
     "one critic step every 2 env steps, not Algorithm 1's one per agent transition")])
def test_the_update_schedule_is_said_in_words(cfg, words):
    from coin_sumo.report.data import schedule_words

    assert schedule_words(cfg) == words
