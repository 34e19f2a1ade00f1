"""The image gallery: for each point whose record names an ``images_dir``, its PNG files in a
fixed order with captions, read only when they are regular files that fit in what the gallery
has left (:data:`MAX_GALLERY_BYTES` embedded in all), and checked to decode as PNG.
"""

from __future__ import annotations

import base64
import io
import os
from collections.abc import Mapping, Sequence
from pathlib import Path

from PIL import Image

from .. import files
from ..errors import CvctsError
from .grouping import PointLabels
from .rows import IOU, _label, _num, _scene_name, _slug, _unique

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


def _gallery(ok_rows: Sequence[Mapping], labels: PointLabels | None = None) -> dict:
    labels = labels or PointLabels(ok_rows)
    points, notes, total, missing, skipped = [], [], 0, 0, 0
    rows = sorted((r for r in ok_rows if r.get("images_dir")),
                  key=lambda r: (str(r.get("scene")), r["method"]))
    for r in rows:
        folder = _images_folder(r)
        if folder is None:
            missing += 1
            continue
        images = []
        for name, caption in _gallery_files(folder, r["method"], _label(r)):
            data = _gallery_bytes(folder / name, MAX_GALLERY_BYTES - total)
            if data is None:
                skipped += 1
                break
            if not _is_png(data):
                notes.append(f"{folder / name} is not a readable PNG and is left out.")
                continue
            if total + len(data) > MAX_GALLERY_BYTES:
                skipped += 1
                break
            total += len(data)
            images.append({"name": name, "caption": caption, "data": data,
                           "legend": name == "diff_legend.png",
                           "uri": "data:image/png;base64," + base64.b64encode(data).decode()})
        if images:
            points.append({"heading": f"{_scene_name(r)} · {_label(r)} · "
                                      f"{labels.of(r)}",
                           "iou": IOU.fmt(_num(r, IOU.column)), "id": _slug(str(r["record_id"])),
                           "images": images})
    if missing:
        notes.append(f"The image folders of {missing} points are missing.")
    if skipped:
        notes.append(f"The gallery stops at {MAX_GALLERY_BYTES // 2**20} MB of embedded images.")
    return {"points": points, "notes": notes}
