"""Executors: run job specs, each in its own process (libsumo holds one simulation per process).

Both executors yield the same events, `(job spec, result dict)`, as jobs finish; a result is
{"state": "done", ...} or {"state": "failed", "error": "..."}. Retrying is the caller's business.
"""
from __future__ import annotations

import ctypes
import multiprocessing as mp
import os
import signal
import time
from collections import deque
from pathlib import Path
from typing import Any, Iterator


def _die_with_parent() -> None:
    """Ask Linux to kill this worker when its parent dies (a SIGKILLed run leaves no orphans)."""
    try:
        libc = ctypes.CDLL("libc.so.6", use_errno=True)
        libc.prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
    except OSError:
        pass


def _child(spec: dict[str, Any], conn: Any) -> None:
    _die_with_parent()
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent handles Ctrl-C and stops us
    from coin_sumo.bench.jobs import run_job_captured

    result = run_job_captured(spec)
    try:  # through a pipe, not a file: a job that failed on a full disk still says why
        conn.send(result)
        conn.close()
    except OSError:
        pass
    os._exit(0 if result["state"] == "done" else 1)


class LocalExecutor:
    """A pool of `workers` processes, one fresh process per job (spawned, so nothing is inherited)."""

    name = "local"
    #: seconds a worker gets to end after SIGTERM before it is killed (a job's checkpoint write is short)
    stop_grace_s: float = 10.0

    def __init__(self, workers: int = 1):
        if workers < 1:
            raise ValueError(f"--workers must be at least 1, got {workers}")
        self.workers = workers
        self.ctx = mp.get_context("spawn")
        self.running: dict[str, tuple[Any, dict[str, Any], Any]] = {}

    def run(self, jobs: list[dict[str, Any]], on_start=None, on_tick=None
            ) -> Iterator[tuple[dict[str, Any], dict[str, Any]]]:
        queue = deque(jobs)
        while queue or self.running:
            while queue and len(self.running) < self.workers:
                spec = queue.popleft()
                if spec["id"] in self.running:  # never two workers in one job folder
                    raise RuntimeError(f"job {spec['id']} is already running")
                recv, send = self.ctx.Pipe(duplex=False)
                proc = self.ctx.Process(target=_child, args=(spec, send), name=f"coin-bench:{spec['id']}")
                proc.start()
                send.close()
                self.running[spec["id"]] = (proc, spec, recv)
                if on_start is not None:
                    on_start(spec)
            time.sleep(0.05)
            if on_tick is not None:
                on_tick()
            for jid in list(self.running):
                proc, spec, recv = self.running[jid]
                result = None
                if recv.poll():  # read before join: a child blocked on a full pipe never exits
                    try:
                        result = recv.recv()
                    except (EOFError, OSError):
                        result = None
                if proc.is_alive() and result is None:
                    continue
                proc.join()
                recv.close()
                del self.running[jid]
                yield spec, self._result(spec, proc.exitcode, result)

    @staticmethod
    def _result(spec: dict[str, Any], exitcode: int | None, sent: dict[str, Any] | None) -> dict[str, Any]:
        if isinstance(sent, dict) and sent.get("state") in ("done", "failed"):
            if sent["state"] == "done" and not (Path(spec["job_dir"]) / "result.json").exists():
                return {"state": "failed", "error": "the job reported done but wrote no result.json"}
            return sent
        return {"state": "failed", "error": f"worker process died (exit code {exitcode})"}

    def stop(self) -> None:
        for proc, _, _ in self.running.values():
            proc.terminate()
        for proc, _, _ in self.running.values():
            proc.join(timeout=self.stop_grace_s)
            if proc.is_alive():
                proc.kill()
                proc.join()  # reaped here, so no worker outlives the run that started it
        self.running.clear()


def _check_reachable(address: str) -> None:
    """Fail fast, with one line, when nothing listens at host:port (before Ray's own long attempts)."""
    import socket

    hostport = address.split("://", 1)[-1]
    host, _, port = hostport.rpartition(":")
    if not host or not port.isdigit():
        raise RuntimeError(f"--ray-address must look like host:port, got {address!r}")
    try:
        with socket.create_connection((host, int(port)), timeout=5):
            pass
    except OSError as exc:
        raise RuntimeError(f"cannot reach the Ray cluster at {address}: {exc.strerror or exc}") from None


#: how often Ray runs a task again after its worker or node died (each retry resumes from the stored checkpoint)
RAY_RETRIES = 3


class RayExecutor:
    """The same jobs as Ray tasks on a cluster (`address`) or a local Ray instance (address None).

    Each task runs in a fresh worker process (`max_calls=1`), asks for one CPU, and for one GPU when
    the job's device may use CUDA and the cluster has GPUs. No disk is shared: a task gets the files it
    reads as contents, writes only its node's scratch folder, and sends its job folder's files back in
    its result (``files``), which the caller writes into the store. With ``storage`` (the run's folder in
    the checkpoint storage, see ``coin_sumo.bench.remote``) each checkpoint is copied there, and a task
    that Ray runs again after a lost worker or node (``RAY_RETRIES`` times, system failures only) resumes
    from it; a finished job's stored checkpoint is deleted once the caller has taken the result.
    """

    name = "ray"

    def __init__(self, workers: int = 1, address: str | None = None, storage: str | None = None):
        try:
            import ray
        except ImportError:
            raise RuntimeError("the Ray executor needs Ray: pip install 'coin-sumo[ray]'") from None
        self.ray = ray
        if address and address != "auto":
            _check_reachable(address)
        try:
            if not ray.is_initialized():
                if address:
                    ray.init(address=address, log_to_driver=False, include_dashboard=False)
                else:
                    self._start_local(workers)
        except (ConnectionError, RuntimeError, ValueError) as exc:
            raise RuntimeError(f"cannot reach the Ray cluster at {address or 'local'}: "
                               f"{str(exc).splitlines()[0] if str(exc) else type(exc).__name__}") from None
        self.gpus = float(ray.cluster_resources().get("GPU", 0))
        self.storage = storage
        self.pending: dict[Any, dict[str, Any]] = {}

    def _start_local(self, workers: int, tries: int = 2) -> None:
        """A new local Ray instance of our own ("local": even where another one's address file is in /tmp/ray),
        tried again once when its node gives up waiting for its own agents, as it can on a busy machine."""
        for i in range(tries):
            try:
                self.ray.init(address="local", num_cpus=workers, log_to_driver=False, include_dashboard=False)
                return
            except Exception as exc:  # noqa: BLE001 - Ray raises a bare Exception for a node that did not start
                if "timed out during startup" not in str(exc) or i == tries - 1:
                    raise RuntimeError(str(exc)) from None
                self.ray.shutdown()

    def run(self, jobs: list[dict[str, Any]], on_start=None, on_tick=None
            ) -> Iterator[tuple[dict[str, Any], dict[str, Any]]]:
        from coin_sumo.bench.remote import remove_checkpoint, run_job_remote

        ray = self.ray
        for spec in jobs:
            gpus = 1 if self.gpus >= 1 and spec.get("device", "auto") in ("auto", "cuda") else 0
            task = ray.remote(max_calls=1, num_cpus=1, num_gpus=gpus, max_retries=RAY_RETRIES,
                              retry_exceptions=False)(run_job_remote)
            self.pending[task.remote(self._remote_spec(spec))] = spec
            if on_start is not None:
                on_start(spec)  # submitted: Ray decides when it starts
        while self.pending:
            done, _ = ray.wait(list(self.pending), num_returns=1, timeout=1.0)
            if on_tick is not None:
                on_tick()
            for ref in done:
                spec = self.pending.pop(ref)
                try:
                    result = ray.get(ref)
                except Exception as exc:  # noqa: BLE001 - a worker that died more often than Ray retries
                    result = {"state": "failed", "error": f"ray task failed: {type(exc).__name__}"}
                yield spec, result
                if self.storage and result.get("state") == "done":  # the caller has written it to the store
                    remove_checkpoint(self._job_storage(spec))

    def _job_storage(self, spec: dict[str, Any]) -> str:
        return f"{self.storage}/{spec['id']}"

    def _remote_spec(self, spec: dict[str, Any]) -> dict[str, Any]:
        """What a task gets: the spec, the contents of the files it reads, its folder in the storage."""
        from coin_sumo.bench.remote import pack_inputs

        out = pack_inputs(spec)
        if self.storage:
            out["storage"] = self._job_storage(spec)
        return out

    def stop(self) -> None:
        for ref in list(self.pending):
            self.ray.cancel(ref, force=True)
        self.pending.clear()
