"""A job away from the store: a Ray task on any node of a cluster that shares no disk with the driver.

The driver packs what a job reads from its own disk (a scenario file with its network and routes, plugin
files) into the job spec as contents (:func:`pack_inputs`). The task (:func:`run_job_remote`) unpacks them in
its node's scratch folder, runs the job there, copies each checkpoint, with the log rows it includes, to the
run's checkpoint storage (a local path or any fsspec URL: ``s3://``, ``gs://``, ``file://`` ...), and returns
every file of its job folder as bytes; the driver alone writes them into the store
(:meth:`coin_sumo.bench.store.ResultsStore.write_job_files`). A task that Ray retries after its node or worker
was lost starts by fetching the stored checkpoint and log, so it resumes where the last checkpoint left off
(replay included where the method keeps it in its checkpoints) instead of training from zero.
"""
from __future__ import annotations

import hashlib
import json
import os
import re
import shutil
import tempfile
import tomllib
from pathlib import Path
from typing import Any

from coin_sumo.train import CHECKPOINT_NAME, LOG_NAME

#: environment variable naming a node's scratch root (default: the system's temporary folder)
SCRATCH_ENV = "COIN_BENCH_SCRATCH"
#: what a resumed job needs, in the order it is stored: the log first, so a stored log is never older
#: than the stored checkpoint (rows past the checkpoint are dropped on resume; missing rows could not be)
RESUME_FILES = (LOG_NAME, CHECKPOINT_NAME)
#: spec fields only the transport uses (left out of the job's config.json)
TRANSPORT_KEYS = ("inputs", "storage")
#: files of the scratch folder that are not results
NOT_RESULTS = (".job.lock",)


class StorageError(RuntimeError):
    """The checkpoint storage cannot be used (one line, naming it)."""


def open_storage(url: str) -> tuple[Any, str]:
    """(fsspec filesystem, path inside it) of a storage URL or a local path."""
    import fsspec

    try:
        return fsspec.core.url_to_fs(url)
    except (ImportError, ValueError) as exc:  # an unknown protocol, or its library not installed
        raise StorageError(f"--storage {url}: {str(exc).splitlines()[0]}") from None


def run_storage(storage: str, resolved: dict[str, Any], root: Path) -> str:
    """The run's folder in ``storage``: the store's name and a digest of its config, so two runs never
    resume from each other's checkpoints. A local path is made absolute (the driver's working folder is
    not the tasks')."""
    if "://" not in storage:
        storage = str(Path(storage).expanduser().resolve())
    digest = hashlib.sha256(json.dumps(resolved, sort_keys=True, default=str).encode()).hexdigest()[:12]
    return f"{storage.rstrip('/')}/{Path(root).name}-{digest}"


def check_storage(url: str) -> None:
    """Write and delete a probe file in ``url``: a storage the driver cannot write is reported before any job."""
    fs, path = open_storage(url)
    probe = f"{path}/.probe-{os.getpid()}"
    try:
        fs.makedirs(path, exist_ok=True)
        fs.pipe_file(probe, b"")
        fs.rm_file(probe)
    except Exception as exc:  # noqa: BLE001 - every backend raises its own errors
        raise StorageError(f"cannot write checkpoint storage {url}: {getattr(exc, 'strerror', None) or exc}") from None


def _put(fs: Any, path: str, data: bytes) -> None:
    """Store ``data`` at ``path`` whole or not at all: a temporary name, then a rename (an object store's
    put is whole by itself)."""
    tmp = f"{path}.part"
    fs.pipe_file(tmp, data)
    fs.mv(tmp, path)


def fetch_checkpoint(job_url: str, out: Path) -> bool:
    """Copy the job's stored checkpoint and log into ``out``; True when there was a checkpoint."""
    fs, path = open_storage(job_url)
    if not fs.exists(f"{path}/{CHECKPOINT_NAME}"):
        return False
    for name in RESUME_FILES:
        if fs.exists(f"{path}/{name}"):
            (out / name).write_bytes(fs.cat_file(f"{path}/{name}"))
    return True


def store_checkpoint(job_url: str, out: Path) -> None:
    """Copy the job's log, then its checkpoint, from ``out`` to the storage (called after each checkpoint)."""
    fs, path = open_storage(job_url)
    fs.makedirs(path, exist_ok=True)
    for name in RESUME_FILES:
        _put(fs, f"{path}/{name}", (out / name).read_bytes())


def remove_checkpoint(job_url: str) -> None:
    """Delete a finished job's stored checkpoint (the store holds its last one): storage is not left full of
    replay buffers."""
    fs, path = open_storage(job_url)
    try:
        if fs.exists(path):
            fs.rm(path, recursive=True)
    except (OSError, FileNotFoundError):
        pass


def _rewrite_paths(text: str, names: dict[str, str], where: str) -> str:
    """The scenario file's TOML text with its ``net_file`` / ``routes_file`` values replaced by ``names``."""
    new = text
    for key, value in names.items():
        new, n = re.subn(rf'(?m)^(\s*{key}\s*=\s*)(["\']).*?\2', lambda m: m.group(1) + json.dumps(value), new, count=1)
        if n != 1:
            raise ValueError(f"scenario file {where}: cannot find its {key} line to pack it for a Ray job")
    data = tomllib.loads(new)
    if any(data.get(k) != v for k, v in names.items()):
        raise ValueError(f"scenario file {where}: its {', '.join(names)} could not be packed for a Ray job")
    return new


def pack_inputs(spec: dict[str, Any]) -> dict[str, Any]:
    """The spec with ``inputs``: the contents of the files the job reads from the driver's disk (its scenario
    file, that file's network and routes, the run's plugins), each under a plain file name."""
    files: dict[str, bytes] = {}
    inputs: dict[str, Any] = {"files": files, "plugins": []}
    if spec.get("scenario_file"):
        src = Path(spec["scenario_file"])
        text = src.read_text()
        data = tomllib.loads(text)
        names = {}
        for key in ("net_file", "routes_file"):
            if isinstance(data.get(key), str):
                target = (src.parent / data[key]).resolve()
                names[key] = f"{key.split('_')[0]}-{target.name}"
                files[names[key]] = target.read_bytes()
        files[src.name] = _rewrite_paths(text, names, str(src)).encode()
        inputs["scenario_file"] = src.name
    for i, p in enumerate(spec.get("plugins", [])):
        name = f"plugin{i}-{Path(p).name}"
        files[name] = Path(p).read_bytes()
        inputs["plugins"].append(name)
    return {**spec, "inputs": inputs}


def _unpack(spec: dict[str, Any], folder: Path) -> dict[str, Any]:
    """The spec the job runs: its scenario file and plugins read from the copies unpacked in ``folder``."""
    inputs = spec.get("inputs") or {}
    folder.mkdir(parents=True, exist_ok=True)
    for name, data in inputs.get("files", {}).items():
        (folder / name).write_bytes(data)
    local = {k: v for k, v in spec.items() if k not in TRANSPORT_KEYS}
    if inputs.get("scenario_file"):
        local["scenario_file"] = str(folder / inputs["scenario_file"])
    if inputs.get("plugins"):
        local["plugins"] = [str(folder / n) for n in inputs["plugins"]]
    return local


def _collect(out: Path) -> dict[str, bytes]:
    """Every result file of a job folder, by its path inside the folder."""
    return {str(p.relative_to(out)): p.read_bytes() for p in sorted(out.rglob("*"))
            if p.is_file() and p.name not in NOT_RESULTS}


def scratch_root() -> Path:
    """This node's scratch root: ``$COIN_BENCH_SCRATCH``, else the system's temporary folder."""
    return Path(os.environ.get(SCRATCH_ENV) or tempfile.gettempdir())


def run_job_remote(spec: dict[str, Any]) -> dict[str, Any]:
    """Run one job in this node's scratch folder and return its result with ``files`` (every file of its job
    folder as bytes). With ``spec["storage"]`` (the job's folder in the run's checkpoint storage) it resumes
    from the checkpoint stored there and stores each new one. Never raises, like ``run_job_captured``; the
    scratch folder is removed whatever happens."""
    from coin_sumo.bench.jobs import failed_result, run_job_captured

    root = scratch_root()
    root.mkdir(parents=True, exist_ok=True)
    scratch = Path(tempfile.mkdtemp(prefix=f"coin-bench-{spec['id']}-", dir=root))
    try:
        out = scratch / "job"
        out.mkdir()
        storage = spec.get("storage")
        record = {k: v for k, v in spec.items() if k not in TRANSPORT_KEYS}
        try:
            local = _unpack(spec, scratch / "inputs")
            if storage:
                fetch_checkpoint(storage, out)
        except Exception as exc:  # noqa: BLE001 - a storage or unpacking failure is this job's failure
            return {**failed_result(exc), "files": _collect(out)}
        hook = (lambda folder: store_checkpoint(storage, folder)) if storage else None
        result = run_job_captured(local, out, on_checkpoint=hook, record=record)
        return {**result, "files": _collect(out)}
    finally:
        shutil.rmtree(scratch, ignore_errors=True)
