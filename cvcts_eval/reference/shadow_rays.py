"""Hard and soft shadow rays from G-buffer points: the mesh truth every method is scored against.

Each pixel with geometry sends its rays toward the scene's light from its G-buffer position,
moved off its surface along the normal (:func:`shadow_ray_offset`): one ray for the hard
shadows, a stratified cone of them for the soft shadows. The ``*_cached`` twins go through the
reference cache (:mod:`cvcts_eval.reference.cache`), each with the checks a stored result must
pass before it is used.

The shadow-ray offset
---------------------
A G-buffer position ``p`` (float64 *world* coordinates, as ``position.npy`` holds them) lies
off its surface by rounding. The shadow ray starts at ``p + offset * n`` with::

    offset = a * max(|p|_inf, E) * eps + b * E          E = the scene's extent

* ``eps`` is the machine epsilon of the positions given: 2^-23 for float32 world positions
  (``position.npy`` before issue 24), 2^-52 for the float64 world positions the G-buffer read-back forms in
  memory (local float32 + the origin in float64), which are exact but for the ``b`` term's
  errors wherever the scene sits: with float32 world positions the reference's shadow rays
  drifted from 1e5 units on (CSM's IoU 0.990 at the origin, 0.976 at 1e5, 0.78 at 1e6).
* ``a = 2`` (:data:`OFFSET_ULP_FACTOR`): rounding a world position to float32 moves each
  coordinate by at most ``2**-24 |p_i|``, so the point by at most ``sqrt(3) * 2**-24 * |p|_inf
  ~ 0.87 * 2**-23 |p|_inf`` along any unit normal; ``a = 2`` covers it more than twice. This term
  grows with the distance from the world origin. Measured on a lit tilted plane (tests): a fixed
  offset of 1e-6 self-shadows about half its pixels once the scene sits 1e3 units from the
  origin; the ``b`` term alone fails from 1e4 on, and ``a = 0.25`` at 1e4 to 1e6.
* ``b = 2**-17 ~ 7.6e-6`` (:data:`OFFSET_EXTENT_FACTOR`): errors that scale with coordinates
  relative to the render origin (at most ~E): the GPU's float32 interpolation of positions
  relative to the origin, the float32 cast of the recentred ray origin and vertices here, and
  Embree's own float32 arithmetic -- each a few units of ``2**-24 E``; ``2**-17 E = 128 * 2**-24
  E``. On llvmpipe the measured off-surface error of G-buffer positions is far below this
  (tested in ``test_gpu_gbuffer_off_surface_error_is_covered_by_the_offset``).
"""

from __future__ import annotations

import math

import numpy as np

from .arrays import as_float64, finite_rows, invalid, max_abs_rows, row_norms, unit_directions
from .cache import cached
from .embree import EmbreeScene

__all__ = ["OFFSET_ULP_FACTOR", "OFFSET_EXTENT_FACTOR", "OFFSET_SCALE", "scene_extent",
           "position_eps", "shadow_ray_offset", "hard_shadows", "soft_shadows", "cone_directions",
           "hard_shadows_cached", "soft_shadows_cached"]

#: ``a`` of the offset formula: multiples of ``2**-23 * max(|p|_inf, E)`` (float32 world rounding).
OFFSET_ULP_FACTOR = 2.0
#: ``b`` of the offset formula: multiples of the scene extent E (origin-relative float32 errors).
OFFSET_EXTENT_FACTOR = 2.0**-17
#: ``(a, b)``, the default ``offset_scale`` of :func:`hard_shadows` and :func:`soft_shadows`.
OFFSET_SCALE = (OFFSET_ULP_FACTOR, OFFSET_EXTENT_FACTOR)


def scene_extent(scene) -> float:
    """The scene's extent E: the longest side of its bounding box (1.0 for a single point)."""
    lo, hi = scene.bounds
    return float(np.max(hi - lo)) or 1.0


def _offset_constants(offset_scale) -> tuple[float, float]:
    try:
        a, b = (float(x) for x in offset_scale)
    except (TypeError, ValueError):
        raise invalid("offset_scale", f"expected two numbers (a, b), got {offset_scale!r}") \
            from None
    if not (math.isfinite(a) and math.isfinite(b) and a >= 0 and b >= 0 and a + b > 0):
        raise invalid("offset_scale", f"expected finite a, b >= 0, not both 0, got {(a, b)}")
    return a, b


def position_eps(points) -> float:
    """The machine epsilon of world positions as given (2^-23 for float32, the files' type; 2^-52
    for float64, the G-buffer read-back's in memory): the ``eps`` of :func:`shadow_ray_offset`."""
    kind = np.asarray(points).dtype
    return float(np.finfo(kind).eps) if np.issubdtype(kind, np.floating) else 2.0**-52


def shadow_ray_offset(scene, points, offset_scale=OFFSET_SCALE, *,
                      eps: float | None = None) -> np.ndarray:
    """Distance to move shadow-ray origins along the normal, per point.

    ``offset = a * max(|p|_inf, E) * eps + b * E`` with ``(a, b) = offset_scale``, E the scene
    extent and ``eps`` the positions' machine epsilon (:func:`position_eps` of ``points`` unless
    given; see the module docstring for the constants).

    Parameters
    ----------
    scene : Scene
    points : (..., 3) array_like
        World positions (the float32 G-buffer positions, or float64).
    offset_scale : (float, float)

    Returns
    -------
    (...) float64
    """
    a, b = _offset_constants(offset_scale)
    # the world rounding of the points as given: 2^-23 for float32 world positions (the files),
    # 2^-52 for the float64 ones the G-buffer read-back forms (origin added in float64): those
    # are exact but for the b term's errors, whatever their distance from the world origin
    eps = position_eps(points) if eps is None else float(eps)
    p = as_float64(points, "position")
    e = scene_extent(scene)
    flat = p.reshape(-1, 3)
    magnitude = np.maximum(max_abs_rows(flat), e).reshape(p.shape[:-1])
    return a * magnitude * eps + b * e


def _gbuffer_inputs(position, normal):
    """Validate (H, W, 3) position and normal: (p (k, 3), n (k, 3) unit, geometry mask (H, W))."""
    p = as_float64(position, "position")
    if p.ndim != 3 or p.shape[2] != 3:
        raise invalid("position", f"expected shape (H, W, 3), got {p.shape}")
    nrm = as_float64(normal, "normal")
    if nrm.shape != p.shape:
        raise invalid("normal", f"expected shape {p.shape} (as position), got {nrm.shape}")
    finite = np.isfinite(p)
    geometry = finite[..., 0] & finite[..., 1] & finite[..., 2]
    partial = (finite[..., 0] | finite[..., 1] | finite[..., 2]) & ~geometry
    if partial.any():
        r, c = np.argwhere(partial)[0]
        raise invalid("position", f"{int(partial.sum())} pixels are partly non-finite (first: "
                                  f"row {r}, column {c}); no geometry is NaN in all three")
    inf = np.isinf(p)
    if inf.any():
        r, c = np.argwhere(inf.any(axis=-1))[0]
        raise invalid("position", f"infinite position at row {r}, column {c}")
    n = nrm[geometry]
    bad = ~finite_rows(n) | (max_abs_rows(n) == 0.0)
    if bad.any():
        r, c = np.argwhere(geometry)[int(np.argmax(bad))]
        raise invalid("normal", f"{int(bad.sum())} pixels with geometry have a zero or non-finite "
                                f"normal (first: row {r}, column {c})")
    n = unit_directions(n, "normal") if len(n) else n.reshape(0, 3)
    return p[geometry], n, geometry


def _light_rays(light, origins: np.ndarray, offsets: np.ndarray):
    """Directions toward the light and ray lengths for shadow rays from ``origins``.

    Returns (directions (k, 3) unit float64, max_distances (k,) or None, usable (k,) bool):
    ``usable`` is False where a point light lies within the offset of the origin (lit).
    """
    if light.type == "directional":
        d = np.asarray(light.direction, np.float64)
        d = np.broadcast_to(d / np.linalg.norm(d), origins.shape)
        return d, None, np.ones(len(origins), bool)
    to_light = np.asarray(light.position, np.float64) - origins
    dist = row_norms(to_light)
    usable = dist > offsets
    safe = np.where(usable, dist, 1.0)[:, None]
    d = np.where(usable[:, None], to_light / safe, np.array([0.0, 1.0, 0.0]))
    return d, np.where(usable, dist - offsets, 1.0), usable


def hard_shadows(scene, position, normal, *, embree: EmbreeScene | None = None,
                 offset_scale=OFFSET_SCALE) -> np.ndarray:
    """Ray-traced hard shadows of the scene's light at G-buffer positions.

    One occlusion ray per pixel with geometry, from ``p + offset * n`` toward the light
    (directional: unbounded; point: up to the light, less the offset). Pixels facing away from
    the light get a ray too (it hits their own surface: shadowed).

    Parameters
    ----------
    scene : Scene
    position : (H, W, 3) array_like
        World positions, NaN (all three) where no geometry (``position.npy``, float64).
    normal : (H, W, 3) array_like
        Normals facing the viewer (normalised here); read only where there is geometry.
    embree : EmbreeScene, optional
        Reuse a built scene (built from ``scene`` when omitted).
    offset_scale : (float, float)
        ``(a, b)`` of :func:`shadow_ray_offset`.

    Returns
    -------
    (H, W) uint8
        1 occluded, 0 lit or no geometry.
    """
    p, n, geometry = _gbuffer_inputs(position, normal)
    embree = EmbreeScene(scene) if embree is None else embree
    out = np.zeros(geometry.shape, np.uint8)
    if not len(p):
        return out
    offsets = shadow_ray_offset(scene, p, offset_scale, eps=position_eps(position))
    origins = p + offsets[:, None] * n
    d, tmax, usable = _light_rays(scene.config.light, origins, offsets)
    hit = np.zeros(len(p), bool)
    if usable.any():
        hit[usable] = embree.occluded(origins[usable], d[usable],
                                      None if tmax is None else tmax[usable])
    out[geometry] = hit
    return out


def _orthonormal_basis(axis: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors completing unit ``axis`` (k, 3) to an orthonormal frame (Duff et al.)."""
    x, y, z = axis[:, 0], axis[:, 1], axis[:, 2]
    sign = np.where(z >= 0, 1.0, -1.0)
    a = -1.0 / (sign + z)
    b = x * y * a
    t = np.stack([1.0 + sign * x * x * a, sign * b, -sign * x], axis=1)
    s = np.stack([b, sign + y * y * a, -y], axis=1)
    return t, s


def _strata(rays_per_pixel: int) -> tuple[int, int]:
    """(cos theta cells, phi cells) with product rays_per_pixel, as square as it divides."""
    nc = max(d for d in range(1, int(math.isqrt(rays_per_pixel)) + 1) if rays_per_pixel % d == 0)
    return nc, rays_per_pixel // nc


def _cone_samples(axis: np.ndarray, cos_max, rays_per_pixel: int, rng):
    """Yield the (k, 3) directions of one stratum at a time (see :func:`cone_directions`);
    ``cos_max``, the cosine of each cone's half angle, is one number or one per axis (k,)."""
    k = len(axis)
    nc, nphi = _strata(rays_per_pixel)
    t, s = _orthonormal_basis(axis)
    rotation = rng.random(k)
    for i in range(nc):
        for j in range(nphi):
            u, v = rng.random(k), rng.random(k)
            cos_theta = 1.0 - (i + u) / nc * (1.0 - cos_max)
            sin_theta = np.sqrt(np.maximum(0.0, 1.0 - cos_theta * cos_theta))
            phi = 2.0 * np.pi * ((j + v) / nphi + rotation)
            yield ((sin_theta * np.cos(phi))[:, None] * t
                   + (sin_theta * np.sin(phi))[:, None] * s + cos_theta[:, None] * axis)


def cone_directions(axis, aperture_deg: float, rays_per_pixel: int, rng) -> np.ndarray:
    """Stratified directions, uniform over the solid angle of a cone around each axis.

    The cone has full apex angle ``aperture_deg``. Cells are a grid in (cos theta, phi) with
    ``rays_per_pixel`` cells (as square as it factors: 16 -> 4 x 4), one jittered sample per
    cell, and a random rotation in phi per axis (which keeps the stratification).

    Parameters
    ----------
    axis : (k, 3) float
        Unit cone axes.
    aperture_deg : float
        Full apex angle in degrees, 0 <= aperture < 180.
    rays_per_pixel : int
    rng : numpy.random.Generator

    Returns
    -------
    (rays_per_pixel, k, 3) float64
        Unit directions; sample ``i * n_phi + j`` lies in cos-theta cell i, phi cell j.
    """
    axis = np.ascontiguousarray(axis, np.float64).reshape(-1, 3)
    return np.stack(list(_cone_samples(axis, _cos_half(aperture_deg), rays_per_pixel, rng)))


def _cos_half(aperture_deg: float) -> float:
    """The cosine of half a cone's full apex angle ``aperture_deg``."""
    return math.cos(math.radians(aperture_deg) / 2.0)


def _light_cones(light, origins: np.ndarray, offsets: np.ndarray, aperture_deg):
    """The soft rays' cones: (axes (k, 3), cosine of each half angle (k,), usable (k,) bool,
    ``lengths``: each ray's length for a sample's directions (k, 3) -> (k,), or None for
    unbounded rays). With ``aperture_deg`` None, the cone is the light's own: a directional
    light's disc (``angular_diameter_deg``); a spherical point light's, seen from each origin
    (half angle asin(radius / distance), origins inside it lit), each ray ending where it meets
    the sphere: d cos t - sqrt(r^2 - d^2 sin^2 t) less the offset, t its angle off the axis.
    Otherwise every cone has that full apex angle (rays as the hard shadows' are)."""
    axis, tmax, usable = _light_rays(light, origins, offsets)
    fixed = lambda sample: tmax  # noqa: E731 - the hard shadows' lengths, whatever the direction
    k = len(origins)
    if aperture_deg is not None:
        return axis, np.full(k, _cos_half(aperture_deg)), usable, fixed
    if light.type == "directional":
        return axis, np.full(k, _cos_half(light.angular_diameter_deg or 0.0)), usable, fixed
    r = float(light.radius or 0.0)
    d = row_norms(np.asarray(light.position, np.float64) - origins)
    sin_half = np.asarray(light.sin_half_angle(d))
    cos_max = np.sqrt(np.maximum(0.0, 1.0 - sin_half * sin_half))
    if r == 0.0:
        return axis, cos_max, usable, fixed
    usable = usable & (d > r + offsets)

    def on_the_sphere(sample: np.ndarray) -> np.ndarray:
        cos_t = np.clip(np.einsum("ij,ij->i", sample, axis), -1.0, 1.0)
        reach = d * cos_t - np.sqrt(np.maximum(r * r - d * d * (1.0 - cos_t * cos_t), 0.0))
        return np.where(usable, np.maximum(reach - offsets, 1e-9 * np.maximum(d, 1.0)), 1.0)
    return axis, cos_max, usable, on_the_sphere


def soft_shadows(scene, position, normal, *, aperture_deg: float | None = None,
                 rays_per_pixel: int = 16, seed: int = 0, embree: EmbreeScene | None = None,
                 offset_scale=OFFSET_SCALE) -> np.ndarray:
    """Fraction of the light that is occluded: a stratified cone of shadow rays over the disc
    the scene's light subtends (``[light] angular_diameter_deg``, or a point light's
    ``radius``), the soft reference every method is scored against.

    Parameters
    ----------
    scene, position, normal, embree, offset_scale
        As for :func:`hard_shadows` (point lights: rays end at the light's near surface).
    aperture_deg : float, optional
        A cone of this full apex angle instead of the light's (0 <= aperture_deg < 180).
    rays_per_pixel : int
        Samples per pixel, stratified in (cos theta, phi) (:func:`cone_directions`). A light
        of no size needs one ray a pixel: all would be the same, so one is traced.
    seed : int
        Seeds the jitter: equal seeds give equal results.

    Returns
    -------
    (H, W) float32
        Occluded fraction in [0, 1], NaN where no geometry.
    """
    if aperture_deg is not None:
        aperture_deg = float(aperture_deg)
        if not (math.isfinite(aperture_deg) and 0.0 <= aperture_deg < 180.0):
            raise invalid("aperture_deg", f"expected 0 <= aperture_deg < 180, got {aperture_deg!r}")
    if isinstance(rays_per_pixel, bool) or int(rays_per_pixel) != rays_per_pixel \
            or rays_per_pixel < 1:
        raise invalid("rays_per_pixel", f"expected an integer >= 1, got {rays_per_pixel!r}")
    rays_per_pixel = int(rays_per_pixel)
    p, n, geometry = _gbuffer_inputs(position, normal)
    embree = EmbreeScene(scene) if embree is None else embree
    out = np.full(geometry.shape, np.nan, np.float32)
    if not len(p):
        return out
    offsets = shadow_ray_offset(scene, p, offset_scale, eps=position_eps(position))
    origins = p + offsets[:, None] * n
    axis, cos_max, usable, lengths = _light_cones(scene.config.light, origins, offsets,
                                                  aperture_deg)
    axis = np.ascontiguousarray(axis)
    count = np.zeros(len(p))

    def occluded(directions: np.ndarray) -> np.ndarray:
        tmax = lengths(directions)
        return embree.occluded(origins[usable], directions[usable],
                               None if tmax is None else tmax[usable])
    if usable.any() and np.all(cos_max[usable] == 1.0):
        # no cone: every sample is the axis itself (sin theta is 0 whatever the jitter)
        count[usable] = rays_per_pixel * occluded(axis)
    elif usable.any():
        for sample in _cone_samples(axis, cos_max, rays_per_pixel, np.random.default_rng(seed)):
            count[usable] += occluded(sample)
    out[geometry] = (count / rays_per_pixel).astype(np.float32)
    return out


# --------------------------------------------------------------------------------------------
# through the cache


def _scene_key(scene) -> dict:
    """What every shadow result depends on in the scene: its triangles and its light."""
    return {"vertices": np.asarray(scene.vertices, np.float64),
            "faces": np.asarray(scene.faces, np.int64),
            "light": scene.config.light}


def _geometry(position: np.ndarray) -> np.ndarray:
    """(H, W) bool: the pixels with geometry (all three coordinates finite)."""
    return np.isfinite(position).all(axis=-1)


def _gbuffer_shape(position: np.ndarray):
    """(H, W) of a well-formed G-buffer, else None (the trace itself says what is wrong)."""
    ok = position.ndim == 3 and position.shape[2] == 3 and position.dtype.kind in "fiu"
    return tuple(position.shape[:2]) if ok else None


def _hard_validator(position: np.ndarray):
    """What a stored hard-shadow mask must be: 0/1, and 0 wherever there is no geometry."""
    def validate(a: np.ndarray) -> str | None:
        top = int(a.max(initial=0))
        if top > 1:
            return f"holds {top} in a 0/1 mask ({int(np.count_nonzero(a > 1))} pixels)"
        stray = int(np.count_nonzero(a[~_geometry(position)]))
        if stray:
            return f"marks {stray} pixels without geometry as shadowed"
        return None
    return validate


def _soft_validator(position: np.ndarray, rays_per_pixel: int):
    """What stored soft shadows must be: NaN exactly off geometry, elsewhere multiples of
    ``1 / rays_per_pixel`` in [0, 1]."""
    def validate(a: np.ndarray) -> str | None:
        geometry = _geometry(position)
        off = int(np.count_nonzero(~np.isnan(a[~geometry])))
        if off:
            return f"has {off} values where there is no geometry (NaN expected)"
        on = a[geometry].astype(np.float64)
        bad = ~(np.isfinite(on) & (on >= 0.0) & (on <= 1.0))
        if bad.any():
            return f"has {int(bad.sum())} fractions outside [0, 1] or not finite"
        counts = on * rays_per_pixel
        if np.any(np.abs(counts - np.rint(counts)) > max(1e-3, 1e-6 * rays_per_pixel)):
            return f"has fractions that are no multiple of 1/{rays_per_pixel}"
        return None
    return validate


def hard_shadows_cached(scene, position, normal, *, offset_scale=OFFSET_SCALE,
                        embree: EmbreeScene | None = None) -> np.ndarray:
    """:func:`hard_shadows` through :func:`cached` (keyed by geometry, light, the G-buffer
    arrays, camera, size and offset constants). An entry is used only if it is a uint8 0/1
    mask of the G-buffer's shape, 0 wherever there is no geometry."""
    a, b = _offset_constants(offset_scale)
    position, normal = np.asarray(position), np.asarray(normal)
    parts = {**_scene_key(scene), "camera": scene.config.camera, "size": list(position.shape),
             "position": position, "normal": normal, "offset_scale": [a, b],
             "origin": None if embree is None else embree.origin}
    shape = _gbuffer_shape(position)
    return cached("hard_shadows", parts, lambda: hard_shadows(
        scene, position, normal, embree=embree, offset_scale=(a, b)),
        shape=shape, dtype=np.uint8, validate=None if shape is None else _hard_validator(position))


def soft_shadows_cached(scene, position, normal, *, aperture_deg: float | None = None,
                        rays_per_pixel: int = 16, seed: int = 0, offset_scale=OFFSET_SCALE,
                        embree: EmbreeScene | None = None) -> np.ndarray:
    """:func:`soft_shadows` through :func:`cached` (also keyed by aperture, rays, seed; the
    light, its size included, keys every entry). An entry is used only if it is float32 of the
    G-buffer's shape, NaN exactly where there is no geometry and elsewhere a multiple of
    ``1 / rays_per_pixel`` in [0, 1]."""
    a, b = _offset_constants(offset_scale)
    position, normal = np.asarray(position), np.asarray(normal)
    parts = {**_scene_key(scene), "camera": scene.config.camera, "size": list(position.shape),
             "position": position, "normal": normal, "offset_scale": [a, b],
             "aperture_deg": None if aperture_deg is None else float(aperture_deg),
             "rays_per_pixel": int(rays_per_pixel),
             "seed": int(seed), "origin": None if embree is None else embree.origin}
    shape = _gbuffer_shape(position)
    validate = None
    if shape is not None and int(rays_per_pixel) >= 1:
        validate = _soft_validator(position, int(rays_per_pixel))
    return cached("soft_shadows", parts, lambda: soft_shadows(
        scene, position, normal, aperture_deg=aperture_deg, rays_per_pixel=rays_per_pixel,
        seed=seed, embree=embree, offset_scale=(a, b)),
        shape=shape, dtype=np.float32, validate=validate)
