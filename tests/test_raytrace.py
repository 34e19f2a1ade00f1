"""The Embree ground truth (cvcts_eval.reference): closed-form shadows, validation, watertightness,
the shadow-ray offset at large coordinates, primary hits against the GPU G-buffer, soft shadows,
and the result cache."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from _scenes import render_once, scene, triangle_scene

from cvcts_eval.config import LightConfig
from cvcts_eval.errors import ArrayValidationError
from cvcts_eval.reference import cache as store
from cvcts_eval.reference import primary_rays as primary
from cvcts_eval.reference import shadow_rays as shadows
from cvcts_eval.reference.embree import EmbreeScene
from cvcts_eval.scene import Scene, SceneObject, rotation_matrix_deg
from cvcts_eval.transforms import pixel_rays


def directional(zenith_deg: float, azimuth_deg: float = 0.0) -> dict:
    """A directional light ``zenith_deg`` from straight up, tilted toward +x (azimuth about y)."""
    th, ph = math.radians(zenith_deg), math.radians(azimuth_deg)
    return {"type": "directional",
            "direction": [math.sin(th) * math.cos(ph), math.cos(th), math.sin(th) * math.sin(ph)]}


def ground_grid(half: float, spacing: float, y: float = 0.0):
    """Exact float64 ground points (H, W, 3) on y = ``y`` and their +y normals."""
    xs = np.arange(-half, half + spacing / 2, spacing)
    x, z = np.meshgrid(xs, xs)
    pos = np.stack([x, np.full_like(x, y), z], axis=-1)
    return pos, np.broadcast_to([0.0, 1.0, 0.0], pos.shape).copy()


def quad(x0, x1, y, z0, z1):
    """Two triangles of the horizontal rectangle [x0, x1] x [z0, z1] at height y, facing up."""
    a, b, c, d = [x0, y, z0], [x1, y, z0], [x1, y, z1], [x0, y, z1]
    return [[a, c, b], [a, d, c]]


def line_distance(points, centre, direction):
    """Distance from ``centre`` to the lines through ``points`` along unit ``direction``."""
    v = np.asarray(centre) - points
    return np.linalg.norm(np.cross(v, direction), axis=-1)


PLANE = {"primitive": "plane", "size": [40.0, 40.0]}


# --------------------------------------------------------------------------------------------
# closed-form hard shadows at exact ground points


@pytest.mark.parametrize("zenith", [0.0, 30.0])
def test_square_over_plane_matches_closed_form(zenith):
    h, spacing = 1.5, 0.05
    light = directional(zenith)
    sc = triangle_scene(quad(-20, 20, 0.0, -20, 20) + quad(-1, 1, h, -1, 1), light=light)
    pos, nrm = ground_grid(4.0, spacing)
    got = shadows.hard_shadows(sc, pos, nrm)
    lx, ly, lz = light["direction"]
    # the ray from (x, 0, z) toward the light reaches height h at x + h lx / ly
    xs, zs = pos[..., 0] + h * lx / ly, pos[..., 2] + h * lz / ly
    ax, az = np.abs(xs), np.abs(zs)
    truth = (ax < 1) & (az < 1)
    inside_dist = np.minimum(1 - ax, 1 - az)
    outside_dist = np.hypot(np.maximum(ax - 1, 0), np.maximum(az - 1, 0))
    boundary = np.where(truth, inside_dist, outside_dist) < spacing
    assert truth[~boundary].sum() > 1000 and (~truth[~boundary]).sum() > 1000
    wrong = (got.astype(bool) != truth) & ~boundary
    assert wrong.sum() == 0, np.argwhere(wrong)[:5]
    assert got.dtype == np.uint8 and set(np.unique(got)) <= {0, 1}


@pytest.mark.parametrize("zenith", [0.0, 30.0])
def test_sphere_over_plane_matches_closed_form(zenith):
    r, centre, spacing = 1.0, np.array([0.3, 2.0, -0.2]), 0.05
    light = directional(zenith, azimuth_deg=20.0)
    sc = scene(light=light, objects=[PLANE, {"primitive": "sphere", "radius": r,
                                             "subdivisions": 4, "translate": list(centre)}])
    pos, nrm = ground_grid(4.0, spacing)
    got = shadows.hard_shadows(sc, pos, nrm).astype(bool)
    d = line_distance(pos, centre, np.asarray(light["direction"]))
    truth = d < r
    boundary = np.abs(d - r) < spacing  # d is 1-Lipschitz in the ground point
    assert truth[~boundary].sum() > 1000 and (~truth[~boundary]).sum() > 1000
    wrong = (got != truth) & ~boundary
    assert wrong.sum() == 0, np.argwhere(wrong)[:5]


def test_point_light_shadows_end_at_the_light():
    # the sphere shadows a disc-like region; a square above the light must shadow nothing
    r, centre, lp, spacing = 0.8, np.array([0.0, 2.0, 0.0]), np.array([0.5, 5.0, 0.3]), 0.05
    occluder = [quad(-6, 6, 7.0, -6, 6)]  # beyond the light: all ground points lie under it
    base = scene(light={"type": "point", "position": list(lp)},
                 objects=[PLANE, {"primitive": "sphere", "radius": r, "subdivisions": 4,
                                  "translate": list(centre)}])
    tri = triangle_scene(occluder, light={"type": "point", "position": list(lp)})
    sc = Scene(base.config, base.objects + tri.objects)
    pos, nrm = ground_grid(4.0, spacing)
    got = shadows.hard_shadows(sc, pos, nrm).astype(bool)
    # distance from the centre to the segment ground point -> light (1-Lipschitz in the point)
    seg = lp - pos
    t = np.clip(np.einsum("hwk,hwk->hw", centre - pos, seg) / np.einsum("hwk,hwk->hw", seg, seg),
                0, 1)
    d = np.linalg.norm(pos + t[..., None] * seg - centre, axis=-1)
    truth = d < r
    boundary = np.abs(d - r) < spacing
    assert truth[~boundary].sum() > 500 and (~truth[~boundary]).sum() > 1000
    assert ((got != truth) & ~boundary).sum() == 0
    # the twin: a directional light the same way shadows everything under the square
    toward = tuple((lp - centre) / np.linalg.norm(lp - centre))
    lit_dir = Scene(replace(sc.config, light=LightConfig("directional", toward, None)), sc.objects)
    assert shadows.hard_shadows(lit_dir, pos, nrm).all()


def test_pixels_facing_away_from_the_light_still_get_a_ray():
    # the plane seen from below (normals facing the viewer, -y) with the light above: shadowed
    sc = scene(objects=[PLANE])
    pos, nrm = ground_grid(3.0, 0.25)
    assert not shadows.hard_shadows(sc, pos, nrm).any()
    assert shadows.hard_shadows(sc, pos, -nrm).all()


def test_no_geometry_pixels_are_zero_and_nan_in_soft_shadows():
    sc = scene(objects=[PLANE, {"primitive": "box", "translate": [0, 2, 0]}])
    pos, nrm = ground_grid(2.0, 0.1)
    pos[:5] = np.nan
    nrm[:5] = np.nan  # normals are not read where there is no geometry
    hard = shadows.hard_shadows(sc, pos, nrm)
    assert (hard[:5] == 0).all() and hard[5:].any()
    soft = shadows.soft_shadows(sc, pos, nrm, aperture_deg=5.0, rays_per_pixel=4)
    assert np.isnan(soft[:5]).all() and np.isfinite(soft[5:]).all()
    assert soft.dtype == np.float32


# --------------------------------------------------------------------------------------------
# validation: errors instead of embreex's crashes and silent "clear"s


@pytest.fixture(scope="module")
def slab():
    """A triangle of the plane y = 1 over the origin, and its Embree scene."""
    sc = triangle_scene([[[-5, 1, -5], [0, 1, 5], [5, 1, -5]]])
    return EmbreeScene(sc)


def test_occluded_basics(slab):
    o = np.zeros((3, 3))
    d = np.array([[0, 1, 0], [0, -1, 0], [0, 2, 0]], float)  # up (hits), down (misses), up
    assert slab.occluded(o, d).tolist() == [True, False, True]
    # max distances: the occluder is exactly 1 away; a float32 round-up must not reach it
    assert slab.occluded(o, d, [1 - 1e-9, 5.0, np.inf]).tolist() == [False, False, True]
    assert slab.occluded(o, d, [1 + 1e-6, 0.5, 0.999]).tolist() == [True, False, False]
    assert slab.last_rays_per_second > 0 and slab.last_seconds > 0
    empty = slab.occluded(np.empty((0, 3)), np.empty((0, 3)))
    assert empty.shape == (0,) and empty.dtype == bool


@pytest.mark.parametrize("origins, directions, dists, key", [
    (np.zeros((4, 3)), np.ones((3, 3)), None, "directions"),           # short: embreex segfaults
    (np.zeros((4, 3)), np.ones((5, 3)), None, "directions"),
    (np.zeros((4, 3)), np.ones((1, 3)), None, "directions"),           # no silent broadcasting
    (np.array([[0, 0, np.nan]] * 2), np.ones((2, 3)), None, "origins"),
    (np.array([[0, np.inf, 0]] * 2), np.ones((2, 3)), None, "origins"),
    (np.zeros((2, 3)), np.array([[0, 1, 0], [0, 0, 0]]), None, "directions"),
    (np.zeros((2, 3)), np.array([[0, 1, 0], [np.nan, 1, 0]]), None, "directions"),
    (np.zeros((2, 2)), np.ones((2, 2)), None, "origins"),
    (np.zeros(3), np.ones(3), None, "origins"),
    (np.zeros((2, 3)), np.ones((2, 3, 1)), None, "directions"),
    (np.zeros((2, 3)), np.ones((2, 3)), np.ones(3), "max_distances"),
    (np.zeros((2, 3)), np.ones((2, 3)), np.array([1.0, 0.0]), "max_distances"),
    (np.zeros((2, 3)), np.ones((2, 3)), np.array([1.0, -2.0]), "max_distances"),
    (np.zeros((2, 3)), np.ones((2, 3)), np.array([1.0, np.nan]), "max_distances"),
    (np.array([["a", "b", "c"]]), np.ones((1, 3)), None, "origins"),
    (np.full((1, 3), 1e39), np.ones((1, 3)), None, "origins"),         # overflows float32
])
def test_occluded_rejects_bad_arrays(slab, origins, directions, dists, key):
    with pytest.raises(ArrayValidationError) as info:
        slab.occluded(origins, directions, dists)
    assert info.value.key == key and info.value.source == "<embree>"


def test_occluded_accepts_and_converts_dtypes_and_layouts(slab):
    rng = np.random.default_rng(3)
    o = rng.uniform(-3, 3, (200, 3)) * [1, 0, 1]
    d = rng.normal(size=(200, 3))
    want = slab.occluded(o, d)
    assert want.any() and not want.all()
    big = np.asfortranarray(np.repeat(d, 2, axis=0)[::2] * 1e200)  # huge, strided, Fortran
    assert (slab.occluded(o.astype(np.float32), d.astype(np.float32)) == want).all()
    assert (slab.occluded(o.tolist(), big) == want).all()
    assert (slab.occluded(o.astype(np.int64), np.sign(d).astype(np.int8))
            == slab.occluded(np.trunc(o), np.sign(d))).all()


def _scene_with(vertices, faces):
    base = scene()
    obj = SceneObject("bad", np.asarray(vertices, float), np.asarray(faces), np.zeros((3, 3)),
                      (1.0, 1.0, 1.0))
    return Scene(base.config, (obj,))


@pytest.mark.parametrize("vertices, faces, key", [
    ([[0, 0, 0], [1, 0, 0], [0, np.nan, 1]], [[0, 1, 2]], "vertices"),
    ([[0, 0, 0], [1, 0, 0], [0, 0, 1]], [[0, 1, 3]], "faces"),
    ([[0, 0, 0], [1, 0, 0], [0, 0, 1]], [[0, -1, 2]], "faces"),
    ([[0, 0, 0], [1, 0, 0], [0, 0, 1]], [[0, 1]], "faces"),
    ([[0, 0, 0], [1, 0, 0], [0, 0, 1]], np.zeros((0, 3), int), "faces"),
])
def test_embree_scene_validates_geometry(vertices, faces, key):
    sc = _scene_with(vertices, faces)
    with pytest.raises(ArrayValidationError) as info:
        EmbreeScene(sc, origin=(0.0, 0.0, 0.0))
    assert info.value.key == key


def test_gbuffer_inputs_are_validated():
    sc = scene()
    pos, nrm = ground_grid(1.0, 0.5)
    for bad_pos, bad_nrm, key in [(pos[..., :2], nrm[..., :2], "position"),
                                  (pos, nrm[:1], "normal"),
                                  (pos.reshape(-1, 3), nrm.reshape(-1, 3), "position")]:
        with pytest.raises(ArrayValidationError) as info:
            shadows.hard_shadows(sc, bad_pos, bad_nrm)
        assert info.value.key == key
    partial = pos.copy()
    partial[0, 0, 1] = np.nan
    zero_n = nrm.copy()
    zero_n[1, 1] = 0.0
    nan_n = nrm.copy()
    nan_n[2, 2, 0] = np.nan
    for p, n, key in [(partial, nrm, "position"), (pos, zero_n, "normal"), (pos, nan_n, "normal")]:
        with pytest.raises(ArrayValidationError) as info:
            shadows.hard_shadows(sc, p, n)
        assert info.value.key == key
    for kwargs, key in [({"aperture_deg": 180.0}, "aperture_deg"),
                        ({"aperture_deg": -1.0}, "aperture_deg"),
                        ({"aperture_deg": 5.0, "rays_per_pixel": 0}, "rays_per_pixel"),
                        ({"aperture_deg": 5.0, "rays_per_pixel": 2.5}, "rays_per_pixel")]:
        with pytest.raises(ArrayValidationError) as info:
            shadows.soft_shadows(sc, pos, nrm, **kwargs)
        assert info.value.key == key
    with pytest.raises(ArrayValidationError):
        shadows.hard_shadows(sc, pos, nrm, offset_scale=(0.0, 0.0))


# --------------------------------------------------------------------------------------------
# robust mode: rays through vertices and edges of closed meshes


CLOSED = {
    "box": {"primitive": "box", "extents": [2.0, 3.0, 1.7], "rotate_deg": [17.0, 33.0, 5.0]},
    "icosphere2": {"primitive": "sphere", "radius": 1.3, "subdivisions": 2},
    "icosphere4": {"primitive": "sphere", "radius": 1.3, "subdivisions": 4},
}


def _vertex_and_edge_targets(sc):
    v, f = sc.vertices, sc.faces
    edges = np.unique(np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1),
                      axis=0)
    on_edges = np.concatenate([v[edges[:, 0]] * (1 - s) + v[edges[:, 1]] * s
                               for s in (0.5, 0.25, 1 / 3, 0.1)])
    return np.unique(v, axis=0), on_edges


def _leaks(embree, centre, targets):
    """Rays aimed at ``targets`` (on the surface): from the centre out, and from outside in,
    ending just past the entry point, and from outside through to the other side."""
    d = targets - centre
    length = np.linalg.norm(d, axis=1)
    out_from_inside = ~embree.occluded(np.broadcast_to(centre, d.shape), d)
    into_entry_only = ~embree.occluded(centre + 3 * d, -d, 2.2 * length)
    through = ~embree.occluded(centre + 3 * d, -d)
    return int(out_from_inside.sum()), int(into_entry_only.sum()), int(through.sum())


@pytest.mark.parametrize("name", sorted(CLOSED))
@pytest.mark.parametrize("shift", [0.0, 1e5])
def test_robust_mode_rays_through_edges_and_vertices_do_not_leak(name, shift):
    obj = {**CLOSED[name], "translate": [0.1 + shift, 0.2 + shift, 0.3 + shift]}
    sc = scene(objects=[obj])
    embree = EmbreeScene(sc)
    assert embree.robust
    centre = sc.vertices.mean(axis=0)
    vertices, on_edges = _vertex_and_edge_targets(sc)
    assert _leaks(embree, centre, on_edges) == (0, 0, 0)
    inside, entry, through = _leaks(embree, centre, vertices)
    assert through == 0  # from outside through to the other side: never clear
    # Embree's robust test is watertight along edges, not quite at vertices: a ray through a
    # vertex of a fan of small triangles can slip through (a few in a thousand on an
    # icosphere of subdivision 4); the far side of a closed mesh still catches it.
    assert inside <= 0.005 * len(vertices) and entry <= 0.005 * len(vertices)
    if name != "icosphere4":
        assert inside == entry == 0


def test_without_robust_mode_rays_do_leak():
    # the twin: the same probes leak without RTC_SCENE_FLAG_ROBUST, so the test above can fail
    sc = scene(objects=[CLOSED["icosphere4"]])
    embree = EmbreeScene(sc, robust=False)
    centre = sc.vertices.mean(axis=0)
    vertices, on_edges = _vertex_and_edge_targets(sc)
    inside, entry, _ = _leaks(embree, centre, on_edges)
    assert inside > 0.01 * len(on_edges) and entry > 0.01 * len(on_edges)


# --------------------------------------------------------------------------------------------
# the shadow-ray offset at large coordinates


def test_offset_formula():
    sc = scene(objects=[{"primitive": "plane", "size": [30.0, 10.0]}])
    e = shadows.scene_extent(sc)
    assert e == 30.0
    p = np.array([[0.0, 0.0, 0.0], [1e6, -3.0, 2.0], [5.0, -4e5, 0.0]])
    a, b = shadows.OFFSET_SCALE
    want = a * np.array([30.0, 1e6, 4e5]) * 2.0**-23 + b * 30.0
    np.testing.assert_allclose(shadows.shadow_ray_offset(sc, p.astype(np.float32)), want,
                               rtol=1e-15)
    # float64 positions (the G-buffer read-back's, exact but for the b term's errors): their
    # own rounding, 2^-52 |p|, wherever they are
    want64 = a * np.array([30.0, 1e6, 4e5]) * 2.0**-52 + b * 30.0
    np.testing.assert_allclose(shadows.shadow_ray_offset(sc, p), want64, rtol=1e-15)
    # the float32 rounding of a world position moves it by at most 0.87 * 2**-23 |p|_inf
    # along any unit normal: a = 2 covers it twice over
    assert a >= 2 * math.sqrt(3) / 2


SCALES = [0.0, 1e3, 1e4, 1e5, 1e6]


def _scaled_scene(shift: float, zenith: float):
    """A tilted plane and a floating sphere, scene and camera moved by ``shift`` in x, y, z."""
    t = np.array([shift, shift, shift]) + [0.3, 0.7, 0.1]
    rot = [10.0, 0.0, 6.0]
    sphere_centre = t + [0.0, 2.5, 0.0]
    sc = scene(light=directional(zenith, 40.0),
               camera={"position": list(t + [3.0, 8.0, 9.0]), "target": list(t),
                       "fov_y_deg": 60.0},
               objects=[{"primitive": "plane", "size": [30.0, 30.0], "rotate_deg": rot,
                         "translate": list(t)},
                        {"primitive": "sphere", "radius": 1.0, "subdivisions": 3,
                         "translate": list(sphere_centre)}])
    return sc, sphere_centre


def _self_hits(shift, zenith, offset_scale=shadows.OFFSET_SCALE):
    """(false shadows on lit pixels, lit pixels checked, missed true shadows, shadows checked)."""
    sc, centre = _scaled_scene(shift, zenith)
    embree = EmbreeScene(sc)
    hits = primary.primary_hits(sc, sc.config.camera, 160, 120, embree=embree)
    pos32 = hits["position"].astype(np.float32)   # what position.npy holds
    nrm32 = hits["normal"].astype(np.float32)
    shadow = shadows.hard_shadows(sc, pos32, nrm32, embree=embree, offset_scale=offset_scale)
    light = np.asarray(sc.config.light.direction)
    on_plane = (hits["prim_id"] >= 0) & (hits["prim_id"] < 2)
    on_sphere = hits["prim_id"] >= 2
    d = line_distance(hits["position"], centre, light)
    n_dot_l = hits["normal"] @ light
    # margins: the sphere is inscribed in radius 1; offsets reach 0.24 at 1e6 (moving origins
    # off the light's axis through the sphere by that much, at most)
    lit = (on_plane & (d > 1.3)) | (on_sphere & (n_dot_l > 0.25))
    dark = (on_plane | (on_sphere & (n_dot_l < 0))) & (d < 0.6)
    return (int(shadow[lit].sum()), int(lit.sum()), int((shadow[dark] == 0).sum()),
            int(dark.sum()))


@pytest.mark.parametrize("zenith", [0.0, 30.0])
@pytest.mark.parametrize("shift", SCALES)
def test_no_self_shadowing_at_any_distance_from_the_origin(shift, zenith):
    false_shadows, lit, missed, dark = _self_hits(shift, zenith)
    assert lit > 5000 and dark > 50
    assert false_shadows == 0
    assert missed == 0


@pytest.mark.parametrize("shift", [1e5, 1e6])
def test_a_fixed_tiny_offset_self_shadows_far_from_the_origin(shift):
    # the discriminating twin: 1e-6 is a fine offset near the origin but not at 1e5 or 1e6,
    # where float32 world positions carry rounding of ~ulp32(|p|) / 2 = 0.004 or 0.03
    sc, _ = _scaled_scene(shift, 30.0)
    fixed = (0.0, 1e-6 / shadows.scene_extent(sc))
    false_shadows, lit, _, _ = _self_hits(shift, 30.0, fixed)
    assert false_shadows > 0.05 * lit
    # the extent term alone (a = 0) fails too: the ulp term is needed
    false_shadows, lit, _, _ = _self_hits(shift, 30.0, (0.0, shadows.OFFSET_EXTENT_FACTOR))
    assert false_shadows > 0.05 * lit
    # and a = 0.25, under the 0.87 bound of the rounding, is not enough either
    false_shadows, lit, _, _ = _self_hits(shift, 30.0, (0.25, shadows.OFFSET_EXTENT_FACTOR))
    assert false_shadows > 0.01 * lit


def test_a_fixed_tiny_offset_is_fine_at_the_origin():
    sc, _ = _scaled_scene(0.0, 30.0)
    false_shadows, lit, _, _ = _self_hits(0.0, 30.0, (0.0, 1e-6 / shadows.scene_extent(sc)))
    assert false_shadows == 0 and lit > 5000


# --------------------------------------------------------------------------------------------
# primary hits and the G-buffer check


def test_primary_hits_match_ray_plane_intersections():
    cam = {"position": [3.0, 6.0, 9.0], "target": [0.0, 0.0, 0.0], "fov_y_deg": 60.0}
    sc = scene(camera=cam, objects=[{"primitive": "plane", "size": [40.0, 40.0]}])
    hits = primary.primary_hits(sc, sc.config.camera, 96, 64)
    o, d = pixel_rays(sc.config.camera, 96, 64)
    t = -o[..., 1] / d[..., 1]
    truth = o + t[..., None] * d
    inside = (t > 0) & np.all(np.abs(truth[..., [0, 2]]) < 19.9, axis=-1)
    outside = (t < 0) | np.any(np.abs(truth[..., [0, 2]]) > 20.1, axis=-1)
    assert inside.sum() > 1000 and outside.sum() > 100
    np.testing.assert_allclose(hits["position"][inside], truth[inside], rtol=0, atol=1e-12)
    np.testing.assert_allclose(hits["distance"][inside], t[inside], rtol=1e-13)
    np.testing.assert_array_equal(hits["normal"][inside], np.broadcast_to([0.0, 1.0, 0.0],
                                                                          truth[inside].shape))
    assert np.isnan(hits["position"][outside]).all() and np.isnan(hits["distance"][outside]).all()
    assert (hits["prim_id"][outside] == -1).all()
    # seen from below, the geometric normal faces the ray
    below = scene(camera={"position": [1.0, -5.0, 2.0], "target": [0.0, 0.0, 0.0]},
                  objects=[{"primitive": "plane", "size": [40.0, 40.0]}])
    h = primary.primary_hits(below, below.config.camera, 32, 32)
    np.testing.assert_array_equal(h["normal"][32 // 2, 32 // 2], [0.0, -1.0, 0.0])


def test_primary_hits_clip_to_near_and_far():
    # a box around the camera's near plane is clipped away; the plane beyond far is not seen
    cam = {"position": [0.0, 5.0, 0.0], "target": [0.0, 0.0, 0.0], "up": [0.0, 0.0, -1.0],
           "near": 1.0, "far": 4.0}
    sc = scene(camera=cam, objects=[{"primitive": "plane", "size": [40.0, 40.0]},
                                    {"primitive": "box", "extents": [0.5, 0.5, 0.5],
                                     "translate": [0.0, 4.6, 0.0]},
                                    {"primitive": "box", "extents": [1.0, 1.0, 1.0],
                                     "translate": [0.0, 2.0, 0.0]}])
    h = primary.primary_hits(sc, sc.config.camera, 33, 33)
    centre = h["position"][16, 16]
    np.testing.assert_allclose(centre, [0.0, 2.5, 0.0], atol=1e-12)  # top of the far box
    assert np.isnan(h["position"][0, 0]).all()  # the plane lies 5 away: beyond far


def test_check_gbuffer_reports_disagreements():
    sc = scene(camera={"position": [3.0, 6.0, 9.0], "target": [0.0, 0.5, 0.0]},
               objects=[PLANE, {"primitive": "sphere", "translate": [0, 1, 0]},
                        {"primitive": "box", "translate": [2.5, 0.5, 0]}])
    ref = primary.primary_hits(sc, sc.config.camera, 64, 48)
    pos = ref["position"].astype(np.float32)
    same = primary.check_gbuffer(sc, pos, reference=ref)
    assert same["agree_fraction"] == 1.0 and same["disagree_count"] == 0
    assert same["max_rel_error"] < 1e-6
    bad = pos.astype(np.float64)
    bad[10, 5:15] += 0.01 * ref["distance"][10, 5:15, None] * np.array([1.0, 0.0, 0.0])
    bad[20, 3] = np.nan      # the GPU missed where the ray tracer hit
    got = primary.check_gbuffer(sc, bad)  # computes its own reference
    assert got["disagree_count"] == 11 and got["reference_only_hits"] == 1
    assert got["disagree_mask"][10, 5:15].all() and got["disagree_mask"][20, 3]
    np.testing.assert_allclose(got["max_rel_error"], 0.01, rtol=1e-3)
    assert got["agree_fraction"] == pytest.approx(1 - 11 / (64 * 48))


# --------------------------------------------------------------------------------------------
# the GPU G-buffer (llvmpipe in CI) against the ray tracer


def _render_gbuffer(ctx, sc):
    return render_once(sc, ctx)[0]


def _small_scene(box_at=(2.5, 0.75, -0.5), gbuffer="raster"):
    return scene(camera={"position": [4.0, 5.0, 8.0], "target": [0.5, 0.5, 0.0],
                         "fov_y_deg": 55.0},
                 render={"width": 128, "height": 96, "gbuffer": gbuffer},
                 light=directional(30.0, 40.0),
                 objects=[PLANE, {"primitive": "sphere", "radius": 1.0, "translate": [0, 1.2, 0]},
                          {"primitive": "box", "extents": [1.0, 1.5, 1.0],
                           "translate": list(box_at)}])


@pytest.mark.parametrize("gbuffer", ["raster", "compute"])
def test_gpu_gbuffer_agrees_with_primary_hits(ctx, gbuffer):
    sc = _small_scene(gbuffer=gbuffer)
    out = _render_gbuffer(ctx, sc)
    got = primary.check_gbuffer(sc, out["position"])
    assert got["agree_fraction"] >= 0.995, got
    # the twin: the same G-buffer against a scene whose box has moved by 0.5 disagrees
    moved = primary.check_gbuffer(_small_scene(box_at=(3.0, 0.75, -0.5)), out["position"])
    assert moved["agree_fraction"] < 0.99 and moved["disagree_count"] > 100


@pytest.mark.parametrize("shift", [0.0, 1e4])
def test_gpu_gbuffer_off_surface_error_is_covered_by_the_offset(ctx, shift):
    t = np.array([shift, shift, shift]) + [0.3, 0.7, 0.1]
    rot = [10.0, 0.0, 6.0]
    sc = scene(camera={"position": list(t + [3.0, 8.0, 9.0]), "target": list(t)},
               render={"width": 128, "height": 96}, light=directional(30.0, 40.0),
               objects=[{"primitive": "plane", "size": [30.0, 30.0], "rotate_deg": rot,
                         "translate": list(t)},
                        {"primitive": "sphere", "translate": list(t + [0.0, 2.5, 0.0])}])
    out = _render_gbuffer(ctx, sc)
    ref = primary.primary_hits(sc, sc.config.camera, 128, 96)
    plane = (ref["prim_id"] >= 0) & (ref["prim_id"] < 2) & np.isfinite(out["position"][..., 0])
    n = rotation_matrix_deg(rot) @ [0.0, 1.0, 0.0]
    off_surface = np.abs((out["position"][plane].astype(np.float64) - t) @ n)
    offset = shadows.shadow_ray_offset(sc, out["position"][plane])
    assert plane.sum() > 5000
    assert np.all(off_surface < offset / 4), np.max(off_surface / offset)
    gpu = shadows.hard_shadows(sc, out["position"], out["normal"])
    cpu = shadows.hard_shadows(sc, ref["position"].astype(np.float32),
                               ref["normal"].astype(np.float32))
    assert (gpu != cpu).mean() < 0.005
    # lit plane pixels far from the sphere's shadow are lit in the GPU-fed reference
    light = np.asarray(sc.config.light.direction)
    far = plane & (line_distance(ref["position"], t + [0.0, 2.5, 0.0], light) > 1.3)
    assert far.sum() > 5000 and gpu[far].sum() == 0


# --------------------------------------------------------------------------------------------
# soft shadows


def test_cone_directions_are_stratified_and_uniform_over_the_solid_angle():
    rng = np.random.default_rng(5)
    axis = rng.normal(size=(3000, 3))
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    aperture = 24.0
    d = shadows.cone_directions(axis, aperture, 16, rng)
    assert d.shape == (16, 3000, 3)
    np.testing.assert_allclose(np.linalg.norm(d, axis=-1), 1.0, atol=1e-12)
    cos = np.einsum("skc,kc->sk", d, axis)
    cos_max = math.cos(math.radians(aperture / 2))
    assert cos.min() >= cos_max - 1e-12 and cos.max() <= 1 + 1e-12
    # 4 x 4 strata: sample i*4+j has cos theta in cell i ...
    cell = np.floor((1 - cos) / (1 - cos_max) * 4).clip(0, 3)
    np.testing.assert_array_equal(cell, np.repeat(np.arange(4), 4)[:, None] * np.ones((1, 3000)))
    # ... and phi in cell j (relative to sample j = 0 of its row: within one cell width)
    t, s = shadows._orthonormal_basis(axis)
    phi = np.arctan2(np.einsum("skc,kc->sk", d, s), np.einsum("skc,kc->sk", d, t))
    for i in range(4):
        rel = ((phi[4 * i:4 * i + 4] - phi[4 * i]) % (2 * np.pi)) / (np.pi / 2)
        assert np.all(np.abs(rel - np.arange(4)[:, None]) < 1)
    # uniform over the solid angle: cos theta uniform on [cos_max, 1]
    hist = np.histogram(cos, bins=8, range=(cos_max, 1))[0] / cos.size
    np.testing.assert_allclose(hist, 1 / 8, atol=0.01)
    # and no preferred azimuth: in each axis's frame the off-axis part averages to zero
    assert abs(np.einsum("skc,kc->sk", d, t).mean()) < 0.005
    assert abs(np.einsum("skc,kc->sk", d, s).mean()) < 0.005


def test_soft_shadows_of_a_half_plane_match_the_closed_form_penumbra():
    # an occluding half-plane x < 0 at height h, light straight up, cone of full angle 20 deg
    h, aperture = 2.0, 20.0
    sc = triangle_scene(quad(-20, 20, 0.0, -20, 20) + quad(-20, 0, h, -20, 20))
    xs = np.linspace(-0.7, 0.7, 29)
    zs = np.linspace(-5, 5, 200)
    x, z = np.meshgrid(xs, zs)
    pos = np.stack([x, np.zeros_like(x), z], axis=-1)
    nrm = np.broadcast_to([0.0, 1.0, 0.0], pos.shape)
    got = shadows.soft_shadows(sc, pos, nrm, aperture_deg=aperture, rays_per_pixel=16, seed=1)
    # closed form: the direction (sin t cos p, cos t, sin t sin p) reaches y = h at
    # x + h tan t cos p: occluded where that is < 0; cos t uniform, p uniform
    cos_max = math.cos(math.radians(aperture / 2))
    ct = 1 - (np.arange(20000) + 0.5) / 20000 * (1 - cos_max)
    tan_t = np.sqrt(1 - ct**2) / ct
    c = np.clip(-xs[:, None] / (h * tan_t[None, :]), -1, 1)
    truth = (1 - np.arccos(c) / np.pi).mean(axis=1)
    np.testing.assert_allclose(got.mean(axis=0), truth, atol=0.02)
    assert (got[:, xs < -h * math.tan(math.radians(aperture / 2)) - 0.05] == 1).all()
    assert (got[:, xs > h * math.tan(math.radians(aperture / 2)) + 0.05] == 0).all()
    # seeded: the same seed repeats exactly, another seed differs in the penumbra
    again = shadows.soft_shadows(sc, pos, nrm, aperture_deg=aperture, rays_per_pixel=16, seed=1)
    other = shadows.soft_shadows(sc, pos, nrm, aperture_deg=aperture, rays_per_pixel=16, seed=2)
    np.testing.assert_array_equal(got, again)
    assert (got != other).any()


def _half_plane_penumbra(xs, h, half_angle_rad):
    """The closed form of the half-plane test above: the occluded fraction of a cone of this
    half angle, uniform over its solid angle, at offsets ``xs`` from the edge's shadow."""
    cos_max = math.cos(half_angle_rad)
    ct = 1 - (np.arange(20000) + 0.5) / 20000 * (1 - cos_max)
    tan_t = np.sqrt(1 - ct**2) / ct
    c = np.clip(-np.asarray(xs)[:, None] / (h * tan_t[None, :]), -1, 1)
    return (1 - np.arccos(c) / np.pi).mean(axis=1)


def test_the_soft_reference_is_the_lights_own_disc():
    """Without an aperture the cone is the light's (issue 26): a sun of 20 degrees gives the
    closed-form penumbra of a 20 degree cone, exactly the rays an explicit 20 degrees traces;
    the twin, the sun's default 0.53 degrees, has almost no penumbra there."""
    h = 2.0
    tris = quad(-20, 20, 0.0, -20, 20) + quad(-20, 0, h, -20, 20)
    xs = np.linspace(-0.7, 0.7, 29)
    x, z = np.meshgrid(xs, np.linspace(-5, 5, 200))
    pos = np.stack([x, np.zeros_like(x), z], axis=-1)
    nrm = np.broadcast_to([0.0, 1.0, 0.0], pos.shape)
    wide = triangle_scene(tris, light={"type": "directional", "direction": [0.0, 1.0, 0.0],
                                       "angular_diameter_deg": 20.0})
    got = shadows.soft_shadows(wide, pos, nrm, rays_per_pixel=16, seed=1)
    np.testing.assert_array_equal(
        got, shadows.soft_shadows(wide, pos, nrm, aperture_deg=20.0, rays_per_pixel=16, seed=1))
    truth = _half_plane_penumbra(xs, h, math.radians(10.0))
    np.testing.assert_allclose(got.mean(axis=0), truth, atol=0.02)
    sun = triangle_scene(tris)   # BASE's light: no size given, the sun's
    narrow = shadows.soft_shadows(sun, pos, nrm, rays_per_pixel=16, seed=1).mean(axis=0)
    assert np.abs(narrow - truth).max() > 0.3
    assert ((narrow > 0) & (narrow < 1)).sum() <= 3   # a penumbra 0.02 wide: one column


def test_a_spherical_point_lights_penumbra_is_its_disc_from_each_point():
    """A point light of radius r at height H over the half-plane's edge: each ground point sees
    a disc of half angle asin(r / d), so the penumbra is that cone's; rays stop at the light's
    near surface; a zero radius traces one ray a pixel and gives the hard shadows."""
    h, height, radius = 2.0, 40.0, 4.0
    tris = quad(-20, 20, 0.0, -20, 20) + quad(-20, 0, h, -20, 20)
    xs = np.linspace(-0.5, 0.5, 21)
    x, z = np.meshgrid(xs, np.linspace(-0.5, 0.5, 200))
    pos = np.stack([x, np.zeros_like(x), z], axis=-1)
    nrm = np.broadcast_to([0.0, 1.0, 0.0], pos.shape)
    light = {"type": "point", "position": [0.0, height, 0.0], "radius": radius}
    sc = triangle_scene(tris, light=light)
    got = shadows.soft_shadows(sc, pos, nrm, rays_per_pixel=64, seed=3)
    # over these few units the distance to the light is height to within 0.02 %
    truth = _half_plane_penumbra(xs, h, math.asin(radius / height))
    np.testing.assert_allclose(got.mean(axis=0), truth, atol=0.03)
    # the twin: as a point, its penumbra is gone (and one ray a pixel is the hard shadow)
    point = triangle_scene(tris, light={**light, "radius": 0.0})
    hard = shadows.hard_shadows(point, pos, nrm)
    calls = []
    embree = EmbreeScene(point)
    real = embree.occluded
    embree.occluded = lambda *a: calls.append(len(a[0])) or real(*a)
    np.testing.assert_array_equal(
        shadows.soft_shadows(point, pos, nrm, rays_per_pixel=64, embree=embree), hard)
    assert calls == [pos.shape[0] * pos.shape[1]]
    # an occluder inside the sphere, beyond its surface along every ray of the cone (0.1 below
    # its centre: the rim rays meet the sphere sqrt(d^2 - r^2) = 39.8 out, the plane 40.1 out),
    # does not shadow; one between the point and the sphere does
    inside = triangle_scene(quad(-20, 20, 0.0, -20, 20) + quad(-20, 20, height - 0.1, -20, 20),
                            light=light)
    assert not shadows.soft_shadows(inside, pos, nrm, rays_per_pixel=4).any()
    # a plane 3 below the centre cuts the sphere: it is past the sphere's near point (36 out) on
    # the axis and before its surface (up to 39.8 out) near the rim, so part of the disc is
    # hidden (a length of d - r for every ray would see none of it: the twin)
    cut = shadows.soft_shadows(triangle_scene(
        quad(-20, 20, 0.0, -20, 20) + quad(-20, 20, height - 3.0, -20, 20), light=light),
        pos, nrm, rays_per_pixel=16)
    assert 0.05 < float(np.mean(cut)) < 0.95
    assert shadows.soft_shadows(triangle_scene(
        quad(-20, 20, 0.0, -20, 20) + quad(-20, 20, height - 5.0, -20, 20), light=light),
        pos, nrm, rays_per_pixel=4).all()


def test_soft_shadows_with_zero_aperture_are_the_hard_shadows():
    sc = scene(light=directional(30.0, 10.0),
               objects=[PLANE, {"primitive": "sphere", "translate": [0, 1.5, 0]}])
    pos, nrm = ground_grid(3.0, 0.1)
    hard = shadows.hard_shadows(sc, pos, nrm)
    soft = shadows.soft_shadows(sc, pos, nrm, aperture_deg=0.0, rays_per_pixel=3)
    np.testing.assert_array_equal(soft, hard.astype(np.float32))
    assert hard.any()


# --------------------------------------------------------------------------------------------
# throughput is recorded (the figure itself belongs to a benchmark)


def test_rays_per_second_is_recorded():
    sc = scene(objects=[PLANE, {"primitive": "sphere", "translate": [0, 1.5, 0]}])
    embree = EmbreeScene(sc)
    assert embree.last_rays_per_second is None
    pos, nrm = ground_grid(3.0, 0.1)
    shadows.hard_shadows(sc, pos, nrm, embree=embree)
    assert embree.last_rays_per_second > 0


# --------------------------------------------------------------------------------------------
# the cache


@pytest.fixture
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv("CVCTS_CACHE_DIR", str(tmp_path / "cache"))
    return tmp_path / "cache"


def test_cached_hits_and_misses(cache):
    calls = []

    def compute():
        calls.append(1)
        return np.arange(len(calls) + 3, dtype=np.float32)

    parts = {"a": np.arange(4.0), "light": scene().config.light, "n": 3, "x": 0.1}
    first = store.cached("demo", parts, compute)
    again = store.cached("demo", dict(parts), compute)
    assert len(calls) == 1 and np.array_equal(first, again) and again.dtype == np.float32
    assert len(list((cache / "demo").glob("*.cache"))) == 1
    changes = [{"a": np.arange(4.0) + [0, 0, 0, 1e-12]}, {"a": np.arange(4.0).astype(np.float32)},
               {"a": np.arange(4.0).reshape(2, 2)}, {"n": 4}, {"x": 0.1 + 1e-16},
               {"light": scene(light=directional(1.0)).config.light}, {"extra": None}]
    for change in changes:
        store.cached("demo", {**parts, **change}, compute)
    assert len(calls) == 1 + len(changes)
    store.cached("other", parts, compute)  # another kind
    assert len(calls) == 2 + len(changes)


def test_cache_key_holds_the_code_version_and_survives_damage(cache, monkeypatch):
    calls = []

    def compute():
        calls.append(1)
        return np.ones(3)

    store.cached("demo", {"k": 1}, compute)
    monkeypatch.setattr(store, "TRACER_VERSION", "raytrace-test")
    store.cached("demo", {"k": 1}, compute)
    assert len(calls) == 2
    for f in (cache / "demo").glob("*.cache"):
        f.write_bytes(b"not an npy file")
    assert np.array_equal(store.cached("demo", {"k": 1}, compute), np.ones(3)) and len(calls) == 3
    assert np.array_equal(store.cached("demo", {"k": 1}, compute), np.ones(3)) and len(calls) == 3


def test_cache_dir_default(monkeypatch, tmp_path):
    monkeypatch.delenv("CVCTS_CACHE_DIR", raising=False)
    monkeypatch.setenv("HOME", str(tmp_path))
    assert store.cache_dir() == tmp_path / ".cache" / "cvcts_eval"


def test_hard_and_soft_shadows_cached(cache, monkeypatch):
    sc = scene(light=directional(20.0),
               objects=[PLANE, {"primitive": "sphere", "translate": [0, 1.5, 0]}])
    pos, nrm = ground_grid(2.0, 0.1)
    pos32, nrm32 = pos.astype(np.float32), nrm.astype(np.float32)
    calls = []
    real_hard, real_soft = shadows.hard_shadows, shadows.soft_shadows
    monkeypatch.setattr(shadows, "hard_shadows",
                        lambda *a, **k: calls.append("h") or real_hard(*a, **k))
    monkeypatch.setattr(shadows, "soft_shadows",
                        lambda *a, **k: calls.append("s") or real_soft(*a, **k))

    hard = shadows.hard_shadows_cached(sc, pos32, nrm32)
    np.testing.assert_array_equal(hard, real_hard(sc, pos32, nrm32))
    assert hard.dtype == np.uint8
    shadows.hard_shadows_cached(sc, pos32, nrm32)
    assert calls == ["h"]
    moved = pos32.copy()
    moved[3, 3, 0] += 1e-3
    other_light = scene(light=directional(25.0), objects=[PLANE, {"primitive": "sphere",
                                                                  "translate": [0, 1.5, 0]}])
    other_geometry = scene(light=directional(20.0), objects=[PLANE, {
        "primitive": "sphere", "translate": [0, 1.5000001, 0]}])
    shadows.hard_shadows_cached(sc, moved, nrm32)
    shadows.hard_shadows_cached(other_light, pos32, nrm32)
    shadows.hard_shadows_cached(other_geometry, pos32, nrm32)
    shadows.hard_shadows_cached(sc, pos32, nrm32, offset_scale=(2.0, 2.0**-16))
    shadows.hard_shadows_cached(sc, pos, nrm)  # float64 positions: other bytes
    assert calls == ["h"] * 6

    soft = shadows.soft_shadows_cached(sc, pos32, nrm32, aperture_deg=5.0, rays_per_pixel=4)
    np.testing.assert_array_equal(soft, real_soft(sc, pos32, nrm32, aperture_deg=5.0,
                                                  rays_per_pixel=4))
    shadows.soft_shadows_cached(sc, pos32, nrm32, aperture_deg=5.0, rays_per_pixel=4)
    assert calls.count("s") == 1
    shadows.soft_shadows_cached(sc, pos32, nrm32, aperture_deg=5.0, rays_per_pixel=4, seed=1)
    shadows.soft_shadows_cached(sc, pos32, nrm32, aperture_deg=5.0, rays_per_pixel=9)
    shadows.soft_shadows_cached(sc, pos32, nrm32, aperture_deg=6.0, rays_per_pixel=4)
    assert calls.count("s") == 4


def test_primary_hits_cached(cache):
    sc = scene(objects=[PLANE, {"primitive": "sphere", "translate": [0, 1.0, 0]}])
    direct = primary.primary_hits(sc, sc.config.camera, 40, 30)
    for _ in range(2):
        got = primary.primary_hits_cached(sc, sc.config.camera, 40, 30)
        for k in direct:
            np.testing.assert_array_equal(got[k], direct[k])
    assert len(list((cache / "primary_hits").glob("*.cache"))) == 1
    primary.primary_hits_cached(sc, sc.config.camera, 40, 31)
    assert len(list((cache / "primary_hits").glob("*.cache"))) == 2
