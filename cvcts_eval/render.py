"""``cvcts-eval render``: run the thesis's frame protocol and write every output, whole or not at all.

Outputs (row 0 is the top of every image):

- ``position.npy`` float32 (H, W, 3) world-space position, NaN where no geometry;
- ``normal.npy`` float32 (H, W, 3) unit world-space normal, NaN where none;
- ``shadow_cvcts.npy`` float32 (H, W): 0 fully lit, 1 fully shadowed, NaN where no geometry;
- ``cascade_index.npy`` int8 (H, W): the cascade (0-based) of the pixel's first sample, -1 none;
- ``image_cvcts.png``, ``cascade_samples.png`` (RGB = samples in cascades 1-3), ``ray_distance.png``;
- ``timings.json``: renderer, per-frame figures, means, memory, resolved settings.
"""

from __future__ import annotations

import json
import os
import shutil
import statistics
import subprocess
import tempfile
from pathlib import Path

import numpy as np

from .config import as_dict
from .errors import CvctsError

__all__ = ["run_protocol", "render_to_folder", "write_outputs_atomically", "FIGURES"]

FIGURES = ("total_draw_gpu_ms", "voxelization_ms", "deferred_rendering_ms", "cone_tracing_ms",
           "total_draw_cpu_ms")


def _mean(values):
    kept = [v for v in values if v is not None]
    return statistics.fmean(kept) if kept else None


def run_protocol(renderer, timing, *, progress: bool = False) -> dict:
    """The thesis's protocol (section 4): per repeat, ``warmup + frames`` frames, the warm-up
    frames dropped, the mean of the rest; the repeats' means averaged.

    Rejected timer results (None) are left out of the means and counted.
    """
    from tqdm import tqdm

    total = timing.repeats * (timing.warmup + timing.frames)
    bar = tqdm(total=total, desc="frames", unit="frame", disable=not progress, leave=False)
    repeats = []
    try:
        for _ in range(timing.repeats):
            frames = []
            for i in range(timing.warmup + timing.frames):
                record = renderer.frame()
                if i >= timing.warmup:
                    frames.append(record)
                bar.update()
            repeats.append(frames)
    finally:
        bar.close()
    figures = list(repeats[0][0]) if repeats and repeats[0] else list(FIGURES)
    repeat_means = [{k: _mean([f[k] for f in frames]) for k in figures} for frames in repeats]
    means = {k: _mean([m[k] for m in repeat_means]) for k in figures}
    rejected = sum(f[k] is None for frames in repeats for f in frames for k in figures)
    return {"protocol": as_dict(timing), "frames": repeats, "repeat_means": repeat_means,
            "means": means, "rejected_results": rejected}


def _git_revision() -> str | None:
    """The checkout's short revision; ``$CVCTS_GIT_REVISION`` where the tree has no .git (a copy
    sent to a GPU machine)."""
    if os.environ.get("CVCTS_GIT_REVISION"):
        return os.environ["CVCTS_GIT_REVISION"]
    try:
        out = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True,
                             text=True, timeout=5, cwd=Path(__file__).resolve().parent)
        return out.stdout.strip() or None if out.returncode == 0 else None
    except (OSError, subprocess.SubprocessError):
        return None


def _png(path: Path, rgb: np.ndarray) -> None:
    from PIL import Image

    Image.fromarray(np.ascontiguousarray(rgb, dtype=np.uint8), "RGB").save(path)


def samples_image(samples: np.ndarray) -> np.ndarray:
    """RGB = samples in cascades 1-3, scaled by a common 99th percentile (thesis Figure 5.1)."""
    rgb = samples[..., :3]
    scale = np.percentile(rgb[rgb > 0], 99) if np.any(rgb > 0) else 1.0
    return (np.clip(rgb / scale, 0, 1) * 255).round().astype(np.uint8)


def distance_image(distance: np.ndarray, max_distance: float) -> np.ndarray:
    """Ray distance travelled before stopping, viridis (thesis Figure 5.2); black: no geometry."""
    from matplotlib import colormaps

    t = np.clip(np.nan_to_num(distance, nan=0.0) / max_distance, 0, 1)
    rgb = (colormaps["viridis"](t)[..., :3] * 255).round().astype(np.uint8)
    rgb[np.isnan(distance)] = 0
    return rgb


def write_outputs_atomically(out: Path, writers: dict) -> list[str]:
    """Write every file into a temporary folder beside ``out``, then move them all into ``out``.

    ``writers`` maps file names to functions ``f(path)``. If any writer fails, nothing in
    ``out`` changes.
    """
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.tmp-", dir=out.parent))
    try:
        for name, write in writers.items():
            write(tmp / name)
        out.mkdir(exist_ok=True)
        for name in writers:
            os.replace(tmp / name, out / name)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return list(writers)


def check_out_folder(out) -> Path:
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise CvctsError(out, "--out", "exists and is not a folder")
    return out


def run_renderer(renderer_class, scene, *, progress: bool = False, method: str) -> tuple[dict, dict]:
    """Run one method by the scene's ``[timing]`` protocol: ``(buffers, record)``.

    The buffers are read back once, after the last frame; the record holds the renderer, the
    per-frame figures and their means, memory and the resolved settings.
    """
    renderer = renderer_class(scene)
    try:
        timings = run_protocol(renderer, scene.config.timing, progress=progress)
        buffers = renderer.read_outputs()
        cascades = [c.summary() for c in renderer.cascades]
        memory = renderer.memory()
        extra = renderer.record_extras()
    finally:
        renderer.release()
    info = renderer.info
    record = {
        "scene": scene.config.name,
        "method": method,
        "renderer": info["renderer"],
        "gl_version": info["version"],
        "software_renderer": info["software_renderer"],
        "timings_meaningful": not info["software_renderer"],
        "git_revision": _git_revision(),
        "width": scene.config.render.width,
        "height": scene.config.render.height,
        "triangles": scene.triangle_count,
        **timings["means"],
        "timing": timings,
        "memory": memory,
        "cascades": cascades,
        **extra,
        "render_origin": [float(c) for c in renderer.origin],
        "settings": as_dict(scene.config),
    }
    return buffers, record


def _json_default(value):
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, Path):
        return str(value)
    raise TypeError(f"not JSON-serializable: {type(value).__name__}")


def _json(record) -> callable:
    return lambda p: p.write_text(json.dumps(record, indent=2, default=_json_default) + "\n")


def cvcts_writers(scene, buffers: dict, record: dict) -> dict:
    """The files ``render`` writes, as name -> writer."""
    max_distance = scene.config.cvcts.resolved_max_distance()
    return {
        "position.npy": lambda p: np.save(p, buffers["position"]),
        "normal.npy": lambda p: np.save(p, buffers["normal"]),
        "shadow_cvcts.npy": lambda p: np.save(p, buffers["shadow"]),
        "cascade_index.npy": lambda p: np.save(p, buffers["cascade_index"]),
        "image_cvcts.png": lambda p: _png(p, buffers["image"]),
        "cascade_samples.png": lambda p: _png(p, samples_image(buffers["samples"])),
        "ray_distance.png": lambda p: _png(p, distance_image(buffers["ray_distance"], max_distance)),
        "timings.json": _json(record),
    }


def render_to_folder(scene, out, *, progress: bool = False) -> dict:
    """Render ``scene`` by its ``[timing]`` protocol and write all outputs into ``out``."""
    from .gl.pipeline import CvctsRenderer

    out = check_out_folder(out)
    buffers, record = run_renderer(CvctsRenderer, scene, progress=progress, method="cvcts")
    record["outputs"] = write_outputs_atomically(out, cvcts_writers(scene, buffers, record))
    return record
