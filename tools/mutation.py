"""Mutation testing of the core with mutmut 3, one module at a time (docs/mutation.md).

mutmut reads its settings from the ``pyproject.toml`` of the directory it runs in, and each module
here is tested by its own small set of tests, so every module gets a directory of its own,
``.mutation/<module>/``: links to the sources, tests and networks, a generated ``pyproject.toml``, and
mutmut's state (``mutants/``, kept between runs, so a rerun continues where the last one stopped and
only re-runs mutants whose function changed). mutmut skips decorated functions, so the numba kernels' entry
(``kernels``) gets a real copy of ``coin_sumo/`` in which ``env/kernels.py`` has its ``@njit(cache=True)`` lines
moved to the file's end, and runs with ``NUMBA_DISABLE_JIT=1`` (plain Python: no mutant is compiled).

    python tools/mutation.py stats              # run (or continue) one module
    python tools/mutation.py stats --results    # list the mutants that survived
    python tools/mutation.py stats --show NAME  # the diff of one mutant

mutmut must be installed (``pip install -e .[mutation]``, best in a venv); the test suite does not need it.
Pin it to a core with ``taskset -c 1``: every mutant is a fork of the process that ran the tests once.
"""
from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
WORK = ROOT / ".mutation"
#: what every per-module directory links to (the tests find networks/ next to the package)
LINKS = ("coin_sumo", "baselines", "tests", "networks", "data", "examples")


@dataclass(frozen=True)
class Module:
    """One piece of the pass: the files mutated, the tests that cover them, and which functions."""

    files: tuple[str, ...]  #: files mutated (glob patterns relative to the repository root)
    tests: tuple[str, ...]  #: pytest node ids or files: the tests that cover these files
    names: tuple[str, ...] = ()  #: mutmut mutant-name globs to restrict to (empty: every function)
    #: numba files: run in pure-Python mode (``NUMBA_DISABLE_JIT=1``) on a copy of the package in which these
    #: files' ``@njit(cache=True)`` decorators are moved to the end of the file (mutmut skips decorated functions)
    unjit: tuple[str, ...] = ()


#: the kernels' subset (constructed situations on the real env, and the kernels called directly)
KERNEL_TESTS = ("tests/test_kernels.py", "tests/test_outcomes.py", "tests/test_observation.py", "tests/test_reward.py")

MODULES: dict[str, Module] = {
    "stats": Module(("coin_sumo/stats.py",), ("tests/test_stats.py",)),
    "reward": Module(("coin_sumo/env/env.py",), ("tests/test_reward.py", "tests/test_outcomes.py"),
                     ("coin_sumo.env.env.xǁ*ǁ_outcomes_and_rewards__mutmut_*",
                      "coin_sumo.env.env.xǁ*ǁ_answer__mutmut_*")),
    "coin": Module(("coin_sumo/coin/coin.py",), ("tests/test_coin_equations.py",),
                   ("coin_sumo.coin.coin.x_coin_actor_loss__mutmut_*",
                    *(f"coin_sumo.coin.coin.xǁCOINǁ{f}__mutmut_*" for f in
                      ("graph_inputs", "_others_next_actions", "targets", "critic_loss", "actor_terms",
                       "actor_loss")))),
    "coin-networks": Module(("coin_sumo/coin/networks.py",), ("tests/test_coin_equations.py",
                                                              "tests/test_coin_networks.py")),
    # the three scenario runs are smoke tests (SUMO, tens of seconds each): left out of the mutants' subset; the
    # core's options (update schedule, observation normalisation, bf16) have their tests in files of their own
    "td3": Module(("coin_sumo/methods/td3.py",), ("tests/test_itd3.py", "tests/test_update_schedule.py",
                                                  "tests/test_obs_norm.py", "tests/test_precision.py",
                                                  "-k", "not each_scenario")),
    "ppo": Module(("baselines/ppo_common.py",), ("tests/test_ppo_common.py",)),
    "copo": Module(("baselines/copo.py",), ("tests/test_copo.py",)),
    # the env's numba kernels, run as plain Python (no mutant is compiled); constructed situations only
    "kernels": Module(("coin_sumo/env/kernels.py",), KERNEL_TESTS, unjit=("coin_sumo/env/kernels.py",)),
}


def _toml_list(xs: tuple[str, ...] | list[str]) -> str:
    return "[" + ", ".join(f'"{x}"' for x in xs) + "]"


JIT_LINE = "@njit(cache=True)"


def unjit(src: str) -> str:
    """The same module with each ``@njit(cache=True)`` moved from its function to the file's end, as
    ``name = njit(cache=True)(name)``: the same program, whose functions mutmut mutates (it skips decorated ones)."""
    import re

    lines = src.splitlines(keepends=True)
    out, names = [], []
    for i, line in enumerate(lines):
        if line.strip() == JIT_LINE:
            m = re.match(r"def (\w+)\(", lines[i + 1]) if i + 1 < len(lines) else None
            if line != JIT_LINE + "\n" or m is None:
                raise SystemExit(f"tools/mutation.py: line {i + 1}: {JIT_LINE} not on a top-level function")
            names.append(m.group(1))
            continue
        out.append(line)
    if not names:
        raise SystemExit(f"tools/mutation.py: no {JIT_LINE} to move")
    text = "".join(out)
    if not text.endswith("\n"):
        text += "\n"
    return text + "\n\n# the decorators, applied after mutmut's rewrite (tools/mutation.py)\n" + "".join(
        f"{n} = njit(cache=True)({n})\n" for n in names)


def _sync_copy(src: Path, dst: Path, transformed: dict[Path, str]) -> None:
    """``dst`` made a copy of the package ``src`` (mtimes kept, so mutmut re-mutates only what changed), with the
    files of ``transformed`` given the text there (rewritten only when it changes); files gone from ``src`` removed."""
    if dst.is_symlink():
        dst.unlink()
    want = set()
    for f in src.rglob("*"):
        rel = f.relative_to(src)
        if "__pycache__" in rel.parts or not f.is_file():
            continue
        want.add(rel)
        g = dst / rel
        g.parent.mkdir(parents=True, exist_ok=True)
        if f in transformed:
            if not g.exists() or g.read_text() != transformed[f]:  # written only when it changes
                g.write_text(transformed[f])
        elif not g.exists() or g.stat().st_mtime != f.stat().st_mtime or g.stat().st_size != f.stat().st_size:
            shutil.copy2(f, g)
    for g in sorted(dst.rglob("*"), reverse=True):
        rel = g.relative_to(dst)
        if "__pycache__" in rel.parts:
            continue
        if g.is_file() and rel not in want:
            g.unlink()


def prepare(name: str) -> Path:
    """The module's directory with its links and mutmut settings (the state in it is left alone)."""
    mod = MODULES[name]
    here = WORK / name
    here.mkdir(parents=True, exist_ok=True)
    copied = {Path(f).parts[0] for f in mod.unjit}
    for link in LINKS:
        p = here / link
        if link in copied:
            files = [ROOT / f for f in mod.unjit]
            _sync_copy(ROOT / link, p, {f: unjit(f.read_text()) for f in files})
        elif not p.is_symlink():
            p.symlink_to(ROOT / link)
    (here / "pyproject.toml").write_text(f"""\
[tool.mutmut]
source_paths = ["coin_sumo", "baselines"]
only_mutate = {_toml_list(mod.files)}
pytest_add_cli_args_test_selection = {_toml_list(mod.tests)}
pytest_add_cli_args = ["-p", "no:cacheprovider", "-q", "-x"]
also_copy = ["networks", "data", "examples"]
# one fork per mutant from the process that ran the tests once; mutants run one at a time
process_isolation = "fork"

[tool.pytest.ini_options]
testpaths = ["tests"]
addopts = '-m "not lint"'
markers = ["lint: checks of the source's and docs' form"]
""")
    return here


def _functions(path: Path) -> dict[str, str]:
    """Every top-level function and method of mutmut's mutated copy of a file, by name."""
    import ast

    src = path.read_text()
    lines = src.splitlines()
    out = {}
    for node in ast.walk(ast.parse(src)):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)) and "__mutmut_" in node.name:
            body = "\n".join(lines[node.lineno - 1:node.end_lineno])
            out[node.name] = body.replace(node.name, "f", 1)
    return out


def survivors(name: str) -> int:
    """Each surviving mutant (exit code 0: its tests passed) with its diff, from mutmut's state files."""
    import difflib
    import json

    here = WORK / name / "mutants"
    n = 0
    for meta in sorted(here.rglob("*.py.meta")):
        codes = json.loads(meta.read_text())["exit_code_by_key"]
        funcs = _functions(meta.with_suffix(""))
        for key, code in codes.items():
            if code != 0:
                continue
            n += 1
            short = key.rsplit(".", 1)[-1] if "ǁ" not in key else key.split(".")[-1]
            base, num = short.rsplit("__mutmut_", 1)
            orig, mut = funcs.get(base + "__mutmut_orig", ""), funcs.get(short, "")
            diff = [ln for ln in difflib.unified_diff(orig.splitlines(), mut.splitlines(), lineterm="", n=0)
                    if ln[:1] in "+-" and ln[:3] not in ("+++", "---")]
            print(f"== {key}")
            print("\n".join(diff))
    print(f"{n} survivors")
    return 0


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("module", choices=sorted(MODULES))
    p.add_argument("--results", action="store_true", help="list the surviving mutants")
    p.add_argument("--survivors", action="store_true", help="print every survivor's diff")
    p.add_argument("--show", metavar="MUTANT", help="print one mutant's diff")
    p.add_argument("--fresh", action="store_true", help="forget the module's state and start over")
    p.add_argument("names", nargs="*", help="mutant-name globs (default: the module's own restriction)")
    a = p.parse_args(argv)
    if a.survivors:
        return survivors(a.module)
    mutmut = shutil.which("mutmut") or str(Path(sys.executable).parent / "mutmut")
    if not Path(mutmut).exists():
        print("tools/mutation.py: mutmut is not installed (pip install -e '.[mutation]')", file=sys.stderr)
        return 2
    if a.fresh:
        shutil.rmtree(WORK / a.module, ignore_errors=True)
    here = prepare(a.module)
    # numba's workqueue threading layer: each mutant is a fork of a process that already ran COIN's parallel
    # kernels, and the OpenMP layer, numba's first choice where it is installed, refuses that (its forked child
    # raises SIGTERM on itself at the first parallel kernel, which mutmut counts as a "suspicious" mutant)
    env = {**os.environ, "PYTHONPATH": "", "OMP_NUM_THREADS": "1", "NUMBA_NUM_THREADS": "1",
           "NUMBA_THREADING_LAYER": "workqueue"}
    if MODULES[a.module].unjit:  # njit is the identity: mutmut's trampolines work and no mutant is compiled
        env["NUMBA_DISABLE_JIT"] = "1"
    if a.results:
        cmd = [mutmut, "results"]
    elif a.show:
        cmd = [mutmut, "show", a.show]
    else:
        cmd = [mutmut, "run", "--max-children", "1", *(a.names or MODULES[a.module].names)]
    return subprocess.run(cmd, cwd=here, env=env).returncode


if __name__ == "__main__":
    sys.exit(main())
