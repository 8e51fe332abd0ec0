"""The method registry: names -> Method classes, via the entry-point group ``coin_sumo.methods``.

Built-ins register exactly as a third party does, in pyproject.toml::

    [project.entry-points."coin_sumo.methods"]
    itd3 = "baselines.itd3:ITD3"

A method can also come from a file (``--plugin path/to/file.py``, :func:`load_plugin`). A broken
entry point never breaks the others: :func:`list_methods` reports it as broken.
"""
from __future__ import annotations

import hashlib
import importlib.metadata
import importlib.util
import inspect
import sys
from pathlib import Path
from typing import Any

from coin_sumo.methods.base import ContractError, Method, validate_method_class

GROUP = "coin_sumo.methods"

#: methods registered at runtime (plugins loaded from files, or `register()` calls)
_RUNTIME: dict[str, type] = {}


class PluginError(ImportError):
    """A plugin file or entry point could not be loaded or does not satisfy the contract (one-line message)."""


class UnknownMethodError(KeyError):
    """No method of that name is registered (the message lists the registered names)."""

    def __str__(self) -> str:  # KeyError would quote the message
        return str(self.args[0]) if self.args else ""


def _entry_points() -> list[importlib.metadata.EntryPoint]:
    eps = importlib.metadata.entry_points(group=GROUP)
    seen: dict[str, importlib.metadata.EntryPoint] = {}
    for ep in eps:  # an editable install seen twice on sys.path yields duplicates: keep the first
        seen.setdefault(ep.name, ep)
    return list(seen.values())


def register(cls: type, name: str | None = None) -> type:
    """Register a class at runtime (checked against the contract); returns it, so it works as a decorator."""
    validate_method_class(cls)
    _RUNTIME[name or cls.name] = cls
    return cls


def registered_names() -> list[str]:
    """All names: entry points and runtime registrations (loaded or not)."""
    return sorted({ep.name for ep in _entry_points()} | set(_RUNTIME))


def get_method(name: str) -> type[Method]:
    """The class registered as ``name``; unknown names raise :class:`UnknownMethodError` listing the known ones."""
    if name in _RUNTIME:
        return _RUNTIME[name]
    for ep in _entry_points():
        if ep.name == name:
            try:
                cls = ep.load()
            except Exception as exc:  # noqa: BLE001 - any import failure becomes a one-line PluginError
                raise PluginError(f"method '{name}' (entry point {ep.value}) failed to import: "
                                  f"{type(exc).__name__}: {exc}") from exc
            try:
                return validate_method_class(cls)
            except ContractError as exc:
                raise PluginError(f"method '{name}' (entry point {ep.value}): {exc}") from exc
    import difflib

    close = difflib.get_close_matches(name, registered_names(), n=1)
    hint = f"; did you mean '{close[0]}'?" if close else ";"
    raise UnknownMethodError(f"unknown method '{name}'{hint} registered methods: "
                             f"{', '.join(registered_names()) or '(none)'}")


def list_methods() -> list[tuple[str, str]]:
    """(name, one-line summary) for every registered method; a broken one gets 'BROKEN: <why>' as summary."""
    out = []
    for name in registered_names():
        try:
            out.append((name, get_method(name).summary))
        except PluginError as exc:
            out.append((name, f"BROKEN: {exc}"))
    return out


def load_plugin(path: str | Path, register_it: bool = True) -> type[Method]:
    """Load a method class from a .py file (``--plugin``); register it under its ``name``.

    The file must define exactly one Method class (or set ``METHOD = TheClass``). Any failure
    raises :class:`PluginError` with one line naming the file and what is wrong or missing.
    """
    p = Path(path).expanduser().resolve()
    if not p.is_file():
        raise PluginError(f"plugin {p}: file not found")
    modname = f"coin_sumo_plugin_{p.stem}_{hashlib.sha1(str(p).encode()).hexdigest()[:8]}"
    try:
        spec = importlib.util.spec_from_file_location(modname, p)
        if spec is None or spec.loader is None:
            raise ImportError("not a Python module")
        module = importlib.util.module_from_spec(spec)
        sys.modules[modname] = module  # dataclasses and pickling look the module up here
        spec.loader.exec_module(module)
    except Exception as exc:  # noqa: BLE001 - an import failure of any kind is reported the same way
        sys.modules.pop(modname, None)
        line = _failing_line(exc, p)
        raise PluginError(f"plugin {p} failed to import{line}: {type(exc).__name__}: {exc}") from exc
    cls = _find_method_class(module, p)
    try:
        validate_method_class(cls)
    except ContractError as exc:
        raise PluginError(f"plugin {p}: {exc}") from exc
    if register_it:
        taken = {ep.name: ep.value for ep in _entry_points()}
        if cls.name in taken:
            raise PluginError(f"plugin {p}: method name '{cls.name}' is already registered by {taken[cls.name]}; "
                              "give the plugin another name")
        _RUNTIME[cls.name] = cls  # a plugin loaded again (or another file with its name) replaces it
    return cls


def _failing_line(exc: BaseException, path: Path) -> str:
    if isinstance(exc, SyntaxError) and exc.lineno:
        return f" (line {exc.lineno})"
    tb = exc.__traceback__
    lineno = None
    while tb is not None:
        if Path(tb.tb_frame.f_code.co_filename).resolve() == path:
            lineno = tb.tb_lineno
        tb = tb.tb_next
    return f" (line {lineno})" if lineno else ""


def _find_method_class(module: Any, path: Path) -> type:
    explicit = getattr(module, "METHOD", None)
    if explicit is not None:
        return explicit
    local = [obj for obj in vars(module).values()
             if inspect.isclass(obj) and obj.__module__ == module.__name__]
    subclasses = [c for c in local if issubclass(c, Method) and not inspect.isabstract(c) and hasattr(c, "name")]
    if len(subclasses) == 1:
        return subclasses[0]
    if len(subclasses) > 1:
        names = ", ".join(c.__name__ for c in subclasses)
        raise PluginError(f"plugin {path}: several Method classes ({names}); set METHOD = <the one to use>")
    # duck-typed: a class with the contract's methods but not a Method subclass
    ducks = [c for c in local if hasattr(c, "act") and hasattr(c, "update")]
    if len(ducks) == 1:
        return ducks[0]
    abstract = [c.__name__ for c in local if issubclass(c, Method)]
    if abstract:
        # a Method subclass that is still abstract: validate it to name the missing methods
        cls = next(c for c in local if issubclass(c, Method))
        try:
            validate_method_class(cls)
        except ContractError as exc:
            raise PluginError(f"plugin {path}: {exc}") from exc
    raise PluginError(f"plugin {path}: no Method class found (define a subclass of "
                      "coin_sumo.methods.base.Method, or set METHOD = <class>)")


def make_method(name_or_cls: str | type, config: Any = None, device: str = "auto", seed: int = 0,
                obs_dim: int | None = None, state_dim: int | None = None, act_dim: int | None = None,
                **config_overrides: Any) -> Method:
    """Instantiate a method by name (or class) with the benchmark's dims; keyword overrides go into its Config."""
    from coin_sumo.methods.base import ACT_DIM, OBS_DIM, STATE_DIM, config_from_dict

    cls = get_method(name_or_cls) if isinstance(name_or_cls, str) else validate_method_class(name_or_cls)
    if config is None:
        config = config_from_dict(cls.Config, config_overrides)
    elif config_overrides:
        import dataclasses

        config = dataclasses.replace(config, **config_overrides)
    return cls(obs_dim or OBS_DIM, state_dim or STATE_DIM, act_dim or ACT_DIM, config, device, seed)


__all__ = ["GROUP", "PluginError", "UnknownMethodError", "get_method", "list_methods", "load_plugin", "make_method",
           "register", "registered_names"]
