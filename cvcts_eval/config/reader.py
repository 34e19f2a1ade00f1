"""A small validating reader of one TOML table, and the checks of every value a scene gives.

:class:`SectionReader` reads typed values out of one table (a scene-file section such as
``[camera]`` or a method's ``[cvcts]``), remembering which keys it consumed; :meth:`finish` then
refuses the keys nobody read. A method's ``parse_settings(reader)`` gets one for its section.
Every refusal is a :class:`~cvcts_eval.errors.ConfigError` naming the file (or ``--set`` when the
key came from the command line), the dotted key and the reason.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from ..errors import ConfigError, did_you_mean

__all__ = ["SectionReader", "section", "describe", "as_float"]


def _number(value, *, positive: bool = False) -> tuple[float | None, str]:
    """``(value as a float, "")``, or ``(None, why)`` for what is no finite number (> 0 when
    ``positive``): the checks a single number and each element of a vector share."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return None, f"expected a number, got {describe(value)}"
    value = as_float(value)
    if not math.isfinite(value):
        return None, f"must be finite, got {value}"
    if positive and not value > 0:
        return None, f"must be > 0, got {value:g}"
    return value, ""


class SectionReader:
    """Reads typed values out of one TOML table, remembering which keys it consumed.

    A method module's ``parse_settings(reader)`` gets one of these for its section; every value
    it reads is checked here (types, ranges, unknown keys via :meth:`finish`)."""

    def __init__(self, source: Path, prefix: str, table: Mapping[str, Any], overridden: set[str],
                 defaults: Mapping[str, Any] | None = None):
        self.source = source
        self.prefix = prefix
        self.table = table
        self.overridden = overridden
        #: defaults that replace the reader's own for keys the table lacks (a preset's)
        self.defaults = dict(defaults or {})
        self.used: set[str] = set()

    def key(self, name: str) -> str:
        return f"{self.prefix}{name}"

    def fail(self, name: str, reason: str) -> ConfigError:
        key = self.key(name) if name else self.prefix.rstrip(".") or "-"
        origin = "--set" if key in self.overridden else self.source
        return ConfigError(origin, key, reason)

    def has(self, name: str) -> bool:
        return name in self.table

    def raw(self, name: str, default: Any = ..., *, required: bool = False) -> Any:
        self.used.add(name)
        if name in self.table:
            return self.table[name]
        if name in self.defaults:
            return self.defaults[name]
        if required:
            raise self.fail(name, "missing (required)")
        return default

    def number(self, name, default=..., *, required=False, positive=False, minimum=None,
               maximum=None, exclusive_minimum=None) -> float:
        value = self.raw(name, default, required=required)
        if value is ...:
            raise self.fail(name, "missing (required)")
        if value is None:
            return None
        value, problem = _number(value, positive=positive)
        if problem:
            raise self.fail(name, problem)
        if exclusive_minimum is not None and not value > exclusive_minimum:
            raise self.fail(name, f"must be > {exclusive_minimum:g}, got {value:g}")
        if minimum is not None and value < minimum:
            raise self.fail(name, f"must be >= {minimum:g}, got {value:g}")
        if maximum is not None and value > maximum:
            raise self.fail(name, f"must be <= {maximum:g}, got {value:g}")
        return value

    def integer(self, name, default=..., *, minimum=None, maximum=None, power_of_two=False) -> int:
        value = self.raw(name, default, required=default is ...)
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.fail(name, f"expected an integer, got {describe(value)}")
        if minimum is not None and value < minimum:
            raise self.fail(name, f"must be >= {minimum}, got {value}")
        if maximum is not None and value > maximum:
            raise self.fail(name, f"must be <= {maximum}, got {value}")
        if power_of_two and (value <= 0 or value & (value - 1)):
            raise self.fail(name, f"must be a power of two, got {value}")
        return value

    def boolean(self, name, default) -> bool:
        value = self.raw(name, default)
        if not isinstance(value, bool):
            raise self.fail(name, f"expected true or false, got {describe(value)}")
        return value

    def string(self, name, default=..., *, choices: Sequence[str] | None = None) -> str:
        value = self.raw(name, default, required=default is ...)
        if value is None:
            return None
        if not isinstance(value, str):
            raise self.fail(name, f"expected a string, got {describe(value)}")
        if choices is not None and value not in choices:
            raise self.fail(name, f"must be one of {', '.join(map(repr, choices))}, got {value!r}")
        return value

    def vector(self, name, length, default=..., *, positive=False,
               bound: float | None = None) -> tuple[float, ...]:
        if name not in self.table and name not in self.defaults and default is not ...:
            self.used.add(name)
            return default
        value = self.raw(name, default, required=default is ...)
        if not isinstance(value, list) or len(value) != length:
            raise self.fail(name, f"expected a list of {length} numbers, got {describe(value)}")
        out = []
        for i, item in enumerate(value):
            item, problem = _number(item, positive=positive)
            if problem:
                raise self.fail(name, f"element {i}: {problem}")
            if bound is not None and abs(item) > bound:
                raise self.fail(name, f"element {i}: must lie within +-{bound:g}, got {item:g}")
            out.append(item)
        return tuple(out)

    def finish(self) -> None:
        unknown = sorted(set(self.table) - self.used)
        if unknown:
            raise self.fail(unknown[0], "unknown key" + did_you_mean(unknown[0], self.used))


def as_float(value: int | float) -> float:
    """float(value), with integers too large for a float mapped to +-inf (so they fail as non-finite)."""
    try:
        return float(value)
    except OverflowError:
        return math.inf if value > 0 else -math.inf


def describe(value: Any) -> str:
    """What a TOML value is, for an error message: ``the string 'x'``, ``a list of 3``, ..."""
    if isinstance(value, bool):
        return "a boolean"
    if isinstance(value, str):
        return f"the string {value!r}"
    if isinstance(value, (int, float)):
        return f"the number {value!r}"
    if isinstance(value, list):
        return f"a list of {len(value)}"
    if isinstance(value, dict):
        return "a table"
    return type(value).__name__


def section(root: SectionReader, name: str, *, required: bool = False,
            defaults: Mapping[str, Any] | None = None) -> SectionReader:
    """The reader of table ``name`` of ``root`` (``{}`` when absent and not ``required``), with
    ``defaults`` replacing its readers' own for the keys it lacks."""
    table = root.raw(name, {}, required=required)
    if not isinstance(table, dict):
        raise root.fail(name, f"expected a table [{name}], got {describe(table)}")
    return SectionReader(root.source, f"{name}.", table, root.overridden, defaults)
