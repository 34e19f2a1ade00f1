"""The verdict at the top of the page: one sentence per scene and budget kind (memory; GPU time
per renderer, only where the records hold meaningful GPU timings) naming both methods' default
points (:func:`.defaults.default_point`, by name or by the methods' ``DEFAULT_POINT``) and their
figures, then the best point of each method within the other's default's cost. Where a method's
default is not in the records, the sentence says so instead of standing another point in.

And the one note on software renderers (:func:`_software_finding`): the page says why their
times are no cost here once, at the top; its other parts point to it.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

from .. import methods
from .defaults import _verdict_default
from .grouping import SceneGroup
from .rows import (IOU, MEMORY, SOFTWARE_WHY, TIME, Cost, _finding, _num, _positive, _renderer,
                   _scene_name, _unique, timings_meaningful)

__all__: list[str] = []


def _best_within(rows: Sequence[Mapping], method: str, cost: Cost,
                 budget: float) -> Mapping | None:
    """The best-IoU point of ``method`` costing at most ``budget`` (of equal IoU, the first)."""
    mine = [r for r in rows if r["method"] == method and _num(r, cost.column) <= budget]
    return max(mine, key=lambda r: _num(r, IOU.column), default=None)


def _best(rows: Sequence[Mapping], method: str) -> Mapping | None:
    return max((r for r in rows if r["method"] == method), key=lambda r: _num(r, IOU.column),
               default=None)


def _summary(row: Mapping | None, cost: Cost, group: SceneGroup) -> dict | None:
    if row is None:
        return None
    return {"record_id": row.get("record_id"), "method": row["method"],
            "iou": _num(row, IOU.column), "cost": _num(row, cost.column),
            "point": group.labels.of(row)}


class _Words:
    """The phrases of one verdict: a method's label, its default's figures, a point's."""

    def __init__(self, group: SceneGroup, cost: Cost):
        self.group, self.cost = group, cost

    def figures(self, row: Mapping, name: str = "IoU ") -> str:
        return (f"{name}{IOU.fmt(_num(row, IOU.column))} at "
                f"{self.cost.fmt(_num(row, self.cost.column))}")

    def point(self, row: Mapping) -> str:
        return (f"{IOU.fmt(_num(row, IOU.column))} ({self.group.labels.of(row)}, "
                f"{self.cost.fmt(_num(row, self.cost.column))})")

    def within(self, method: str, default: Mapping | None, best: Mapping | None,
               other: Mapping) -> str:
        """What ``best``, the best ``method`` point within the cost of ``other`` (the other
        method's default), scores."""
        label, budget = methods.method_label(method), _num(other, self.cost.column)
        where = f"within {self.cost.fmt(budget)}"
        if best is None:
            return f"no {label} point fits {where}"
        if best is default:
            return f"{where} {label}'s best point is its defaults"
        return f"{where} the best {label} point scores {self.point(best)}"


def _verdict(group: SceneGroup, rows: Sequence[Mapping], cost: Cost, what: str,
             budget: str, renderer: str | None = None) -> dict:
    """The verdict of one scene and budget kind (``rows``: the scored points of that kind)."""
    subject, baseline = methods.SUBJECT, methods.BASELINE
    s_label, b_label = methods.method_label(subject), methods.method_label(baseline)
    (s_row, s_rule), (b_row, b_rule) = (_verdict_default(rows, subject),
                                        _verdict_default(rows, baseline))
    words = _Words(group, cost)
    parts = []
    if s_row is not None and b_row is not None:
        parts.append(f"{s_label}'s defaults score {words.figures(s_row)} against {b_label}'s "
                     f"defaults' {words.figures(b_row, '')}")
    elif s_row is None and b_row is None:
        parts.append(f"the records hold neither {s_label}'s nor {b_label}'s defaults")
        parts += [f"the best {methods.method_label(m)} point scores {words.point(best)}"
                  for m in (subject, baseline) if (best := _best(rows, m)) is not None]
    elif s_row is None:
        parts += [f"the records hold no {s_label} point at its defaults",
                  f"{b_label}'s defaults score {words.figures(b_row)}"]
    else:
        parts += [f"{s_label}'s defaults score {words.figures(s_row)}",
                  f"the records hold no {b_label} point at its defaults"]
    # the best point of each method within the other's default's cost, found once for the
    # sentence and the finding's fields
    s_in = b_row and _best_within(rows, subject, cost, _num(b_row, cost.column))
    b_in = s_row and _best_within(rows, baseline, cost, _num(s_row, cost.column))
    if b_row is not None:
        parts.append(words.within(subject, s_row, s_in, b_row))
    if s_row is not None:
        parts.append(words.within(baseline, b_row, b_in, s_row))
    text = f"{group.name}, {what}: " + "; ".join(parts) + "."
    return _finding("verdict", text, group.name, budget=budget, renderer=renderer,
                    unit=cost.unit, subject=_summary(s_row, cost, group),
                    baseline=_summary(b_row, cost, group),
                    rules={subject: s_rule, baseline: b_rule},
                    subject_within_baseline=_summary(s_in, cost, group),
                    baseline_within_subject=_summary(b_in, cost, group))


def _group_verdicts(group: SceneGroup) -> list[dict]:
    """Memory, then GPU time on each renderer whose records hold meaningful timings: where both
    the subject and the baseline have scored points of that cost."""
    pair = {methods.SUBJECT, methods.BASELINE}
    out = []
    scored = [r for r in group.rows if _num(r, IOU.column) is not None]
    memory = [r for r in scored if _positive(r, MEMORY.column) is not None]
    if {r["method"] for r in memory} >= pair:
        out.append(_verdict(group, memory, MEMORY, "memory", "memory"))
    timed = [r for r in scored if timings_meaningful(r) and _positive(r, TIME.column) is not None]
    for renderer in _unique(_renderer(r) for r in timed):
        part = [r for r in timed if _renderer(r) == renderer]
        if {r["method"] for r in part} >= pair:
            out.append(_verdict(group, part, TIME, f"GPU time on {renderer}", "time",
                                renderer=renderer))
    return out


def _verdicts(groups: Sequence[SceneGroup]) -> list[dict]:
    """The verdict sentences of every scene (see the module notes)."""
    return [v for group in groups for v in _group_verdicts(group)]


def _software_finding(ok_rows: Sequence[Mapping]) -> list[dict]:
    """The page's one note on software renderers' timings (none when every record has
    meaningful ones)."""
    software = [r for r in ok_rows if not timings_meaningful(r)]
    if not software:
        return []
    renderers = _unique(_renderer(r) for r in software)
    scenes = _unique(_scene_name(r) for r in software)
    whole = len(software) == len(ok_rows)
    text = ((f"All {len(ok_rows)} records come" if whole else
             f"{len(software)} of {len(ok_rows)} records ({', '.join(scenes)}) come")
            + f" from a software renderer ({'; '.join(renderers)}): {SOFTWARE_WHY}; "
            + ("memory is the only cost on this page." if whole
               else "those scenes are compared by memory only."))
    return [_finding("software", text, None, records=len(software), renderers=renderers,
                     scenes=scenes)]
