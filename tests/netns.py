"""Run a command in a network namespace of its own that has only loopback (`unshare -n`, lo brought up).

Ray advertises a node by the machine's outward address even when told 127.0.0.1; in a namespace with
loopback alone that address does not exist, so every Ray node and driver talks on 127.0.0.1. The Ray
tests run their drivers and clusters this way (it needs root, or user namespaces).
"""
from __future__ import annotations

import functools
import subprocess

LOOPBACK = "127.0.0.1"
#: Ray's wait for a node's agents (Python processes, slow to start when the core is busy), lengthened where
#: this Ray reads it; the wait for the metrics agent's port file is fixed in some versions (the cluster tests
#: then start the node again); and Ray's workers at the tests' own priority: Ray runs them at nice 15, so beside
#: the suite's other processes (nice 0) a Ray job got about 1/28 of a core and a 30 s test took 5-6 minutes
RAY_PATIENT_ENV = {"RAY_agent_register_timeout_ms": "300000", "RAY_worker_niceness": "0"}


def in_loopback_netns(cmd: list[str]) -> list[str]:
    """``cmd`` wrapped to run in a fresh network namespace with only ``lo``, brought up."""
    return ["unshare", "-n", "sh", "-c", 'ip link set lo up && exec "$@"', "sh", *cmd]


@functools.cache
def netns_available() -> bool:
    """Whether this process may create a network namespace and bring its loopback up."""
    try:
        return subprocess.run(in_loopback_netns(["true"]), capture_output=True, timeout=30).returncode == 0
    except (OSError, subprocess.TimeoutExpired):
        return False
