"""Reading a results store for the report: only files in the store, finished jobs only, the rest reported.

A job counts as finished when its ``result.json`` exists (the run writes it last, atomically). Jobs the
run config plans but that are not finished (failed, interrupted, pending, running) are listed with their
manifest state and error so the report can say which, and mark the rows they would have fed.
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any

import pandas as pd

from coin_sumo.metrics import METRIC_KEYS as _RUN_METRIC_KEYS
from coin_sumo.metrics import SSM_KEYS as _RUN_SSM_KEYS
from coin_sumo.metrics import TTC_THRESHOLD

METRICS: tuple[tuple[str, str, str], ...] = (
    # key, column title (the paper's), direction: "up" = higher is better
    ("success_rate", "Success Rate", "up"),
    ("off_road_rate", "Off-Road Rate", "down"),
    ("collision_rate", "Collision Rate", "down"),
    ("efficiency", "Efficiency", "up"),
    ("safety", "Safety", "up"),
    ("avg_travel_steps", "Average Travel Steps", "down"),
)
METRIC_KEYS = tuple(m[0] for m in METRICS)  #: the six keys of coin_sumo.metrics, in Table 1's column order
if set(METRIC_KEYS) != set(_RUN_METRIC_KEYS):  # the report names exactly the metrics the run writes
    raise ImportError(f"report metrics {METRIC_KEYS} differ from coin_sumo.metrics {_RUN_METRIC_KEYS}")
#: SUMO's surrogate safety measures (test episodes of runs with ``test_env.ssm = true``): the table beside Table 1
SSM_METRICS: tuple[tuple[str, str, str], ...] = (
    ("min_ttc", "Min TTC (s)", "up"),
    ("ttc_conflicts", f"TTC Conflicts (under {TTC_THRESHOLD:g} s)", "down"),
    ("max_drac", "Max DRAC", "down"),  # m/s^2, said in the caption (the titles are typeset as LaTeX and HTML alike)
    ("min_pet", "Min PET (s)", "up"),
)
SSM_KEYS = tuple(m[0] for m in SSM_METRICS)
if SSM_KEYS != _RUN_SSM_KEYS:
    raise ImportError(f"report SSM metrics {SSM_KEYS} differ from coin_sumo.metrics {_RUN_SSM_KEYS}")
DIRECTION = {k: d for k, _, d in METRICS + SSM_METRICS}
TITLE = {k: t for k, t, _ in METRICS + SSM_METRICS}

METHODS_FILE = "methods.json"  #: the run's table of every registered method's display name, table group and rank


class ReportError(RuntimeError):
    """The report cannot be made from this input (the message is one line)."""


def known_method_names() -> list[str]:
    """Registered method names from the package entry points (read without importing torch)."""
    import importlib.metadata

    return sorted({ep.name for ep in importlib.metadata.entry_points(group="coin_sumo.methods")})


@dataclass
class MethodTable:
    """How the report labels and places each method: ``methods.json``, written by ``coin-bench run``
    from the classes' ``display_name``, ``table_group`` and ``table_rank`` (coin_sumo.methods.base).

    A method it does not know (a store older than the file, a reference row of a method unknown at
    run time) is shown under its registry name, in Table 1, after the known ones in its given order.
    """

    groups: list[str] = field(default_factory=list)  #: the table groups in the report's order
    info: dict[str, dict[str, Any]] = field(default_factory=dict)  #: name -> display_name, table_group, table_rank

    def display_name(self, method: str) -> str:
        return str(self.info.get(method, {}).get("display_name") or method)

    def group(self, method: str) -> str:
        return str(self.info.get(method, {}).get("table_group", "extra"))

    def order(self, methods: list[str]) -> list[str]:
        """Known methods by (table group, rank), the rest after in their given order."""
        known = [m for m in methods if m in self.info]
        key = {m: (self.groups.index(self.group(m)) if self.group(m) in self.groups else len(self.groups),
                   int(self.info[m].get("table_rank", 1000)), i) for i, m in enumerate(known)}
        return sorted(known, key=key.__getitem__) + [m for m in methods if m not in self.info]

    def in_group(self, group: str) -> list[str]:
        """Every method of the table (all registered at run time, not only the run's), in row order."""
        return self.order(sorted(m for m in self.info if self.group(m) == group))


def read_method_table(root: Path, warnings: list[str]) -> MethodTable:
    """The store's methods.json; missing (an older store) or unreadable: an empty table (names as labels)."""
    path = root / METHODS_FILE
    if not path.exists():
        warnings.append(f"no {METHODS_FILE} (a store from before it was written): methods are shown under their "
                        "registry names, all in Table 1; running the same coin-bench run command again writes it")
        return MethodTable()
    try:
        raw = json.loads(path.read_text())
        groups, info = raw["table_groups"], raw["methods"]
        if not (isinstance(groups, list) and all(isinstance(g, str) for g in groups) and isinstance(info, dict)):
            raise ValueError("not {table_groups: [...], methods: {...}}")
        good = {m: i for m, i in info.items() if isinstance(i, dict) and isinstance(i.get("display_name"), str)
                and i.get("table_group") in groups and isinstance(i.get("table_rank"), int)}
    except (OSError, ValueError, KeyError, TypeError, UnicodeDecodeError) as exc:
        warnings.append(f"{METHODS_FILE} does not parse ({type(exc).__name__}): methods are shown under their "
                        "registry names, all in Table 1")
        return MethodTable()
    bad = sorted(set(info) - set(good))
    if bad:
        warnings.append(f"{METHODS_FILE}: entries for {', '.join(bad)} are malformed: shown under their names")
    return MethodTable(list(groups), good)


def schedule_words(cfg: dict[str, Any]) -> str:
    """A TD3-family config's update ratio in words: per agent transition is Algorithm 1's, anything less is not."""
    steps, every = int(cfg.get("gradient_steps", 1) or 1), int(cfg.get("update_every", 1) or 1)
    if cfg.get("update_schedule") == "per_agent":
        n = "one critic step" if steps == 1 else f"{steps} critic steps"
        return (f"{n} per agent transition (Algorithm 1)" if every == 1
                else f"{n} per agent of every {every}th env step (below Algorithm 1's one per agent transition)")
    n = "one critic step" if steps == 1 else f"{steps} critic steps"
    per = "per env step" if every == 1 else f"every {every} env steps"
    return f"{n} {per}, not Algorithm 1's one per agent transition"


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
    table: MethodTable = field(default_factory=MethodTable)  #: labels and table places (methods.json)

    @property
    def methods(self) -> list[str]:
        """The run's methods in the report's row order (table group, then rank; see MethodTable.order)."""
        return self.table.order(list(self.config.get("methods", [])))

    def display_name(self, method: str) -> str:
        """The method's label in tables, figures and tests (its registry name when the store does not say)."""
        return self.table.display_name(method)

    @property
    def mixed_label(self) -> str:
        """The run's traffic, when it is not the paper's: its [mixed] section enabled ("" otherwise), e.g.
        "mixed traffic: 10 SUMO-driven vehicles (Krauss) among the agents"."""
        mixed = self.config.get("mixed", {})
        if not isinstance(mixed, dict) or not mixed.get("enabled"):
            return ""
        return (f"mixed traffic: {mixed.get('background', '?')} SUMO-driven vehicles "
                f"({mixed.get('model', 'Krauss')}) among the agents")

    @cached_property
    def update_schedules(self) -> dict[str, str]:
        """method -> how often its critic was updated, for the methods whose job configs have an update schedule
        (the TD3 family), read from each finished job's ``config.json`` (``method_config_full``)."""
        out: dict[str, str] = {}
        for job in self.done():
            try:
                cfg = json.loads((job.dir / "config.json").read_text()).get("method_config_full", {})
            except (OSError, ValueError, AttributeError):
                continue
            if not isinstance(cfg, dict) or "update_schedule" not in cfg:
                continue
            out.setdefault(job.method, schedule_words(cfg))
        return out

    def schedule_label(self, methods: list[str] | None = None) -> str:
        """One sentence on the TD3 family's update ratio among ``methods`` (default: the run's; "" when none of
        them has an update schedule): Algorithm 1 of the COIN paper updates once per agent transition; one
        update per env step is 1/N of that."""
        by_words: dict[str, list[str]] = {}
        schedules = self.update_schedules
        shown = self.methods if methods is None else self.table.order(list(methods))
        for method in [m for m in shown if m in schedules]:  # the tables' row order
            by_words.setdefault(schedules[method], []).append(self.display_name(method))
        if not by_words:
            return ""
        parts = [f"{', '.join(names)}: {words}" for words, names in by_words.items()]
        return "TD3-family updates: " + "; ".join(parts)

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


class BadFile(ValueError):
    """A job's file that is there but cannot be trusted (the message names the file and the first problem)."""


def read_csv_strict(path: Path, numeric: tuple[str, ...] = ()) -> pd.DataFrame:
    """Read a CSV the run wrote, refusing (BadFile) what a partial write or a hand edit leaves.

    A file whose last row has no line end (cut in the middle of a row), a row with more or fewer
    fields than the header, or a non-numeric / infinite value in a ``numeric`` column is rejected as
    a whole, never read in part. Empty cells are missing values (e.g. no successful agent).
    """
    import csv
    import io
    import math

    name = f"{path.parent.name}/{path.name}"
    try:
        text = path.read_bytes().decode("utf-8")
    except OSError as exc:
        raise BadFile(f"{name}: cannot be read ({exc.strerror or exc})") from None
    except UnicodeDecodeError:
        raise BadFile(f"{name}: is not UTF-8 text") from None
    if not text.strip():
        raise BadFile(f"{name}: is empty")
    if not text.endswith("\n"):
        raise BadFile(f"{name}: its last row is cut short (no line end): a partial write")
    rows = list(csv.reader(io.StringIO(text)))
    header = rows[0]
    for i, r in enumerate(rows[1:], start=2):
        if r and len(r) != len(header):
            raise BadFile(f"{name}: row {i} has {len(r)} fields, the header {len(header)}")
    try:
        df = pd.read_csv(io.StringIO(text))
    except (pd.errors.ParserError, pd.errors.EmptyDataError) as exc:
        raise BadFile(f"{name}: not a readable CSV ({type(exc).__name__})") from None
    import numpy as np

    for col in numeric:
        if col not in df.columns:
            continue
        if pd.api.types.is_numeric_dtype(df[col]) and not pd.api.types.is_bool_dtype(df[col]):
            vals = df[col]  # parsed as numbers already: only infinities can be wrong (the common, fast path)
            bad = np.isinf(vals.to_numpy(np.float64))
            if not bad.any():
                continue
        else:
            vals = pd.to_numeric(df[col], errors="coerce")
            bad = ((vals.isna() & df[col].notna()) | vals.abs().eq(math.inf)).to_numpy()
        if bad.any():
            i = int(bad.nonzero()[0][0])
            raise BadFile(f"{name}: row {i + 2}: {col} {df[col].iloc[i]!r} is not a finite number")
        df[col] = vals
    return df


EPISODE_NUMERIC = ("train_seed", "test_seed", *METRIC_KEYS, *SSM_KEYS)
TRAIN_LOG_NUMERIC = ("episode", "env_steps", "mean_return", *METRIC_KEYS)


def check_job_files(job: Job, test_seeds: list[int], sweep_seeds: list[int] | None = None
                    ) -> tuple[pd.DataFrame, pd.DataFrame | None, pd.DataFrame | None]:
    """A finished job's episodes, sweep and train log, each file checked; BadFile names the first bad one.

    Beyond the CSV checks: every planned test seed exactly once with this job's train seed (an episode
    counted twice or missing would bias the means and break the pairing), as many rows as result.json
    says, and trajectories.json, collisions.csv and latents.npz readable when present.
    """
    from coin_sumo.bench.store import read_result

    result = read_result(job.dir) or {}
    ep = read_csv_strict(job.dir / "test_episodes.csv", EPISODE_NUMERIC)
    where = f"{job.id}/test_episodes.csv"
    for col in ("train_seed", "test_seed"):
        if col not in ep.columns:
            raise BadFile(f"{where}: no {col} column")
    if len(ep) and not (ep["train_seed"] == job.train_seed).all():
        raise BadFile(f"{where}: rows of another train seed than {job.train_seed}")
    got = sorted(int(x) for x in ep["test_seed"])
    if got != sorted(int(x) for x in test_seeds):
        dup = sorted({x for x in got if got.count(x) > 1})
        raise BadFile(f"{where}: " + (f"test seed {dup[0]} appears {got.count(dup[0])} times" if dup else
                                      f"test seeds {got} are not the run's {sorted(test_seeds)}"))
    if "test_episodes" in result and int(result["test_episodes"]) != len(ep):
        raise BadFile(f"{where}: {len(ep)} rows but result.json says {result['test_episodes']}")
    sweep = None
    if (job.dir / "sweep.csv").exists():
        sweep = read_csv_strict(job.dir / "sweep.csv", (*EPISODE_NUMERIC, "initial_agents"))
        key = ["test_seed", "initial_agents"]
        if set(key) <= set(sweep.columns) and sweep.duplicated(key).any():
            raise BadFile(f"{job.id}/sweep.csv: an episode (test seed, initial agents) appears twice")
    log = None
    if (job.dir / "train_log.csv").exists():
        log = read_csv_strict(job.dir / "train_log.csv", TRAIN_LOG_NUMERIC)
        if "episode" in log.columns and log["episode"].duplicated().any():
            raise BadFile(f"{job.id}/train_log.csv: an episode is logged twice")
    coll = job.dir / "collisions.csv"
    if coll.exists() and coll.stat().st_size > 1:  # one line end alone: no collisions (stores before the header fix)
        read_csv_strict(job.dir / "collisions.csv", ("test_seed", "step", "x", "y"))
    traj = job.dir / "trajectories.json"
    if traj.exists():
        try:
            t = json.loads(traj.read_text())
            if not isinstance(t, dict) or not all(isinstance(v, dict) for v in t.values()):
                raise ValueError("not {test seed: {agent: points}}")
        except (OSError, ValueError, UnicodeDecodeError) as exc:
            raise BadFile(f"{job.id}/trajectories.json: does not parse ({type(exc).__name__})") from None
    lat = job.dir / "latents.npz"
    if lat.exists():
        check_latents(lat, f"{job.id}/latents.npz")
    return ep, sweep, log


def check_latents(path: Path, name: str) -> None:
    """latents.npz loads without pickles and holds the arrays the t-SNE reads, of one length."""
    import zipfile

    import numpy as np

    from coin_sumo.bench.latents import FEATURES

    try:
        with np.load(path, allow_pickle=False) as f:
            arrays = {k: f[k] for k in ("z", "road_i", "road_j", *FEATURES)}
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile) as exc:
        raise BadFile(f"{name}: does not load ({type(exc).__name__})") from None
    n = {len(v) for v in arrays.values()}
    if len(n) != 1:
        raise BadFile(f"{name}: its arrays differ in length")


def _read_manifest(path: Path, warnings: list[str]) -> dict[str, Any]:
    if not path.exists():
        return {"jobs": {}}
    try:
        manifest = json.loads(path.read_text())
        if not isinstance(manifest, dict) or not isinstance(manifest.get("jobs", {}), dict):
            raise ValueError("not a manifest")
        return manifest
    except (OSError, ValueError, UnicodeDecodeError) as exc:
        warnings.append(f"{path.name} does not parse ({type(exc).__name__}); job states read from the job folders")
        return {"jobs": {}}


def _register_scenario_files(config: dict[str, Any], warnings: list[str]) -> None:
    """Make the run's scenario files known by name (the trajectory figures draw their networks)."""
    from coin_sumo.scenarios import register_scenario_file

    files = config.get("scenario_files", {})
    for name, path in (files.items() if isinstance(files, dict) else ()):
        try:
            register_scenario_file(path, name)
        except ValueError as exc:
            warnings.append(f"scenario {name}: {str(exc).splitlines()[0]}")


def load_store(root: str | Path) -> StoreData:
    """Read a store written by ``coin-bench run``; raise ReportError (one line) if ``root`` is not one.

    Every file of a finished job is checked (check_job_files); a job with a bad file is left out,
    its state "corrupt" and its error naming the file, and the report goes on without it.
    """
    from coin_sumo.bench.store import job_id, read_result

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
    except (OSError, ValueError, UnicodeDecodeError) as exc:
        raise ReportError(f"{cfg_path} does not parse ({type(exc).__name__}); running the same `coin-bench run` "
                          "command again rebuilds it from run.toml and the job folders") from None
    if not isinstance(config, dict) or "methods" not in config or "protocol" not in config:
        raise ReportError(f"{root}/run.json is not a coin-bench run config (no methods / protocol)")
    warnings: list[str] = []
    _register_scenario_files(config, warnings)
    manifest = _read_manifest(man_path, warnings)
    table = read_method_table(root, warnings)

    jobs: list[Job] = []
    for method in config["methods"]:
        for scenario in config.get("scenarios", []):
            for seed in config["protocol"].get("train_seeds", []):
                jid = job_id(method, scenario, seed)
                d = root / "jobs" / jid
                entry = manifest.get("jobs", {}).get(jid, {})
                entry = entry if isinstance(entry, dict) else {}
                if read_result(d) is not None:
                    state, error = "done", ""
                elif (d / "result.json").exists():
                    state, error = "corrupt", "result.json does not parse"
                else:
                    state, error = entry.get("state", "pending"), str(entry.get("error") or "")
                    if state == "done":  # the manifest says so, but the job's own marker is gone
                        state, error = "incomplete", "result.json is missing"
                jobs.append(Job(jid, method, scenario, int(seed), d, state, error))

    frames, sweeps, logs = [], [], []
    test_seeds = list(config["protocol"].get("test_seeds", []))
    for j in jobs:
        if j.state != "done":
            continue
        try:
            ep, sw, lg = check_job_files(j, test_seeds)
        except BadFile as exc:
            j.state, j.error = "corrupt", str(exc)
            continue
        frames.append(ep)
        if sw is not None:
            sweeps.append(sw)
        if lg is not None:
            logs.append(lg.assign(method=j.method, scenario=j.scenario, train_seed=j.train_seed))
    cat = lambda fs: pd.concat(fs, ignore_index=True) if fs else pd.DataFrame()  # noqa: E731
    return StoreData(root, config, jobs, cat(frames), cat(sweeps), cat(logs), warnings, table)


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
        ref = pd.read_csv(path, comment="#", skipinitialspace=True, dtype={"mean": str, "std": str},
                          keep_default_na=False)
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
    import math

    for col in ("mean", "std"):  # a published number is finite, a std present and not negative
        vals = pd.to_numeric(ref[col], errors="coerce")
        bad = vals.isna() | vals.abs().eq(math.inf) | ((vals < 0) if col == "std" else False)
        if bad.any():
            line = int(bad.to_numpy().nonzero()[0][0]) + 2
            cell, v = str(ref[col].iloc[line - 2]).strip(), vals.iloc[line - 2]
            what = ("is missing" if not cell else "is negative" if col == "std" and v < 0 and not math.isinf(v)
                    else "is not finite" if cell.lower().lstrip("+-") in ("nan", "inf", "infinity")
                    else "is not a number")
            raise ReportError(f"reference file {path} line {line}: {col} {cell!r} {what}")
        ref[col] = vals
    dup = ref.duplicated(["method", "scenario", "metric"])
    if dup.any():
        r = ref[dup].iloc[0]
        raise ReportError(f"reference file {path}: {r['method']}/{r['scenario']}/{r['metric']} appears twice")
    return ref[need]


__all__ = ["DIRECTION", "METHODS_FILE", "METRICS", "METRIC_KEYS", "SSM_KEYS", "SSM_METRICS", "TITLE", "Job", "MethodTable", "ReportError",
           "StoreData", "load_store", "read_method_table", "read_reference"]
