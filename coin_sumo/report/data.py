"""Reading a results store for the report: only files in the store, finished jobs only, the rest reported.

A job counts as finished when its ``result.json`` exists (the run writes it last, atomically). Jobs the
run config plans but that are not finished (failed, interrupted, pending, running) are listed with their
manifest state and error so the report can say which, and mark the rows they would have fed.
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pandas as pd

METRICS: tuple[tuple[str, str, str], ...] = (
    # key, column title (the paper's), direction: "up" = higher is better
    ("success_rate", "Success Rate", "up"),
    ("off_road_rate", "Off-Road Rate", "down"),
    ("collision_rate", "Collision Rate", "down"),
    ("efficiency", "Efficiency", "up"),
    ("safety", "Safety", "up"),
    ("avg_travel_steps", "Average Travel Steps", "down"),
)
METRIC_KEYS = tuple(m[0] for m in METRICS)
DIRECTION = {k: d for k, _, d in METRICS}
TITLE = {k: t for k, t, _ in METRICS}

#: Table 1's row order and the paper's names; other methods follow in run order under their own names
DISPLAY = {
    "ippo": "IPPO", "mfpo": "MFPO", "cppo": "CPPO", "copo": "CoPO", "itd3": "ITD3", "traco": "TraCo",
    "coin": "COIN", "coin-no-gat": "COIN w/o GAT", "coin-no-vae": "COIN w/o VAE",
    "coin-no-vae-gat": "COIN w/o VAE+GAT", "coin-attn-local": "COIN (attention)",
    "coin-sparse-graph": "COIN (sparse graph)", "coin-gcn": "COIN (GCN)", "coin-sage": "COIN (GraphSAGE)",
}
ORDER = list(DISPLAY)


class ReportError(RuntimeError):
    """The report cannot be made from this input (the message is one line)."""


def known_method_names() -> list[str]:
    """Registered method names from the package entry points (read without importing torch), plus the paper's."""
    import importlib.metadata

    names = {ep.name for ep in importlib.metadata.entry_points(group="coin_sumo.methods")}
    return sorted(names | set(ORDER))


def display_name(method: str) -> str:
    return DISPLAY.get(method, method)


def method_order(methods: list[str]) -> list[str]:
    """Paper order first (Table 1, then the ablations), unknown methods after in their given order."""
    known = [m for m in ORDER if m in methods]
    return known + [m for m in methods if m not in known]


@dataclass
class Job:
    id: str
    method: str
    scenario: str
    train_seed: int
    dir: Path
    state: str  #: "done" when result.json exists, else the manifest's state
    error: str = ""


@dataclass
class StoreData:
    """What the report reads from one store."""

    root: Path
    config: dict[str, Any]
    jobs: list[Job]
    episodes: pd.DataFrame  #: test_episodes.csv of every finished job
    sweep: pd.DataFrame  #: sweep.csv of every finished job (may be empty)
    train_logs: pd.DataFrame  #: train_log.csv of every finished job, with method/scenario/train_seed
    warnings: list[str] = field(default_factory=list)

    @property
    def methods(self) -> list[str]:
        return method_order(list(self.config.get("methods", [])))

    @property
    def scenarios(self) -> list[str]:
        """The run's scenarios in the paper's order (intersection, roundabout, bottleneck), others after."""
        from coin_sumo.scenarios import ALL_SCENARIOS

        given = list(self.config.get("scenarios", []))
        return [s for s in ALL_SCENARIOS if s in given] + [s for s in given if s not in ALL_SCENARIOS]

    def done(self, method: str | None = None, scenario: str | None = None) -> list[Job]:
        return [j for j in self.jobs if j.state == "done" and (method is None or j.method == method)
                and (scenario is None or j.scenario == scenario)]

    def unfinished(self) -> list[Job]:
        return [j for j in self.jobs if j.state != "done"]

    def incomplete_cells(self) -> dict[tuple[str, str], tuple[int, int]]:
        """(method, scenario) -> (finished jobs, planned jobs) where not all planned jobs finished."""
        out = {}
        for m in self.methods:
            for s in self.scenarios:
                planned = [j for j in self.jobs if j.method == m and j.scenario == s]
                done = [j for j in planned if j.state == "done"]
                if len(done) < len(planned):
                    out[(m, s)] = (len(done), len(planned))
        return out

    def initial_agents(self, scenario: str) -> int | None:
        """The initial agent count of the scenario's test episodes (the scenario default if none ran)."""
        e = self.episodes
        if not e.empty and "initial_agents" in e:
            v = e.loc[e["scenario"] == scenario, "initial_agents"].dropna()
            if len(v):
                return int(v.mode().iloc[0])
        try:
            from coin_sumo.scenarios import get_scenario

            return get_scenario(scenario).default_agents
        except ValueError:
            return None


def _read_csv(path: Path, warnings: list[str]) -> pd.DataFrame | None:
    try:
        return pd.read_csv(path)
    except (OSError, pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError) as exc:
        warnings.append(f"unreadable {path.name} in {path.parent.name}: {type(exc).__name__}")
        return None


def load_store(root: str | Path) -> StoreData:
    """Read a store written by ``coin-bench run``; raise ReportError (one line) if ``root`` is not one."""
    root = Path(root)
    if not root.exists():
        raise ReportError(f"{root} does not exist")
    if not root.is_dir():
        raise ReportError(f"{root} is not a results store (not a folder)")
    cfg_path, man_path = root / "run.json", root / "manifest.json"
    if not cfg_path.exists() or not (root / "jobs").is_dir() and not man_path.exists():
        raise ReportError(f"{root} is not a results store (no run.json / manifest.json written by coin-bench run)")
    try:
        config = json.loads(cfg_path.read_text())
        manifest = json.loads(man_path.read_text()) if man_path.exists() else {"jobs": {}}
    except (OSError, json.JSONDecodeError) as exc:
        raise ReportError(f"{root} has an unreadable run.json or manifest.json ({type(exc).__name__})") from None
    if not isinstance(config, dict) or "methods" not in config or "protocol" not in config:
        raise ReportError(f"{root}/run.json is not a coin-bench run config (no methods / protocol)")

    from coin_sumo.bench.store import job_id

    warnings: list[str] = []
    jobs: list[Job] = []
    for method in config["methods"]:
        for scenario in config.get("scenarios", []):
            for seed in config["protocol"].get("train_seeds", []):
                jid = job_id(method, scenario, seed)
                d = root / "jobs" / jid
                entry = manifest.get("jobs", {}).get(jid, {})
                state = "done" if (d / "result.json").exists() else entry.get("state", "pending")
                if state == "done" and not (d / "test_episodes.csv").exists():
                    state, entry = "failed", {"error": "result.json without test_episodes.csv"}
                jobs.append(Job(jid, method, scenario, int(seed), d, state, str(entry.get("error") or "")))

    frames, sweeps, logs = [], [], []
    for j in jobs:
        if j.state != "done":
            continue
        ep = _read_csv(j.dir / "test_episodes.csv", warnings)
        if ep is None:
            j.state, j.error = "failed", "unreadable test_episodes.csv"
            continue
        frames.append(ep)
        if (j.dir / "sweep.csv").exists():
            sw = _read_csv(j.dir / "sweep.csv", warnings)
            if sw is not None:
                sweeps.append(sw)
        if (j.dir / "train_log.csv").exists():
            lg = _read_csv(j.dir / "train_log.csv", warnings)
            if lg is not None:
                logs.append(lg.assign(method=j.method, scenario=j.scenario, train_seed=j.train_seed))
    cat = lambda fs: pd.concat(fs, ignore_index=True) if fs else pd.DataFrame()  # noqa: E731
    return StoreData(root, config, jobs, cat(frames), cat(sweeps), cat(logs), warnings)


def read_reference(path: str | Path, known_methods: set[str] | None = None) -> pd.DataFrame:
    """A CSV of published numbers (method, scenario, metric, mean, std); ReportError on anything unknown.

    Methods must be registered coin-bench names (or in ``known_methods``), metrics one of the six metric
    keys, scenarios known scenario names: a typo would otherwise silently drop a published row.
    """
    from coin_sumo.scenarios import ALL_SCENARIOS

    path = Path(path)
    if not path.is_file():
        raise ReportError(f"reference file {path} does not exist")
    try:
        ref = pd.read_csv(path, comment="#", skipinitialspace=True)
    except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError) as exc:
        raise ReportError(f"reference file {path} is not a readable CSV ({type(exc).__name__})") from None
    need = ["method", "scenario", "metric", "mean", "std"]
    missing = [c for c in need if c not in ref.columns]
    if missing:
        raise ReportError(f"reference file {path} lacks column(s) {', '.join(missing)} (needs {', '.join(need)})")
    known_methods = set(known_methods or ()) | set(known_method_names())
    for col, known, what in (("method", known_methods, "method"), ("metric", set(METRIC_KEYS), "metric"),
                             ("scenario", set(ALL_SCENARIOS), "scenario")):
        bad = [(i, v) for i, v in enumerate(ref[col].astype(str), start=2) if v not in known]
        if bad:
            line, value = bad[0]
            raise ReportError(f"reference file {path} line {line}: unknown {what} {value!r} "
                              f"(known: {', '.join(sorted(known))})")
    for col in ("mean", "std"):
        vals = pd.to_numeric(ref[col], errors="coerce")
        bad = vals.isna() & ref[col].notna()
        if bad.any():
            line = int(bad.to_numpy().nonzero()[0][0]) + 2
            raise ReportError(f"reference file {path} line {line}: {col} {ref[col].iloc[line - 2]!r} is not a number")
        ref[col] = vals
    dup = ref.duplicated(["method", "scenario", "metric"])
    if dup.any():
        r = ref[dup].iloc[0]
        raise ReportError(f"reference file {path}: {r['method']}/{r['scenario']}/{r['metric']} appears twice")
    return ref[need]


__all__ = ["DIRECTION", "DISPLAY", "METRICS", "METRIC_KEYS", "TITLE", "Job", "ReportError", "StoreData",
           "display_name", "load_store", "method_order", "read_reference"]
