"""A Ray job away from the store (coin_sumo/bench/remote.py), without Ray: what travels with a job, what
comes back, the checkpoint storage, and the one-line errors of --storage.

A node of a cluster has no path to the driver's disk, so the checks delete the driver's copy of a scenario
file before the job's copy is read, and use fsspec's in-memory filesystem as a second storage backend
beside a local folder (a real fsspec filesystem, as s3:// or gs:// would be).
"""
from __future__ import annotations

import shutil
import uuid

import pytest

from coin_sumo.bench import remote
from coin_sumo.bench.store import ResultsStore, StoreError
from coin_sumo.scenario_file import read_scenario_file
from coin_sumo.train import CHECKPOINT_NAME, LOG_NAME

PLUGIN = '''
from baselines.itd3 import ITD3


class Shipped(ITD3):
    """ITD3 under another name, from a plugin file."""

    name = "shipped-itd3"
    summary = "a plugin that travels with its job"
'''


@pytest.fixture(scope="module")
def grid_net(tmp_path_factory):
    from test_custom_scenario import netgenerate

    return netgenerate(tmp_path_factory.mktemp("net") / "grid.net.xml")


@pytest.mark.parametrize("absolute", [False, True], ids=["relative-net-path", "absolute-net-path"])
def test_a_scenario_file_and_a_plugin_travel_as_contents(tmp_path, grid_net, absolute):
    """The job's copies are read after the driver's folder is gone: same scenario, network bytes and routes,
    the network named from the job's own folder; the plugin loads from its copy under its own name."""
    from test_custom_scenario import SCENARIO

    from coin_sumo.methods.registry import load_plugin

    src = tmp_path / "driver"
    src.mkdir()
    shutil.copy(grid_net, src / "grid.net.xml")
    net_value = str(src / "grid.net.xml") if absolute else "grid.net.xml"
    (src / "grid.toml").write_text(SCENARIO.replace('net_file = "grid.net.xml"', f'net_file = "{net_value}"'))
    (src / "plugin.py").write_text(PLUGIN)
    original = read_scenario_file(src / "grid.toml")
    net_bytes = (src / "grid.net.xml").read_bytes()
    spec = remote.pack_inputs({"id": "j", "scenario": "grid3", "scenario_file": str(src / "grid.toml"),
                               "plugins": [str(src / "plugin.py")]})
    shutil.rmtree(src)  # the node has no path to the driver's disk

    local = remote._unpack(spec, tmp_path / "node")
    copy = read_scenario_file(local["scenario_file"])
    assert copy["net_path"].parent == tmp_path / "node"
    assert copy["net_path"].read_bytes() == net_bytes
    assert (copy["name"], copy["routes"], copy["spawn_lanes"], copy["default_agents"]) == \
        (original["name"], original["routes"], original["spawn_lanes"], original["default_agents"])
    assert "inputs" not in local and load_plugin(local["plugins"][0]).name == "shipped-itd3"


@pytest.mark.parametrize("backend", ["local", "memory"])
def test_checkpoint_storage_round_trip(tmp_path, backend):
    """store_checkpoint then fetch_checkpoint into a fresh folder gives the same bytes, whole (no temporary
    file left); a job with nothing stored fetches nothing; remove_checkpoint deletes the job's folder."""
    url = str(tmp_path / "storage") if backend == "local" else f"memory://coin-bench-{uuid.uuid4().hex}"
    job = f"{url}/run/job"
    work = tmp_path / "work"
    work.mkdir()
    (work / LOG_NAME).write_text("episode,env_steps\n0,30\n")
    (work / CHECKPOINT_NAME).write_bytes(bytes(range(256)) * 40)
    fresh = tmp_path / "fresh"
    fresh.mkdir()
    assert remote.fetch_checkpoint(job, fresh) is False and list(fresh.iterdir()) == []
    remote.check_storage(url)
    remote.store_checkpoint(job, work)
    fs, path = remote.open_storage(job)
    assert sorted(p.rsplit("/", 1)[-1] for p in fs.ls(path, detail=False)) == sorted([LOG_NAME, CHECKPOINT_NAME])
    assert remote.fetch_checkpoint(job, fresh) is True
    for name in (LOG_NAME, CHECKPOINT_NAME):
        assert (fresh / name).read_bytes() == (work / name).read_bytes()
    remote.remove_checkpoint(job)
    assert not fs.exists(path)


def test_each_run_has_a_storage_folder_of_its_own(tmp_path, monkeypatch):
    """Another config, or another store, never resumes from this run's checkpoints; a relative path is made
    absolute on the driver (a task's working folder is not the driver's)."""
    monkeypatch.chdir(tmp_path)
    a = remote.run_storage("ckpts", {"protocol": {"train_env_steps": 150}}, tmp_path / "store")
    assert a.startswith(str(tmp_path / "ckpts") + "/store-")
    assert a == remote.run_storage(str(tmp_path / "ckpts"), {"protocol": {"train_env_steps": 150}}, tmp_path / "store")
    assert a != remote.run_storage("ckpts", {"protocol": {"train_env_steps": 151}}, tmp_path / "store")
    assert a != remote.run_storage("ckpts", {"protocol": {"train_env_steps": 150}}, tmp_path / "other")
    assert remote.run_storage("s3://bucket/x/", {}, tmp_path / "s").startswith("s3://bucket/x/s-")


def test_the_files_a_job_sends_back_land_in_its_folder_and_nowhere_else(tmp_path):
    store = ResultsStore(tmp_path / "store")
    files = {"config.json": b"{}", "result.json": b'{"state": "done"}', "sub/extra.csv": b"a\n1\n"}
    store.write_job_files("j", files)
    d = tmp_path / "store" / "jobs" / "j"
    assert {str(p.relative_to(d)): p.read_bytes() for p in d.rglob("*") if p.is_file()} == files
    assert store.job_done("j")
    with pytest.raises(StoreError, match="outside its folder"):
        store.write_job_files("k", {"../j/result.json": b"{}"})
    assert (d / "result.json").read_bytes() == b'{"state": "done"}'


@pytest.mark.parametrize("args, message", [
    (["--storage", "{tmp}/s"], "--storage is for --executor ray"),
    (["--executor", "ray", "--storage", "{tmp}/file/s"], "cannot write checkpoint storage"),
    (["--executor", "ray", "--storage", "nosuchproto://x"], "--storage nosuchproto://x"),
])
def test_bad_storage_is_one_clear_line(tmp_path, capsys, args, message):
    from coin_sumo.cli import main

    (tmp_path / "file").write_text("")
    code = main(["run", "--methods", "itd3", "--scenarios", "bottleneck", "--out", str(tmp_path / "store"),
                 *[a.format(tmp=tmp_path) for a in args]])
    err = capsys.readouterr().err
    assert code != 0
    assert message in err and "Traceback" not in err and len(err.strip().splitlines()) == 1, err
    assert not (tmp_path / "store").exists()  # refused before anything was written
