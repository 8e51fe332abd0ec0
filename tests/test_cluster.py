"""The Ray executor on a real multi-node Ray cluster on this machine, with no disk shared with the driver.

``ray.cluster_utils.Cluster`` starts a head node (no CPUs: it runs no jobs) and two worker nodes of one CPU
each, every node with a scratch root of its own (``COIN_BENCH_SCRATCH``), all on 127.0.0.1 inside a network
namespace that has only loopback. The driver (``coin-bench run --executor ray``) runs in a mount namespace of
its own where its store folder is bind-mounted: the nodes see that path empty, so a job that wrote to the
store's path instead of sending its files back would leave them there, and the store would miss them.
Checkpoints go to ``--storage`` (a folder every node reaches, as a bucket would be). Each check compares the
store with the local executor's, file by file (``store_compare``):

* a run across the nodes writes the same store;
* a worker node killed in the middle of a job: Ray runs the task again on the other node, it resumes from
  the stored checkpoint (not from zero), and the store is still the same;
* a driver SIGKILLed in the middle of the run and started again resumes the same store.

Minutes of CPU (a Ray cluster and six short jobs), so the group is marked ``cluster`` and left out of the
default run: ``python -m pytest -q -m cluster tests/test_cluster.py``. The one test collected outside the
namespace starts the others inside it.
"""
from __future__ import annotations

import importlib.util
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest

from netns import LOOPBACK, RAY_PATIENT_ENV, in_loopback_netns, netns_available
from store_compare import store_differences

from coin_sumo.bench.remote import SCRATCH_ENV

INNER_ENV = "COIN_BENCH_CLUSTER_TESTS"
INNER = os.environ.get(INNER_ENV) == "1"
pytestmark = [pytest.mark.cluster,
              pytest.mark.skipif(importlib.util.find_spec("ray") is None, reason="Ray not installed ([test] extra)")]

#: two itd3 jobs of 150 env steps, a checkpoint at the first episode end after every 30, the replay kept in
#: the checkpoints (as the paper profile does), so a resumed job continues exactly where it stopped
ARGS = ["--methods", "itd3", "--scenarios", "bottleneck", "--profile", "smoke",
        "--set", "protocol.train_env_steps=150", "--set", "protocol.checkpoint_every=30",
        "--set", "protocol.train_seeds=[0, 1]", "--set", "protocol.test_seeds=[0, 1]",
        "--set", "train_env.horizon=10", "--set", "train_env.max_agent_steps=20", "--set", "test_env.horizon=40",
        "--set", "sweep.test_seeds=[0]", "--set", "sweep.bottleneck=[8]",
        "--set", "method_config.learning_starts=64", "--set", "method_config.warmup_transitions=64",
        "--set", "method_config.checkpoint_replay=true"]
#: a lost node noticed within about a second, not Ray's default of many; a worker process given minutes to
#: start on a loaded core
SYSTEM_CONFIG = {"health_check_failure_threshold": 2, "health_check_period_ms": 500,
                 "health_check_initial_delay_ms": 0, "worker_register_timeout_seconds": 300}
#: how long a starting node may take to register (Ray waits 30 s, too little for a shared, loaded core)
NODE_START_S = 90
TIMEOUT = 1500


def test_cluster_checks_run_in_a_loopback_only_network_namespace():
    """Outside the namespace: run this file's checks inside one (with a Ray temp folder of their own)."""
    if INNER:
        pytest.skip("already inside the namespace")
    if not netns_available():
        pytest.skip("needs a network namespace (unshare -n: root or user namespaces)")
    ray_tmp = tempfile.mkdtemp(prefix="cbray", dir="/tmp")  # short: Ray's socket paths live under it
    env = {**os.environ, **RAY_PATIENT_ENV, INNER_ENV: "1", "RAY_TMPDIR": ray_tmp}
    # -n 0: the three checks share one cluster and run in order, in one process
    res = subprocess.run(in_loopback_netns([sys.executable, "-m", "pytest", "-q", "-x", "-p", "no:cacheprovider",
                                            "-n", "0", "-m", "cluster", __file__]),
                         capture_output=True, text=True, timeout=TIMEOUT + 600, env=env)
    assert res.returncode == 0, res.stdout[-8000:] + res.stderr[-3000:]
    assert "3 passed" in res.stdout, res.stdout[-3000:]


inner = pytest.mark.skipif(not INNER, reason="runs inside the loopback-only namespace (the test above starts it)")


def _patient(get_node):
    """Ray's node lookup, retried for NODE_START_S: a node start then waits that long for its raylet to
    register instead of Ray's fixed 30 s (it asks again in a loop and gives up after 30 s)."""
    def lookup(*args, **kwargs):
        deadline = time.monotonic() + NODE_START_S
        while True:
            try:
                return get_node(*args, **kwargs)
            except RuntimeError:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.5)
    return lookup


def _agent_ports() -> dict[str, int]:
    """Free ports for a node's agents: given their ports, a raylet does not wait for the agents (Python
    processes, slow to start on a loaded core) to write them to files, a wait Ray caps at about 15 s."""
    import socket

    names = ("metrics_agent_port", "metrics_export_port", "runtime_env_agent_port", "dashboard_agent_listen_port")
    socks = [socket.socket() for _ in names]
    for s in socks:
        s.bind((LOOPBACK, 0))
    ports = {n: s.getsockname()[1] for n, s in zip(names, socks)}
    for s in socks:
        s.close()
    return ports


def _started(start, tries: int = 3):
    """``start()``, tried again when the node it starts gives up on its own agents: a raylet waits a fixed 15 s
    or so for its metrics agent (a Python process) to write its port file, which a loaded core can miss; the
    raylet then exits, taking its agents with it, and a new try starts afresh."""
    for i in range(tries):
        try:
            return start()
        except Exception as exc:  # noqa: BLE001 - Ray raises a bare Exception for a node that did not start
            if "timed out during startup" not in str(exc) or i == tries - 1:
                raise
    raise AssertionError("unreachable")


class LocalCluster:
    """A head and worker nodes; ``add`` starts a worker node with its own scratch root."""

    def __init__(self, base: Path):
        import ray._private.services
        from ray.cluster_utils import Cluster

        ray._private.services.get_node = _patient(ray._private.services.get_node)
        for k, v in RAY_PATIENT_ENV.items():  # inherited by every node's raylet
            os.environ.setdefault(k, v)

        self.base = base
        self.cluster = _started(lambda: Cluster(initialize_head=True, head_node_args={
            "num_cpus": 0, "node_ip_address": LOOPBACK, "include_dashboard": False, "_system_config": SYSTEM_CONFIG,
            **_agent_ports()}))
        self.nodes: dict[str, tuple[object, Path]] = {}

    @property
    def address(self) -> str:
        return self.cluster.address

    def add(self, name: str) -> None:
        scratch = self.base / f"scratch-{name}"
        scratch.mkdir()
        os.environ[SCRATCH_ENV] = str(scratch)  # the node's processes (and the jobs' workers) inherit it
        try:
            node = _started(lambda: self.cluster.add_node(num_cpus=1, node_ip_address=LOOPBACK, **_agent_ports()))
        finally:
            os.environ.pop(SCRATCH_ENV)
        self.nodes[name] = (node, scratch)
        self.cluster.wait_for_nodes()

    def node_running(self, jid: str) -> str | None:
        """The worker node whose scratch holds job ``jid``'s folder now."""
        for name, (_, scratch) in self.nodes.items():
            if any(scratch.glob(f"coin-bench-{jid}-*")):
                return name
        return None

    def kill(self, name: str) -> None:
        node, _ = self.nodes.pop(name)
        self.cluster.remove_node(node, allow_graceful=False)  # SIGKILL: the node is lost, not drained


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    c = LocalCluster(tmp_path_factory.mktemp("cluster"))
    c.add("a")
    c.add("b")
    yield c
    c.cluster.shutdown()


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """The same run on the local executor."""
    out = tmp_path_factory.mktemp("local") / "store"
    res = subprocess.run([sys.executable, "-m", "coin_sumo.cli", "run", *ARGS, "--out", str(out), "--workers", "2"],
                         capture_output=True, text=True, timeout=TIMEOUT)
    assert res.returncode == 0, res.stderr
    return out


def driver(cluster: LocalCluster, real: Path, seen: Path, storage: Path) -> subprocess.Popen:
    """`coin-bench run --executor ray` on the cluster, its store at ``seen/store``: in the driver's own mount
    namespace ``seen`` is ``real`` (bind-mounted); the nodes see ``seen`` as the empty folder it is."""
    real.mkdir(exist_ok=True)
    seen.mkdir(exist_ok=True)
    cmd = ["unshare", "-m", "sh", "-c", 'mount --bind "$1" "$2" && shift 2 && exec "$@"', "sh", str(real), str(seen),
           sys.executable, "-m", "coin_sumo.cli", "run", *ARGS, "--executor", "ray", "--ray-address", cluster.address,
           "--storage", str(storage), "--out", str(seen / "store"), "--workers", "2"]
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)


def finish(proc: subprocess.Popen) -> str:
    _, err = proc.communicate(timeout=TIMEOUT)
    assert proc.returncode == 0, err[-3000:]
    return err


def first_checkpoint(proc: subprocess.Popen, storage: Path) -> Path:
    """The first checkpoint a job stores (polled while the driver runs)."""
    deadline = time.monotonic() + TIMEOUT
    while time.monotonic() < deadline:
        found = sorted(storage.rglob("checkpoint.pt"))
        if found:
            return found[0]
        assert proc.poll() is None, proc.communicate()[1][-3000:]
        time.sleep(0.2)
    raise AssertionError("no checkpoint was stored")


def check_store(reference: Path, real: Path, seen: Path, cluster: LocalCluster, storage: Path,
                scratch_clean: bool = True) -> None:
    """The store equals the local executor's; no node wrote to the store's path; the finished jobs' stored
    checkpoints are deleted; (``scratch_clean``) no job left its scratch folder behind (a SIGKILLed one does)."""
    assert store_differences(reference, real / "store") == []
    assert list(seen.iterdir()) == []  # what the nodes see at the store's path: nothing was written there
    for name, (_, scratch) in cluster.nodes.items():
        assert not scratch_clean or list(scratch.iterdir()) == [], name
    assert list(storage.rglob("checkpoint.pt")) == []


def resumed(store: Path) -> dict[str, int]:
    return {d.name: json.loads((d / "result.json").read_text())["resumed_from_env_steps"]
            for d in sorted((store / "jobs").iterdir())}


@inner
def test_a_run_across_nodes_writes_the_local_executors_store(cluster, reference, tmp_path):
    real, seen, storage = tmp_path / "real", tmp_path / "seen", tmp_path / "storage"
    finish(driver(cluster, real, seen, storage))
    check_store(reference, real, seen, cluster, storage)
    assert set(resumed(real / "store").values()) == {0}  # nothing was lost, nothing resumed


@inner
def test_a_node_lost_mid_job_is_survived_and_the_job_resumes(cluster, reference, tmp_path):
    """A worker node is SIGKILLed once its job stored a checkpoint; Ray runs the task again on the other node,
    it resumes from that checkpoint (its result says from which env step), and the store is the same. (No
    node is added in its place: a node started on a loaded core can miss Ray's fixed 15 s wait for its
    agents, and the test would then check the machine's load, not the executor.)"""
    real, seen, storage = tmp_path / "real", tmp_path / "seen", tmp_path / "storage"
    proc = driver(cluster, real, seen, storage)
    jid = first_checkpoint(proc, storage).parent.name
    victim = cluster.node_running(jid)
    assert victim is not None, f"job {jid} stored a checkpoint but runs on no node"
    cluster.kill(victim)  # the other node takes the task once its own job is done
    finish(proc)
    check_store(reference, real, seen, cluster, storage)
    assert resumed(real / "store")[jid] > 0
    manifest = json.loads((real / "store" / "manifest.json").read_text())
    assert {e["state"] for e in manifest["jobs"].values()} == {"done"}


@inner
def test_a_driver_killed_mid_run_and_started_again_resumes_the_store(cluster, reference, tmp_path):
    real, seen, storage = tmp_path / "real", tmp_path / "seen", tmp_path / "storage"
    proc = driver(cluster, real, seen, storage)
    first_checkpoint(proc, storage)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    err = finish(driver(cluster, real, seen, storage))
    assert "resuming" in err
    check_store(reference, real, seen, cluster, storage, scratch_clean=False)  # the killed driver's jobs left theirs
    assert max(resumed(real / "store").values()) > 0
