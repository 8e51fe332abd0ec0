"""Run configuration: profiles (plain TOML files), overrides, the resolved config and its diff.

A profile is data: `coin_sumo/bench/profiles/<name>.toml` or any TOML file a user copies and edits.
The resolved config (profile + command-line choices + `--set` overrides) is what `run.toml` holds;
running again with a different resolved config for the same store is refused, naming what differs.
"""
from __future__ import annotations

import copy
import tomllib
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from coin_sumo.names import nearest
from coin_sumo.scenario_file import (AGENT_STEPS_WHY, BACKGROUND_WHY, HORIZON_WHY, MAX_AGENT_STEPS, MAX_BACKGROUND,
                                     MAX_HORIZON)

PROFILE_DIR = Path(__file__).with_name("profiles")
PROFILES = ("smoke", "quick", "paper")
MAX_SEED = 2**31 - 1  #: seeds are 0..MAX_SEED (SUMO takes 31-bit seeds)

#: the sections and keys a profile may hold, with their types (method_config is checked against the methods)
SCHEMA: dict[str, dict[str, type | tuple[type, ...]]] = {
    "protocol": {"train_env_steps": int, "train_seeds": list, "test_seeds": list, "checkpoint_every": int},
    "train_env": {"horizon": int, "max_agent_steps": int},
    # ssm: SUMO's surrogate safety measures in the test episodes (docs/ssm.md; off by default)
    "test_env": {"horizon": int, "max_agent_steps": int, "ssm": bool},
    "sweep": {"enabled": bool, "test_seeds": list, "intersection": list, "roundabout": list, "bottleneck": list},
    #: mixed traffic (docs/mixed-traffic.md); absent or enabled = false (every built-in profile) = the paper's
    "mixed": {"enabled": bool, "background": int, "model": str},
    "method_config": {},
}
#: integer keys that must be at least 1
POSITIVE = {("protocol", "train_env_steps"), ("protocol", "checkpoint_every"), ("train_env", "horizon"),
            ("train_env", "max_agent_steps"), ("test_env", "horizon"), ("test_env", "max_agent_steps")}
#: seed lists: non-empty (the sweep's only when it is enabled), no duplicates, each in 0..MAX_SEED
SEED_LISTS = {("protocol", "train_seeds"), ("protocol", "test_seeds"), ("sweep", "test_seeds")}
MAX_TRAIN_SEEDS = 1000  #: train seeds of a run (each is one job per method and scenario)
MAX_TEST_SEEDS = 10_000  #: test seeds of a run (each is one test episode per job)
MAX_TRAIN_ENV_STEPS = 10**9  #: a job's training env steps (1000 times the paper's 1M; years of CPU time)
#: upper bounds of integer keys, with the reason the refusal gives (docs/limits.md)
UPPER: dict[tuple[str, str], tuple[int, str]] = {
    ("protocol", "train_env_steps"): (MAX_TRAIN_ENV_STEPS, "1000 times the paper's 1M steps a job"),
    ("protocol", "checkpoint_every"): (MAX_TRAIN_ENV_STEPS, "no more than a job's training"),
    ("protocol", "train_seeds"): (MAX_TRAIN_SEEDS, "each train seed is one job per method and scenario"),
    ("protocol", "test_seeds"): (MAX_TEST_SEEDS, "each test seed is one test episode per job"),
    ("sweep", "test_seeds"): (MAX_TEST_SEEDS, "each is one episode per job and sweep count"),
    ("mixed", "background"): (MAX_BACKGROUND, BACKGROUND_WHY),
    **{(s, "horizon"): (MAX_HORIZON, HORIZON_WHY) for s in ("train_env", "test_env")},
    **{(s, "max_agent_steps"): (MAX_AGENT_STEPS, AGENT_STEPS_WHY) for s in ("train_env", "test_env")},
}
SWEEP_SCENARIOS = ("intersection", "roundabout", "bottleneck")


class ConfigError(ValueError):
    """A profile or override that cannot be used (the message says which and why)."""




def load_profile(name_or_path: str) -> dict[str, Any]:
    """A built-in profile by name, or a TOML file by path."""
    path = Path(name_or_path)
    if name_or_path in PROFILES:
        path = PROFILE_DIR / f"{name_or_path}.toml"
    elif not path.suffix == ".toml" or not path.is_file():
        raise ConfigError(f"unknown profile {name_or_path!r}: use one of {', '.join(PROFILES)} or a .toml file path"
                          + nearest(name_or_path, PROFILES))
    try:
        data = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"malformed profile {path}: {exc}") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"cannot read profile {path}: {getattr(exc, 'strerror', None) or exc}") from None
    validate(data, str(path))
    return data


def _is_int(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def check_int_list(values: list[Any], name: str, lo: int, hi: int, allow_empty: bool = False,
                   max_len: tuple[int, str] | None = None) -> None:
    """A list of distinct integers in lo..hi (duplicates would run or count the same episode twice), at most
    ``max_len[0]`` long (``max_len[1]``: why); one pass over the list, so a long one is refused at once."""
    if not values and not allow_empty:
        raise ConfigError(f"{name} is empty: give at least one value")
    if max_len is not None and len(values) > max_len[0]:
        raise ConfigError(f"{name} holds {len(values)} values, more than {max_len[0]} ({max_len[1]})")
    seen: set[int] = set()
    dup = None
    for x in values:
        if not _is_int(x):
            raise ConfigError(f"{name} must be a list of integers, got {_short(values)}")
        if not lo <= x <= hi:
            raise ConfigError(f"{name}: {x} is out of range (accepted: {lo}..{hi})")
        if x in seen and (dup is None or x < dup):
            dup = x
        seen.add(x)
    if dup is not None:
        raise ConfigError(f"{name} holds {dup} more than once ({_short(values)}): give each value once")


def _short(values: list[Any], n: int = 12) -> str:
    """A list's repr, cut after ``n`` items (a message stays one readable line)."""
    return repr(values) if len(values) <= n else repr(values[:n])[:-1] + f", ... ({len(values)} values)]"


def validate(data: dict[str, Any], where: str) -> None:
    """Sections, keys, types, signs and ranges of a profile; ConfigError naming the first bad field."""
    for section, value in data.items():
        if section not in SCHEMA:
            raise ConfigError(f"{where}: unknown section [{section}] (valid: {', '.join(SCHEMA)})"
                              + nearest(section, SCHEMA))
        if not isinstance(value, dict):
            raise ConfigError(f"{where}: [{section}] must be a table")
        if section == "method_config":
            continue  # checked against the chosen methods' Config dataclasses: check_method_config
        for key, v in value.items():
            if key not in SCHEMA[section]:
                raise ConfigError(f"{where}: unknown key {section}.{key} (valid: {', '.join(SCHEMA[section])})"
                                  + nearest(key, SCHEMA[section]))
            typ = SCHEMA[section][key]
            if not isinstance(v, typ) or (typ is int and isinstance(v, bool)):
                raise ConfigError(f"{where}: {section}.{key} must be {typ.__name__}, got {v!r}")
            if (section, key) in POSITIVE and v < 1:
                raise ConfigError(f"{where}: {section}.{key} must be at least 1, got {v!r}")
            if typ is int and (section, key) in UPPER and v > UPPER[section, key][0]:
                hi, why = UPPER[section, key]
                raise ConfigError(f"{where}: {section}.{key} = {v!r} is more than {hi} ({why})")
            if (section, key) in SEED_LISTS:
                enabled = section != "sweep" or data["sweep"].get("enabled", False)
                check_int_list(v, f"{where}: {section}.{key}", 0, MAX_SEED, allow_empty=not enabled,
                               max_len=UPPER[section, key])
            elif typ is list:  # the sweep's agent counts; their upper bound is checked per scenario at plan time
                check_int_list(v, f"{where}: {section}.{key}", 1, 10**6, allow_empty=True)
    for key in ("train_env_steps", "train_seeds", "test_seeds"):
        if key not in data.get("protocol", {}):
            raise ConfigError(f"{where}: missing protocol.{key}")
    sweep = data.get("sweep", {})
    if sweep.get("enabled") and not sweep.get("test_seeds"):
        raise ConfigError(f"{where}: sweep.enabled is true but sweep.test_seeds is missing or empty")
    _check_mixed(data.get("mixed", {}), where)


def _check_mixed(mixed: dict[str, Any], where: str) -> None:
    """An enabled [mixed] section needs background >= 1 and, if given, one of SUMO's car-following models."""
    if not mixed.get("enabled"):
        return
    if mixed.get("background", 0) < 1:
        raise ConfigError(f"{where}: mixed.enabled is true but mixed.background is missing or below 1 "
                          f"(the number of SUMO-driven vehicles), got {mixed.get('background')!r}")
    from coin_sumo.sim.sumo import CAR_FOLLOWING_MODELS

    model = mixed.get("model", "Krauss")
    if model not in CAR_FOLLOWING_MODELS:
        raise ConfigError(f"{where}: mixed.model {model!r} is not a SUMO car-following model (accepted: "
                          f"{', '.join(CAR_FOLLOWING_MODELS)})" + nearest(model, CAR_FOLLOWING_MODELS))


def mixed_env(resolved: dict[str, Any]) -> dict[str, Any]:
    """The make_env overrides of an enabled [mixed] section (none when it is absent or off)."""
    mixed = resolved.get("mixed", {})
    if not mixed.get("enabled"):
        return {}
    return {"background": int(mixed["background"]), "background_model": str(mixed.get("model", "Krauss"))}


def scenario_capacity(scenario: str) -> int:
    """The most initial agents `scenario` can hold: its spawn slots (from the network geometry)."""
    from coin_sumo.scenarios import get_scenario
    from coin_sumo.sim.geometry import load_geometry

    return sum(len(sl.slot_xy) for sl in load_geometry(get_scenario(scenario)).spawn_lanes)


def check_sweep_capacity(resolved: dict[str, Any]) -> None:
    """Each planned scenario's sweep counts against its spawn slots, before any job is trained."""
    sweep = resolved.get("sweep", {})
    if not sweep.get("enabled"):
        return
    for scenario in resolved["scenarios"]:
        counts = sweep.get(scenario, [])
        if counts:
            cap = scenario_capacity(scenario)
            bad = [c for c in counts if not 1 <= c <= cap]
            if bad:
                raise ConfigError(f"sweep.{scenario}: {bad[0]} initial agents is out of range "
                                  f"(accepted: 1..{cap}, the scenario's spawn slots)")


def type_ok(value: Any, default: Any) -> bool:
    """Whether `value` may replace a config field whose default is `default` (int for float is fine)."""
    if default is None:
        return True
    if isinstance(default, bool):
        return isinstance(value, bool)
    if isinstance(default, int):
        return _is_int(value)
    if isinstance(default, float):
        return _is_int(value) or isinstance(value, float)
    if isinstance(default, (list, tuple)):
        return isinstance(value, (list, tuple))
    return isinstance(value, type(default))


def check_method_config(values: dict[str, Any], classes: dict[str, type], registered: dict[str, type] | None = None,
                        explicit: set[str] | frozenset[str] = frozenset()) -> None:
    """method_config keys against the methods' Config dataclasses, read at run time (new fields pass).

    A key must be a field of some registered method (a profile is shared by runs of different method
    subsets, so the smoke profile's COIN-only fields do not stop an ITD3 run); a key given on the
    command line (`explicit`) must be a field of a chosen method, since it would otherwise be ignored.
    Values must have the type of the field in every chosen method that has it, and pass its Config.
    """
    import dataclasses

    def field_defaults(group: dict[str, type]) -> dict[str, list[tuple[str, Any]]]:
        out: dict[str, list[tuple[str, Any]]] = {}
        for name, cls in group.items():
            default = cls.Config()
            for f in dataclasses.fields(cls.Config):
                out.setdefault(f.name, []).append((name, getattr(default, f.name)))
        return out

    chosen = field_defaults(classes)
    known = field_defaults({**(registered or {}), **classes})
    for key, value in values.items():
        if key not in known:
            raise ConfigError(f"unknown key method_config.{key}: no method's config has it" + nearest(key, known))
        if key in explicit and key not in chosen:
            raise ConfigError(f"--set method_config.{key}: no chosen method ({', '.join(classes)}) has it"
                              + nearest(key, chosen))
        for name, default in chosen.get(key, []):
            if not type_ok(value, default):
                raise ConfigError(f"method_config.{key} must be {type(default).__name__} (as in {name}), got {value!r}")
    for name, cls in classes.items():  # the Config's own checks (__post_init__), then its declared ranges
        own = {k: v for k, v in values.items() if any(n == name for n, _ in chosen.get(k, []))}
        check_config_values(cls.Config, own, name, "method_config.")


def check_config_values(config_cls: type, values: dict[str, Any], owner: str, prefix: str) -> Any:
    """``config_cls(**values)`` whose every field is in its declared range (coin_sumo/methods/ranges.py)
    and whose ``validate()``, where the Config has one, accepts the fields together; ConfigError naming the
    field, the value and the range (a default out of range is named as one), or validate's reason."""
    from coin_sumo.methods.ranges import RangeError, check_config

    def not_valid(exc: Exception) -> ConfigError:
        return ConfigError(f"{prefix.rstrip('.')} is not valid for {owner}: {str(exc).strip().splitlines()[0]}")

    try:
        cfg = config_cls(**values)
    except (TypeError, ValueError) as exc:
        raise not_valid(exc) from None
    try:
        check_config(cfg)
    except RangeError as exc:
        if exc.field in values:
            raise ConfigError(exc.line(prefix, owner)) from None
        raise ConfigError(exc.line(f"{config_cls.__qualname__}.", owner) + " (its default)") from None
    validate = getattr(cfg, "validate", None)  # settings that conflict with each other (each is in range)
    if callable(validate):
        try:
            validate()
        except ValueError as exc:
            raise not_valid(exc) from None
    return cfg


def check_device(device: str) -> None:
    """Refuse a CUDA device on a machine (or torch build) without one, before any job runs."""
    if device == "cuda" or str(device).startswith("cuda:"):
        import torch

        if not torch.cuda.is_available():
            build = "a CPU-only torch build" if torch.version.cuda is None else "no visible CUDA device"
            raise ConfigError(f"--device {device}: CUDA is not available here ({build}); use --device cpu or auto")
        if ":" in device:
            idx = device.split(":", 1)[1]
            n = torch.cuda.device_count()
            if not idx.isdigit() or int(idx) >= n:
                raise ConfigError(f"--device {device}: no such CUDA device (accepted: cuda:0..cuda:{n - 1})")
    elif device not in ("auto", "cpu"):
        raise ConfigError(f"--device {device!r}: use auto, cpu or cuda")


def parse_value(text: str) -> Any:
    """A KEY=VALUE value, typed: TOML syntax first (``3``, ``2.5``, ``1e-3``, ``true``, ``[0, 1]``, ``"x"``),
    then Python's own numbers (``.5``), then true/false in any case; anything else is the bare string."""
    text = text.strip()
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        pass
    for kind in (int, float):
        try:
            return kind(text)
        except ValueError:
            pass
    return {"true": True, "false": False}.get(text.lower(), text)


def parse_kv(items: Iterable[str] | None, flag: str, dotted: bool = False) -> dict[str, Any]:
    """``KEY=VALUE`` items (``--set``, ``--env``) -> {KEY: typed value (:func:`parse_value`)}; a later item wins.

    :param flag: the option the items came from, for the message of a bad one.
    :param dotted: KEY must be ``section.key`` (``coin-bench run --set``).
    :raises ConfigError: one line naming the first item that is not KEY=VALUE.
    """
    out: dict[str, Any] = {}
    for item in items or []:
        key = item.split("=", 1)[0]
        if "=" not in item or not key or (dotted and "." not in key):
            raise ConfigError(f"override {item!r} must look like section.key=value" if dotted
                              else f"{flag} {item!r} must look like KEY=VALUE")
        out[key] = parse_value(item.split("=", 1)[1])
    return out


def apply_overrides(data: dict[str, Any], overrides: list[str]) -> dict[str, Any]:
    """Apply `section.key=value` overrides (values in TOML syntax: 3, [0, 1], true, "x")."""
    out = copy.deepcopy(data)
    for dotted, value in parse_kv(overrides, "--set", dotted=True).items():
        section, key = dotted.split(".", 1)
        out.setdefault(section, {})[key] = value
    validate(out, "--set")
    return out


def diff(old: dict[str, Any], new: dict[str, Any], prefix: str = "") -> list[str]:
    """Human-readable differences between two resolved configs."""
    lines = []
    for key in sorted(set(old) | set(new)):
        a, b = old.get(key, "<absent>"), new.get(key, "<absent>")
        name = f"{prefix}{key}"
        if isinstance(a, dict) and isinstance(b, dict):
            lines += diff(a, b, name + ".")
        elif a != b:
            lines.append(f"{name}: {a!r} -> {b!r}")
    return lines


def dump_toml(data: dict[str, Any]) -> str:
    """TOML text of a config made of tables of scalars and lists (all run.toml needs)."""
    def scalar(v: Any) -> str:
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, (int, float)):
            return repr(v)
        if isinstance(v, str):
            return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
        if isinstance(v, (list, tuple)):
            return "[" + ", ".join(scalar(x) for x in v) + "]"
        raise TypeError(f"cannot write {type(v).__name__} to TOML")

    top = [f"{k} = {scalar(v)}" for k, v in data.items() if not isinstance(v, dict)]
    parts = ["\n".join(top)] if top else []
    for k, v in data.items():
        if isinstance(v, dict):
            parts.append(f"[{k}]\n" + "\n".join(f"{kk} = {scalar(vv)}" for kk, vv in v.items()))
    return "\n\n".join(parts) + "\n"
