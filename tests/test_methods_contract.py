"""The Method contract, the registry (entry points, plugins from files) and their error messages."""
from __future__ import annotations

import dataclasses
import re
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
import torch

from coin_sumo.methods.base import ContractError, JointFrame, Method, config_docs, config_from_dict, \
    resolve_device, validate_method_class
from coin_sumo.methods.registry import PluginError, UnknownMethodError, get_method, list_methods, load_plugin, \
    make_method, registered_names

torch.set_num_threads(1)
ROOT = Path(__file__).resolve().parents[1]
TEMPLATE = ROOT / "examples" / "plugin_template.py"


def test_builtins_register_through_entry_points():
    names = registered_names()
    assert {"itd3", "traco"} <= set(names)
    listed = dict(list_methods())
    assert listed["itd3"] and not listed["itd3"].startswith("BROKEN")
    assert "no public code" in listed["traco"]
    for name in names:  # every registered method satisfies the contract
        if listed[name].startswith("BROKEN"):
            continue
        validate_method_class(get_method(name))


@pytest.mark.lint
def test_every_registered_config_field_has_a_doc():
    listed = dict(list_methods())
    for name in registered_names():
        if listed[name].startswith("BROKEN"):
            continue
        cls = get_method(name)
        fields = {f.name for f in dataclasses.fields(cls.Config)}
        assert set(config_docs(cls.Config)) == fields, f"{name}: config fields without a #: doc"


#: the longest a config field's ``#:`` doc may be: one line that says what the field is; the reasons go to docs/
MAX_FIELD_DOC = 140


@pytest.mark.lint
def test_every_config_field_doc_is_one_short_line():
    """Every field of the methods' Configs, the env's and the scripted driver's has a one-line ``#:`` doc on its
    own line of at most MAX_FIELD_DOC characters (a field's history and rationale live in docs/)."""
    from coin_sumo.env.env import EnvConfig
    from coin_sumo.scripted import ScriptedConfig

    listed = dict(list_methods())
    classes = [get_method(n).Config for n in registered_names() if not listed[n].startswith("BROKEN")]
    for cls in [*classes, EnvConfig, ScriptedConfig]:
        docs = config_docs(cls)
        assert set(docs) == {f.name for f in dataclasses.fields(cls)}, f"{cls.__name__}: a field without a #: doc"
        long = {k: len(v) for k, v in docs.items() if len(v) > MAX_FIELD_DOC}
        assert not long, f"{cls.__name__}: field docs over {MAX_FIELD_DOC} characters: {long}"


def test_unknown_method_lists_registered_names():
    with pytest.raises(UnknownMethodError) as exc:
        get_method("no-such-method")
    msg = str(exc.value)
    assert "no-such-method" in msg and "itd3" in msg and "traco" in msg


def test_device_auto_and_config_overrides():
    assert resolve_device("auto").type == ("cuda" if torch.cuda.is_available() else "cpu")
    m = make_method("itd3", device="cpu", buffer_size=1000, batch_size="32")
    assert m.config.batch_size == 32 and m.device.type == "cpu"
    with pytest.raises(ValueError, match="unknown config field.*'nope'.*known"):
        config_from_dict(m.Config, {"nope": 1})


def test_contract_check_names_what_is_missing():
    class NoUpdate(Method):
        name = "x"
        summary = "x"

        @dataclasses.dataclass
        class Config:
            a: int = 1  #: doc

        def act(self, obs, agent_ids, states=None, deterministic=False): ...
        def observe(self, frame): ...
        def update_due(self, env_steps): ...
        def state_dict(self): ...
        def load_state_dict(self, state): ...

    with pytest.raises(ContractError, match=r"NoUpdate .*missing method 'update\(\)'"):
        validate_method_class(NoUpdate)

    class NoDefaults(NoUpdate):
        @dataclasses.dataclass
        class Config:
            a: int  #: no default

        def update(self): ...

    with pytest.raises(ContractError, match=r"defaults for Config fields \['a'\]"):
        validate_method_class(NoDefaults)
    with pytest.raises(ContractError, match="'summary'"):
        validate_method_class(type("Bare", (), {"name": "b"}))


def test_joint_frame_check():
    n = 3
    f = JointFrame(ids=["a", "b", "c"], obs=np.zeros((n, 91), np.float32), states=np.zeros((n, 10), np.float32),
                   actions=np.zeros((n, 2), np.float32), rewards=np.zeros(n, np.float32), global_reward=0.0,
                   terminated=np.zeros(n, bool), truncated=np.zeros(n, bool), next_obs=np.zeros((2, 91), np.float32),
                   next_states=np.zeros((n, 10), np.float32))
    with pytest.raises(ValueError, match="next_obs"):
        f.check()


# ---- plugins from files ------------------------------------------------------------------------
@pytest.mark.lint
def test_docs_template_is_the_example_file():
    md = (ROOT / "docs" / "methods.md").read_text()
    blocks = [b for b in re.findall(r"```python\n(.*?)```", md, re.S) if "class MyDDPG(Method)" in b]
    assert len(blocks) == 1 and blocks[0] == TEMPLATE.read_text()


def test_plugin_from_the_docs_template_loads_and_trains(tmp_path):
    """The template of docs/methods.md, as printed, trains on the real intersection with respawning agents."""
    from coin_sumo.train import read_log, train

    md = (ROOT / "docs" / "methods.md").read_text()
    src = [b for b in re.findall(r"```python\n(.*?)```", md, re.S) if "class MyDDPG(Method)" in b][0]
    path = tmp_path / "my_method.py"
    path.write_text(src)
    cls = load_plugin(path)
    assert cls.name == "my-ddpg" and get_method("my-ddpg") is cls
    assert ("my-ddpg", cls.summary) in list_methods()
    m = make_method("my-ddpg", device="cpu", seed=0, learning_starts=20, batch_size=16, buffer_size=2000)
    seen: list[JointFrame] = []
    observe = m.observe
    m.observe = lambda f: (seen.append(f), observe(f))  # also check the frames it got
    res = train(m, "intersection", 120, seed=0, out_dir=tmp_path / "run", num_agents=8,
                env_overrides={"horizon": 30, "max_agent_steps": 25})
    assert res["updates"] > 50 and len(read_log(tmp_path / "run")) >= 2
    assert len({a for f in seen for a in f.ids}) > 8  # agents ended and new ones spawned
    for f in seen:  # each row's next state is that agent's own: within one step's travel (80 km/h x 0.1 s)
        assert (np.hypot(*(f.next_states[:, :2] - f.states[:, :2]).T) <= 22.3 * 0.1 + 0.5).all()
        np.testing.assert_allclose(f.next_obs[:, 5:7], (np.clip(f.actions, -1, 1) + 1) / 2, atol=1e-5)
    state = torch.load(tmp_path / "run" / "checkpoint.pt", weights_only=True)
    assert state["method"] == "my-ddpg"


def test_plugin_on_the_real_env(tmp_path):
    from coin_sumo.train import train

    cls = load_plugin(TEMPLATE)
    m = cls(91, 10, 2, cls.Config(learning_starts=30, batch_size=16, buffer_size=5000), device="cpu", seed=0)
    res = train(m, "straight", 60, seed=0, out_dir=tmp_path, env_overrides={"horizon": 20, "max_agent_steps": 40})
    assert res["env_steps"] == 60 and res["updates"] > 0


def write(tmp_path: Path, name: str, body: str) -> Path:
    p = tmp_path / name
    p.write_text(textwrap.dedent(body))
    return p


def test_plugin_that_fails_to_import_names_the_file_and_line(tmp_path):
    p = write(tmp_path, "broken.py", """\
        import numpy as np
        raise RuntimeError("boom")
        """)
    with pytest.raises(PluginError) as exc:
        load_plugin(p)
    msg = str(exc.value)
    assert str(p) in msg and "line 2" in msg and "RuntimeError: boom" in msg and "\n" not in msg
    p2 = write(tmp_path, "syntax.py", "def f(:\n")
    with pytest.raises(PluginError, match=r"syntax\.py failed to import \(line 1\): SyntaxError"):
        load_plugin(p2)
    p3 = write(tmp_path, "missing_dep.py", "import not_a_real_module_xyz\n")
    with pytest.raises(PluginError, match="missing_dep.py.*No module named 'not_a_real_module_xyz'"):
        load_plugin(p3)
    with pytest.raises(PluginError, match="file not found"):
        load_plugin(tmp_path / "nope.py")


def test_plugin_lacking_the_contract_names_what_is_missing(tmp_path):
    src = TEMPLATE.read_text()
    # the template minus its update() and with no summary
    no_update = re.sub(r"    def update\(self\).*?(?=\n    def state_dict)", "", src, flags=re.S)
    no_update = no_update.replace('    summary = "example plugin: independent DDPG with parameter sharing"\n', "")
    p = write(tmp_path, "incomplete.py", no_update)
    with pytest.raises(PluginError) as exc:
        load_plugin(p)
    msg = str(exc.value)
    assert str(p) in msg and "method 'update()'" in msg and "'summary'" in msg and "\n" not in msg
    p2 = write(tmp_path, "empty.py", "X = 1\n")
    with pytest.raises(PluginError, match=r"empty\.py: no Method class found"):
        load_plugin(p2)


def test_a_broken_entry_point_does_not_break_listing(tmp_path, monkeypatch):
    """A real (temporary) distribution whose entry point cannot import is listed as BROKEN; the others still load."""
    dist = tmp_path / "broken_plugin-0.1.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: broken-plugin\nVersion: 0.1\n")
    (dist / "entry_points.txt").write_text("[coin_sumo.methods]\nbroken-one = not_a_module_abc:Thing\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    listed = dict(list_methods())
    assert listed["broken-one"].startswith("BROKEN") and "not_a_module_abc" in listed["broken-one"]
    assert not listed["itd3"].startswith("BROKEN")
    with pytest.raises(PluginError, match="broken-one.*failed to import"):
        get_method("broken-one")
    assert "broken-one" not in sys.modules


def test_plugin_may_not_take_a_registered_name(tmp_path):
    src = TEMPLATE.read_text().replace('name = "my-ddpg"', 'name = "itd3"')
    with pytest.raises(PluginError, match="'itd3' is already registered by baselines.itd3:ITD3"):
        load_plugin(write(tmp_path, "clash.py", src))
    assert get_method("itd3").__module__ == "baselines.itd3"  # the built-in is untouched
    first = load_plugin(TEMPLATE)
    again = load_plugin(write(tmp_path, "copy.py", TEMPLATE.read_text()))  # loading a plugin again replaces it
    assert get_method("my-ddpg") is again and again is not first


@pytest.mark.lint
def test_the_straight_preset_table_in_the_docs_is_the_preset():
    """docs/learning-tests.md's table of the "straight" preset (config, env steps, episode length per method)
    says what coin_sumo/methods/presets.py holds."""
    from coin_sumo.methods import presets

    md = (ROOT / "docs" / "learning-tests.md").read_text()
    section = md.split("## The preset and why each setting", 1)[1].split("\n## ", 1)[0]
    rows = [ln.strip("|").split("|") for ln in section.splitlines() if ln.startswith("| ") and "`STRAIGHT_" in ln]
    seen = {}
    for names, config, steps, episode in ([c.strip() for c in r] for r in rows):
        for name in names.split(", "):
            seen[name] = (config.strip("`"), int(steps.replace(",", "")), int(episode.split()[0]))
    expected = {}
    for name, p in presets.PRESETS["straight"].items():
        config = next(k for k in ("STRAIGHT_TD3_FOUR_STEPS", "STRAIGHT_COIN", "STRAIGHT_PPO")
                      if getattr(presets, k) is p.method_config)
        expected[name] = (config, p.env_steps, p.env["max_agent_steps"])
    assert seen == expected
