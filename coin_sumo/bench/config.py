"""Run configuration: profiles (plain TOML files), overrides, the resolved config and its diff.

A profile is data: `coin_sumo/bench/profiles/<name>.toml` or any TOML file a user copies and edits.
The resolved config (profile + command-line choices + `--set` overrides) is what `run.toml` holds;
running again with a different resolved config for the same store is refused, naming what differs.
"""
from __future__ import annotations

import copy
import tomllib
from pathlib import Path
from typing import Any

PROFILE_DIR = Path(__file__).with_name("profiles")
PROFILES = ("smoke", "quick", "paper")

#: the sections and keys a profile may hold, with their types (method_config is free-form)
SCHEMA: dict[str, dict[str, type | tuple[type, ...]]] = {
    "protocol": {"train_env_steps": int, "train_seeds": list, "test_seeds": list, "checkpoint_every": int},
    "train_env": {"horizon": int, "max_agent_steps": int},
    "test_env": {"horizon": int, "max_agent_steps": int},
    "sweep": {"enabled": bool, "test_seeds": list, "intersection": list, "roundabout": list, "bottleneck": list},
    "method_config": {},
}


class ConfigError(ValueError):
    """A profile or override that cannot be used (the message says which and why)."""


def load_profile(name_or_path: str) -> dict[str, Any]:
    """A built-in profile by name, or a TOML file by path."""
    path = Path(name_or_path)
    if name_or_path in PROFILES:
        path = PROFILE_DIR / f"{name_or_path}.toml"
    elif not path.suffix == ".toml" or not path.exists():
        raise ConfigError(f"unknown profile {name_or_path!r}: use one of {', '.join(PROFILES)} or a .toml file path")
    try:
        data = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"malformed profile {path}: {exc}") from None
    validate(data, str(path))
    return data


def validate(data: dict[str, Any], where: str) -> None:
    for section, value in data.items():
        if section not in SCHEMA:
            raise ConfigError(f"{where}: unknown section [{section}] (valid: {', '.join(SCHEMA)})")
        if not isinstance(value, dict):
            raise ConfigError(f"{where}: [{section}] must be a table")
        if section == "method_config":
            continue
        for key, v in value.items():
            if key not in SCHEMA[section]:
                raise ConfigError(f"{where}: unknown key {section}.{key} (valid: {', '.join(SCHEMA[section])})")
            typ = SCHEMA[section][key]
            if not isinstance(v, typ) or (typ is int and isinstance(v, bool)):
                raise ConfigError(f"{where}: {section}.{key} must be {typ.__name__}, got {v!r}")
            if typ is list and not all(isinstance(x, int) and not isinstance(x, bool) for x in v):
                raise ConfigError(f"{where}: {section}.{key} must be a list of integers, got {v!r}")
    for key in ("train_env_steps", "train_seeds", "test_seeds"):
        if key not in data.get("protocol", {}):
            raise ConfigError(f"{where}: missing protocol.{key}")
    if data["protocol"]["train_env_steps"] <= 0:
        raise ConfigError(f"{where}: protocol.train_env_steps must be positive")


def _parse_value(text: str) -> Any:
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text  # a bare string


def apply_overrides(data: dict[str, Any], overrides: list[str]) -> dict[str, Any]:
    """Apply `section.key=value` overrides (values in TOML syntax: 3, [0, 1], true, "x")."""
    out = copy.deepcopy(data)
    for item in overrides:
        if "=" not in item or "." not in item.split("=", 1)[0]:
            raise ConfigError(f"override {item!r} must look like section.key=value")
        dotted, text = item.split("=", 1)
        section, key = dotted.split(".", 1)
        out.setdefault(section, {})[key] = _parse_value(text.strip())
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
