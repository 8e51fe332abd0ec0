"""Shared fixtures. Tests run the real libsumo and the committed networks (one simulation per process)."""
from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")

import importlib.util  # noqa: E402
import shutil  # noqa: E402

import pytest  # noqa: E402

import coin_sumo  # noqa: E402


def pytest_terminal_summary(terminalreporter, exitstatus: int, config: pytest.Config) -> None:
    """Say which optional tools the tests found (each missing one skips its tests, listed with the reason)."""
    have = {"pdflatex": shutil.which("pdflatex") is not None, "pdftotext": shutil.which("pdftotext") is not None,
            "ray": importlib.util.find_spec("ray") is not None}
    missing = [k for k, v in have.items() if not v]
    terminalreporter.write_line("optional test tools: " + (f"MISSING {', '.join(missing)} (see the README's Tests)"
                                                           if missing else "pdflatex, pdftotext, ray all found"))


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


@pytest.fixture(autouse=True)
def _isolated_method_registry():
    """Plugins a test registers at run time (``--plugin``, ``register``) stay in that test: without this, a
    test's throw-away plugin is listed by every later test in the same process."""
    from coin_sumo.methods import registry

    saved = dict(registry._RUNTIME)
    yield
    registry._RUNTIME.clear()
    registry._RUNTIME.update(saved)


def pytest_collection_modifyitems(session: pytest.Session, config: pytest.Config, items: list[pytest.Item]) -> None:
    """The learning tests first: their pool of two training processes is the suite's longest part, so with
    pytest-xdist's one worker per file it should start at once while the other worker takes the other files."""
    items.sort(key=lambda item: item.path.name != "test_learning.py")  # stable: every other order kept


def pytest_configure(config: pytest.Config) -> None:
    """One torch and one numba thread in the test process (the test modules already ask torch for one): with
    numba's default of a thread per core, each of COIN's parallel kernels waits for a thread on the other
    core, and a test that took 1-2 s took 35-42 s while a nice'd process held that core."""
    from coin_sumo.threads import set_threads

    set_threads(1)
