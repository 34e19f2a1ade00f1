"""Figures and the Markdown page of the stress suite (:mod:`cvcts_eval.stress`), built from its
rows only: nothing here renders or measures. The methods, their order, styles and settings come
from the registry (:mod:`cvcts_eval.methods`) and each method's module."""

from __future__ import annotations

from collections.abc import Mapping, Sequence

from ..images import save_figure
from ..methods import SUBJECT, method_module, method_names
from .cases import CASES
from .jobs import methods_with
from .seams import seam_jump
from .thin_wall import leak_onset

__all__ = ["figure_writers", "index_markdown", "headlines", "path_summary",
           "wall_summary", "method_style"]

#: A method's line in the figures, by its place in the registry.
STYLES = (dict(color="#1f77b4", marker="o"), dict(color="#d62728", marker="s"),
          dict(color="#2ca02c", marker="^"), dict(color="#9467bd", marker="D"),
          dict(color="#ff7f0e", marker="v"), dict(color="#8c564b", marker="P"))


def method_style(method: str) -> dict:
    """The colour and marker of ``method``'s line: :data:`STYLES` in the registry's order."""
    return STYLES[method_names().index(method) % len(STYLES)]


def _seam_method(row: Mapping) -> str:
    # rows written before the seams case measured more than one method carry none: the subject's
    return row.get("method", SUBJECT)


def _ok(rows, case: str, **match) -> list[Mapping]:
    return [r for r in rows if r.get("case") == case and r.get("status") == "ok"
            and all(r.get(k) == v for k, v in match.items())]


def _pct(x) -> str:
    return "-" if x is None else f"{100 * x:.2f}%"


def _series(rows, x: str, y: str):
    pts = sorted((r[x], r[y]) for r in rows if r.get(y) is not None)
    return [p[0] for p in pts], [p[1] for p in pts]


def _by_method(ax, rows, case, x, y, label_suffix="", **match):
    for m in method_names():
        xs, ys = _series(_ok(rows, case, method=m, **match), x, y)
        if xs:
            ax.plot(xs, ys, label=f"{m}{label_suffix}", **method_style(m))


def _draw_invariance(rows, case: str, x: str, xlabel: str):
    """IoU and mismatch against the case's parameter, a line a method (which should be flat);
    x = 0 is drawn at 1 on the log axis."""
    def draw(plt):
        fig, axes = plt.subplots(1, 2, figsize=(8, 3.2))
        for ax, y, title in zip(axes, ("iou", "mismatch"), ("IoU", "mismatch (of pixels)")):
            for m in method_names():
                pts = sorted((r[x] or 1.0, r[y]) for r in _ok(rows, case, method=m))
                if pts:
                    ax.plot(*zip(*pts), label=m, **method_style(m))
            ax.set_xscale("log")
            ax.set_xlabel(xlabel)
            ax.set_title(title)
            ax.legend()
        return fig
    return draw


def _draw_scale(rows):
    return _draw_invariance(rows, "scale", "scale", "scale of the scene and its settings")


def _draw_far_origin(rows):
    return _draw_invariance(rows, "far-origin", "shift",
                            "scene moved by (x, 0, -2x); x = 0 at 1")


def _draw_elevation(rows):
    def draw(plt):
        fig, axes = plt.subplots(1, 3, figsize=(12, 3.4))
        panels = (("plane", "false_shadow", "bare plane: acne (shadowed fraction)"),
                  ("standing_box", "false_shadow_of_shadow",
                   "standing box: false shadow (of true shadow)"),
                  ("standing_box", "false_lit_of_shadow",
                   "standing box: false lit (of true shadow)"))
        for ax, (scene, y, title) in zip(axes, panels):
            _by_method(ax, rows, "elevation", "elevation_deg", y, scene=scene,
                       setting="defaults")
            ax.set_xscale("log")
            ax.set_xlabel("sun elevation (degrees)")
            ax.set_title(title, fontsize=9)
            ax.legend()
        return fig
    return draw


def wall_summary(rows) -> list[dict]:
    """The thin wall's rows, one a (variant, format, cascade, orientation): where leaking stops
    (:func:`~cvcts_eval.stress.leak_onset`, in finest voxels and in voxels of that cascade),
    the worst leak over every thickness and phase, the thinnest wall measured and the fewest
    interior pixels a leak was counted on."""
    groups: dict = {}
    for r in _ok(rows, "thin-wall"):
        groups.setdefault((r["variant"], r["voxel_format"], r.get("cascade", 0),
                           r["orientation"]), []).append(r)
    out = []
    for (variant, fmt, k, orientation), mine in sorted(groups.items()):
        onset = leak_onset(mine)
        leaks = [r["leak"] for r in mine if r.get("leak") is not None]
        out.append({"variant": variant, "voxel_format": fmt, "cascade": k,
                    "orientation": orientation,
                    "onset_voxels": onset,
                    "onset_cascade_voxels": None if onset is None else onset / 2.0 ** k,
                    "thinnest": min(r["thickness_voxels"] for r in mine),
                    "worst_leak": max(leaks) if leaks else None,
                    "fewest_pixels": min(r["leak_pixels"] for r in mine)})
    return out


def _worst_by_thickness(rows) -> tuple[list, list]:
    worst: dict = {}
    for r in rows:
        if r.get("leak") is not None:
            worst[r["thickness_voxels"]] = max(r["leak"], worst.get(r["thickness_voxels"], 0.0))
    xs = sorted(worst)
    return xs, [worst[x] for x in xs]


def _draw_thin_wall(rows):
    ok = _ok(rows, "thin-wall")
    orientations = list(dict.fromkeys(r["orientation"] for r in ok))   # the suite's order
    cascades = sorted({r.get("cascade", 0) for r in ok})
    kinds = sorted({(r["variant"], r["voxel_format"]) for r in ok})

    def draw(plt):
        nr, nc = max(len(cascades), 1), max(len(orientations), 1)
        fig, axes = plt.subplots(nr, nc, figsize=(4 * nc, 3.2 * nr), squeeze=False)
        for row, k in zip(axes, cascades):
            for ax, orientation in zip(row, orientations):
                for variant, fmt in kinds:
                    xs, ys = _worst_by_thickness(
                        [r for r in ok if r["orientation"] == orientation
                         and r.get("cascade", 0) == k
                         and (r["variant"], r["voxel_format"]) == (variant, fmt)])
                    ax.plot(xs, [100 * y for y in ys], marker="o", label=f"{variant} {fmt}")
                ax.set_xscale("log")
                ax.set_xlabel("wall thickness (finest voxels)")
                ax.set_ylabel("leak: lit % of the interior", fontsize=8)
                ax.set_title(f"cascade {k} (0: finest), rotated {orientation} (x/y/z deg); "
                             "the worse phase", fontsize=8)
                ax.legend(fontsize=7)
        return fig
    return draw


def seam_label(method: str) -> tuple[str, str]:
    """(its blend setting, the unit of its boundary distance) of ``method``'s ``SEAM_BLEND``."""
    key, _, unit = method_module(method).SEAM_BLEND
    return key, unit


def _draw_seams(rows):
    ok = _ok(rows, "seams")
    methods = [m for m in methods_with("SEAM_BLEND") if any(_seam_method(r) == m for r in ok)]

    def draw(plt):
        fig, axes = plt.subplots(max(len(methods), 1), 2, figsize=(9, 3.4 * max(len(methods), 1)),
                                 squeeze=False)
        for row, m in zip(axes, methods):
            setting, unit = seam_label(m)
            mine = [r for r in ok if _seam_method(r) == m]
            for ax, y, title in zip(row, ("iou", "mismatch"),
                                    ("IoU (pixels shadowed by either)", "mismatch (of pixels)")):
                for b in sorted({r["blend"] for r in mine}):
                    pts = [((r["bin_lo"] + r["bin_hi"]) / 2, r[y]) for r in mine
                           if r["blend"] == b and r[y] is not None]
                    if pts:
                        ax.plot(*zip(*sorted(pts)), marker="o",
                                label="no blending" if b == 0 else f"{setting} {b:g}")
                ax.axvline(0.0, color="grey", lw=0.8)
                ax.set_xlabel(f"signed distance to a cascade boundary (finer cascade's {unit}; "
                              "< 0 inside it)", fontsize=8)
                ax.set_title(f"{m}: {title}", fontsize=9)
                ax.legend(fontsize=7)
        return fig
    return draw


def path_summary(rows) -> list[dict]:
    """The camera path's rows, one a (segment, mode, method, setting): the mean and the largest
    flicker over its steps."""
    stable = methods_with("STABLE_KEY")   # the methods whose stable cascades the path turns off
    groups: dict = {}
    for r in _ok(rows, "camera-path"):
        if r.get("flicker") is None:
            continue
        setting = (f"snap {'on' if r.get('snap') else 'off'}" if r["mode"] == "cascades"
                   else f"stable {'on' if r.get('stable') else 'off'}" if r["method"] in stable
                   else "defaults")
        key = (r["segment"], r["mode"], r["method"], setting)
        groups.setdefault(key, []).append(r["flicker"])
    return [{"segment": k[0], "mode": k[1], "method": k[2], "setting": k[3],
             "mean_flicker": sum(v) / len(v), "max_flicker": max(v), "steps": len(v)}
            for k, v in groups.items()]


def _draw_camera_path(rows):
    summary = path_summary(rows)
    segments = list(dict.fromkeys(r["segment"] for r in summary))
    series = list(dict.fromkeys((r["mode"], r["method"], r["setting"]) for r in summary))

    def draw(plt):
        fig, ax = plt.subplots(figsize=(9, 3.6))
        width = 0.8 / max(len(series), 1)
        for j, key in enumerate(series):
            ys = [next((100 * r["mean_flicker"] for r in summary if r["segment"] == seg
                        and (r["mode"], r["method"], r["setting"]) == key), 0.0)
                  for seg in segments]
            ax.bar([i + j * width for i in range(len(segments))], ys, width,
                   label=f"{key[1]} {key[2]} ({key[0]})")
        ax.set_xticks([i + 0.4 - width / 2 for i in range(len(segments))], segments)
        ax.set_ylabel("flicker: % of pixels a frame")
        ax.set_title("pixels that change lit/shadowed between frames where the truth did not",
                     fontsize=9)
        ax.legend(fontsize=7)
        return fig
    return draw


DRAWERS = {"scale": _draw_scale, "far-origin": _draw_far_origin, "elevation": _draw_elevation,
           "thin-wall": _draw_thin_wall, "seams": _draw_seams, "camera-path": _draw_camera_path}


def figure_writers(rows: Sequence[Mapping]) -> dict:
    """``<case>.png`` for each case the rows hold."""
    cases = [c for c in DRAWERS if _ok(rows, c)]
    return {f"{c}.png": (lambda p, c=c: save_figure(DRAWERS[c](rows), p)) for c in cases}


def _invariance_headlines(rows) -> list[str]:
    """scale and far-origin: how far each method's mismatch moves from scale 1 (the origin),
    and each refused frame."""
    out = []
    for case, label in (("scale", "scale"), ("far-origin", "shift")):
        for m in method_names():
            ok = _ok(rows, case, method=m)
            if len(ok) > 1:
                base = [r for r in ok if r[label] == (1.0 if case == "scale" else 0.0)]
                if base:
                    worst = max(abs(r["mismatch"] - base[0]["mismatch"]) for r in ok)
                    out.append(f"{case}: {m}'s mismatch moves by at most {100 * worst:.3f} "
                               f"percentage points over {label}s "
                               f"{', '.join(f'{r[label]:g}' for r in ok)}.")
        refused = [r for r in rows if r.get("case") == case and r.get("status") == "refused"]
        for r in refused:
            out.append(f"{case}: {label} {r[label]:g} is refused: {r['reason']}")
    return out


def _acne_headlines(rows) -> list[str]:
    """elevation, the defaults: where each method shows acne on the bare plane."""
    out = []
    for m in method_names():
        acne = _ok(rows, "elevation", method=m, scene="plane", setting="defaults")
        clean = [r["elevation_deg"] for r in acne if (r["false_shadow"] or 0) == 0]
        bad = [r for r in acne if (r["false_shadow"] or 0) > 0]
        if acne:
            text = (f"elevation: {m} shows no acne on the bare plane at "
                    f"{', '.join(f'{e:g}' for e in sorted(clean, reverse=True)) or 'no elevation'}"
                    " degrees")
            if bad:
                text += "; acne " + ", ".join(
                    f"{_pct(r['false_shadow'])} at {r['elevation_deg']:g}"
                    for r in sorted(bad, key=lambda r: -r["elevation_deg"]))
            out.append(text + ".")
    return out


def _remedy_headlines(rows) -> list[str]:
    """elevation, each method's grazing remedies: its acne on the bare plane, and the false lit
    on the standing box beside that of its defaults."""
    out = []
    for m, setting in dict.fromkeys((r["method"], r["setting"]) for r in _ok(rows, "elevation")
                                    if r.get("setting", "defaults") != "defaults"):
        mine = _ok(rows, "elevation", method=m, setting=setting)
        plane = sorted((r for r in mine if r["scene"] == "plane"),
                       key=lambda r: -r["elevation_deg"])
        box = {r["elevation_deg"]: r for r in mine if r["scene"] == "standing_box"}
        base = {r["elevation_deg"]: r for r in _ok(rows, "elevation", method=m,
                                                   scene="standing_box", setting="defaults")}
        out.append(f"elevation: {m} with {setting}: acne on the bare plane "
                   + ", ".join(f"{_pct(r['false_shadow'])} at {r['elevation_deg']:g}"
                               for r in plane)
                   + "; on the standing box false lit of the true shadow "
                   + ", ".join(f"{_pct(box[e]['false_lit_of_shadow'])} at {e:g}"
                               + (f" (defaults {_pct(base[e]['false_lit_of_shadow'])})"
                                  if e in base else "") for e in sorted(box, reverse=True)) + ".")
    return out


def _seam_headlines(rows) -> list[str]:
    """seams: each method's step across a cascade boundary, at each of its blends."""
    out = []
    seams = _ok(rows, "seams")
    for m in methods_with("SEAM_BLEND"):
        setting, unit = seam_label(m)
        for b in sorted({r["blend"] for r in seams if _seam_method(r) == m}):
            mine = [r for r in seams if r["blend"] == b and _seam_method(r) == m]
            jump, iou_jump = seam_jump(mine), seam_jump(mine, "iou")
            if jump is not None:
                out.append(f"seams: {m}, {'no blending' if b == 0 else f'{setting} {b:g}'}: "
                           f"across a cascade boundary the mismatch steps by {100 * jump:+.2f} "
                           f"points" + ("" if iou_jump is None else
                                        f", the IoU by {iou_jump:+.3f}")
                           + f" (bins of {unit} of the finer cascade).")
    return out


def _path_headlines(rows) -> list[str]:
    """camera-path: the flicker with the cascades moving, and under a sub-voxel camera move."""
    out = []
    for r in path_summary(rows):
        if r["mode"] == "cascades" or r["segment"] == "sub-voxel":
            where = ("the view fixed, only the cascades moving" if r["mode"] == "cascades"
                     else "the camera moving")
            out.append(f"camera-path: {r['segment']}, {where}: {r['method']} ({r['setting']}) "
                       f"flickers on {_pct(r['mean_flicker'])} of the pixels a frame "
                       f"(at most {_pct(r['max_flicker'])}).")
    return out


def _wall_headlines(rows) -> list[str]:
    """thin-wall: for each variant and format, where it leaks (or that it does not)."""
    out = []
    summary = wall_summary(rows)
    for kind in sorted({(r["variant"], r["voxel_format"]) for r in summary}):
        mine = [r for r in summary if (r["variant"], r["voxel_format"]) == kind]
        leaking = [r for r in mine if r["onset_voxels"] != r["thinnest"]]
        where = (f"{len({r['cascade'] for r in mine})} cascades x "
                 f"{len({r['orientation'] for r in mine})} orientations")
        if not leaking:
            out.append(f"thin-wall: {kind[0]} {kind[1]}: no leak (over 1% of the shadow's "
                       f"interior lit) in {where} and both phases, down to "
                       f"{min(r['thinnest'] for r in mine):g} finest voxels.")
        else:
            out.append(f"thin-wall: {kind[0]} {kind[1]} leaks (over 1% of the shadow's interior "
                       f"lit; {where}): " + "; ".join(
                           f"cascade {r['cascade']} rotated {r['orientation']} "
                           + ("at every thickness" if r["onset_voxels"] is None else
                              f"below {r['onset_voxels']:g} finest voxels "
                              f"({r['onset_cascade_voxels']:g} of its own)")
                           + f", at worst {_pct(r['worst_leak'])}" for r in leaking)
                       + "; no leak elsewhere.")
    return out


def headlines(rows: Sequence[Mapping]) -> list[str]:
    """One sentence a measured case, from the numbers."""
    return [*_invariance_headlines(rows), *_acne_headlines(rows), *_remedy_headlines(rows),
            *_seam_headlines(rows), *_path_headlines(rows), *_wall_headlines(rows)]


def _table(rows, columns: Sequence[tuple[str, str]]) -> list[str]:
    lines = ["| " + " | ".join(h for h, _ in columns) + " |",
             "|" + "---|" * len(columns)]
    for r in rows:
        cells = []
        for _, key in columns:
            v = r.get(key)
            cells.append(("-" if v is None else f"{v:.4f}" if isinstance(v, float) and key in
                          ("iou",) else _pct(v) if isinstance(v, float) and key not in
                          ("scale", "shift", "elevation_deg", "thickness_voxels", "angle_deg",
                           "steps", "blend", "bin_lo", "bin_hi", "onset_voxels",
                           "onset_cascade_voxels", "thinnest")
                          else f"{v:g}" if isinstance(v, float) else str(v)))
        lines.append("| " + " | ".join(cells) + " |")
    return lines


TABLES = {
    "scale": [("scale", "scale"), ("method", "method"), ("IoU", "iou"), ("mismatch", "mismatch"),
              ("false lit", "false_lit"), ("false shadow", "false_shadow")],
    "far-origin": [("shift", "shift"), ("method", "method"), ("IoU", "iou"),
                   ("mismatch", "mismatch"), ("false lit", "false_lit"),
                   ("false shadow", "false_shadow")],
    "elevation": [("elevation", "elevation_deg"), ("scene", "scene"), ("method", "method"),
                  ("setting", "setting"),
                  ("IoU", "iou"), ("shadowed", "method_shadowed"),
                  ("false shadow of shadow", "false_shadow_of_shadow"),
                  ("false lit of shadow", "false_lit_of_shadow"),
                  ("acne away from edges", "false_shadow_away_from_edges")],
    "thin-wall": [("variant", "variant"), ("format", "voxel_format"), ("cascade", "cascade"),
                  ("rotated (x/y/z deg)", "orientation"),
                  ("no leak from (finest voxels)", "onset_voxels"),
                  ("(its voxels)", "onset_cascade_voxels"), ("thinnest", "thinnest"),
                  ("worst leak", "worst_leak"), ("fewest interior pixels", "fewest_pixels")],
    "seams": [("method", "method"), ("blend", "blend"),
              ("from (voxels or texels)", "bin_lo"), ("to", "bin_hi"),
              ("pixels", "pixels"), ("shadowed (either)", "shadow_pixels"), ("IoU", "iou"),
              ("mismatch", "mismatch")],
    "camera-path": [("segment", "segment"), ("moving", "mode"), ("method", "method"),
                    ("setting", "setting"), ("mean flicker", "mean_flicker"),
                    ("max flicker", "max_flicker"), ("steps", "steps")],
}


def index_markdown(document: Mapping) -> str:
    """The page: what ran, the headline sentences, then a figure and a table a case."""
    rows = document["rows"]
    lines = ["# Numerical stress suite", "",
             f"Renderer: {document.get('renderer') or 'unknown'}; size: {document['size']} "
             f"(overrides: {' '.join(document['overrides']) or 'none'}). Every frame is scored "
             "against Embree's hard shadows on the same pixels. Made by "
             "`cvcts-eval stress` (cvcts_eval/stress/).", "", "## Findings", ""]
    lines += [f"- {h}" for h in headlines(rows)] + [""]
    for name, case in CASES.items():
        mine = [r for r in rows if r.get("case") == name]
        if not mine:
            continue
        lines += [f"## {name}", "", case.description + ".", ""]
        if _ok(rows, name):
            lines += [f"![{name}]({name}.png)", ""]
        table_rows = (path_summary(rows) if name == "camera-path" else wall_summary(rows)
                      if name == "thin-wall" else [r for r in mine if r.get("status") == "ok"])
        lines += _table(table_rows, TABLES[name]) + [""]
        for r in mine:
            if r.get("status") == "refused":
                lines.append(f"- refused: {r['reason']}")
        lines.append("")
    return "\n".join(lines)
