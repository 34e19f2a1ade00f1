"""Error metrics of a shadow buffer against the Embree ray-traced reference. No GL.

Every metric compares two ``(H, W)`` buffers of one view (row 0 = top of the image):

* ``shadow_method``: float32, 0 lit .. 1 shadowed, NaN where there is no geometry (CVCTS: soft
  cone-traced values; CSM: PCF-filtered values);
* ``shadow_reference``: uint8, 1 occluded, 0 lit or no geometry (Embree hard shadows).

Only *evaluated* pixels count: geometry present (finite position and normal, finite method value)
and facing the light (``dot(normal, to_light) > 0``). Back-facing pixels are in shadow by shading
alone whatever the shadow buffer says, so they would reward every method equally.

The method's binary mask is ``shadow_method > threshold``; the reference mask is
``shadow_reference > 0``. Every value returned is JSON-ready (Python ``int``/``float``/``None``,
lists and dicts of those): a rate over an empty set is ``None``, never NaN.

Definitions
-----------
mismatch
    Fraction of evaluated pixels whose masks differ (``false_shadow + false_lit``).
false_shadow
    Method shadowed where the reference is lit, as a fraction of evaluated pixels.
false_lit
    Method lit where the reference is shadowed (light leaking), as a fraction of evaluated pixels.
iou
    ``|M & R| / |M | R|`` of the two shadow regions over evaluated pixels; 1.0 when both are empty.
false_lit_of_shadow, false_shadow_of_shadow
    The same two errors as fractions of the reference's shadow area (``|R|``): how much of the
    true shadow leaks, and how much the shadow grows. ``None`` when the reference has no shadow.
reference boundary (edge band)
    Two-sided: evaluated reference pixels 4-adjacent to an evaluated pixel of the other state
    (both the shadowed and the lit side of every edge).
mismatch_away_from_edges
    Mismatch over the evaluated pixels whose world position is at least
    ``2 * finest_voxel_size`` from every reference boundary pixel's world position (nearest
    neighbour by :class:`scipy.spatial.cKDTree`): the error that is not explained by a voxel-sized
    displacement of an edge. With no reference boundary, every evaluated pixel is away from edges.
false_lit_of_shadow_away_from_edges, false_shadow_away_from_edges
    Over the same pixels: the lit fraction of the reference's shadow (light leaking through an
    occluder, not an edge displaced; ``None`` when no shadow is that far from its edges), and the
    shadowed fraction of the pixels (acne, not a grown edge).
boundary_mean_px, boundary_p95_px
    For each contour pixel of the method's mask, the image-space distance in pixels
    (:func:`scipy.ndimage.distance_transform_edt`) to the nearest contour pixel of the reference
    mask. A *contour* pixel is a shadowed evaluated pixel 4-adjacent to a lit evaluated pixel (the
    shadow side only, so that an edge displaced by one pixel reads as exactly 1 px; a two-sided
    band would read 0.5). ``None`` when either contour is empty.
boundary_signed_mean_px, boundary_signed_mean_voxels, boundary_signed_median_voxels, boundary_p95_voxels, boundary_outward_fraction
    The same contour distances with a sign: ``+`` where the method's contour pixel lies outside
    the reference's shadow (lit there: the method's shadow reaches past the truth's), ``-`` where
    it lies inside. A grown shadow reads ``+``, a shrunk one ``-``, a shifted one about 0 (one
    side out, the other in). The ``_voxels`` figures measure in world space instead, from each
    method contour pixel's world position to the nearest reference contour pixel's, in
    ``finest_voxel_size`` units (the median as well: a few far contours, such as small holes in
    the shadow, pull the mean); ``boundary_outward_fraction`` is the fraction of method contour
    pixels outside the truth's shadow.
boundary_shift_world, boundary_shift_voxels
    The mean of those world-space vectors (from the method's contour to the nearest reference
    contour point), and its length in ``finest_voxel_size`` units. A shifted shadow has every
    vector pointing one way (a long mean); a grown or shrunk one has them cancel around the shape.
    Together with the signed mean they tell a displacement from a growth, which IoU cannot.
"""

from __future__ import annotations

import math

import numpy as np
from skimage.metrics import structural_similarity
from scipy import ndimage
from scipy.spatial import cKDTree

__all__ = [
    "DEFAULT_DISTANCE_BANDS_WORLD",
    "EDGE_BAND_VOXELS",
    "light_directions",
    "evaluated_mask",
    "shadow_boundary",
    "away_from_edges",
    "mask_rates",
    "signed_boundary_displacement",
    "ssim_rgb",
    "flip_mean",
    "shadow_metrics",
]

#: Default edges of the camera-distance bands, in world units: ``[0, 8), [8, 16), ... [64, inf)``.
#: They follow the default cascades (sides 32, 64, 128: half-sides 16, 32, 64).
DEFAULT_DISTANCE_BANDS_WORLD = (0.0, 8.0, 16.0, 32.0, 64.0, math.inf)

#: Width of the band around reference shadow edges left out of ``mismatch_away_from_edges``, in
#: voxels of the finest cascade.
EDGE_BAND_VOXELS = 2.0


# --------------------------------------------------------------------------------------------
# helpers


def _json_float(x) -> float | None:
    x = float(x)
    return x if math.isfinite(x) else None


def _image_shape(shadow_method) -> tuple[int, int]:
    a = np.asarray(shadow_method)
    if a.ndim != 2 or a.size == 0:
        raise ValueError(f"shadow_method must be a non-empty (H, W) array, got shape {a.shape}")
    return a.shape


def _vector_field(name: str, value, shape: tuple[int, int], *, allow_single: bool) -> np.ndarray:
    a = np.asarray(value, dtype=np.float64)
    if allow_single and a.shape == (3,):
        return np.broadcast_to(a, shape + (3,))
    if a.shape != shape + (3,):
        expected = f"(3,) or {shape + (3,)}" if allow_single else f"{shape + (3,)}"
        raise ValueError(f"{name} must have shape {expected}, got {a.shape}")
    return a


def _same_shape(name: str, value, shape: tuple[int, int]) -> np.ndarray:
    a = np.asarray(value)
    if a.shape != shape:
        raise ValueError(f"{name} must have shape {shape} (that of shadow_method), got {a.shape}")
    return a


def light_directions(position, light_type: str, direction_or_position) -> np.ndarray:
    """Unit directions from each pixel's surface point toward the light.

    Parameters
    ----------
    position : (H, W, 3) float array
        World positions, NaN where there is no geometry.
    light_type : {"directional", "point"}
    direction_or_position : (3,) float
        ``"directional"``: the direction from the scene toward the light (normalized here);
        ``"point"``: the light's world position.

    Returns
    -------
    (H, W, 3) float64
        Unit vectors; NaN where ``position`` is NaN or coincides with a point light.
    """
    p = np.asarray(position, dtype=np.float64)
    if p.ndim != 3 or p.shape[-1] != 3:
        raise ValueError(f"position must have shape (H, W, 3), got {p.shape}")
    v = np.asarray(direction_or_position, dtype=np.float64).reshape(-1)
    if v.shape != (3,) or not np.all(np.isfinite(v)):
        raise ValueError(f"direction_or_position must be a finite 3-vector, got {v.tolist()}")
    if light_type == "directional":
        length = float(np.linalg.norm(v))
        if length == 0.0:
            raise ValueError("a directional light's direction has zero length")
        out = np.broadcast_to(v / length, p.shape).copy()
        out[~np.all(np.isfinite(p), axis=-1)] = np.nan
        return out
    if light_type == "point":
        d = v - p
        length = np.linalg.norm(d, axis=-1, keepdims=True)
        with np.errstate(invalid="ignore", divide="ignore"):
            out = np.where(length > 0, d / np.where(length > 0, length, 1.0), np.nan)
        return out
    raise ValueError(f"light_type must be 'directional' or 'point', got {light_type!r}")


def evaluated_mask(shadow_method, *, position, normal, to_light) -> np.ndarray:
    """The pixels the metrics count: geometry present and facing the light.

    Parameters
    ----------
    shadow_method : (H, W) float array
        NaN where there is no geometry.
    position, normal : (H, W, 3) float arrays
        World positions and normals, NaN where there is no geometry.
    to_light : (3,) or (H, W, 3) float array
        Direction toward the light (one for a directional light, per pixel for a point light; see
        :func:`light_directions`). Only the sign of ``dot(normal, to_light)`` matters.

    Returns
    -------
    (H, W) bool
        ``True`` where position, normal and method value are finite and ``dot(normal, to_light) > 0``.
    """
    shape = _image_shape(shadow_method)
    s = np.asarray(shadow_method, dtype=np.float64)
    p = _vector_field("position", position, shape, allow_single=False)
    n = _vector_field("normal", normal, shape, allow_single=False)
    ell = _vector_field("to_light", to_light, shape, allow_single=True)
    geometry = np.all(np.isfinite(p), axis=-1) & np.all(np.isfinite(n), axis=-1) & np.isfinite(s)
    with np.errstate(invalid="ignore"):
        n_dot_l = np.einsum("hwc,hwc->hw", np.nan_to_num(n), np.nan_to_num(ell))
    return geometry & np.all(np.isfinite(ell), axis=-1) & (n_dot_l > 0.0)


def shadow_boundary(mask, evaluated, *, two_sided: bool = True) -> np.ndarray:
    """Pixels on a shadow edge: evaluated pixels 4-adjacent to an evaluated pixel of the other state.

    Parameters
    ----------
    mask : (H, W) bool
        ``True`` where shadowed.
    evaluated : (H, W) bool
        Pixels that take part; an edge against a pixel that is not evaluated is no edge.
    two_sided : bool, keyword-only
        ``True``: both the shadowed and the lit pixel of every differing pair; ``False``: only the
        shadowed one (the shadow's inner contour).

    Returns
    -------
    (H, W) bool
    """
    m = np.asarray(mask, dtype=bool)
    e = np.asarray(evaluated, dtype=bool)
    if m.shape != e.shape or m.ndim != 2:
        raise ValueError(f"mask and evaluated must be equal (H, W) shapes, got {m.shape}, {e.shape}")
    out = np.zeros_like(m)
    for axis in (0, 1):
        lo = (slice(None, -1), slice(None)) if axis == 0 else (slice(None), slice(None, -1))
        hi = (slice(1, None), slice(None)) if axis == 0 else (slice(None), slice(1, None))
        pair = e[lo] & e[hi] & (m[lo] != m[hi])
        if two_sided:
            out[lo] |= pair
            out[hi] |= pair
        else:
            out[lo] |= pair & m[lo]
            out[hi] |= pair & m[hi]
    return out


def signed_boundary_displacement(method_contour, reference_contour, reference_mask, position,
                                 voxel_size: float) -> dict:
    """Signed distances from the method's shadow contour to the reference's (module docstring).

    Parameters
    ----------
    method_contour, reference_contour : (H, W) bool
        One-sided shadow contours (:func:`shadow_boundary` with ``two_sided=False``).
    reference_mask : (H, W) bool
        The reference's shadow; a method contour pixel outside it counts ``+``.
    position : (H, W, 3) float
        World positions (finite on every contour pixel).
    voxel_size : float
        The world length of one voxel, the unit of the ``_voxels`` figures.

    Returns
    -------
    dict
        ``boundary_signed_mean_px``, ``boundary_signed_mean_voxels``,
        ``boundary_signed_median_voxels`` (robust to a few far contours, such as small holes),
        ``boundary_p95_voxels``, ``boundary_outward_fraction``, ``boundary_shift_voxels`` (floats) and
        ``boundary_shift_world`` (a list of 3 floats); all ``None`` when either contour is empty.
    """
    keys = ("boundary_signed_mean_px", "boundary_signed_mean_voxels",
            "boundary_signed_median_voxels", "boundary_p95_voxels",
            "boundary_outward_fraction", "boundary_shift_voxels", "boundary_shift_world")
    mc = np.asarray(method_contour, dtype=bool)
    rc = np.asarray(reference_contour, dtype=bool)
    if not (mc.any() and rc.any()):
        return dict.fromkeys(keys)
    outward = ~np.asarray(reference_mask, dtype=bool)[mc]
    sign = np.where(outward, 1.0, -1.0)
    d_px = ndimage.distance_transform_edt(~rc)[mc]
    p = np.asarray(position, dtype=np.float64)
    targets = p[rc]
    dist, nearest = cKDTree(targets).query(p[mc], k=1)
    shift = np.mean(targets[nearest] - p[mc], axis=0)
    return {
        "boundary_signed_mean_px": float(np.mean(sign * d_px)),
        "boundary_signed_mean_voxels": float(np.mean(sign * dist)) / voxel_size,
        "boundary_signed_median_voxels": float(np.median(sign * dist)) / voxel_size,
        "boundary_p95_voxels": float(np.percentile(dist, 95)) / voxel_size,
        "boundary_outward_fraction": float(np.mean(outward)),
        "boundary_shift_voxels": float(np.linalg.norm(shift)) / voxel_size,
        "boundary_shift_world": [float(c) for c in shift],
    }


def away_from_edges(position, reference_mask, evaluated, band: float) -> np.ndarray:
    """The evaluated pixels whose world position lies at least ``band`` from every pixel of
    the reference's two-sided boundary (:func:`shadow_boundary`); all evaluated pixels when it
    has none."""
    p = np.asarray(position, dtype=np.float64)
    evaluated = np.asarray(evaluated, dtype=bool)
    edge = shadow_boundary(reference_mask, evaluated, two_sided=True)
    away = evaluated.copy()
    if edge.any():
        # a little over the band, then the exact test: points at exactly the band count as away
        dist, _ = cKDTree(p[edge]).query(p[evaluated], k=1,
                                         distance_upper_bound=band * (1 + 1e-9))
        away[evaluated] = dist >= band
    return away


def mask_rates(method_mask, reference_mask, selection) -> dict:
    """The basic rates of two boolean shadow masks over the selected pixels.

    Returns
    -------
    dict
        ``evaluated_pixels`` (int), and ``mismatch``, ``false_shadow``, ``false_lit`` (fractions of
        the selected pixels), ``iou`` (1.0 when both shadow regions are empty),
        ``reference_shadowed`` and ``method_shadowed`` (fractions), ``false_lit_of_shadow`` and
        ``false_shadow_of_shadow`` (fractions of the reference's shadowed pixels, ``None`` when
        there are none); all ``None`` when nothing is selected.
    """
    sel = np.asarray(selection, dtype=bool)
    m = np.asarray(method_mask, dtype=bool)[sel]
    r = np.asarray(reference_mask, dtype=bool)[sel]
    n = int(m.size)
    if n == 0:
        return {"evaluated_pixels": 0, "mismatch": None, "false_shadow": None, "false_lit": None,
                "iou": None, "reference_shadowed": None, "method_shadowed": None,
                "false_lit_of_shadow": None, "false_shadow_of_shadow": None}
    false_shadow = int(np.count_nonzero(m & ~r))
    false_lit = int(np.count_nonzero(~m & r))
    inter = int(np.count_nonzero(m & r))
    union = int(np.count_nonzero(m | r))
    shadow = int(np.count_nonzero(r))
    return {
        "evaluated_pixels": n,
        "mismatch": (false_shadow + false_lit) / n,
        "false_shadow": false_shadow / n,
        "false_lit": false_lit / n,
        "iou": inter / union if union else 1.0,
        "reference_shadowed": shadow / n,
        "method_shadowed": int(np.count_nonzero(m)) / n,
        "false_lit_of_shadow": false_lit / shadow if shadow else None,
        "false_shadow_of_shadow": false_shadow / shadow if shadow else None,
    }


def _as_uint8_rgb(name: str, image) -> np.ndarray:
    a = np.asarray(image)
    if a.ndim != 3 or a.shape[-1] not in (3, 4):
        raise ValueError(f"{name} must be an (H, W, 3) RGB image, got shape {a.shape}")
    a = a[..., :3]
    if a.dtype == np.uint8:
        return np.ascontiguousarray(a)
    if np.issubdtype(a.dtype, np.floating):
        if not np.all(np.isfinite(a)):
            raise ValueError(f"{name} holds non-finite values")
        return np.ascontiguousarray(np.round(np.clip(a, 0.0, 1.0) * 255.0).astype(np.uint8))
    raise ValueError(f"{name} must be uint8 (0..255) or float (0..1), got {a.dtype}")


def ssim_rgb(image_method, image_reference) -> float:
    """Mean SSIM of two RGB images, as uint8 (``data_range=255``, ``channel_axis=-1``).

    Parameters
    ----------
    image_method, image_reference : (H, W, 3) uint8, or float in [0, 1] (rounded to uint8)

    Notes
    -----
    scikit-image's default 7x7 window; images smaller than that use the largest odd window that
    fits (at least 3x3).
    """
    a = _as_uint8_rgb("image_method", image_method)
    b = _as_uint8_rgb("image_reference", image_reference)
    if a.shape != b.shape:
        raise ValueError(f"image_method {a.shape} and image_reference {b.shape} differ in shape")
    side = min(a.shape[:2])
    if side < 3:
        raise ValueError(f"SSIM needs images of at least 3x3 pixels, got {a.shape[:2]}")
    win_size = None if side >= 7 else (side if side % 2 else side - 1)
    return float(structural_similarity(a, b, channel_axis=-1, data_range=255, win_size=win_size))


def flip_mean(image_method, image_reference) -> tuple[float | None, str | None, float | None]:
    """Mean LDR FLIP error of ``image_method`` against ``image_reference`` (0 = identical).

    Uses the ``flip-evaluator`` package (``flip_evaluator.evaluate(reference, test, "LDR")``,
    sRGB inputs in [0, 1], its default 67 pixels per degree), imported on first use.

    Returns
    -------
    (flip, note, ppd)
        ``flip`` the mean error, or ``None`` with ``note`` saying why FLIP is unavailable;
        ``ppd`` the pixels per degree FLIP assumed (``None`` when unavailable).
    """
    a = _as_uint8_rgb("image_method", image_method)
    b = _as_uint8_rgb("image_reference", image_reference)
    if a.shape != b.shape:
        raise ValueError(f"image_method {a.shape} and image_reference {b.shape} differ in shape")
    try:
        import flip_evaluator   # optional at run time: a missing one is a reason, not a crash
    except Exception as exc:  # ImportError, or a broken binary wheel
        return None, f"flip_evaluator is not available ({type(exc).__name__}: {exc}); " \
                     "install it with `pip install flip-evaluator`", None
    test = np.ascontiguousarray(a, dtype=np.float32) / np.float32(255.0)
    reference = np.ascontiguousarray(b, dtype=np.float32) / np.float32(255.0)
    try:
        _, mean, parameters = flip_evaluator.evaluate(reference, test, "LDR", applyMagma=False)
    except Exception as exc:
        return None, f"flip_evaluator.evaluate failed ({type(exc).__name__}: {exc})", None
    ppd = parameters.get("ppd") if isinstance(parameters, dict) else None
    return _json_float(mean), None, (None if ppd is None else _json_float(ppd))


def _check_bands(distance_bands) -> tuple[float, ...]:
    edges = tuple(float(x) for x in distance_bands)
    if len(edges) < 2 or edges[0] < 0 or any(math.isnan(x) for x in edges) \
            or any(b <= a for a, b in zip(edges, edges[1:])):
        raise ValueError("distance_bands must be >= 2 strictly increasing non-negative edges, "
                         f"got {list(distance_bands)}")
    return edges


# --------------------------------------------------------------------------------------------
# the metrics


def _contour_figures(method_mask, reference_mask, evaluated, p, finest_voxel_size) -> dict:
    """The contour distances (image space, pixels) and the signed displacement of
    :func:`shadow_metrics`."""
    out = {}
    method_contour = shadow_boundary(method_mask, evaluated, two_sided=False)
    reference_contour = shadow_boundary(reference_mask, evaluated, two_sided=False)
    out["boundary_pixels_method"] = int(np.count_nonzero(method_contour))
    out["boundary_pixels_reference"] = int(np.count_nonzero(reference_contour))
    if method_contour.any() and reference_contour.any():
        d = ndimage.distance_transform_edt(~reference_contour)[method_contour]
        out["boundary_mean_px"] = float(np.mean(d))
        out["boundary_p95_px"] = float(np.percentile(d, 95))
        out["boundary_max_px"] = float(np.max(d))
    else:
        out["boundary_mean_px"] = out["boundary_p95_px"] = out["boundary_max_px"] = None
    out.update(signed_boundary_displacement(method_contour, reference_contour, reference_mask,
                                            p, finest_voxel_size))
    return out


def _per_cascade(cascade_index, cascades, shape, evaluated, method_mask, reference_mask) -> list:
    """``per_cascade`` of :func:`shadow_metrics` ([] without ``cascade_index``)."""
    per_cascade = []
    if cascade_index is not None:
        ci = _same_shape("cascade_index", cascade_index, shape)
        if not np.issubdtype(ci.dtype, np.integer):
            raise ValueError(f"cascade_index must be an integer array, got {ci.dtype}")
        by_index = {int(c["index"]): c for c in (cascades or ())}
        for index in np.unique(ci[evaluated]).tolist():
            entry = {"cascade": int(index)}
            if int(index) in by_index:
                entry["size"] = _json_float(by_index[int(index)]["size"])
                entry["voxel_size"] = _json_float(by_index[int(index)]["voxel_size"])
            entry.update(mask_rates(method_mask, reference_mask, evaluated & (ci == index)))
            per_cascade.append(entry)
    return per_cascade


def _per_band(p, camera, edges, evaluated, method_mask, reference_mask) -> list:
    """``per_distance_band`` of :func:`shadow_metrics`: every band of camera distance."""
    with np.errstate(invalid="ignore"):
        distance = np.linalg.norm(p - camera, axis=-1)
    per_band = []
    for lo, hi in zip(edges, edges[1:]):
        with np.errstate(invalid="ignore"):
            sel = evaluated & (distance >= lo) & (distance < hi)
        entry = {"distance_min_world": lo, "distance_max_world": _json_float(hi)}
        entry.update(mask_rates(method_mask, reference_mask, sel))
        per_band.append(entry)
    return per_band


def shadow_metrics(shadow_method, shadow_reference, *, position, normal, to_light,
                   cascade_index=None, finest_voxel_size, camera_position,
                   distance_bands=DEFAULT_DISTANCE_BANDS_WORLD, soft_reference=None,
                   image_method=None, image_reference=None, threshold=0.5,
                   cascades=None, receivers=None) -> dict:
    """Compare one shadow buffer with the ray-traced reference.

    Parameters
    ----------
    shadow_method : (H, W) float array
        0 lit .. 1 shadowed, NaN where there is no geometry.
    shadow_reference : (H, W) uint8 or bool array
        Nonzero where occluded (Embree hard shadows); 0 lit or no geometry.
    position : (H, W, 3) float array, keyword-only
        World positions, NaN where there is no geometry.
    normal : (H, W, 3) float array, keyword-only
        Normals (unit or not: only the sign of N.L is used), NaN where there is no geometry.
    to_light : (3,) or (H, W, 3) float array, keyword-only
        Direction toward the light (see :func:`light_directions` for point lights).
    cascade_index : (H, W) int array, optional, keyword-only
        The cascade serving each pixel, -1 none. Gives ``per_cascade``.
    finest_voxel_size : float, keyword-only
        Voxel side of the finest cascade, world units; the edge band is
        ``EDGE_BAND_VOXELS * finest_voxel_size`` wide.
    camera_position : (3,) float, keyword-only
        World position of the camera, for ``per_distance_band``.
    distance_bands : sequence of float, keyword-only
        Increasing band edges of camera distance, world units (``inf`` allowed as the last);
        band ``i`` is ``[edges[i], edges[i+1])``. Default :data:`DEFAULT_DISTANCE_BANDS_WORLD`.
    soft_reference : (H, W) float array, optional, keyword-only
        Fraction of the light occluded, NaN where there is no geometry. Gives ``mae_soft`` and
        ``mae_soft_penumbra``.
    image_method, image_reference : (H, W, 3) uint8 RGB (or float in [0, 1]), optional, keyword-only
        The shaded images; both or neither. Give ``ssim`` and ``flip``.
    threshold : float, keyword-only
        The method's mask is ``shadow_method > threshold``.
    cascades : sequence of dict, optional, keyword-only
        Cascade summaries (``index``, ``size``, ``voxel_size``, ...); their ``size`` and
        ``voxel_size`` are copied into the matching ``per_cascade`` entries.
    receivers : mapping of str to (H, W) bool, optional, keyword-only
        Pixels of each receiver kind (``compare.receivers``: ``ground``, ``occluder``). Gives
        ``per_receiver`` and, for each kind, ``receiver_<kind>_iou``,
        ``receiver_<kind>_false_lit_of_shadow`` and ``receiver_<kind>_false_shadow_of_shadow``.

    Returns
    -------
    dict
        JSON-ready. Keys: ``threshold``, ``pixels``, ``evaluated_pixels``, ``mismatch``,
        ``false_shadow``, ``false_lit``, ``iou``, ``reference_shadowed``, ``method_shadowed``,
        ``edge_band_world``, ``evaluated_away_from_edges``, ``mismatch_away_from_edges``,
        ``false_lit_of_shadow_away_from_edges``, ``false_shadow_away_from_edges``,
        ``boundary_pixels_method``, ``boundary_pixels_reference``, ``boundary_mean_px``,
        ``boundary_p95_px``, ``boundary_max_px``, the signed figures of
        :func:`signed_boundary_displacement`, ``mae_hard`` (mean ``|method - reference|`` of
        the unthresholded values), ``mae_soft``, ``soft_pixels``, ``mae_soft_penumbra`` and
        ``penumbra_pixels`` (the same over the pixels whose soft reference is neither 0 nor 1:
        the penumbra band), ``per_cascade`` (list of
        ``{"cascade": i, <basic rates>}`` for each index present among evaluated pixels, -1
        included), ``per_distance_band`` (list of ``{"distance_min_world", "distance_max_world"
        (None for inf), <basic rates>}`` for every band), ``per_receiver`` (list of
        ``{"receiver": kind, <basic rates>}``, empty without ``receivers``) and its
        ``receiver_*`` scalars, ``ssim``, ``flip``, ``flip_note``, ``flip_ppd``. Rates are fractions of the evaluated pixels (of the subset, for the
        per-cascade and per-band entries); see the module docstring for the definitions.
    """
    # Over 80 lines with its docstring (half of it): the body is one dict built in its documented
    # key order, its parts in the helpers above.
    shape = _image_shape(shadow_method)
    s = np.asarray(shadow_method, dtype=np.float64)
    ref = _same_shape("shadow_reference", shadow_reference, shape)
    if not (ref.dtype == bool or np.issubdtype(ref.dtype, np.integer)):
        raise ValueError(f"shadow_reference must be uint8 or bool, got {ref.dtype}")
    reference_mask = ref > 0
    finest_voxel_size = float(finest_voxel_size)
    if not (finest_voxel_size > 0 and math.isfinite(finest_voxel_size)):
        raise ValueError(f"finest_voxel_size must be a positive number, got {finest_voxel_size}")
    threshold = float(threshold)
    camera = np.asarray(camera_position, dtype=np.float64).reshape(-1)
    if camera.shape != (3,) or not np.all(np.isfinite(camera)):
        raise ValueError(f"camera_position must be a finite 3-vector, got {camera.tolist()}")
    edges = _check_bands(distance_bands)
    if (image_method is None) != (image_reference is None):
        raise ValueError("give both image_method and image_reference, or neither")

    evaluated = evaluated_mask(s, position=position, normal=normal, to_light=to_light)
    p = np.asarray(position, dtype=np.float64)
    with np.errstate(invalid="ignore"):
        method_mask = s > threshold  # NaN compares False; NaN pixels are not evaluated anyway

    out: dict = {"threshold": threshold, "pixels": int(s.size)}
    out.update(mask_rates(method_mask, reference_mask, evaluated))

    # --- away from the reference's edges (world space)
    edge_band = EDGE_BAND_VOXELS * finest_voxel_size
    away = away_from_edges(p, reference_mask, evaluated, edge_band)
    away_rates = mask_rates(method_mask, reference_mask, away)
    out["edge_band_world"] = edge_band
    out["evaluated_away_from_edges"] = away_rates["evaluated_pixels"]
    out["mismatch_away_from_edges"] = away_rates["mismatch"]
    out["false_lit_of_shadow_away_from_edges"] = away_rates["false_lit_of_shadow"]
    out["false_shadow_away_from_edges"] = away_rates["false_shadow"]

    out.update(_contour_figures(method_mask, reference_mask, evaluated, p, finest_voxel_size))

    # --- unthresholded errors
    n_eval = int(np.count_nonzero(evaluated))
    out["mae_hard"] = (float(np.mean(np.abs(s[evaluated] - reference_mask[evaluated])))
                       if n_eval else None)
    if soft_reference is None:
        out["mae_soft"], out["soft_pixels"] = None, None
        out["mae_soft_penumbra"], out["penumbra_pixels"] = None, None
    else:
        soft = _same_shape("soft_reference", soft_reference, shape).astype(np.float64)
        sel = evaluated & np.isfinite(soft)
        out["soft_pixels"] = int(np.count_nonzero(sel))
        out["mae_soft"] = float(np.mean(np.abs(s[sel] - soft[sel]))) if sel.any() else None
        # the penumbra: where the reference sees part of the light (neither 0 nor 1)
        with np.errstate(invalid="ignore"):
            band = sel & (soft > 0.0) & (soft < 1.0)
        out["penumbra_pixels"] = int(np.count_nonzero(band))
        out["mae_soft_penumbra"] = (float(np.mean(np.abs(s[band] - soft[band])))
                                    if band.any() else None)

    out["per_cascade"] = _per_cascade(cascade_index, cascades, shape, evaluated, method_mask,
                                      reference_mask)

    out["per_distance_band"] = _per_band(p, camera, edges, evaluated, method_mask, reference_mask)

    # --- per receiver kind
    per_receiver = []
    for kind, pixels in (receivers or {}).items():
        sel = evaluated & _same_shape(f"receivers[{kind}]", pixels, shape).astype(bool)
        entry = {"receiver": kind, **mask_rates(method_mask, reference_mask, sel)}
        per_receiver.append(entry)
        for key in ("iou", "false_lit_of_shadow", "false_shadow_of_shadow"):
            out[f"receiver_{kind}_{key}"] = entry[key]
    out["per_receiver"] = per_receiver

    # --- shaded images
    if image_method is None:
        out["ssim"] = out["flip"] = out["flip_ppd"] = None
        out["flip_note"] = "no shaded images given"
    else:
        out["ssim"] = ssim_rgb(image_method, image_reference)
        out["flip"], out["flip_note"], out["flip_ppd"] = flip_mean(image_method, image_reference)
    return out
