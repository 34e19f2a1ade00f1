"""What every stress case shares: its scenes, the suite's two sizes, the methods it measures (asked
of the registry), a frame scored against Embree (:class:`Job`, :func:`score`) and the masks and
scores of one shadow buffer.

A method takes part in a case by what its module exports (see :mod:`cvcts_eval.methods`): every
registered method is scored in the cases that need nothing of it (scale, far-origin, the
elevation's defaults, the moving camera); a case that varies a method's own setting runs for the
methods whose module names that setting (:func:`methods_with`).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..compare import EVALUATION_VOXEL_WORLD, compare_scene
from ..errors import ConfigError
from ..methods import SUBJECT, method_module, method_names, method_section
from ..metrics import EDGE_BAND_VOXELS, away_from_edges, evaluated_mask, mask_rates
from ..resources import scene_dir
from ..scene import load_scene

__all__ = ["BOX", "PLANE", "WALL", "SEAMS", "STANDING", "QUICK", "FULL", "ONE_FRAME", "SCORES",
           "num", "vec", "and_list", "setting", "settings_of", "methods_with", "finest_voxel",
           "is_quick",
           "Job", "Case", "score", "refused", "masks", "mask_scores"]

_SCENES = scene_dir()   # the checkout's scenes/, or the wheel's copy
BOX = _SCENES / "box_plane.toml"
PLANE = _SCENES / "stress" / "plane.toml"
WALL = _SCENES / "stress" / "thin_wall.toml"
SEAMS = _SCENES / "stress" / "seams.toml"
STANDING = _SCENES / "stress" / "standing_box.toml"


def num(x: float) -> str:
    return repr(float(x))


def vec(v: Iterable[float]) -> str:
    return "[" + ",".join(num(c) for c in v) + "]"


def and_list(items: Iterable[str]) -> str:
    """``"a"``, ``"a and b"``, ``"a, b and c"``: the case descriptions' lists."""
    items = list(items)
    return " and ".join(items) if len(items) < 3 else f"{', '.join(items[:-1])} and {items[-1]}"


def setting(method: str, key: str, value: str) -> str:
    """The ``--set`` text ``<method's section>.<key>=<value>``."""
    return f"{method_section(method)}.{key}={value}"


def settings_of(config, method: str):
    """Method ``method``'s settings in a ``SceneConfig`` (its section's dataclass)."""
    return getattr(config, method_section(method))


def methods_with(attribute: str) -> tuple[str, ...]:
    """The registered methods whose module exports ``attribute``, in the registry's order."""
    return tuple(m for m in method_names() if hasattr(method_module(m), attribute))


def finest_voxel(config, method: str = SUBJECT) -> float:
    """The side of a voxel of ``method``'s finest cascade: the unit of the thin wall's thickness
    and of the camera path's moves."""
    s = settings_of(config, method)
    return s.cascade_size / s.cascade_resolution


#: The small size: every frame renders in about a second on llvmpipe (each method's own settings
#: at that size are its module's ``STRESS_SMALL``).
QUICK = ("render.width=96", "render.height=96",
         *(setting(m, k, str(v)) for m in methods_with("STRESS_SMALL")
           for k, v in method_module(m).STRESS_SMALL.items()))
#: The scenes' own size and the methods' defaults.
FULL: tuple[str, ...] = ()


def is_quick(size: Sequence[str]) -> bool:
    """Whether ``size`` is :data:`QUICK`, with or without overrides after it (a case that renders
    more pixels at the small size keeps doing so when a caller adds settings)."""
    return tuple(size[:len(QUICK)]) == QUICK
#: One frame a render, no warm-up: the suite scores, it does not time.
ONE_FRAME = ("timing.frames=1", "timing.warmup=0", "timing.repeats=1")
SCORES = ("iou", "mismatch", "false_lit", "false_shadow", "false_lit_of_shadow",
          "false_shadow_of_shadow", "method_shadowed", "reference_shadowed",
          "mismatch_away_from_edges", "false_lit_of_shadow_away_from_edges",
          "false_shadow_away_from_edges")


def refused(labels: dict, exc: Exception) -> list[dict]:
    """The one row of a frame the testbed refuses: its labels and the reason."""
    return [{**labels, "method": None, "status": "refused", "reason": str(exc)}]


def score(path, overrides: Sequence[str] = (), *, methods: Sequence[str] | None = None,
          extra=None, **labels) -> list[dict]:
    """Render ``path`` with ``overrides`` by each of ``methods`` (every registered one by
    default) that applies, score each against Embree (hard shadows, no voxel truth) and return
    one row a method: ``labels``, the method, the reference's shadowed pixels, :data:`SCORES` and
    ``extra(comparison, method)`` (a dict) when given. A scene the testbed refuses gives one row
    with ``status = "refused"`` and the reason."""
    methods = method_names() if methods is None else tuple(methods)
    try:
        scene = load_scene(path, list(overrides))
        c = compare_scene(scene, soft_rays=0, voxel_truth=False, methods=methods)
    except ConfigError as exc:
        return refused(labels, exc)
    rows = []
    for m in methods:
        metrics = c.metrics.get(m, {})
        if metrics.get("applies") is False:
            continue
        rows.append({**labels, "method": m, "status": "ok", "renderer": c.metrics["renderer"],
                     "reference_pixels": int(c.reference.hard.sum()),
                     **{k: metrics.get(k) for k in SCORES},
                     **(extra(c, m) if extra is not None else {})})
    return rows


@dataclass(frozen=True)
class Job:
    """One frame of a case: ``path`` with ``overrides``, scored by :func:`score` for each of
    ``methods`` (every registered method unless the case names some); ``labels`` go on its
    rows."""

    path: Path
    overrides: tuple[str, ...]
    labels: dict
    methods: tuple[str, ...] = field(default_factory=method_names)

    def run(self) -> list[dict]:
        return score(self.path, self.overrides, methods=self.methods, **self.labels)


@dataclass(frozen=True)
class Case:
    """A stress case: ``run(size, **kw)`` returns its jobs (each with ``run() -> rows``)."""

    name: str
    run: Callable
    description: str


def masks(buffers, threshold: float = 0.5):
    """(shadowed, evaluated) boolean masks of a method's shadow buffer (NaN: no geometry)."""
    shadow = np.asarray(buffers["shadow"], np.float64)
    evaluated = np.isfinite(shadow)
    with np.errstate(invalid="ignore"):
        return shadow > threshold, evaluated


def mask_scores(shadow, reference, gbuffer) -> dict:
    """:data:`SCORES` of one shadow buffer against the reference, as
    :func:`~cvcts_eval.compare.score_run` gives them (the same pixels, threshold and edge band)
    without the image metrics (SSIM, FLIP) and boundary distances it also computes: the thin
    wall scores six frames a wall, and those would be most of its time."""
    s = np.asarray(shadow, np.float64)
    truth = np.asarray(reference.hard) > 0
    evaluated = evaluated_mask(s, position=gbuffer["position"], normal=gbuffer["normal"],
                               to_light=reference.to_light)
    with np.errstate(invalid="ignore"):
        method = s > 0.5
    out = mask_rates(method, truth, evaluated)
    away = mask_rates(method, truth, away_from_edges(
        np.asarray(gbuffer["position"], np.float64), truth, evaluated,
        EDGE_BAND_VOXELS * EVALUATION_VOXEL_WORLD))
    out.update(mismatch_away_from_edges=away["mismatch"],
               false_lit_of_shadow_away_from_edges=away["false_lit_of_shadow"],
               false_shadow_away_from_edges=away["false_shadow"])
    return out
