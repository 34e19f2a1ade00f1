"""The settings a record ran at: its ``section.key`` columns, the sections a method adds to the
common ones, keys for "equal in these settings", and its ``point`` column (the overrides that
made the point) parsed back into values.
"""

from __future__ import annotations

import functools
import json
import re
import tomllib
from collections.abc import Iterable, Mapping, Sequence

from .rows import _unique, _value_key

COMMON_SECTIONS = frozenset({"camera", "light", "render", "timing"})
NOT_SETTINGS = frozenset({"metric", "reference"})


def _setting_columns(rows: Iterable[Mapping]) -> list[str]:
    """The ``section.key`` columns of ``rows`` in order of first appearance (rows of one file
    share their columns: each distinct column list is looked at once)."""
    shapes = _unique(tuple(r) for r in rows)
    return _unique(c for shape in shapes for c in _shape_columns(shape))


@functools.lru_cache(maxsize=1024)
def _shape_columns(shape: tuple) -> tuple[str, ...]:
    """The setting columns among one row's column names ``shape``, in its order."""
    return tuple(k for k in shape if "." in k and not k.startswith("_")
                 and k.split(".", 1)[0] not in NOT_SETTINGS)


@functools.lru_cache(maxsize=1024)
def _sorted_columns(shape: tuple, leave_out: frozenset) -> tuple[str, ...]:
    """:func:`_shape_columns` of ``shape`` without ``leave_out``, sorted."""
    return tuple(sorted(c for c in _shape_columns(shape) if c not in leave_out))


def _settings_key(row: Mapping, leave_out: frozenset = frozenset()) -> tuple:
    """``row``'s setting columns but ``leave_out`` with their values, sorted by column: equal
    exactly for rows equal in those settings (values compared as their JSON texts)."""
    return tuple((c, _value_key(row.get(c))) for c in _sorted_columns(tuple(row), leave_out))


def _varying(rows: Sequence[Mapping], columns: Iterable[str]) -> list[str]:
    return [c for c in columns if len({_value_key(r.get(c)) for r in rows}) > 1]


def method_sections(rows: Iterable[Mapping]) -> set[str]:
    """The setting sections a method's rows carry beyond the common ones (its own section)."""
    return {c.split(".", 1)[0] for c in _setting_columns(rows)} - COMMON_SECTIONS


_OVERRIDE_KEY = re.compile(r"(?:^|(?<=\s))([A-Za-z_][A-Za-z0-9_]*(?:\.[A-Za-z0-9_]+)*)=")


def _point_overrides(row: Mapping) -> dict:
    """A record's ``point`` column as ``{dotted path: value}``: JSON text, or the sweep's
    ``path=value path=value`` (values in TOML: ``<section>.cascade_resolution=256``)."""
    text = row.get("point")
    if isinstance(text, dict):
        return dict(text)
    if not isinstance(text, str) or not text.strip():
        return {}
    if len(text) <= _POINT_CACHE_TEXT:
        return dict(_parsed_point(text))
    return _parse_point(text)


#: Point texts up to this length are parsed once (every section of the report reads them).
_POINT_CACHE_TEXT = 4096


@functools.lru_cache(maxsize=1 << 15)
def _parsed_point(text: str) -> dict:
    return _parse_point(text)


def _parse_point(text: str) -> dict:
    try:
        value = json.loads(text)
        return value if isinstance(value, dict) else {}
    except ValueError:
        pass
    keys = list(_OVERRIDE_KEY.finditer(text))
    out = {}
    for match, after in zip(keys, keys[1:] + [None]):
        raw = text[match.end():after.start() if after else len(text)].strip()
        try:
            out[match.group(1)] = tomllib.loads(f"v = {raw}")["v"]
        except tomllib.TOMLDecodeError:
            out[match.group(1)] = raw
    return out
