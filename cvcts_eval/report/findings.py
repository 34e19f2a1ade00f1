"""The findings: sentences generated from the numbers (:func:`compute_findings`), as plain data.

Per scene with two methods or more: who gives the best IoU within each budget of memory and of
GPU time (the IoU front of all methods together, :func:`pareto_front`, walked with
:class:`_BestWithin`), and the cheapest point of each other method that matches or beats the
baseline's default point; then the two paths' speed-ups (:mod:`.paths`) and how pass times scale
(:mod:`.pass_scaling`).

The findings open with the verdict (:mod:`.verdict`: both methods' defaults, one sentence per
scene and budget kind). The baseline's "default point" (the :data:`cvcts_eval.methods.BASELINE`
point that the other methods' points are held against) is :func:`.defaults.default_point`'s.
When none qualifies the finding says so.
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Iterable, Mapping, Sequence

from .. import methods
from .defaults import default_point
from .grouping import SceneGroup, _scene_groups
from .pass_scaling import _scaling_findings
from .paths import _path_findings
from .rows import (IOU, MEMORY, MEMORY_COST, MISMATCH_AWAY, TIME, TIME_COST, Cost, Quality,
                   _finding, _Grouped, _label, _num, _ok, _positive, _renderer, _unique,
                   timings_meaningful)
from .verdict import _software_finding, _verdicts

__all__ = ["compute_findings", "default_point", "pareto_front"]


def pareto_front(costs: Sequence[float | None], values: Sequence[float | None], *,
                 maximize: bool = True) -> list[int]:
    """Indices of the points that no cheaper-or-equal point beats, in increasing cost.

    A point is on the front when its value is strictly better than that of every point of lower
    or equal cost (of equal cost and value, only the first is kept). Points with a missing or
    non-finite cost or value are left out.
    """
    points = [(float(c), float(v), i) for i, (c, v) in enumerate(zip(costs, values))
              if c is not None and v is not None and math.isfinite(c) and math.isfinite(v)]
    sign = -1.0 if maximize else 1.0
    points.sort(key=lambda p: (p[0], sign * p[1], p[2]))
    front: list[int] = []
    best = None
    for _, value, index in points:
        if best is None or (value > best if maximize else value < best):
            front.append(index)
            best = value
    return front


def _best(rows: Sequence[Mapping], quality: Quality) -> Mapping | None:
    scored = [r for r in rows if _num(r, quality.column) is not None]
    if not scored:
        return None
    key = (lambda r: _num(r, quality.column))
    return max(scored, key=key) if quality.higher_is_better else min(scored, key=key)


def _budget_findings(group: SceneGroup, rows: Sequence[Mapping], cost: Cost, kind: str,
                     where: str = "") -> list[dict]:
    """Walk the budgets of the IoU front of all methods together: who wins at each budget."""
    rows = [r for r in rows if _positive(r, cost.column) is not None
            and _num(r, IOU.column) is not None]
    if not rows:
        return []
    front = [rows[i] for i in pareto_front([_num(r, cost.column) for r in rows],
                                           [_num(r, IOU.column) for r in rows])]
    by_method = _Grouped(rows, lambda r: r["method"])
    methods = by_method.keys
    within = {i: _BestWithin(mine, cost.column) for i, mine in enumerate(by_method.buckets)}
    labels = group.labels
    details = []
    for point in front:
        budget = _num(point, cost.column)
        others = []
        for i, method in enumerate(methods):
            if method == point["method"]:
                continue
            best = within[i].best(budget)
            others.append(f"no {_label(by_method.buckets[i][0])} point fits" if best is None else
                          f"the best {_label(best)} point reaches "
                          f"{IOU.fmt(_num(best, IOU.column))} ({labels.of(best)}"
                          f", {cost.fmt(_num(best, cost.column))})")
        text = (f"{group.name}{where}: at ≤ {cost.fmt(budget)} the best IoU is {_label(point)}'s "
                f"{IOU.fmt(_num(point, IOU.column))} ({labels.of(point)})"
                + (f"; {'; '.join(others)}" if others else "") + ".")
        details.append(_finding(kind, text, group.name, method=point["method"],
                                budget=budget, unit=cost.unit, iou=_num(point, IOU.column)))
    return [_budget_summary(group, front, cost, kind, where)] + details


class _BestWithin:
    """The best-IoU row among ``rows`` whose cost is at most a budget (as :func:`_best` of
    those rows: of equal IoU, the first in ``rows``), for many budgets: the rows sorted by cost
    once, with the best of every prefix."""

    def __init__(self, rows: Sequence[Mapping], column: str):
        order = sorted(range(len(rows)), key=lambda i: _num(rows[i], column))
        self.costs = [_num(rows[i], column) for i in order]
        self.prefix: list[Mapping] = []
        best, best_i, best_v = None, -1, -math.inf
        for i in order:
            value = _num(rows[i], IOU.column)
            if best is None or value > best_v or (value == best_v and i < best_i):
                best, best_i, best_v = rows[i], i, value
            self.prefix.append(best)

    def best(self, budget: float) -> Mapping | None:
        n = bisect.bisect_right(self.costs, budget)
        return self.prefix[n - 1] if n else None


def _label_of(rows: Sequence[Mapping], method: str) -> str:
    return next(_label(r) for r in rows if r["method"] == method)


def _budget_summary(group: SceneGroup, front: Sequence[Mapping], cost: Cost, kind: str,
                    where: str) -> dict:
    runs: list[tuple[str, str, float, float]] = []   # method, label, first and last budget
    for point in front:
        budget = _num(point, cost.column)
        if runs and runs[-1][0] == point["method"]:
            runs[-1] = runs[-1][:3] + (budget,)
        else:
            runs.append((point["method"], _label(point), budget, budget))
    parts = []
    for i, (_, label, first, last) in enumerate(runs):
        span = (f"from {cost.fmt(first)} on" if i == len(runs) - 1
                else cost.fmt(first) if first == last
                else f"{cost.fmt(first)} to {cost.fmt(last)}")
        parts.append(f"{label} ({span})")
    text = (f"{group.name}{where}, by {cost.label}: the best IoU within a budget comes from "
            + ", then ".join(parts) + f"; below {cost.fmt(runs[0][2])} no point fits.")
    return _finding(kind + "_summary", text, group.name,
                    winners=[{"method": m, "from": a, "to": b} for m, _, a, b in runs])


def _default_match_findings(group: SceneGroup) -> list[dict]:
    """The cheapest point of each other method that matches or beats the baseline's default."""
    baseline_method = methods.BASELINE
    baseline, rule = default_point(group.rows, baseline_method)
    others = [m for m in _unique(r["method"] for r in group.rows) if m != baseline_method]
    if baseline is None:
        if not others or not any(r["method"] == baseline_method for r in group.rows):
            return []
        label = _label_of(group.rows, baseline_method)
        text = (f"{group.name}: {rule.replace(baseline_method, label, 1)}, so no other "
                f"method's point is held against {label}'s default.")
        return [_finding("default_match", text, group.name, method=None, match=None)]
    b_iou, b_mis = _num(baseline, IOU.column), _num(baseline, MISMATCH_AWAY.column)
    ref = (f"{_label(baseline)}'s default point ({rule}: IoU {IOU.fmt(b_iou)}, mismatch away "
           f"from edges {MISMATCH_AWAY.fmt(b_mis)}, {MEMORY.fmt(_num(baseline, MEMORY_COST))})")
    out = []
    for method in others:
        mine = [r for r in group.rows if r["method"] == method
                and _num(r, IOU.column) is not None and _num(r, MISMATCH_AWAY.column) is not None]
        if not mine:
            continue
        label = _label(mine[0])
        good = [r for r in mine if _num(r, IOU.column) >= b_iou
                and _num(r, MISMATCH_AWAY.column) <= b_mis]
        if not good:
            out.append(_no_match_finding(group, mine, label, ref, method))
            continue
        cheapest = min(good, key=lambda r: (_positive(r, MEMORY_COST) or math.inf,
                                            -_num(r, IOU.column)))
        text = (f"{group.name}: the cheapest {label} point that matches or beats {ref} is "
                f"{group.labels.of(cheapest)} at {MEMORY.fmt(_num(cheapest, MEMORY_COST))}"
                f" (IoU {IOU.fmt(_num(cheapest, IOU.column))}, mismatch away from edges "
                f"{MISMATCH_AWAY.fmt(_num(cheapest, MISMATCH_AWAY.column))})"
                + _fastest_match(good, baseline) + f"; {len(good)} of {len(mine)} {label} "
                f"points match.")
        out.append(_finding("default_match", text, group.name, method=method,
                            match=cheapest.get("record_id"),
                            memory_mb=_num(cheapest, MEMORY_COST)))
    return out


def _no_match_finding(group: SceneGroup, mine: Sequence[Mapping], label: str, ref: str,
                      method: str) -> dict:
    best, lowest = _best(mine, IOU), _best(mine, MISMATCH_AWAY)
    text = (f"{group.name}: no {label} point matches or beats {ref}; the best {label} IoU is "
            f"{IOU.fmt(_num(best, IOU.column))} ({group.labels.of(best)}), its lowest "
            f"mismatch away from edges {MISMATCH_AWAY.fmt(_num(lowest, MISMATCH_AWAY.column))}.")
    return _finding("default_match", text, group.name, method=method, match=None)


def _fastest_match(good: Sequence[Mapping], baseline: Mapping) -> str:
    if not timings_meaningful(baseline) or _positive(baseline, TIME_COST) is None:
        return ""
    timed = [r for r in good if timings_meaningful(r) and _renderer(r) == _renderer(baseline)
             and _positive(r, TIME_COST) is not None]
    if not timed:
        return ""
    fastest = min(timed, key=lambda r: _num(r, TIME_COST))
    return (f"; the fastest such point on {_renderer(baseline)} takes "
            f"{TIME.fmt(_num(fastest, TIME_COST))} against the default's "
            f"{TIME.fmt(_num(baseline, TIME_COST))}")


def compute_findings(rows: Iterable[Mapping]) -> list[dict]:
    """Every finding of the report, as plain data: ``kind``, ``scene`` (or None), ``text`` (a
    sentence generated from the numbers) and the figures behind it."""
    ok_rows = _ok(rows)
    groups = _scene_groups(ok_rows)
    out: list[dict] = _verdicts(groups) + _software_finding(ok_rows)
    for group in groups:
        if len({r["method"] for r in group.rows}) < 2:
            continue    # nothing to compare: who dominates needs two methods
        out += _budget_findings(group, group.rows, MEMORY, "memory_budget")
        timed = [r for r in group.rows if timings_meaningful(r)]
        for renderer in _unique(_renderer(r) for r in timed):
            out += _budget_findings(group, [r for r in timed if _renderer(r) == renderer], TIME,
                                    "time_budget", f" on {renderer}")
        out += _default_match_findings(group)
    return out + _path_findings(ok_rows) + _scaling_findings(ok_rows)
