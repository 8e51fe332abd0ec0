"""The README's commands run as written, at a tiny size, so that they stay true.

Every fenced block of README.md is read in order: a ```bash block is split into commands (``\\``
continuations joined, ``&&`` chains split, comments dropped), a ```toml block whose first line names a
file (``# my/grid.toml: ...``) is written there, a ```python block is executed. They run in a scratch
folder laid out as a checkout is (``data/`` and ``examples/`` linked in; a store that a ``report`` names
and no command made is a copy of the committed ``results/reference-smoke``), all in ONE child process
(``coin-bench`` through ``coin_sumo.cli.main``, so the interpreter and torch start once). Each command
gets the smallest overrides that keep its meaning (RULES): ``run`` only plans (``--dry-run``), ``train``
trains 40 env steps of 4 agents on 30-step episodes, ``perf`` measures 30 steps, ``report`` writes no
figures. What cannot run here is listed in SKIP with its reason (reported as skipped tests); a README
command that matches neither fails, so a new command in the README needs a rule here.
"""
from __future__ import annotations

import contextlib
import io
import json
import os
import re
import shlex
import shutil
import subprocess
import sys
import traceback
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"

#: commands that are not run here, by their first words, and why
SKIP = {
    ("pip", "install"): "installs packages: the tests run in the installed environment",
    ("python", "-m", "pytest"): "the test suite itself",
    ("python", "tests/plant_bugs.py"): "reruns the suite once per planted bug (many minutes); docs/testing.md",
}
#: overrides appended per coin-bench subcommand (argparse keeps the last value of a repeated option)
RULES = {
    "list": [],
    "run": ["--dry-run"],
    "train": ["--steps", "40", "--num-agents", "4", "--env", "horizon=30"],
    "report": ["--no-figures"],
    "perf": ["--steps", "30"],
}
#: shell tools the README uses, run as they are
TOOLS = {"mkdir", "cp", "netgenerate"}
#: a placeholder in the README that a reader replaces
PLACEHOLDERS = {"HOST:PORT": "127.0.0.1:6379", "STORAGE_URI": "checkpoint-storage"}


def blocks(md: str) -> list[tuple[str, str]]:
    return re.findall(r"^```(\w+)\n(.*?)^```", md, re.S | re.M)


def commands(block: str) -> list[list[str]]:
    """One argv per command of a bash block."""
    out = []
    for line in block.replace("\\\n", " ").splitlines():
        words = shlex.split(line, comments=True)
        while words:
            cut = words.index("&&") if "&&" in words else len(words)
            out.append(words[:cut])
            words = words[cut + 1:]
    return [w for w in out if w]


def skip_reason(argv: list[str]) -> str | None:
    for prefix, why in SKIP.items():
        if tuple(argv[:len(prefix)]) == prefix:
            return why
    if argv[:2] == ["coin-bench", "perf"]:
        only = argv[argv.index("--only") + 1] if "--only" in argv else "env,methods"  # perf's default
        if "methods" in only.split(","):
            return "times every method's update and training rate: minutes"
    return None


def plan(md: str) -> tuple[list[dict], list[tuple[str, str]]]:
    """(steps to run, [(command, why skipped)]); a command without a rule raises ValueError."""
    steps, skipped = [], []
    for lang, body in blocks(md):
        if lang == "toml":
            m = re.match(r"# (\S+\.toml):", body)
            if m:
                steps.append({"kind": "file", "path": m.group(1), "text": body})
        elif lang == "python":
            steps.append({"kind": "python", "code": body})
        elif lang == "bash":
            for argv in commands(body):
                text = " ".join(argv)
                why = skip_reason(argv)
                if why:
                    skipped.append((text, why))
                elif argv[0] in TOOLS:
                    steps.append({"kind": "tool", "argv": argv, "text": text})
                elif argv[0] == "coin-bench" and len(argv) > 1 and argv[1] in RULES:
                    args = [PLACEHOLDERS.get(a, a) for a in argv[1:]]
                    if "--dry-run" in args and argv[1] == "run":
                        args = [a for a in args if a != "--dry-run"]
                    rule = RULES[argv[1]]
                    if argv[1] == "train" and "--preset" in argv:  # a preset's scenario has its own agent count
                        rule = [a for a in rule if a not in ("--num-agents", "4")]
                    steps.append({"kind": "cli", "argv": args + rule, "text": text})
                else:
                    raise ValueError(f"no rule in tests/test_readme.py for the README command: {text}")
    return steps, skipped


def _store_of_report(argv: list[str]) -> str:
    return next(a for a in argv[1:] if not a.startswith("-"))


def drive(steps: list[dict], reference: Path) -> list[dict]:
    """Run the steps in order in this process (the child); one result per step."""
    from coin_sumo.cli import main

    results = []
    for step in steps:
        out, err, rc = io.StringIO(), io.StringIO(), 0
        try:
            with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
                if step["kind"] == "file":
                    Path(step["path"]).parent.mkdir(parents=True, exist_ok=True)
                    Path(step["path"]).write_text(step["text"])
                elif step["kind"] == "python":
                    exec(compile(step["code"], "README.md", "exec"), {"__name__": "__readme__"})
                elif step["kind"] == "tool":
                    argv = list(step["argv"])
                    argv[0] = shutil.which(argv[0]) or argv[0]
                    res = subprocess.run(argv, capture_output=True, text=True)
                    rc = res.returncode
                    err.write(res.stderr)
                else:
                    argv = step["argv"]
                    if argv[0] == "report" and not Path(_store_of_report(argv)).exists():
                        shutil.copytree(reference, _store_of_report(argv))
                    try:
                        rc = main(argv)
                    except SystemExit as exc:  # argparse refusing the command
                        rc = exc.code if isinstance(exc.code, int) else 1
        except Exception:
            rc = 1
            err.write(traceback.format_exc())
        results.append({"step": step.get("text", step["kind"]), "rc": rc, "stderr": err.getvalue()[-1500:]})
    return results


try:
    STEPS, SKIPPED = plan(README.read_text())
except ValueError:  # test_every_readme_command_has_a_rule names the command
    STEPS, SKIPPED = [], []


def test_every_readme_command_has_a_rule():
    steps, skipped = plan(README.read_text())
    assert steps and skipped
    assert any(s["kind"] == "cli" and s["argv"][0] == "train" for s in steps)


def test_a_command_without_a_rule_is_refused():
    with pytest.raises(ValueError, match="no rule.*rm -rf results"):
        plan("```bash\ncoin-bench list\nrm -rf results\n```\n")
    assert [s["argv"] for s in plan("```bash\nmkdir -p my && coin-bench list   # the methods\n```\n")[0]] == \
        [["mkdir", "-p", "my"], ["list"]]


@pytest.mark.parametrize("command,why", SKIPPED, ids=[c for c, _ in SKIPPED])
def test_readme_command_not_run_here(command, why):
    pytest.skip(f"{command}: {why}")


def test_runs_that_write_a_store_name_stores_of_their_own():
    """Two `coin-bench run` commands of the README that would write one store with different plans: the second
    would be refused (a store holds one config). A run without --out writes results/<profile>."""
    from coin_sumo.cli import build_parser

    stores: dict[str, dict] = {}
    for step in STEPS:
        if step["kind"] != "cli" or step["argv"][0] != "run" or "--dry-run" in step["text"].split():
            continue
        ns = vars(build_parser().parse_args(step["argv"][:-len(RULES["run"])]))
        out = ns.pop("out") or f"results/{Path(str(ns['profile'])).stem}"
        plan_args = {k: v for k, v in ns.items() if k not in ("func", "dry_run")}
        assert stores.setdefault(out, plan_args) == plan_args, f"two different runs write {out}: {stores[out]}, {plan_args}"
    assert stores


def test_the_readme_commands_run(tmp_path):
    for name in ("data", "examples"):
        (tmp_path / name).symlink_to(ROOT / name)
    plan_file = tmp_path / "plan.json"
    plan_file.write_text(json.dumps(STEPS))
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]),
           "OMP_NUM_THREADS": "1", "NUMBA_NUM_THREADS": "1"}
    assert STEPS, "README.md has a command without a rule (test_every_readme_command_has_a_rule)"
    res = subprocess.run([sys.executable, __file__, str(plan_file), str(ROOT / "results" / "reference-smoke")],
                         cwd=tmp_path, env=env, capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr[-3000:]
    results = json.loads((tmp_path / "plan.json.results").read_text())
    failed = [r for r in results if r["rc"] != 0]
    assert not failed, "\n\n".join(f"README command failed (rc {r['rc']}): {r['step']}\n{r['stderr']}" for r in failed)
    assert len(results) == len(STEPS)
    # the grid the README builds has the 3.5 m lanes its next section asks for
    nets = [Path(s["argv"][s["argv"].index("-o") + 1]) for s in STEPS if s["kind"] == "tool" and s["argv"][0] == "netgenerate"]
    assert nets
    for net in nets:
        widths = {float(lane.get("width", "3.2")) for lane in ET.parse(tmp_path / net).iter("lane")
                  if not lane.get("id", "").startswith(":")}
        assert widths == {3.5}, f"{net}: lane widths {widths}"
    # the commands that train wrote what the README says they do
    for step in STEPS:
        if step["kind"] == "cli" and step["argv"][0] == "train":
            out = tmp_path / step["argv"][step["argv"].index("--out") + 1]
            assert (out / "checkpoint.pt").exists() and (out / "train_log.csv").exists(), step["text"]


if __name__ == "__main__":  # the child: run the plan, write the results beside it
    import torch

    torch.set_num_threads(1)
    _plan = Path(sys.argv[1])
    _results = drive(json.loads(_plan.read_text()), Path(sys.argv[2]))
    Path(str(_plan) + ".results").write_text(json.dumps(_results))
