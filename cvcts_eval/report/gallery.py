"""The image gallery: per scene, the Embree truth beside each method's defaults (the verdict's
rule) and its best point by IoU, as far as their records name an ``images_dir``: shaded image,
shadow buffer and difference in rows, one diff legend for the whole gallery, a point's other
images (cascade samples, ray distance, the voxel truth's difference) under its column. Images
are read only when they are regular files that fit in what the gallery has left
(:data:`MAX_GALLERY_BYTES` embedded in all), and checked to decode as PNG.

The reference's and the methods' images come from the image writers outside the report, with one
sky colour (the reference's shadow buffer is NaN where the G-buffer holds no geometry, as the
methods' are).
"""

from __future__ import annotations

import base64
import io
import os
from collections.abc import Mapping, Sequence
from pathlib import Path

from PIL import Image

from .. import files, methods
from ..errors import CvctsError
from .grouping import PointLabels
from .rows import (IOU, MEMORY, MEMORY_COST, _fmt, _label, _num, _scene_name, _slug, _unique,
                   against_the_light)
from .defaults import _verdict_default

#: The most image bytes the gallery embeds (in all, over every point).
MAX_GALLERY_BYTES = 48 * 2**20


def _gallery_files(folder: Path, method: str, label: str) -> list[tuple[str, str]]:
    names = {p.name for p in folder.glob("*.png") if p.is_file()}

    def who(part: str) -> str:
        return "Embree reference" if part == "reference" else label if part == method else part

    order = [f"image_{method}.png", "image_reference.png"]
    order += sorted(n for n in names if n.startswith("image_") and n not in order)
    order += [f"shadow_{method}.png", "shadow_reference.png"]
    order += sorted(n for n in names if n.startswith("shadow_") and n not in order)
    order += [f"diff_{method}.png", "diff_legend.png"]
    order += sorted(n for n in names if n.startswith("diff_") and n not in order)
    order += ["cascade_samples.png", "ray_distance.png"]
    captions = {"diff_legend.png": "diff legend",
                f"diff_voxel_truth_{method}.png": "difference: the voxel truth (these voxels "
                                                   "traced exactly) vs reference: the voxels' "
                                                   "error",
                "cascade_samples.png": "samples per cascade (RGB: cascades 1-3; thesis Fig. 5.1)",
                "ray_distance.png": "shadow-ray distance (thesis Fig. 5.2)"}
    out = []
    for n in _unique(order):
        if n not in names:
            continue
        stem = n.removesuffix(".png")
        kind, _, part = stem.partition("_")
        caption = captions.get(n) or {"image": f"shaded: {who(part)}",
                                      "shadow": f"shadow buffer: {who(part)}",
                                      "diff": f"difference: {who(part)} vs reference"}[kind]
        out.append((n, caption))
    return out


def _is_png(data: bytes) -> bool:
    if not data.startswith(b"\x89PNG\r\n\x1a\n"):
        return False
    try:
        with Image.open(io.BytesIO(data)) as im:
            im.verify()
        return True
    except Exception:   # noqa: BLE001 - any decoding failure means "not an image we can show"
        return False


def _gallery_bytes(path: Path, room: int) -> bytes | None:
    """The bytes of a gallery image, read only when it is a regular file that fits in the
    ``room`` the gallery has left (None: it does not fit). A file that cannot be read is
    ``b""`` (not a PNG: the gallery says so and leaves it out)."""
    try:
        size = os.stat(path).st_size
    except (OSError, ValueError):
        return b""
    if size > room:
        return None
    try:
        return files.read_bytes(path, limit=room, what="gallery image")
    except CvctsError:   # gone, not a regular file any more, or grew past the room
        return b""


def _images_folder(row: Mapping) -> Path | None:
    """``images_dir`` relative to the records' folder (or absolute); a sweep folder that was
    moved since is looked in at ``images/<record_id>``."""
    base = Path(row.get("_dir", "."))
    for folder in (base / str(row["images_dir"]), base / "images" / str(row.get("record_id"))):
        if folder.is_dir():
            return folder
    return None


class _Reader:
    """Gallery images read within :data:`MAX_GALLERY_BYTES` in all, each checked to be a PNG."""

    def __init__(self):
        self.total, self.skipped, self.notes = 0, 0, []

    def read(self, folder: Path, name: str, caption: str, point_id: str) -> dict | None:
        data = _gallery_bytes(folder / name, MAX_GALLERY_BYTES - self.total)
        if data is None:   # it does not fit in the room left (read_bytes holds it to that)
            self.skipped += 1
            return None
        if not _is_png(data):
            self.notes.append(f"{folder / name} is not a readable PNG and is left out.")
            return None
        self.total += len(data)
        return {"name": name, "caption": caption, "data": data, "id": point_id,
                "path": f"gallery/{point_id}/{name}",
                "uri": "data:image/png;base64," + base64.b64encode(data).decode()}


#: The gallery's rows: what each column shows of its point, by file-name prefix (the truth's
#: column: its shaded image, its hard shadows, no difference, and the soft reference).
PANEL_KINDS = (("image", "shaded"), ("shadow", "shadow buffer"), ("diff", "difference"),
               ("softdiff", "soft difference"))


def _choose(rows: Sequence[Mapping], method: str, labels: PointLabels) -> tuple[list, list]:
    """``method``'s columns of one scene, ``(role, row)``: its defaults (the verdict's rule)
    and its best point by IoU, each where its images are at hand; and notes on what is not."""
    label = methods.method_label(method) if method in methods.REGISTRY else method
    scored = [r for r in rows if r["method"] == method and _num(r, IOU.column) is not None]
    if not scored:
        return [], []
    default, _ = _verdict_default(scored, method)
    pictured = [r for r in scored if r.get("_images") is not None]
    best = max(scored, key=lambda r: _num(r, IOU.column))
    columns, notes = [], []
    if default is None:
        notes.append(f"The records hold no {label} point at its defaults.")
    elif default.get("_images") is None:
        notes.append(f"{label}'s defaults ({labels.of(default)}) have no images.")
    else:
        columns.append((f"{label} defaults" + (", its best point" if best is default else ""),
                        default))
    shown = None
    if best is not default:
        shown = best if best.get("_images") is not None else max(
            (r for r in pictured if r is not default), key=lambda r: _num(r, IOU.column),
            default=None)
        if shown is not best:
            notes.append(f"{label}'s best point ({labels.of(best)}, IoU "
                         f"{IOU.fmt(_num(best, IOU.column))}) has no images"
                         + ("; shown: its best point with images." if shown else "."))
        if shown is not None:
            columns.append((f"{label} best" + (" with images" if shown is not best else ""),
                            shown))
    # and its best soft shadow (against the light's own soft reference only: scores against an
    # older one are not compared), where that is another point with images
    soft = [r for r in scored if against_the_light(r) and _num(r, "metric.mae_soft") is not None]
    best_soft = min(soft, key=lambda r: _num(r, "metric.mae_soft"), default=None)
    if best_soft is not None and best_soft is not default and best_soft is not shown:
        if best_soft.get("_images") is None:
            notes.append(f"{label}'s best soft shadow ({labels.of(best_soft)}, soft MAE "
                         f"{_fmt(_num(best_soft, 'metric.mae_soft'))}) has no images.")
        else:
            columns.append((f"{label} best soft shadow", best_soft))
    return columns, notes


def _column(role: str, row: Mapping, labels: PointLabels, reader: _Reader) -> dict:
    folder, method, point_id = row["_images"], row["method"], _slug(str(row["record_id"]))
    label = _label(row)
    cells = [reader.read(folder, f"{kind}_{method}.png", f"{what}: {role}", point_id)
             if (folder / f"{kind}_{method}.png").is_file() else None
             for kind, what in PANEL_KINDS]
    shown = {f"{kind}_{method}.png" for kind, _ in PANEL_KINDS} | {"diff_legend.png"}
    extras = [reader.read(folder, name, caption, point_id)
              for name, caption in _gallery_files(folder, method, label) if name not in shown
              and not name.endswith("_reference.png")]
    return {"title": role, "point": labels.of(row), "iou": IOU.fmt(_num(row, IOU.column)),
            "mae_soft": _fmt(_num(row, "metric.mae_soft")),
            "memory": MEMORY.fmt(_num(row, MEMORY_COST)), "cells": cells,
            "extras": [e for e in extras if e is not None]}


def _truth(row: Mapping, reader: _Reader) -> dict:
    folder, point_id = row["_images"], _slug(str(row["record_id"]))
    panels = [(f"{kind}_reference.png", f"{what}: Embree reference")
              for kind, what in PANEL_KINDS[:2]]
    panels += [None, ("shadow_soft_reference.png",
                      "soft reference: Embree rays over the light's disc")]
    cells = [None if panel is None or not (folder / panel[0]).is_file()
             else reader.read(folder, panel[0], panel[1], point_id) for panel in panels]
    return {"title": "truth (Embree reference)", "point": "", "iou": "", "memory": "",
            "mae_soft": "", "cells": cells, "extras": []}


def _scene_gallery(name: str, rows: Sequence[Mapping], labels: PointLabels,
                   reader: _Reader) -> dict | None:
    chosen, notes = [], []
    for method in _unique([methods.SUBJECT, methods.BASELINE] + [r["method"] for r in rows]):
        columns, said = _choose(rows, method, labels)
        chosen += columns
        notes += said
    if not chosen:
        return {"heading": name, "columns": [], "notes": notes} if notes else None
    columns = [_truth(chosen[0][1], reader)]
    columns += [_column(role, row, labels, reader) for role, row in chosen]
    return {"heading": name, "columns": columns, "notes": notes, "shown": [r for _, r in chosen],
            "rows": [{"what": what, "cells": [c["cells"][i] for c in columns]}
                     for i, (_, what) in enumerate(PANEL_KINDS)]}


def _gallery(ok_rows: Sequence[Mapping], labels: PointLabels | None = None) -> dict:
    """Per scene with images: the truth beside each method's defaults and best point (shaded,
    shadow buffer, difference), one diff legend for the whole gallery."""
    labels = labels or PointLabels(ok_rows)
    reader, missing, legend = _Reader(), 0, None
    rows = [dict(r, _images=None) for r in ok_rows]
    for r in rows:
        if r.get("images_dir"):
            r["_images"] = _images_folder(r)
            missing += r["_images"] is None
    scenes = []
    for name in _unique(_scene_name(r) for r in rows if r["_images"] is not None):
        mine = [r for r in rows if _scene_name(r) == name]
        found = _scene_gallery(name, mine, labels, reader)
        if found:
            scenes.append(found)
        if legend is None and found:     # from a point shown, else any of the scene
            pictured = found.get("shown", []) + [r for r in mine if r["_images"] is not None]
            legend = next((reader.read(r["_images"], "diff_legend.png", "diff legend",
                                       _slug(str(r["record_id"])))
                           for r in pictured if (r["_images"] / "diff_legend.png").is_file()),
                          None)
    notes = reader.notes
    if missing:
        notes.append(f"The image folders of {missing} points are missing.")
    if reader.skipped:
        notes.append(f"The gallery stops at {MAX_GALLERY_BYTES // 2**20} MB of embedded images.")
    images = [im for sc in scenes for c in sc.get("columns", [])
              for im in c["cells"] + c["extras"] if im is not None]
    images += [legend] if legend else []
    return {"scenes": scenes, "legend": legend, "notes": notes, "images": images,
            "present": bool(scenes or notes)}
