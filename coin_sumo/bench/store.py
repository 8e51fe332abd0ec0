"""The results store: `results/<name>/` with run.toml, manifest.json and one folder per job.

Every file is written atomically (a temporary file in the same folder, then os.replace), so a killed
run never leaves a half-written file; the manifest is written only by the parent process.
"""
from __future__ import annotations

import fcntl
import json
import os
import time
from pathlib import Path
from typing import Any

from coin_sumo.bench.config import dump_toml

MANIFEST = "manifest.json"
RUN_TOML = "run.toml"
RESOLVED = "run.json"  # the same resolved config in JSON, read back exactly
JOB_STATES = ("pending", "running", "done", "failed", "interrupted")


class StoreError(RuntimeError):
    """The store cannot be used (unwritable, locked by another run, or holding another config)."""


def atomic_write_text(path: Path, text: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    with open(tmp, "w") as fh:
        fh.write(text)
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)


def atomic_write_json(path: Path, data: Any) -> None:
    atomic_write_text(path, json.dumps(data, indent=1, sort_keys=True, default=_jsonable))


def _jsonable(v: Any) -> Any:
    if hasattr(v, "item"):
        return v.item()
    if hasattr(v, "tolist"):
        return v.tolist()
    raise TypeError(f"not JSON serialisable: {type(v).__name__}")


def job_id(method: str, scenario: str, train_seed: int) -> str:
    return f"{method}__{scenario}__seed{train_seed}"


class ResultsStore:
    def __init__(self, root: Path):
        self.root = Path(root)
        self._lock_fh = None

    # -- opening -------------------------------------------------------------------------------
    def open(self, resolved: dict[str, Any]) -> bool:
        """Create or reopen the store for `resolved`; True when it already existed (a resume)."""
        try:
            self.root.mkdir(parents=True, exist_ok=True)
            probe = self.root / f".write-test-{os.getpid()}"
            probe.write_text("")
            probe.unlink()
        except OSError as exc:
            raise StoreError(f"cannot write to {self.root}: {exc.strerror or exc}") from None
        self._lock()
        existing = self.root / RESOLVED
        if existing.exists():
            from coin_sumo.bench.config import diff

            old = json.loads(existing.read_text())
            changes = diff(old, resolved)
            if changes:
                raise StoreError(f"{self.root} holds a run with another config ({'; '.join(changes[:6])}); "
                                 "use another --out or the same options")
            return True
        atomic_write_text(self.root / RUN_TOML, "# the resolved config of this run (coin-bench run)\n" + dump_toml(resolved))
        atomic_write_json(existing, resolved)
        return False

    def _lock(self) -> None:
        self._lock_fh = open(self.root / ".lock", "w")
        try:
            fcntl.flock(self._lock_fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise StoreError(f"another coin-bench run is using {self.root}") from None

    def close(self) -> None:
        if self._lock_fh is not None:
            self._lock_fh.close()
            self._lock_fh = None

    # -- manifest ------------------------------------------------------------------------------
    def read_manifest(self) -> dict[str, Any]:
        path = self.root / MANIFEST
        if not path.exists():
            return {"jobs": {}}
        return json.loads(path.read_text())

    def write_manifest(self, manifest: dict[str, Any]) -> None:
        manifest["updated"] = time.strftime("%Y-%m-%dT%H:%M:%S")
        atomic_write_json(self.root / MANIFEST, manifest)

    def job_dir(self, jid: str) -> Path:
        return self.root / "jobs" / jid

    def job_done(self, jid: str) -> bool:
        """A job is finished when its result file exists (written last, atomically)."""
        return (self.job_dir(jid) / "result.json").exists()
