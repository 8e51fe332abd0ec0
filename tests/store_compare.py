"""Compare two results stores job folder by job folder, wall times and the store's own path left out.

Two runs of the same config must write the same files with the same contents: the CSV rows (every column
but ``wall_s``), the JSON files (``config.json`` without its ``job_dir``, ``result.json`` without its
``wall_s``, ``train_wall_s`` and, where a job was resumed, its ``resumed_from_env_steps``), and each checkpoint's tensors.
"""
from __future__ import annotations

import csv
import json
from pathlib import Path
from typing import Any

import torch

#: fields that differ between two equal runs: wall times, the folder, and where a resumed job started
VOLATILE = {"wall_s", "train_wall_s", "job_dir", "resumed_from_env_steps"}


def _rows(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as fh:
        return [{k: v for k, v in r.items() if k not in VOLATILE} for r in csv.DictReader(fh)]


def _json(path: Path) -> Any:
    data = json.loads(path.read_text())
    return {k: v for k, v in data.items() if k not in VOLATILE} if isinstance(data, dict) else data


def _same(a: Any, b: Any, where: str) -> list[str]:
    if isinstance(a, torch.Tensor) or isinstance(b, torch.Tensor):
        ok = isinstance(a, torch.Tensor) and isinstance(b, torch.Tensor) and a.shape == b.shape and torch.equal(a, b)
        return [] if ok else [where]
    if isinstance(a, dict) and isinstance(b, dict):
        if set(a) != set(b):
            return [f"{where}: keys {sorted(set(a) ^ set(b), key=str)}"]
        return [d for k in a for d in _same(a[k], b[k], f"{where}.{k}")]
    if isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)):
        if len(a) != len(b):
            return [f"{where}: length {len(a)} != {len(b)}"]
        return [d for i, (x, y) in enumerate(zip(a, b)) for d in _same(x, y, f"{where}[{i}]")]
    return [] if a == b else [f"{where}: {a!r} != {b!r}"]


def job_differences(a: Path, b: Path) -> list[str]:
    """What differs between two job folders (empty when they hold the same results)."""
    names_a = {p.name for p in a.iterdir() if p.is_file() and not p.name.startswith(".")}
    names_b = {p.name for p in b.iterdir() if p.is_file() and not p.name.startswith(".")}
    if names_a != names_b:
        return [f"{a.name}: files {sorted(names_a ^ names_b)} in one store only"]
    out = []
    for name in sorted(names_a):
        if name.endswith(".csv"):
            same = _rows(a / name) == _rows(b / name)
            out += [] if same else [f"{a.name}/{name}"]
        elif name.endswith(".json"):
            out += _same(_json(a / name), _json(b / name), f"{a.name}/{name}")
        elif name.endswith(".pt"):
            out += _same(torch.load(a / name, weights_only=True), torch.load(b / name, weights_only=True),
                         f"{a.name}/{name}")
        elif (a / name).read_bytes() != (b / name).read_bytes():
            out.append(f"{a.name}/{name}")
    return out


def store_differences(a: Path, b: Path) -> list[str]:
    """What differs between the job folders of two stores."""
    jobs_a = sorted(p.name for p in (a / "jobs").iterdir())
    jobs_b = sorted(p.name for p in (b / "jobs").iterdir())
    if jobs_a != jobs_b:
        return [f"jobs {jobs_a} != {jobs_b}"]
    return [d for j in jobs_a for d in job_differences(a / "jobs" / j, b / "jobs" / j)]
