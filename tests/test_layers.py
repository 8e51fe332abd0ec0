"""The package's imports point one way (docs/design.md section 1), read from the source with ast.

Every ``import`` and ``from ... import`` of every module in ``coin_sumo/`` and ``baselines/``, at module
level and inside functions alike (not those under ``if TYPE_CHECKING:``, which never run), is resolved
to the module it names. Each module has a layer; a module
may import only its own layer or lower ones (scenario -> sim -> env -> rollout -> training -> bench ->
stats -> report -> cli), methods import only the Method contract's own modules and the bottom helpers,
the report reads files and so imports no simulator, env, rollout, training or method code, and the whole
graph has no cycle (none is exempt). Adding an import that breaks one of these fails here, naming the file and the import.
"""
from __future__ import annotations

import ast
import functools
from pathlib import Path

import pytest

#: the source's form, not its behaviour: a lint step (``python -m pytest -q -m lint``; .ci/run runs it)
pytestmark = pytest.mark.lint

ROOT = Path(__file__).resolve().parents[1]

#: (module prefix, layer): the longest matching prefix gives a module's layer
LAYERS = (
    ("coin_sumo.atomic", "base"), ("coin_sumo.metrics", "base"), ("coin_sumo.names", "base"),
    ("coin_sumo.threads", "base"), ("coin_sumo.precision", "base"),
    ("coin_sumo.scenarios", "scenario"), ("coin_sumo.scenario_file", "scenario"), ("coin_sumo.netfile", "scenario"),
    ("coin_sumo.sim", "sim"),
    ("coin_sumo", "env"),  # the package itself: make_env
    ("coin_sumo.env", "env"),
    ("coin_sumo.scripted", "env users"), ("coin_sumo.vector", "env users"), ("coin_sumo.wrappers", "env users"),
    ("coin_sumo.methods", "methods"), ("coin_sumo.coin", "methods"), ("baselines", "methods"),
    ("coin_sumo.rollout", "rollout"),
    ("coin_sumo.train", "training"), ("coin_sumo.evaluate", "training"),
    ("coin_sumo.bench", "bench"), ("coin_sumo.fcd", "bench"),  # `coin-bench replay` re-runs a job's test episode
    ("coin_sumo.stats", "stats"),
    ("coin_sumo.report", "report"),
    ("coin_sumo.cli", "cli"),
)
#: the data flow, left to right; methods sit beside it (see METHODS_MAY_IMPORT)
RANK = {layer: k for k, layer in enumerate(
    ("base", "scenario", "sim", "env", "env users", "methods", "rollout", "training", "bench", "stats", "report", "cli"))}
#: a method never touches the simulator or the env (it gets JointFrames) and knows nothing downstream
METHODS_MAY_IMPORT = {"base", "methods"}
#: the report reads the results store's files only
REPORT_MUST_NOT_IMPORT = {"sim", "env", "env users", "methods", "rollout", "training"}


def _modules() -> dict[str, Path]:
    out = {}
    for base in ("coin_sumo", "baselines"):
        for path in (ROOT / base).rglob("*.py"):
            parts = list(path.relative_to(ROOT).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            out[".".join(parts)] = path
    return out


def _resolve(name: str, known: dict[str, Path]) -> str | None:
    """The known module ``name`` is, or the longest known package it is inside (None: not ours)."""
    while name and name not in known:
        name = name.rpartition(".")[0]
    return name or None


def _runtime_nodes(tree: ast.AST):
    """Every node of ``tree`` except those under ``if TYPE_CHECKING:`` (imports for type hints only)."""
    stack = [tree]
    while stack:
        node = stack.pop()
        yield node
        for child in ast.iter_child_nodes(node):
            if isinstance(child, ast.If) and ast.unparse(child.test) in ("TYPE_CHECKING", "typing.TYPE_CHECKING"):
                stack.extend(child.orelse)
                continue
            stack.append(child)


def import_graph() -> dict[str, set[str]]:
    """Module -> the package modules it imports (anywhere in its file), from its source (a fresh copy)."""
    return {m: set(t) for m, t in _import_graph().items()}


@functools.lru_cache(maxsize=1)
def _import_graph() -> dict[str, frozenset[str]]:
    known = _modules()
    graph: dict[str, frozenset[str]] = {}
    for mod, path in known.items():
        edges = set()
        for node in _runtime_nodes(ast.parse(path.read_text(), str(path))):
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                names = [f"{node.module}.{a.name}" for a in node.names]
            for n in names:
                target = _resolve(n, known)
                if target is not None and target != mod:
                    edges.add(target)
        graph[mod] = frozenset(edges)
    return graph


def layer_of(mod: str) -> str:
    best = max((p for p, _ in LAYERS if mod == p or mod.startswith(p + ".")), key=len)
    return dict(LAYERS)[best]


def violations(graph: dict[str, set[str]]) -> list[str]:
    """Every import that goes against the layering, as 'module imports target (layer -> layer)'."""
    bad = []
    for mod, targets in sorted(graph.items()):
        src = layer_of(mod)
        for t in sorted(targets):
            dst = layer_of(t)
            why = None
            if src == "methods" and dst not in METHODS_MAY_IMPORT:
                why = "a method imports only the contract's modules and the bottom helpers"
            elif src == "report" and dst in REPORT_MUST_NOT_IMPORT:
                why = "the report reads files; it runs nothing"
            elif dst == "methods" and src in ("base", "scenario", "sim", "env", "env users"):
                why = "the env and the layers under it know nothing of methods"
            elif dst != "methods" and src != "methods" and RANK[dst] > RANK[src]:
                why = "an import against the data flow"
            if why:
                bad.append(f"{mod} imports {t} ({src} -> {dst}): {why}")
    return bad


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The import cycles of the graph (one path per cycle found by depth-first search)."""
    found, state = [], {}

    def visit(m: str, path: list[str]) -> None:
        state[m] = 1
        for t in sorted(graph.get(m, ())):
            if state.get(t) == 1:
                found.append(path[path.index(t):] + [t])
            elif t not in state:
                visit(t, path + [t])
        state[m] = 2

    for m in sorted(graph):
        if m not in state:
            visit(m, [m])
    return found


def test_every_module_has_a_layer():
    for mod in _modules():
        assert layer_of(mod) in RANK, mod


def test_imports_point_one_way():
    bad = violations(import_graph())
    assert not bad, "\n".join(bad)


def test_no_import_cycle():
    found = cycles(import_graph())
    assert not found, "\n".join(" -> ".join(c) for c in found)


@pytest.mark.parametrize("mod, target, message", [
    ("coin_sumo.env.env", "coin_sumo.bench.store", "against the data flow"),
    ("coin_sumo.scenarios", "coin_sumo.sim.netgen", "against the data flow"),  # the last debt, paid
    ("coin_sumo.sim.sumo", "coin_sumo.methods.base", "know nothing of methods"),
    ("coin_sumo.methods.td3", "coin_sumo.sim.sumo", "a method imports only"),
    ("baselines.itd3", "coin_sumo.env.env", "a method imports only"),
    ("coin_sumo.report.data", "coin_sumo.rollout", "the report reads files"),
    ("coin_sumo.report.figures", "coin_sumo.train", "the report reads files"),
    ("coin_sumo.train", "coin_sumo.bench.run", "against the data flow"),
    ("coin_sumo.rollout", "coin_sumo.evaluate", "against the data flow"),
    ("coin_sumo.bench.jobs", "coin_sumo.report.latents", "against the data flow"),
])
def test_an_added_import_against_the_layers_is_caught(mod, target, message):
    graph = import_graph()
    assert not any(v.startswith(f"{mod} imports {target} ") for v in violations(graph))
    graph[mod].add(target)
    assert any(v.startswith(f"{mod} imports {target} ") and message in v for v in violations(graph))


def test_type_checking_imports_do_not_count():
    tree = ast.parse("from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    import coin_sumo.train\n"
                     "else:\n    import coin_sumo.rollout\nimport coin_sumo.atomic\n")
    names = {a.name for n in _runtime_nodes(tree) if isinstance(n, ast.Import) for a in n.names}
    assert names == {"coin_sumo.rollout", "coin_sumo.atomic"}


def test_an_added_cycle_is_caught():
    graph = import_graph()
    graph["coin_sumo.rollout"].add("coin_sumo.train")  # train imports rollout: now both ways
    assert any({"coin_sumo.rollout", "coin_sumo.train"} <= set(c) for c in cycles(graph))


def test_imports_inside_functions_count():
    """The old evaluate <-> train cycle went through a function-level import; the graph sees those."""
    graph = import_graph()
    assert "coin_sumo.rollout" in graph["coin_sumo.bench.latents"]  # imported inside collect_latents
    assert "coin_sumo.bench.latents" in graph["coin_sumo.bench.jobs"]  # imported inside _run_job


#: the longest function body the package allows (docs/design.md: one job per function, readable top to bottom)
MAX_FUNCTION_LINES = 80


def long_functions(source: str, limit: int = MAX_FUNCTION_LINES) -> list[tuple[str, int]]:
    """(name, lines) of every function or method in ``source`` longer than ``limit`` lines, decorators excluded."""
    return [(n.name, n.end_lineno - n.lineno + 1) for n in ast.walk(ast.parse(source))
            if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef)) and n.end_lineno - n.lineno + 1 > limit]


def test_no_function_is_longer_than_80_lines():
    found = {str(f.relative_to(ROOT)): long for pkg in ("coin_sumo", "baselines") for f in sorted((ROOT / pkg).rglob("*.py"))
             if (long := long_functions(f.read_text()))}
    assert not found, found
    body = "\n".join(f"    x{i} = {i}" for i in range(MAX_FUNCTION_LINES))  # 1 def line + 80 = 81 lines: caught
    assert long_functions(f"def f():\n{body}\n") == [("f", MAX_FUNCTION_LINES + 1)]
    assert long_functions(f"def f():\n{body[:body.rindex(chr(10))]}\n") == []
