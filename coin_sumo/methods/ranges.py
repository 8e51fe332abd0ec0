"""Ranges of config fields, declared beside their types and checked for any dataclass.

A field says what it accepts in its annotation, so a reader sees it on the field's own line::

    hidden: Annotated[int, Range(1, 4096)] = 256  #: hidden units of every MLP layer
    actor_lr: Annotated[float, Range(0, 1, open_lo=True)] = 2e-4  #: actor Adam learning rate
    update_schedule: Annotated[str, OneOf(*UPDATE_SCHEDULES)] = "per_env_step"  #: ...

:func:`check_config` reads these declarations from the dataclass (a subclass that only changes a
default keeps its parent's range) and raises :class:`RangeError` with one line naming the field, the
value and what is accepted. Every float field must be finite (inf and nan are refused) unless its
Range says ``finite=False``, declared or not: a plugin's Config gets the same check with no code of its own.
"""
from __future__ import annotations

import dataclasses
import math
import sys
import typing
from dataclasses import dataclass
from typing import Any

__all__ = ["OneOf", "Range", "RangeError", "check_config", "check_value", "constraints", "describe"]


class RangeError(ValueError):
    """A config value outside its declared range or set (the message names the field, value and range)."""

    def __init__(self, field: str, value: Any, problem: str, accepted: str) -> None:
        self.field, self.value, self.problem, self.accepted = field, value, problem, accepted
        super().__init__(self.line())

    def line(self, prefix: str = "", owner: str = "") -> str:
        """'PREFIXfield = value problem[ for OWNER] (accepted: ...)': one line."""
        where = f" for {owner}" if owner else ""
        accepted = f" (accepted: {self.accepted})" if self.accepted else ""
        return f"{prefix}{self.field} = {self.value!r} {self.problem}{where}{accepted}"


@dataclass(frozen=True)
class Range:
    """Numbers from ``lo`` to ``hi`` (None: unbounded on that side), ends included unless open.

    ``why`` is said in the refusal (the reason of a bound that is not obvious, e.g. memory)."""

    lo: float | None = None
    hi: float | None = None
    open_lo: bool = False  #: lo itself is refused (a learning rate of 0 learns nothing)
    open_hi: bool = False  #: hi itself is refused
    finite: bool = True  #: inf and nan are refused
    why: str = ""

    def accepts(self, v: float) -> bool:
        if not math.isfinite(v):
            return not self.finite and not math.isnan(v) and self._within(v)
        return self._within(v)

    def _within(self, v: float) -> bool:
        if self.lo is not None and (v < self.lo or (self.open_lo and v == self.lo)):
            return False
        return not (self.hi is not None and (v > self.hi or (self.open_hi and v == self.hi)))

    def text(self, integer: bool = False) -> str:
        """'1..4096' for integers with both ends, else interval notation: '(0, 1]', '[0, inf)'."""
        def num(x: float | None, inf: str) -> str:
            return inf if x is None else f"{x:g}" if isinstance(x, float) else str(x)

        if integer and self.lo is not None and self.hi is not None and not (self.open_lo or self.open_hi):
            return f"{self.lo}..{self.hi}"
        if integer and self.hi is None and self.lo is not None and not self.open_lo:
            return f"{self.lo} or more"
        return (("(" if self.open_lo or self.lo is None else "[") + num(self.lo, "-inf") + ", "
                + num(self.hi, "inf") + (")" if self.open_hi or self.hi is None else "]"))


@dataclass(frozen=True, init=False)
class OneOf:
    """One of a fixed set of values (strings, usually)."""

    values: tuple[Any, ...]

    def __init__(self, *values: Any) -> None:
        object.__setattr__(self, "values", tuple(values))

    def text(self) -> str:
        return ", ".join(repr(v) for v in self.values)


def _hint(klass: type, name: str, annotation: Any) -> Any:
    """The evaluated annotation of ``name`` in ``klass`` (string annotations under postponed evaluation)."""
    if not isinstance(annotation, str):
        return annotation
    module = sys.modules.get(klass.__module__)
    namespace = {"Annotated": typing.Annotated, "Range": Range, "OneOf": OneOf, **vars(module or {})}
    try:
        return eval(annotation, namespace, dict(vars(klass)))  # noqa: S307 - the class's own source text
    except Exception:  # noqa: BLE001 - an annotation that does not evaluate declares no range
        return None


def constraints(config_cls: type) -> dict[str, tuple[type | None, Range | OneOf | None]]:
    """Field name -> (declared base type, its Range or OneOf or None), for a dataclass (or an instance's class).

    The most derived declaration wins; a class that re-annotates a field without a range (only to
    change its default) keeps the range its parent declared."""
    if not isinstance(config_cls, type):
        config_cls = type(config_cls)
    out: dict[str, tuple[type | None, Range | OneOf | None]] = {}
    for klass in reversed(config_cls.__mro__):
        for name, ann in vars(klass).get("__annotations__", {}).items():
            hint = _hint(klass, name, ann)
            base, found = hint, None
            if typing.get_origin(hint) is typing.Annotated:
                base = typing.get_args(hint)[0]
                found = next((m for m in hint.__metadata__ if isinstance(m, (Range, OneOf))), None)
            prev = out.get(name, (None, None))
            out[name] = (base if isinstance(base, type) else prev[0], found if found is not None else prev[1])
    names = {f.name for f in dataclasses.fields(config_cls)} if dataclasses.is_dataclass(config_cls) else set(out)
    return {k: v for k, v in out.items() if k in names}


def describe(rule: Range | OneOf | None, typ: type | None = None) -> str:
    """What a field accepts, in words ('' when nothing is declared)."""
    if isinstance(rule, OneOf):
        return f"one of {rule.text()}"
    if isinstance(rule, Range):
        return rule.text(integer=typ is int) + (f"; {rule.why}" if rule.why else "")
    return ""


def check_value(name: str, value: Any, rule: Range | OneOf | None, typ: type | None = None) -> None:
    """RangeError unless ``value`` is in ``rule``; a float is refused when not finite even without a rule."""
    if isinstance(rule, OneOf):
        if value not in rule.values:
            raise RangeError(name, value, "is not accepted", rule.text())
        return
    number = isinstance(value, (int, float)) and not isinstance(value, bool)
    if not number:
        return  # types are the caller's check; ranges are for numbers
    if isinstance(value, float) and not math.isfinite(value) and (rule is None or rule.finite):
        raise RangeError(name, value, "is not a finite number", describe(rule, typ))
    if isinstance(rule, Range) and not (rule._within(value) if isinstance(value, int) else rule.accepts(value)):
        raise RangeError(name, value, "is out of range", describe(rule, typ))


def check_config(config: Any) -> None:
    """Check every field of a dataclass instance against its declaration; RangeError on the first bad one."""
    rules = constraints(config)
    for f in dataclasses.fields(config):
        typ, rule = rules.get(f.name, (None, None))
        check_value(f.name, getattr(config, f.name), rule, typ)
