"""One way to write a file so that a reader never sees half of it: write a temporary file, then rename.

Every file coin-bench writes (the store's JSON and CSV files, checkpoints, latents, the report) goes
through :func:`atomic_write`: the bytes go to ``.<name>.<pid>.tmp`` in the target's folder, are
flushed and ``fsync``ed, then ``os.replace`` puts them over the target in one step. A kill leaves
either the old file or the new one. A write that fails (a full disk, a callback that raises) removes
the temporary file, leaves the old target as it was, and, for an ``OSError``, raises one naming the
target path (``OSError: [Errno 28] No space left on device: '.../checkpoint.pt'``).

This module is the bottom layer: it imports nothing from the package.
"""
from __future__ import annotations

import json
import os
from collections.abc import Callable
from pathlib import Path
from typing import IO, Any


class _Recording:
    """A file wrapper that keeps the OSError of a failed write or flush.

    torch's zip writer turns a failed write (ENOSPC) into ``RuntimeError: unexpected pos``; the kept
    error lets the message name the real reason. Other attributes (tell, seek) pass through.
    """

    def __init__(self, fh: IO[Any]):
        self._fh = fh
        self.error: OSError | None = None

    def write(self, data: Any) -> int:
        try:
            return self._fh.write(data)
        except OSError as exc:
            self.error = exc
            raise

    def flush(self) -> None:
        try:
            self._fh.flush()
        except OSError as exc:
            self.error = exc
            raise

    def __getattr__(self, name: str) -> Any:
        return getattr(self._fh, name)


def temp_path(path: Path) -> Path:
    """The temporary file a write of ``path`` goes through (same folder, hidden, this process's)."""
    return path.with_name(f".{path.name}.{os.getpid()}.tmp")


def atomic_write(path: str | Path, write: Callable[[Any], Any], binary: bool = True) -> None:
    """Write ``path`` atomically: ``write(fh)`` fills a temporary file that then replaces ``path``.

    :param write: called once with the open temporary file (bytes, or text with ``binary=False``;
        text is written as given, no newline translation).
    :raises OSError: naming ``path`` when any step fails with an OSError (the temporary file is gone
        and the old ``path`` untouched); any other exception of ``write`` passes through likewise.
    """
    path = Path(path)
    tmp = temp_path(path)
    rec: _Recording | None = None
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        with open(tmp, "wb") if binary else open(tmp, "w", newline="") as fh:
            rec = _Recording(fh)
            write(rec)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException as exc:
        try:
            tmp.unlink(missing_ok=True)
        except OSError:
            pass
        err = exc if isinstance(exc, OSError) else rec.error if rec is not None else None
        if err is not None:
            raise OSError(err.errno, err.strerror, str(path)) from None
        raise


def atomic_write_text(path: str | Path, text: str) -> None:
    """``text`` to ``path``, atomically."""
    atomic_write(path, lambda fh: fh.write(text), binary=False)


def atomic_write_bytes(path: str | Path, data: bytes) -> None:
    """``data`` to ``path``, atomically."""
    atomic_write(path, lambda fh: fh.write(data))


def _jsonable(v: Any) -> Any:
    """numpy (and torch) scalars and one-element arrays as numbers, larger arrays as lists."""
    if hasattr(v, "item") and getattr(v, "size", 1) == 1:
        return v.item()
    if hasattr(v, "tolist"):
        return v.tolist()
    raise TypeError(f"not JSON serialisable: {type(v).__name__}")


def atomic_write_json(path: str | Path, data: Any) -> None:
    """``data`` as JSON (indent 1, sorted keys; numpy scalars and arrays as numbers and lists), atomically."""
    atomic_write_text(path, json.dumps(data, indent=1, sort_keys=True, default=_jsonable))


def atomic_torch_save(obj: Any, path: str | Path) -> None:
    """``torch.save(obj)`` to ``path``, atomically (a crash never leaves a half-written checkpoint)."""
    import torch

    class _WriteOnly:  # torch.save gets a plain stream (write and flush), as it always had
        def __init__(self, fh: Any):
            self.write, self.flush = fh.write, fh.flush

    atomic_write(path, lambda fh: torch.save(obj, _WriteOnly(fh)))


def atomic_savez(path: str | Path, **arrays: Any) -> None:
    """``numpy.savez_compressed(**arrays)`` to ``path``, atomically (``path`` keeps its name: no .npz added)."""
    import numpy as np

    atomic_write(path, lambda fh: np.savez_compressed(fh, **arrays))


__all__ = ["atomic_savez", "atomic_torch_save", "atomic_write", "atomic_write_bytes", "atomic_write_json",
           "atomic_write_text", "temp_path"]
