"""A stand-in for :mod:`cvcts_eval.points` in the sweep's tests (no GL, no Embree, no meshes).

``prepare_point`` validates like the real one (the scene file through ``load_scene_config`` with
the overrides: unknown keys, types, ranges, the memory budget) but loads no mesh; its record id is
a hash of the resolved settings. ``run_point`` sleeps ``SLEEP`` seconds and returns a small row
holding the pid of the process that ran it; points whose overrides contain one of ``FAIL`` raise,
and those containing one of ``FAIL_ONCE`` raise the first time only (a marker file per record id
in ``FAIL_ONCE_DIR``). A switch left at its default is read from the environment
(``FAKE_SLEEP``, ``FAKE_FAIL``, ``FAKE_FAIL_ONCE``, ``FAKE_FAIL_ONCE_DIR``: comma-separated), which
is how a subprocess driver and Dask's worker processes (which import this module afresh) get them.
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

from cvcts_eval.config import as_dict, load_scene_config
from cvcts_eval.points import PointSpec  # the real one: only prepare/run are faked
from cvcts_eval.records import point_key

SLEEP = 0.0
FAIL: tuple[str, ...] = ()
FAIL_ONCE: tuple[str, ...] = ()
FAIL_ONCE_DIR: str | None = None
#: record ids of the points run in this process, in order
RUN: list[str] = []


def _switch(name: str):
    value = globals()[name]
    if value:
        return value
    text = os.environ.get(f"FAKE_{name}", "")
    if name == "SLEEP":
        return float(text or 0)
    if name == "FAIL_ONCE_DIR":
        return text or None
    return tuple(s for s in text.split(",") if s)


def prepare_point(scene_path, method, overrides=(), *, soft_rays=16) -> PointSpec:
    config = load_scene_config(scene_path, list(overrides))
    settings = {s: as_dict(getattr(config, s)) for s in ("camera", "light", "render", "timing",
                                                         method)}
    settings["objects"] = as_dict(config.objects)
    return PointSpec(str(scene_path), method, tuple(overrides),
                     point_key("fake-scene", method, settings), config.name)


def run_point(spec: PointSpec, *, soft_rays=16, images_dir=None, extras=None,
              command="sweep", voxel_truth=True, share_gbuffer=True) -> dict:
    if _switch("SLEEP"):
        time.sleep(_switch("SLEEP"))
    text = " ".join(spec.overrides)
    if any(s in text for s in _switch("FAIL")):
        raise RuntimeError(f"fake failure of {spec.record_id}")
    if _switch("FAIL_ONCE_DIR") and any(s in text for s in _switch("FAIL_ONCE")):
        marker = Path(_switch("FAIL_ONCE_DIR")) / spec.record_id
        if not marker.exists():
            marker.write_text("failed once\n")
            raise RuntimeError(f"fake first-time failure of {spec.record_id}")
    row = {"record_id": spec.record_id, "status": "ok", "error": "", "command": command,
           "scene": spec.scene_name, "scene_file": spec.scene_path, "method": spec.method,
           "overrides": json.dumps(list(spec.overrides)), "soft_rays": soft_rays,
           "pid": os.getpid(), **dict(extras or {})}
    if images_dir is not None:
        Path(images_dir).mkdir(parents=True, exist_ok=True)
        (Path(images_dir) / f"image_{spec.method}.png").write_bytes(b"not a png")
        row["images_dir"] = str(images_dir)
    RUN.append(spec.record_id)
    return row


def failed_row(scene_path, method, overrides, error, *, record_id=None, extras=None,
               command="sweep") -> dict:
    return {"record_id": record_id or "", "status": "failed", "error": " ".join(error.split()),
            "command": command, "scene_file": str(scene_path), "method": method,
            "overrides": json.dumps(list(overrides)), "pid": os.getpid(), **dict(extras or {})}
