"""The results store: `results/<name>/` with run.toml, manifest.json and one folder per job.

Every file is written atomically through ``coin_sumo.atomic`` (a temporary file in the same folder,
fsync, then os.replace), so a killed run never leaves a half-written file, and a failed write (a full
disk) removes its temporary file; the manifest is written only by the parent process.

The store never mixes two configs: a run is checked against `run.json` (or `run.toml` when that is
gone) AND against every job folder's own `config.json`, so deleting the top-level files cannot slip a
second config in. A manifest that does not parse is moved aside and rebuilt from the job folders.
"""
from __future__ import annotations

import fcntl
import json
import os
import sys
import time
import tomllib
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

from coin_sumo.atomic import _jsonable, atomic_write_bytes, atomic_write_json, atomic_write_text
from coin_sumo.bench.config import diff, dump_toml

MANIFEST = "manifest.json"
RUN_TOML = "run.toml"
RESOLVED = "run.json"  # the same resolved config in JSON, read back exactly
JOB_STATES = ("pending", "running", "done", "failed", "interrupted")
#: job spec fields shared by every job of a run (compared for job folders the plan does not hold)
SHARED_SPEC_KEYS = ("train_env_steps", "checkpoint_every", "test_seeds", "train_env", "test_env",
                    "sweep_test_seeds", "method_config", "plugins", "device")
#: job spec fields that identify one job, compared too when the plan holds the folder
JOB_SPEC_KEYS = ("method", "scenario", "train_seed", "sweep_counts")
#: what a job writes after its config.json (a folder holding one of these without config.json is refused)
JOB_WORK_FILES = ("result.json", "checkpoint.pt", "train_log.csv", "test_episodes.csv")


class StoreError(RuntimeError):
    """The store cannot be used (unwritable, locked by another run, or holding another config)."""


def oserror_line(exc: OSError, path: Path | str | None = None) -> str:
    """'cannot write PATH: No space left on device': the path and the reason, one line."""
    where = path or exc.filename or "?"
    return f"cannot write {where}: {exc.strerror or exc}"


def job_id(method: str, scenario: str, train_seed: int) -> str:
    return f"{method}__{scenario}__seed{train_seed}"


def _warn(msg: str) -> None:
    print(f"coin-bench: warning: {msg}", file=sys.stderr)


def move_aside(path: Path) -> Path:
    """Rename a corrupt file to `<name>.corrupt` (kept for inspection, out of the way of a rebuild)."""
    dest = path.with_name(path.name + ".corrupt")
    os.replace(path, dest)
    return dest


class ResultsStore:
    def __init__(self, root: Path, warn: Callable[[str], None] = _warn):
        self.root = Path(root)
        self.warn = warn
        self._lock_fh = None

    # -- opening -------------------------------------------------------------------------------
    def open(self, resolved: dict[str, Any], jobs: Iterable[dict[str, Any]] = ()) -> bool:
        """Create or reopen the store for `resolved` and its planned `jobs`; True when it held a run.

        Refused (StoreError, nothing written) when run.json / run.toml or any job folder's
        config.json says another config.
        """
        try:
            self.root.mkdir(parents=True, exist_ok=True)
            probe = self.root / f".write-test-{os.getpid()}"
            probe.write_text("")
            probe.unlink()
        except OSError as exc:
            raise StoreError(f"cannot write to {self.root}: {exc.strerror or exc}") from None
        self._lock()
        try:
            old, source = self._stored_config()
            if old is not None:
                changes = diff(old, resolved)
                if changes:
                    raise StoreError(f"{self.root} holds a run with another config ({'; '.join(changes[:6])}, "
                                     f"from {source}); use another --out or the same options")
            had_jobs = self._check_job_folders(list(jobs))
            if old is None or source != RESOLVED:  # new, or rebuilt from run.toml / the job folders
                atomic_write_text(self.root / RUN_TOML,
                                  "# the resolved config of this run (coin-bench run)\n" + dump_toml(resolved))
                atomic_write_json(self.root / RESOLVED, resolved)
            elif self._toml_differs(resolved):  # run.json is the record; an edited run.toml copy is put right
                atomic_write_text(self.root / RUN_TOML,
                                  "# the resolved config of this run (coin-bench run)\n" + dump_toml(resolved))
        except OSError as exc:
            self.close()
            raise StoreError(oserror_line(exc)) from None
        except BaseException:
            self.close()
            raise
        return old is not None or had_jobs

    def _stored_config(self) -> tuple[dict[str, Any] | None, str]:
        """The store's resolved config from run.json, else run.toml; a corrupt one is moved aside."""
        for name, parse in ((RESOLVED, json.loads), (RUN_TOML, tomllib.loads)):
            path = self.root / name
            if not path.exists():
                continue
            try:
                data = parse(path.read_text())
                if not isinstance(data, dict) or "methods" not in data or "protocol" not in data:
                    raise ValueError("not a resolved run config")
                return data, name
            except (ValueError, UnicodeDecodeError) as exc:  # JSONDecodeError and TOMLDecodeError are ValueErrors
                dest = move_aside(path)
                self.warn(f"{path} does not parse ({type(exc).__name__}); moved to {dest.name}, "
                          "checking the job folders instead")
        return None, ""

    def _toml_differs(self, resolved: dict[str, Any]) -> bool:
        """Whether run.toml is missing or says something else than run.json (the run's own record); warns."""
        path = self.root / RUN_TOML
        try:
            changes = diff(tomllib.loads(path.read_text()), resolved)
        except FileNotFoundError:
            self.warn(f"{path} is missing; written again from {RESOLVED}")
            return True
        except (OSError, ValueError, UnicodeDecodeError) as exc:
            changes = [type(exc).__name__]
        if changes:
            self.warn(f"{path} differs from {RESOLVED} ({'; '.join(changes[:3])}); written again from {RESOLVED}, "
                      "the config the jobs ran with")
        return bool(changes)

    def _check_job_folders(self, jobs: list[dict[str, Any]]) -> bool:
        """Compare each job folder's config.json with the planned spec; True when any folder exists."""
        planned = {spec["id"]: spec for spec in jobs}
        shared = jobs[0] if jobs else None
        jobs_dir = self.root / "jobs"
        if not jobs_dir.is_dir():
            return False
        found = False
        for d in sorted(p for p in jobs_dir.iterdir() if p.is_dir()):
            found = True
            cfg = d / "config.json"
            if not cfg.exists():
                made = [n for n in JOB_WORK_FILES if (d / n).exists()]
                if made:  # work of a config nobody knows: resuming or skipping it could mix two configs
                    raise StoreError(f"{cfg} is missing, so the config that job's {made[0]} came from is unknown; "
                                     "move that job folder away to rerun it")
                continue
            if shared is None:
                continue
            try:
                old = json.loads(cfg.read_text())
                if not isinstance(old, dict):
                    raise ValueError("not an object")
            except (ValueError, UnicodeDecodeError):
                raise StoreError(f"{cfg} does not parse, so the config that job ran with is unknown; "
                                 "move that job folder away to rerun it") from None
            spec = planned.get(d.name)
            keys = SHARED_SPEC_KEYS + (JOB_SPEC_KEYS if spec is not None else ())
            ref = spec if spec is not None else shared
            changes = [f"{k}: {old[k]!r} -> {ref.get(k, '<absent>')!r}" for k in keys
                       if k in old and _plain(old[k]) != _plain(ref.get(k))]
            if changes:
                raise StoreError(f"job {d.name} in {self.root} ran with another config ({'; '.join(changes[:4])}); "
                                 "use another --out or the same options")
        return found

    def _lock(self) -> None:
        self._lock_fh = open(self.root / ".lock", "w")
        try:
            fcntl.flock(self._lock_fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            self.close()
            raise StoreError(f"another coin-bench run is using {self.root}") from None

    def close(self) -> None:
        if self._lock_fh is not None:
            self._lock_fh.close()
            self._lock_fh = None

    # -- manifest ------------------------------------------------------------------------------
    def read_manifest(self) -> dict[str, Any]:
        """The manifest; one that does not parse is moved aside and an empty one returned (the
        caller rebuilds each job's state from its folder: result.json = done)."""
        path = self.root / MANIFEST
        if not path.exists():
            return {"jobs": {}}
        try:
            data = json.loads(path.read_text())
            if not isinstance(data, dict) or not isinstance(data.get("jobs", {}), dict) or not all(
                    isinstance(e, dict) for e in data.get("jobs", {}).values()):
                raise ValueError("not a manifest")
        except (ValueError, UnicodeDecodeError) as exc:
            dest = move_aside(path)
            self.warn(f"{path} does not parse ({type(exc).__name__}); moved to {dest.name} and rebuilt "
                      "from the job folders")
            return {"jobs": {}}
        data.setdefault("jobs", {})
        for entry in data["jobs"].values():
            entry.setdefault("state", "pending")
            entry.setdefault("attempts", 0)
        return data

    def write_manifest(self, manifest: dict[str, Any]) -> None:
        manifest["updated"] = time.strftime("%Y-%m-%dT%H:%M:%S")
        atomic_write_json(self.root / MANIFEST, manifest)

    def job_dir(self, jid: str) -> Path:
        return self.root / "jobs" / jid

    def write_job_files(self, jid: str, files: dict[str, bytes]) -> None:
        """Write the files a job sent back (a Ray job on another node writes only its own scratch folder)
        into its job folder, each atomically and ``result.json`` last, so the folder reads as finished only
        once everything else is in; a name that would leave the folder is refused."""
        out = self.job_dir(jid).resolve()
        for name in sorted(files, key=lambda n: n == "result.json"):
            path = (out / name).resolve()
            if out not in path.parents:
                raise StoreError(f"job {jid} sent back a file outside its folder: {name!r}")
            path.parent.mkdir(parents=True, exist_ok=True)
            atomic_write_bytes(path, files[name])

    def job_done(self, jid: str) -> bool:
        """A job is finished when its result file exists and parses (written last, atomically)."""
        return read_result(self.job_dir(jid)) is not None


def read_result(job_dir: Path) -> dict[str, Any] | None:
    """The job's result.json when it is there and is a finished job's summary, else None."""
    try:
        data = json.loads((Path(job_dir) / "result.json").read_text())
    except (OSError, ValueError, UnicodeDecodeError):
        return None
    return data if isinstance(data, dict) and data.get("state") == "done" else None


def _plain(v: Any) -> Any:
    """Tuples as lists, so a spec compares equal to its JSON round trip."""
    return json.loads(json.dumps(v, default=_jsonable))
