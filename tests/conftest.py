"""Shared fixtures. Tests run the real libsumo and the committed networks (one simulation per process)."""
from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")

import pytest  # noqa: E402

import coin_sumo  # noqa: E402


@pytest.fixture
def make():
    """make_env that closes what it opened."""
    envs = []

    def _make(*args, **kwargs):
        env = coin_sumo.make_env(*args, **kwargs)
        envs.append(env)
        return env

    yield _make
    for env in envs:
        env.close()
