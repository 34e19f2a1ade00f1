"""The report's figures, drawn with matplotlib (Agg) and kept as PNG bytes (:class:`Plot`):
accuracy against a cost with each series' Pareto front, per-pass stacked bars, the error split
of the voxel truth, the error against the sun's elevation and the thesis's figures redrawn.

matplotlib is imported late, in :func:`cvcts_eval.images.pyplot` only: it is heavy, and a report without plots
(or a module that only reads records) does not need it.
"""

from __future__ import annotations

import base64
import io
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from .. import methods
from ..images import pyplot
from .elevation import _series_text, sun_elevation_deg
from .findings import pareto_front
from .grouping import COLORS, MARKERS, PointLabels, SceneGroup, Series
from .named import short_labels
from .rows import (GBUFFER, IOU, QUALITIES, TIME_COST, Cost, _num, _pass_figures, _positive,
                   _slug)
from .thesis_tables import THESIS_FIGURES, THESIS_VERTICES_PER_DRAGON, ThesisExperiment, _thesis_x

#: At most this many points (bars) in an error split.
MAX_BARS = 60
#: Panels a line of the headline figure.
HEADLINE_COLUMNS = 3
#: At most this many points (bars) in a per-pass plot: the named points, the time front first.
MAX_PASS_BARS = 16


@dataclass
class Plot:
    name: str       # file name in the report folder
    title: str
    data: bytes = field(repr=False)

    @property
    def uri(self) -> str:
        return "data:image/png;base64," + base64.b64encode(self.data).decode("ascii")


def _mpl(text: Any) -> str:
    """User text for matplotlib: no mathtext."""
    return str(text).replace("$", r"\$")


def _save(fig, name: str, title: str) -> Plot:
    plt = pyplot()
    buf = io.BytesIO()
    try:
        with warnings.catch_warnings():   # a layout that does not fit is still a plot
            # (matplotlib names the caller as the warning's module, hence no module filter)
            warnings.filterwarnings("ignore", category=UserWarning)
            fig.savefig(buf, format="png", dpi=96)
    finally:
        plt.close(fig)
    return Plot(name, title, buf.getvalue())


def _plain_log_ticks(axis) -> None:
    """Log-axis ticks as plain numbers (0.75, 16, 384), not powers of ten."""
    formatter = pyplot().FuncFormatter   # matplotlib.ticker's, as pyplot has it
    axis.set_major_formatter(formatter(lambda v, _: f"{v:g}"))
    axis.set_minor_formatter(formatter(lambda v, _: ""))


def _name_points(ax, points: Sequence[tuple[float, float, str, str]], *,
                 spread: bool = True) -> None:
    """Label the named points ``(x, y, text, colour)`` of ``ax`` (after its layout is drawn),
    each text on the side of its point that faces the axes' middle, so none is cut, and (with
    ``spread``) moved further out while it would overlap a label placed before it."""
    to_axes = ax.transAxes.inverted()
    points_per_px = 72.0 / ax.figure.dpi
    placed: list[tuple[float, float]] = []   # (x, y) of the labels placed, in points
    for x, y, text, color in points:
        display = ax.transData.transform((x, y))
        fx, fy = to_axes.transform(display)
        right, above = fx < 0.6, fy < 0.5
        px, py = display * points_per_px
        dy = 10.0
        while any(abs(px - qx) < 90.0 and abs(py + (dy if above else -dy) - qy) < 12.0
                  for qx, qy in placed) and dy < 200.0 and spread:
            dy += 12.0
        placed.append((px, py + (dy if above else -dy)))
        ax.annotate(_mpl(text), (x, y), xytext=(8 if right else -8, dy if above else -dy),
                    textcoords="offset points", ha="left" if right else "right",
                    va="bottom" if above else "top", fontsize=7, color=color, zorder=5,
                    bbox=dict(boxstyle="round,pad=0.15", fc="white", ec="none", alpha=0.8),
                    arrowprops=dict(arrowstyle="-", color=color, lw=0.8)).set_in_layout(False)
        ax.scatter([x], [y], s=70, facecolors="none", edgecolors=color, linewidths=1.2,
                   zorder=4)


def _quality_axis(ax, series: Sequence[Series], cost: Cost, quality,
                  names: Mapping[int, str]) -> list[tuple[float, float, str, str]]:
    """One quality against ``cost`` on ``ax``: a scatter and the Pareto front of each series.
    Returns the named points it holds (``(x, y, name, colour)``, for :func:`_name_points` once
    the figure's layout is drawn)."""
    scale = 100.0 if quality.percent else 1.0
    named = []
    for s in series:
        pts = [(_positive(r, cost.column), _num(r, quality.column), r) for r in s.rows]
        pts = [(c, v * scale, r) for c, v, r in pts if c is not None and v is not None]
        named += [(c, v, names[id(r)], s.color) for c, v, r in pts if id(r) in names]
        if not pts:
            continue
        ax.scatter([p[0] for p in pts], [p[1] for p in pts], color=s.color, marker=s.marker,
                   alpha=0.75, label=_mpl(s.label), zorder=3)
        front = [pts[i] for i in pareto_front([p[0] for p in pts], [p[1] for p in pts],
                                              maximize=quality.higher_is_better)]
        ax.step([p[0] for p in front], [p[1] for p in front], where="post", color=s.color,
                linewidth=1.5, zorder=2)
    if cost.log:
        ax.set_xscale("log")
        _plain_log_ticks(ax.xaxis)
    if quality.percent:
        # errors span 0.01% to tens of % (a start bias that self-shadows): linear below 0.1%,
        # logarithmic above, so one outlier does not flatten every other point
        ax.set_yscale("symlog", linthresh=0.1, linscale=0.5)
        ax.set_ylim(bottom=0)
    ax.margins(x=0.08, y=0.08)
    ax.set_xlabel(f"{cost.label} ({cost.unit})")
    ax.set_ylabel(quality.axis)
    ax.grid(True, which="both", alpha=0.3)
    return named


def _legend_and_labels(fig, axes, labelled) -> None:
    """The figure's one legend (the first axis's series) and the named points' labels."""
    handles, labels = axes[0].get_legend_handles_labels()
    if handles:
        fig.legend(handles, labels, loc="outside lower center", ncol=min(4, len(labels)),
                   frameon=False)
    if any(named for _, named in labelled):
        fig.draw_without_rendering()   # the layout first: labels are placed in its points
        for ax, named in labelled:
            _name_points(ax, named)


def _accuracy_plot(group: SceneGroup, series: Sequence[Series], cost: Cost, name: str,
                   names: Mapping[int, str] | None = None) -> Plot:
    """Each quality against ``cost``, a scatter and Pareto front per series; the named points
    (``names``: :func:`.named.named_points`) ringed and labelled."""
    plt = pyplot()
    fig, axes = plt.subplots(1, len(QUALITIES), figsize=(5.0 * len(QUALITIES), 4.2),
                             squeeze=False, layout="constrained")
    labelled = []
    for ax, quality in zip(axes[0], QUALITIES):
        labelled.append((ax, _quality_axis(ax, series, cost, quality, names or {})))
        ax.set_title(f"{quality.label} against {cost.label.split(' (')[0]}", fontsize=10)
    fig.suptitle(_mpl(f"{group.name}: accuracy against {cost.label}; step lines are each "
                      f"series' Pareto front"), fontsize=11)
    _legend_and_labels(fig, axes[0], labelled)
    return _save(fig, name, f"{group.name}: accuracy against {cost.label}")


def _headline_plot(panels: Sequence[tuple[str, Sequence[Series], Cost, Mapping[int, str]]],
                   name: str = "headline.png") -> Plot:
    """The page's headline figure: IoU against each cost of each scene (``panels``: title,
    series, cost, named points), one panel each in a row, both fronts drawn and the named points
    labelled."""
    plt = pyplot()
    columns = min(len(panels), HEADLINE_COLUMNS)
    lines = -(-len(panels) // columns)
    fig, axes = plt.subplots(lines, columns, figsize=(4.4 * columns, 0.4 + 2.9 * lines),
                             squeeze=False, layout="constrained")
    axes = list(axes.flat)
    labelled = []
    for ax, (title, series, cost, names) in zip(axes, panels):
        labelled.append((ax, _quality_axis(ax, series, cost, IOU, names)))
        ax.set_title(_mpl(title), fontsize=10)
    for ax in axes[len(panels):]:
        ax.set_visible(False)
    _legend_and_labels(fig, axes, labelled)
    return _save(fig, name, "IoU against cost, every scene: step lines are each method's "
                            "Pareto front, ringed points are named")


def pass_bar_rows(rows: Sequence[Mapping], names: Mapping[int, str]) -> list[Mapping]:
    """The points of one method that the per-pass bars draw (at most :data:`MAX_PASS_BARS`,
    fastest first): its named points (``names``: :func:`.named.named_points`), then its front of
    IoU against GPU time per scene (evenly thinned, its ends kept, where it is longer than the
    room left), then the fastest others while room is left."""
    time = lambda r: _num(r, TIME_COST) or 0.0   # noqa: E731
    chosen = {id(r): r for r in rows if id(r) in names}
    by_scene: dict = {}
    for r in rows:
        by_scene.setdefault(r.get("_scene") or r.get("scene"), []).append(r)
    front = [mine[i] for mine in by_scene.values()
             for i in pareto_front([_num(r, TIME_COST) for r in mine],
                                   [_num(r, IOU.column) for r in mine])
             if id(mine[i]) not in chosen]
    room = max(MAX_PASS_BARS - len(chosen), 0)
    if len(front) > room:
        front = [front[round(i * (len(front) - 1) / (room - 1))] for i in range(room)] \
            if room > 1 else front[:room]
    chosen.update((id(r), r) for r in front)
    for r in sorted(rows, key=time):
        if len(chosen) >= MAX_PASS_BARS:
            break
        chosen.setdefault(id(r), r)
    return sorted(chosen.values(), key=time)


def pass_labels(figures: Sequence[str]) -> list[str]:
    """The legend's name of each pass figure."""
    return ["G-buffer" if f == GBUFFER else f.removesuffix("_ms").replace("_", " ")
            for f in figures]


def _pass_bars(rows: Sequence[Mapping], method_label: str, color_cycle: Sequence[str],
               names: Mapping[int, str], name: str) -> Plot:
    """Stacked bars of the mean GPU time per pass of ``rows`` (:func:`pass_bar_rows`), numbered
    as the section's table and labelled short (:func:`.named.short_labels`): named points bold."""
    plt = pyplot()
    figures = [GBUFFER] + _pass_figures(rows)
    texts = [_mpl(f"{i}. {t}") for i, t in enumerate(short_labels(rows, names), 1)]
    fig, ax = plt.subplots(figsize=(8.0, 1.5 + 0.3 * len(rows)), layout="constrained")
    left = [0.0] * len(rows)
    for i, (figure, text) in enumerate(zip(figures, pass_labels(figures))):
        widths = [_num(r, f"{figure}_mean") or 0.0 for r in rows]
        ax.barh(range(len(rows)), widths, left=left, color=color_cycle[i % len(color_cycle)],
                label=text, height=0.7)
        left = [a + b for a, b in zip(left, widths)]
    ax.set_yticks(range(len(rows)), texts, fontsize=8)
    for tick, r in zip(ax.get_yticklabels(), rows):
        if id(r) in names:
            tick.set_fontweight("bold")
    for y, total in enumerate(left):   # the frame's time at the end of each bar
        ax.annotate(f"{total:.2f}", (total, y), xytext=(3, 0), textcoords="offset points",
                    va="center", fontsize=7)
    ax.set_xlim(0, max(left, default=1.0) * 1.12 or 1.0)
    ax.invert_yaxis()
    ax.set_xlabel("GPU time per frame, mean (ms)")
    fig.suptitle(_mpl(f"{method_label}: mean GPU time per pass"), fontsize=11)
    fig.legend(loc="outside lower center", ncol=len(figures), fontsize=8, frameon=False)
    ax.grid(True, axis="x", alpha=0.3)
    return _save(fig, name, f"{method_label}: mean GPU time per pass")


def _split_bars(rows: Sequence[Mapping], point_labels: PointLabels, title: str,
                name: str) -> Plot:
    """Per point: 1 - IoU against the mesh, split into the voxels' part (the voxel truth against
    the mesh) and the tracer's (the subject method against the voxel truth)."""
    plt = pyplot()
    subject = methods.method_label(methods.SUBJECT)
    labels = [point_labels.of(r) for r in rows]
    labels = [_mpl(t if len(t) <= 64 else t[:61] + "...") for t in labels]   # the table: whole
    y = range(len(rows))
    fig, ax = plt.subplots(figsize=(11.0, 1.8 + 0.32 * len(rows)), layout="constrained")
    h = 0.27
    series = (("metric.iou", f"{subject} against the mesh truth (1 - IoU)", "#555555"),
              ("metric.representation_iou", "voxels: voxel truth against the mesh", COLORS[0]),
              ("metric.tracing_iou", f"tracer: {subject} against the voxel truth", COLORS[3]))
    for i, (column, text, color) in enumerate(series):
        ax.barh([v + (i - 1) * h for v in y], [1.0 - (_num(r, column) or 0.0) for r in rows],
                height=h, color=color, label=text)
    ax.set_yticks(list(y), labels, fontsize=8)
    ax.invert_yaxis()
    ax.set_xlabel("1 - IoU (lower is better)")
    fig.suptitle(_mpl(title), fontsize=11)
    fig.legend(loc="outside lower center", ncol=3, fontsize=8, frameon=False)
    ax.grid(True, axis="x", alpha=0.3)
    return _save(fig, name, title)


def _elevation_plot(scene: str, series: Sequence[Sequence[Mapping]]) -> Plot:
    """IoU (dotted: the voxel truth's) and the false-lit share of the true shadow against the
    sun's elevation, one line per series of ``scene``."""
    plt = pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(11.0, 4.2), layout="constrained")
    for i, rows in enumerate(series):
        x = [sun_elevation_deg(r) for r in rows]
        style = dict(color=COLORS[i % len(COLORS)], marker=MARKERS[i % len(MARKERS)])
        axes[0].plot(x, [_num(r, IOU.column) for r in rows], "-", label=_mpl(
            _series_text(rows[0])), **style)
        if any(_num(r, "metric.representation_iou") is not None for r in rows):
            axes[0].plot(x, [_num(r, "metric.representation_iou") for r in rows], ":",
                         alpha=0.7, **style)
        axes[1].plot(x, [100.0 * (_num(r, "metric.false_lit_of_shadow") or 0.0)
                         for r in rows], "-", **style)
    axes[0].set_ylabel("IoU against Embree (dotted: the voxel truth's)")
    axes[1].set_ylabel("false-lit (% of the true shadow's area)")
    for ax in axes:
        ax.set_xlabel("sun elevation (degrees above the ground)")
        ax.grid(True, alpha=0.3)
    fig.legend(loc="outside lower center", ncol=min(3, len(series)), fontsize=8,
               frameon=False)
    title = f"{scene}: error against the sun's elevation"
    fig.suptitle(_mpl(title), fontsize=11)
    return _save(fig, f"sun_elevation_{_slug(scene)}.png", title)


def _thesis_plot(exp: ThesisExperiment, rows: Sequence[Mapping], thesis: Sequence[dict],
                 ranks: Mapping[float, int], scene: str, renderer: str, name: str) -> Plot:
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(11.0, 5.0), layout="constrained")
    theirs = [t for t in thesis if t["experiment"] == exp.thesis_rows]
    ticks: set[float] = set()
    for i, figure in enumerate(THESIS_FIGURES):
        color = COLORS[i % len(COLORS)]
        xy: dict[float, list[float]] = {}
        for r in rows:
            x, y = _thesis_x(r, exp, ranks), _num(r, f"{figure}_mean")
            if x is not None and y is not None:
                xy.setdefault(x, []).append(y)
        xs = sorted(xy)
        text = figure.removesuffix("_ms").replace("_", " ")
        ax.plot(xs, [sum(xy[x]) / len(xy[x]) for x in xs], "-o", color=color,
                label=f"{text}: this run")
        tx = [float(t["value"]) / (THESIS_VERTICES_PER_DRAGON if exp.name == "vertices" else 1)
              for t in theirs]
        ax.plot(tx, [float(t[figure]) for t in theirs], "--", marker="o", mfc="none",
                color=color, alpha=0.8, label=f"{text}: thesis")
        ticks |= set(xs) | set(tx)
    if exp.log_x:
        ax.set_xscale("log", base=2)
        _plain_log_ticks(ax.xaxis)
    ax.set_xticks(sorted(ticks))
    unit = ("dragons (thesis: 50,000 vertices each)" if exp.name == "vertices" else
            "cascade resolution (voxels per side)" if exp.name == "cascade_resolution" else
            "side of Cascade_1 (world units)" if exp.name == "cascade_size" else "cascades")
    ax.set_xlabel(unit)
    ax.set_ylabel("GPU time per frame, mean (ms)")
    fig.suptitle(_mpl(f"{exp.figure} redrawn: {scene} on {renderer}. Solid: this run; "
                      "dashed, hollow: the thesis (GTX 750 Ti)"), fontsize=10)
    fig.legend(fontsize=8, loc="outside right upper", frameon=False)
    ax.grid(True, which="both", alpha=0.3)
    return _save(fig, name, f"{exp.figure} redrawn: {scene} on {renderer}")
