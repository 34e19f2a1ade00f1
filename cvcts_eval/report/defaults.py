"""A method's "default point" among records (:func:`default_point`): what the verdict and the
findings hold the methods' other points against.

In this order: a record whose settings equal the method module's ``DEFAULT_POINT``
(:func:`cvcts_eval.methods.default_point`; for CSM: resolution 2048, 4 cascades, pcf3), the one
with the fewest overrides first (today's defaults, whatever revision ran them); else a record
whose ``point_name`` (a grid's named point) is ``default``/``defaults`` (a grid's name for its
revision's defaults, which may since have changed); else a record whose ``point`` overrides
nothing of the method's own section (:data:`PLAIN_RULE`: the scene's settings). When none
qualifies, (None, why). The verdict (:mod:`.verdict`) takes only the first.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from .. import methods
from ..records import added_settings
from .rows import IOU, MISMATCH_AWAY, _num, _ok, _same
from .settings import _point_overrides, method_sections

DEFAULT_PRESETS = ("default", "defaults")
#: The rule of the last resort: a point that overrides nothing of its method's own section.
PLAIN_RULE = "no override of its own settings"


def _method_defaults(method: str) -> dict[str, Any]:
    """The settings that make a point ``method``'s default (its module's ``DEFAULT_POINT``)."""
    return methods.default_point(method) if method in methods.REGISTRY else {}


def _settings_text(settings: Mapping[str, Any]) -> str:
    """``key=value, ...`` of ``{"<section>.<key>": value}``."""
    return ", ".join(f"{k.split('.', 1)[1]}={v}" for k, v in settings.items())


def _setting(row: Mapping, key: str, added: Mapping[str, Any]) -> Any:
    """``row``'s value of ``key``; a record from before the setting was added ran at its earlier
    behaviour (``added``: :func:`cvcts_eval.records.added_settings`)."""
    return row.get(key, added.get(key))


def _at_settings(row: Mapping, settings: Mapping[str, Any],
                 added: Mapping[str, Any] | None = None) -> bool:
    """Whether ``row`` ran at ``settings`` (:func:`_setting`; ``added`` computed here when not
    given, once a call of the caller that asks for many rows)."""
    added = added_settings() if added is None else added
    return bool(settings) and all(_same(_setting(row, k, added), v) for k, v in settings.items())


def _plain(rows: Sequence[Mapping]) -> list[Mapping]:
    """The rows (of one method) whose ``point`` overrides nothing of the method's section."""
    own = method_sections(rows)
    return [r for r in rows if not any(k.split(".", 1)[0] in own for k in _point_overrides(r))]


def default_point(rows: Sequence[Mapping], method: str) -> tuple[Mapping | None, str]:
    """The default point of ``method`` among ``rows`` (see the module notes) and the rule that
    chose it; (None, reason) when there is none."""
    mine = [r for r in _ok(rows) if r.get("method") == method
            and _num(r, IOU.column) is not None and _num(r, MISMATCH_AWAY.column) is not None]
    if not mine:
        return None, f"no scored {method} point"
    defaults, added = _method_defaults(method), added_settings()
    equal = [r for r in mine if _at_settings(r, defaults, added)]
    if equal:
        return min(equal, key=lambda r: len(_point_overrides(r))), _settings_text(defaults)
    by_name = [r for r in mine if str(r.get("point_name") or "").lower() in DEFAULT_PRESETS]
    if by_name:
        return by_name[0], f"point {by_name[0]['point_name']!r}"
    plain = _plain(mine)
    if plain:
        return plain[0], PLAIN_RULE
    wanted = _settings_text(defaults)
    return None, (f"no {method} point is a default point (none is named 'default'"
                  + (f", the default settings {wanted}" if wanted else "")
                  + f" or {PLAIN_RULE})")


def _verdict_default(rows: Sequence[Mapping], method: str) -> tuple[Mapping | None, str]:
    """``method``'s defaults among ``rows``: a point at its ``DEFAULT_POINT`` (a point named
    "default" may be an earlier revision's; one that overrides nothing ran at the scene's
    settings: neither is today's defaults)."""
    wanted = _method_defaults(method)
    row, rule = default_point(rows, method)
    if row is None or not _at_settings(row, wanted):
        return None, _settings_text(wanted)
    return row, rule
