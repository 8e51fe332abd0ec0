"""coin_sumo.atomic: every kind of write lands whole, and a failed one leaves the old file and no temporary file.

The failures are real ones: a callback that raises after writing half its bytes, and a write past the
process's file-size limit (RLIMIT_FSIZE, which makes the kernel refuse the write with EFBIG the way a
full disk refuses it with ENOSPC), so torch's zip writer meets a failing stream as it would on a full disk.
"""
from __future__ import annotations

import contextlib
import errno
import json
import resource
import signal

import numpy as np
import pytest
import torch

from coin_sumo.atomic import (atomic_savez, atomic_torch_save, atomic_write, atomic_write_bytes, atomic_write_json,
                              atomic_write_text)

OLD = "the old contents\n"


def leftovers(folder):
    return sorted(p.name for p in folder.iterdir() if p.name != "target")


@pytest.fixture
def target(tmp_path):
    path = tmp_path / "target"
    path.write_text(OLD)
    return path


def test_each_kind_of_write_replaces_the_file_whole(tmp_path):
    atomic_write_text(tmp_path / "a.txt", "x,y\r\n1,2\n")
    assert (tmp_path / "a.txt").read_bytes() == b"x,y\r\n1,2\n"  # written as given: no newline translation
    atomic_write_bytes(tmp_path / "b.bin", bytes(range(256)))
    assert (tmp_path / "b.bin").read_bytes() == bytes(range(256))
    atomic_write_json(tmp_path / "c.json", {"b": np.float32(0.5), "a": np.arange(3)})
    assert (tmp_path / "c.json").read_text() == json.dumps({"a": [0, 1, 2], "b": 0.5}, indent=1, sort_keys=True)
    atomic_savez(tmp_path / "d.npz", z=np.eye(3, dtype=np.float32), s=np.asarray(["r1", "r2"]))
    with np.load(tmp_path / "d.npz", allow_pickle=False) as f:
        np.testing.assert_array_equal(f["z"], np.eye(3, dtype=np.float32))
        assert f["s"].tolist() == ["r1", "r2"]
    state = {"w": torch.arange(6.0).reshape(2, 3), "step": 7}
    atomic_torch_save(state, tmp_path / "e.pt")
    back = torch.load(tmp_path / "e.pt", weights_only=True)
    assert back["step"] == 7 and torch.equal(back["w"], state["w"])
    atomic_write_text(tmp_path / "sub" / "f.txt", "made")  # the folder is made when missing
    assert (tmp_path / "sub" / "f.txt").read_text() == "made"
    assert not [p for p in tmp_path.rglob("*") if ".tmp" in p.name]


def test_an_oserror_mid_write_keeps_the_old_file_and_names_the_path(target):
    def half_then_full(fh):
        fh.write(b"half of the new ")
        raise OSError(errno.ENOSPC, "No space left on device")

    with pytest.raises(OSError) as info:
        atomic_write(target, half_then_full)
    assert (info.value.errno, info.value.filename) == (errno.ENOSPC, str(target))
    assert "No space left on device" in str(info.value)
    assert target.read_text() == OLD and leftovers(target.parent) == []


def test_any_other_failure_passes_through_and_leaves_nothing(target):
    def broken(fh):
        fh.write("new")
        raise ValueError("a bug in the caller")

    with pytest.raises(ValueError, match="a bug in the caller"):
        atomic_write(target, broken, binary=False)
    with pytest.raises(TypeError):  # not JSON: fails before anything replaces the target
        atomic_write_json(target, {"x": object()})
    assert target.read_text() == OLD and leftovers(target.parent) == []


@contextlib.contextmanager
def file_size_limit(nbytes):
    """Writes past ``nbytes`` fail with EFBIG (SIGXFSZ ignored, so the process is not killed)."""
    soft, hard = resource.getrlimit(resource.RLIMIT_FSIZE)
    old_handler = signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
    resource.setrlimit(resource.RLIMIT_FSIZE, (nbytes, hard))
    try:
        yield
    finally:
        resource.setrlimit(resource.RLIMIT_FSIZE, (soft, hard))
        signal.signal(signal.SIGXFSZ, old_handler)


@pytest.mark.parametrize("kind", ["text", "torch", "npz"])
def test_a_write_the_kernel_refuses_keeps_the_old_file(target, kind):
    big = np.random.default_rng(0).normal(size=200_000).astype(np.float32)  # 800 kB, past the 64 kB limit
    write = {"text": lambda: atomic_write_text(target, "x" * 1_000_000),
             "torch": lambda: atomic_torch_save({"w": torch.from_numpy(big)}, target),
             "npz": lambda: atomic_savez(target, z=big)}[kind]
    with file_size_limit(64_000), pytest.raises(OSError) as info:
        write()
    # torch's zip writer reports the failed write as a RuntimeError: the helper raises the kernel's reason
    assert (info.value.errno, info.value.filename) == (errno.EFBIG, str(target))
    assert target.read_text() == OLD and leftovers(target.parent) == []
