"""``--set section.key=value``: parsing one override, and applying a list of them to a document."""

from __future__ import annotations

import copy
import tomllib
from collections.abc import Sequence
from typing import Any

from ..errors import ConfigError
from .reader import describe

__all__ = ["parse_override", "apply_overrides", "dotted"]


def parse_override(text: str) -> tuple[list[str | int], Any]:
    """Parse ``section.key=value`` (``objects.0.color=[1,0,0]`` for an object).

    The value is read as a TOML value; a bare word that is not valid TOML (``point``) is taken
    as a string, so ``--set light.type=point`` works without shell quoting.
    """
    if "=" not in text:
        raise ConfigError("--set", text, "expected section.key=value")
    path_text, value_text = text.split("=", 1)
    parts = [p.strip() for p in path_text.strip().split(".")]
    if len(parts) < 2 or any(not p for p in parts):
        raise ConfigError("--set", path_text.strip() or "-", "expected section.key=value")
    path: list[str | int] = [int(p) if p.isdecimal() else p for p in parts]
    try:
        value = tomllib.loads(f"v = {value_text}")["v"]
    except tomllib.TOMLDecodeError:
        if not value_text.strip() or any(c in value_text for c in "[]{}\"'=,"):
            raise ConfigError("--set", path_text.strip(),
                              f"cannot parse value {value_text!r} as TOML") from None
        value = value_text.strip()
    return path, value


def dotted(path: Sequence[str | int]) -> str:
    """``["objects", 0, "color"]`` -> ``objects[0].color`` (the key errors name)."""
    out = ""
    for p in path:
        out += f"[{p}]" if isinstance(p, int) else (f".{p}" if out else p)
    return out


def apply_overrides(data: dict[str, Any], overrides: Sequence[str]) -> tuple[dict[str, Any], set[str]]:
    """Return a copy of ``data`` with each ``section.key=value`` set, and the dotted keys set."""
    data = copy.deepcopy(data)
    keys = set()
    for text in overrides:
        path, value = parse_override(text)
        node: Any = data
        for depth, part in enumerate(path[:-1]):
            where = dotted(path[: depth + 1])
            if isinstance(part, int):
                if not isinstance(node, list) or part >= len(node):
                    raise ConfigError("--set", where, "no such object")
                node = node[part]
            else:
                if not isinstance(node, dict):
                    raise ConfigError("--set", where, "is not a table")
                if part not in node:  # a table that only --set names: its errors name --set
                    keys.add(where)
                node = node.setdefault(part, {})
        last = path[-1]
        if isinstance(last, int) or isinstance(node, list):
            raise ConfigError("--set", dotted(path), "cannot set a whole object or list element")
        if not isinstance(node, dict):
            raise ConfigError("--set", dotted(path[:-1]),
                              f"is a value ({describe(node)}), not a table: it has no key "
                              f"{last!r}")
        node[last] = value
        keys.add(dotted(path))
    return data, keys
