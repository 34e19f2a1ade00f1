"""Issue 10's numerical stress suite (cvcts_eval/stress/) at llvmpipe's size: each check and its
discriminating twin (the feature that makes it hold, turned off)."""

from __future__ import annotations

import json
import math
import subprocess
import sys
import zipfile

import numpy as np
import pytest

import cvcts_eval.methods.cvcts.passes.voxelize as voxelize
from cvcts_eval import methods, stress
from cvcts_eval.cli import main
from cvcts_eval.compare import compare_scene
from cvcts_eval.methods.csm.csm_math import fit_cascades
from cvcts_eval.methods.cvcts.cascades import build_cascades, select_cascade
from cvcts_eval.scene import load_scene

from _scenes import ROOT

KEYS = ("iou", "mismatch", "false_lit", "false_shadow")


def _rows(case, **kw):
    return stress.run_case(case, stress.QUICK, **kw)


def _of(rows, method, **match):
    (row,) = [r for r in rows if r["method"] == method and all(r[k] == v for k, v in match.items())]
    return row


# -- the methods: the registry's, a third one included ----------------------------------------

@pytest.fixture
def toy_registered(monkeypatch):
    """A third method added the way the README says: one module (tests/_toy_method.py) and one
    registry line; nothing in cvcts_eval.stress changes."""
    monkeypatch.syspath_prepend(str(ROOT / "tests"))
    monkeypatch.setitem(methods.REGISTRY, "toy", "_toy_method")


def _job_methods(job) -> tuple:
    return tuple(job.methods) if hasattr(job, "methods") else (job.method,)


def test_a_third_method_joins_every_case_that_needs_nothing_of_it(toy_registered):
    """The toy method, registered and nothing else changed, is planned in every case that varies
    none of a method's own settings (scale, far-origin, the elevation's defaults, the moving
    camera) and in none of those that vary a setting it does not export (its thin wall, seams,
    grazing remedies, snapping); cvcts and csm keep exactly their frames."""
    planned = {name: [_job_methods(j) for j in case.run(stress.QUICK)]
               for name, case in stress.CASES.items()}
    with_toy = {name: {m for ms in jobs for m in ms} for name, jobs in planned.items()}
    assert {n for n, ms in with_toy.items() if "toy" in ms} == {"scale", "far-origin",
                                                               "elevation", "camera-path"}
    assert {ms for ms in planned["elevation"] if "toy" in ms} == {("cvcts", "csm", "toy")}
    assert ("cvcts",) in planned["elevation"]                  # its remedies: its own
    assert all(ms == ("cvcts",) for ms in planned["thin-wall"])
    assert {ms for ms in planned["seams"]} == {("cvcts",), ("csm",)}
    assert "render.width=96" in stress.QUICK


def test_without_its_registry_line_no_case_plans_the_third_method():
    """The twin: the same cases without the registry line plan cvcts and csm only."""
    found = {m for case in stress.CASES.values() for job in case.run(stress.QUICK)
             for m in _job_methods(job)}
    assert found == {"cvcts", "csm"}


def test_a_third_method_is_scored_and_reported_by_the_suite(ctx, toy_registered):
    """A tiny render: the scale case scores the toy (it shadows nothing: no false shadow, all of
    the true shadow false lit) beside cvcts and csm, and the page and headlines report it."""
    rows = _rows("scale", scales=(1e-3, 1.0))
    assert [r["method"] for r in rows] == ["cvcts", "csm", "toy"] * 2
    toy = [r for r in rows if r["method"] == "toy"]
    assert all(r["false_shadow"] == 0 and r["false_lit_of_shadow"] == 1.0 for r in toy)
    page = stress.index_markdown({"size": "quick", "overrides": list(stress.QUICK),
                                  "renderer": "x", "rows": rows})
    assert "| 0.001 | toy |" in page
    assert any(h.startswith("scale: toy's mismatch moves by at most")
               for h in stress.headlines(rows))


# -- scale -----------------------------------------------------------------------------------

@pytest.mark.parametrize("path", [stress.BOX, ROOT / "scenes" / "dragon_plane.toml"],
                         ids=["box_plane", "dragon_plane"])
@pytest.mark.parametrize("s", [1e-3, 1e3])
def test_scaled_overrides_scale_the_geometry_and_the_settings(path, s):
    base = load_scene(path, [])
    scaled = load_scene(path, stress.scaled_overrides(base.config, s))
    np.testing.assert_allclose(scaled.vertices, base.vertices * s, rtol=1e-9, atol=1e-12 * s)
    c, b = scaled.config, base.config
    assert math.isclose(c.cvcts.cascade_size, b.cvcts.cascade_size * s, rel_tol=1e-12)
    assert math.isclose(c.camera.near, b.camera.near * s, rel_tol=1e-12)
    assert math.isclose(c.csm.resolved_max_distance(), b.csm.resolved_max_distance() * s,
                        rel_tol=1e-12)


def test_a_scaled_scene_scores_as_at_scale_one(ctx):
    """box_plane scaled by 1e-3 and 1e3, its settings alike: the reference and both methods'
    scores equal those at scale 1 (measured: equal to the last digit; before the voxelizer
    snapped its vertices and CSM's rounding became relative, CVCTS's IoU was 0.727 at 1e-3
    against 0.772, CSM's 0.934 and 0.985 against 0.996)."""
    rows = _rows("scale")
    for method in ("cvcts", "csm"):
        one = _of(rows, method, scale=1.0)
        assert one["reference_pixels"] > 100
        for s in (1e-3, 1e3):
            other = _of(rows, method, scale=s)
            assert other["reference_pixels"] == one["reference_pixels"]
            for key in KEYS:
                assert abs(other[key] - one[key]) <= 5e-4, (method, s, key, other[key], one[key])


def test_twin_without_vertex_snapping_a_small_scene_voxelizes_otherwise(ctx, monkeypatch):
    """The raster voxelizer (the cone's), where the snap matters: with it the scene at 1e-3
    scores as at 1; the twin, the grid snap off, lets the box's faces, which lie on voxel
    planes, fall on either side by float32 rounding at 1e-3 (measured: IoU 0.727 against
    0.772). (The defaults' compute voxelizer scores alike with or without it.)"""
    size = (*stress.QUICK, "cvcts.voxelization=raster")
    for snap, differs in ((voxelize.GRID_SNAP, False), (0, True)):
        monkeypatch.setattr(voxelize, "GRID_SNAP", snap)
        rows = stress.run_case("scale", size, scales=(1e-3, 1.0))
        small, one = _of(rows, "cvcts", scale=1e-3), _of(rows, "cvcts", scale=1.0)
        assert (abs(small["mismatch"] - one["mismatch"]) > 5e-4) is differs, snap


# -- far from the origin ---------------------------------------------------------------------

def test_far_from_the_origin_the_scores_hold_and_beyond_the_bound_it_is_refused(ctx):
    rows = _rows("far-origin", shifts=(0.0, 1e9, 1e13))
    for method in ("cvcts", "csm"):
        for key in KEYS:
            assert abs(_of(rows, method, shift=1e9)[key] - _of(rows, method, shift=0.0)[key]) <= 5e-4
    (refused,) = [r for r in rows if r["status"] == "refused"]
    assert refused["shift"] == 1e13 and "1e+12" in refused["reason"]


# -- light elevation -------------------------------------------------------------------------

def _acne(elevations, *extra):
    return [r for e in elevations
            for r in stress.score(stress.PLANE, [*stress.QUICK, *stress.ONE_FRAME,
                                                 f"light.direction={stress.vec(stress.sun(e))}",
                                                 *extra], elevation_deg=e)]


def test_no_acne_on_a_bare_plane_at_5_degrees_and_above(ctx):
    rows = _acne((90.0, 45.0, 15.0, 5.0))
    assert len(rows) == 8
    for r in rows:
        assert r["reference_pixels"] == 0 and r["false_shadow"] == 0, r


@pytest.mark.parametrize("method,off", [
    ("cvcts", ["cvcts.start_bias_voxels=0", "cvcts.start_slope_voxels=0",
               "cvcts.light_bias_voxels=0"]),
    ("csm", ["csm.depth_bias_texels=0", "csm.slope_bias_texels=0", "csm.normal_offset_texels=0"]),
])
def test_twin_without_its_bias_each_method_shadows_the_bare_plane(ctx, method, off):
    """The twin: CVCTS (the DDA) without any offset of its ray's start, along the normal (nor
    its slope) and along the light, shadows the whole plane at 5 degrees (measured 100%; the
    light's alone keeps it lit); CSM without its biases about half of it."""
    (row,) = [r for r in _acne((5.0,), *off) if r["method"] == method]
    assert row["false_shadow"] > 0.3


def test_under_a_grazing_sun_cvcts_leaves_the_plane_lit_and_keeps_the_shadow(ctx):
    """At 2 degrees CVCTS's defaults (the DDA on voxels cut to their bricks' surface bounds)
    leave the bare plane lit and keep the standing box's shadow, with little false shadow
    (measured 2.2% of the view); the twin, no offset of the ray's start, shadows the whole
    plane. Without the slope of the normal offset (half a voxel only) the plane stays lit but
    the ground beside the box's foot is shadowed (measured 20%: a ray from the ground that
    starts inside the ground's voxels is stopped where the wall's bricks hold the ground too,
    their bounds holding both). The cone at its defaults leaves the
    plane lit (issue 26: samples under 1.5 voxels above the tangent plane read unfiltered) and
    its twin, nearest_height_voxels = 0, shadows it whole; a long skip along the light
    (light_bias_max_voxels = 32) leaves the plane lit by stepping over the box too (measured
    89% of its shadow lit)."""
    rows = stress.run_case("elevation", stress.QUICK, elevations=(2.0,), grazing=(2.0,))
    row = {(r["scene"], r["method"], r["setting"]): r for r in rows}
    assert row["plane", "csm", "defaults"]["false_shadow"] == 0
    for fix in ("defaults", "tracer=cone"):
        assert row["plane", "cvcts", fix]["false_shadow"] == 0
        box = row["standing_box", "cvcts", fix]
        assert box["reference_pixels"] > 300 and box["false_lit_of_shadow"] < 0.02
        assert box["false_shadow"] < 0.04, fix
    for twin in ("start_bias_voxels=0 start_slope_voxels=0 light_bias_voxels=0",
                 "tracer=cone nearest_height_voxels=0"):
        assert row["plane", "cvcts", twin]["false_shadow"] > 0.9, twin
    assert row["plane", "cvcts", "start_slope_voxels=0"]["false_shadow"] == 0
    assert row["standing_box", "cvcts", "start_slope_voxels=0"]["false_shadow"] > 0.1
    skip = "tracer=cone light_bias_max_voxels=32"
    assert row["plane", "cvcts", skip]["false_shadow"] == 0
    assert row["standing_box", "cvcts", skip]["false_lit_of_shadow"] > 0.5


def test_sun_vectors_are_unit_and_at_their_elevation():
    for e in (90.0, 45.0, 5.0, 1.0):
        v = np.array(stress.sun(e, 30.0))
        assert math.isclose(np.linalg.norm(v), 1.0, rel_tol=1e-12)
        assert math.isclose(math.degrees(math.asin(v[1])), e, abs_tol=1e-9)


# -- thin walls ------------------------------------------------------------------------------

def test_conservative_voxels_hold_a_tilted_tenth_of_a_voxel_wall_and_plain_raster_leaks(ctx):
    """A wall a tenth of a finest voxel thick, tilted in every axis (35/45/35 degrees), centred in
    a voxel, in the finest and the coarsest cascade: the conservative and compute voxelizers let
    no light through it away from its shadow's edges, traced by the defaults' DDA (compute on
    bricks with their surface bounds) and by the cone; plain rasterization (the twin:
    conservative coverage off) leaks, through the cone 2.6% and 7.6% of the shadow's interior
    (measured on llvmpipe; through the DDA, which reads every voxel the ray crosses, a pixel or
    two: 0.2%). Square to the light, the same wall does not leak even rasterized: its faces
    project whole onto their dominant axis."""
    kw = dict(thicknesses=(0.1,), orientations=((35.0, 45.0, 35.0), (0.0, 0.0, 0.0)),
              cascades=(0, 2), phases=(0.5,))
    rows = _rows("thin-wall", variants=(("conservative", "r8"), ("compute", "bricks")), **kw)
    cone = stress.run_case("thin-wall", (*stress.QUICK, "cvcts.tracer=cone"),
                           variants=(("compute", "bricks"), ("raster", "r8")), **kw)
    leak = {(r["variant"], r["orientation"], r["cascade"]): r["leak"] for r in rows}
    by_cone = {(r["variant"], r["orientation"], r["cascade"]): r["leak"] for r in cone}
    assert all(r["leak_pixels"] > 300 and r["in_cascade"] == 1.0 for r in rows + cone)
    for k in (0, 2):
        assert leak["conservative", "35/45/35", k] == 0 and leak["compute", "35/45/35", k] == 0
        assert by_cone["compute", "35/45/35", k] == 0
        assert by_cone["raster", "35/45/35", k] > 0.01
        assert by_cone["raster", "0/0/0", k] == 0


def test_the_wall_is_measured_in_the_cascade_it_names(ctx):
    """Each frame's anchor puts the wall's shadow in the cascade its row names: every pixel of
    the shadow's interior started its cone there. The twin: the cascades centred on the scene's
    camera (what the suite did before) hold the wall in cascade 0 but its shadow on the ground
    in cascade 1 (the camera is 9 units up, the finest box 8 units a side from it)."""
    rows = _rows("thin-wall", thicknesses=(0.5,), orientations=((0.0, 45.0, 0.0),), phases=(0.0,),
                 variants=(("conservative", "r8"),))
    assert [(r["cascade"], r["in_cascade"]) for r in rows] == [(0, 1.0), (1, 1.0), (2, 1.0)]
    assert all(r["leak_pixels"] > 200 for r in rows)
    config = load_scene(stress.WALL, list(stress.QUICK)).config
    cv = config.cvcts
    lo, hi = stress.wall_region(config)
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1])
                        for z in (lo[2], hi[2])])
    for k in range(3):
        cascades = build_cascades(stress.wall_anchor(config, k), cv.cascade_size,
                                  cv.cascade_count, cv.cascade_resolution)
        assert set(select_cascade(corners, cascades).tolist()) == {k}
    at_camera = build_cascades(config.camera.position, cv.cascade_size, cv.cascade_count,
                               cv.cascade_resolution)
    assert set(select_cascade(corners[corners[:, 1] == 0.0], at_camera).tolist()) == {1}


@pytest.mark.parametrize("phase", [0.0, 0.5, 0.25])
def test_the_anchor_puts_the_walls_centre_at_its_phase_of_the_voxel_grid(phase):
    """With ``cvcts.snap = false`` the boxes are centred on the anchor, so the wall's centre lies
    ``phase`` of a voxel past a voxel boundary in every cascade. The twin: with snapping on
    (the default), the same anchors put it on a voxel plane whatever the phase asked."""
    config = load_scene(stress.WALL, list(stress.QUICK)).config
    cv = config.cvcts
    wall_x = config.objects[1].translate[0]
    for k in range(3):
        anchor = stress.wall_anchor(config, k, phase)
        for snap, expected in ((False, phase), (True, 0.0)):
            c = build_cascades(anchor, cv.cascade_size, cv.cascade_count, cv.cascade_resolution,
                               snap=snap)[k]
            assert math.isclose((wall_x - c.box_min[0]) / c.voxel_size % 1.0, expected,
                                abs_tol=1e-9)


def test_leak_onset_is_the_thinnest_wall_from_which_on_nothing_leaks():
    def row(t, leak):
        return {"status": "ok", "thickness_voxels": t, "leak": leak}

    assert stress.leak_onset([row(0.1, 0.2), row(0.5, 0.0), row(1.0, 0.004), row(2.0, 0.0)]) == 0.5
    assert stress.leak_onset([row(0.1, 0.0), row(2.0, 0.0)]) == 0.1
    assert stress.leak_onset([row(0.1, 0.0), row(2.0, 0.05)]) is None
    # two phases of one thickness: the worse counts, in either order
    two = [row(0.1, 0.2), row(0.5, 0.0), row(0.5, 0.03), row(1.0, 0.0), row(1.0, 0.0)]
    assert stress.leak_onset(two) == 1.0 and stress.leak_onset(two[::-1]) == 1.0


# -- the command -----------------------------------------------------------------------------

def test_stress_command_writes_the_rows_figures_and_page(ctx, tmp_path, capsys):
    out = tmp_path / "stress"
    assert main(["stress", "--out", str(out), "--case", "scale", "--quiet"]) == 0
    doc = json.loads((out / "stress.json").read_text())
    assert {r["case"] for r in doc["rows"]} == {"scale"} and len(doc["rows"]) == 6
    assert (out / "scale.png").stat().st_size > 1000
    page = (out / "index.md").read_text()
    assert "![scale](scale.png)" in page and "| 0.001 | cvcts |" in page
    assert "scale: cvcts's mismatch moves by at most 0.000" in capsys.readouterr().out


@pytest.mark.parametrize("argv,needle", [
    (["--case", "nonsense"], "unknown stress case"),
    (["--case", "scale", "--out", "FILE"], "exists and is not a folder"),
])
def test_stress_command_refuses_bad_arguments_in_one_line(tmp_path, capsys, argv, needle):
    (tmp_path / "FILE").write_text("x")
    argv = [a.replace("FILE", str(tmp_path / "FILE")) for a in argv]
    if "--out" not in argv:
        argv += ["--out", str(tmp_path / "o")]
    assert main(["stress", *argv]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and needle in err[0]
    assert not (tmp_path / "o").exists()


# -- camera path -----------------------------------------------------------------------------

def test_sub_voxel_moves_of_the_cascades_flicker_nowhere_and_without_snapping_they_do(ctx):
    """The view fixed, the cascades' anchor moved by 0.1 finest voxel four times: with snapping
    no pixel changes, at the defaults and with the cone; the twin, snapping off, changes some of
    the cone's (measured 0.02% to 0.4% a frame). (The defaults' DDA on voxels cut to their
    surface bounds measured no change unsnapped either, on this path: the bounds, not the
    grid's phase, place the shadow's edge.)"""
    rows = _rows("camera-path", segments=(stress.PATH[0],))
    cone = stress.run_case("camera-path", (*stress.QUICK, "cvcts.tracer=cone"),
                           segments=(stress.PATH[0],))
    for rows, twin in ((rows, False), (cone, True)):
        on = [r["flicker"] for r in rows if r["mode"] == "cascades" and r["snap"]]
        off = [r["flicker"] for r in rows if r["mode"] == "cascades" and not r["snap"]]
        assert len(on) == len(off) == 4
        assert on == [0.0] * 4
        if twin:
            assert max(off) > 0
    view = [r for r in rows if r["mode"] == "view"]
    assert {r["method"] for r in view} == {"cvcts", "csm"}
    assert all(r["flicker"] is not None and r["flicker"] < 0.05 for r in view)


def test_flicker_counts_changes_only_where_the_truth_held():
    a = (np.array([True, False, True, False]), np.array([True, True, True, False]))
    b = (np.array([False, False, True, True]), np.array([True, True, True, True]))
    assert stress.flicker(a, b) == pytest.approx(1 / 3)
    truth_a, truth_b = np.array([True, False, True, False]), np.array([False, False, True, False])
    assert stress.flicker(a, b, truth_a, truth_b) == 0.0   # the one change is the truth's own


def test_path_cameras_move_by_voxels_and_turn_by_degrees():
    config = load_scene(stress.BOX, list(stress.QUICK)).config
    voxel = config.cvcts.cascade_size / config.cvcts.cascade_resolution
    moves = stress.path_cameras(config, ("m", 1.5, 2, "move"))
    step = np.subtract(moves[1][0], moves[0][0])
    assert math.isclose(np.linalg.norm(step), 1.5 * voxel * np.linalg.norm(stress.PATH_DIRECTION))
    np.testing.assert_allclose(np.subtract(moves[1][1], moves[0][1]), step)
    turns = stress.path_cameras(config, ("t", 0.5, 2, "turn"))
    d0, d1 = (np.subtract(t, p) for p, t in turns[:2])
    h0, h1 = d0[[0, 2]], d1[[0, 2]]   # about the vertical: the horizontal part turns, y stays
    cos = h0 @ h1 / np.linalg.norm(h0) / np.linalg.norm(h1)
    assert math.isclose(math.degrees(math.acos(min(cos, 1.0))), 0.5, rel_tol=1e-6)
    assert math.isclose(d0[1], d1[1]) and turns[0][0] == turns[1][0]


# -- cascade seams and blending --------------------------------------------------------------

def test_cascade_blending_removes_the_seam_and_changes_nothing_outside_its_band(ctx):
    """A fence's shadow across the cascade boundaries: without blending CVCTS's mismatch steps
    up across the boundary (measured +1.18 points, IoU -0.12, at 256 x 256 and 3 x 128^3); with
    cascade_blend 0.1 the step is under half of that (measured +0.29 points: the band ramps from
    one cascade's shadow to the next one's); pixels outside the band are bit-identical."""
    rows = _rows("seams", blends={"cvcts": (0.0, 0.1)})
    off = [r for r in rows if r["blend"] == 0.0]
    on = [r for r in rows if r["blend"] == 0.1]
    jump_off, jump_on = stress.seam_jump(off), stress.seam_jump(on)
    assert jump_off > 0.005                        # the twin: the seam is there without blending
    assert abs(jump_on) < 0.5 * jump_off
    band = 0.1 * 128                               # voxels: cascade_blend x cascade_resolution
    for a, b in zip(off, on):
        if a["bin_hi"] <= -band - 1 or a["bin_lo"] >= 0:
            assert (a["pixels"], a["iou"], a["mismatch"]) == (b["pixels"], b["iou"], b["mismatch"])


def test_seam_distance_is_signed_in_voxels_of_the_finer_cascade():
    cascades = [{"center": [0.0, 0.0, 0.0], "size": 8.0, "voxel_size": 0.5},
                {"center": [0.0, 0.0, 0.0], "size": 16.0, "voxel_size": 1.0},
                {"center": [0.0, 0.0, 0.0], "size": 32.0, "voxel_size": 2.0}]
    p = np.array([[[3.0, 0.0, 0.0], [5.0, 0.0, 0.0], [7.5, 0.0, 0.0], [np.nan] * 3]])
    s = stress.seam_distance(p, cascades)
    np.testing.assert_allclose(s[0, :3], [-2.0, 2.0, -0.5])   # 1 inside c0; 1 out; 0.5 inside c1
    assert np.isnan(s[0, 3])


@pytest.mark.slow
def test_the_wheel_carries_the_stress_scenes(tmp_path):
    """An installed wheel finds the stress suite's scenes (and the dragon mesh the shipped scenes
    read) inside the package: ``cvcts-eval stress`` runs from a wheel, not only a checkout."""
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation",
                    "-q", "-w", str(tmp_path), str(ROOT)], check=True, capture_output=True)
    wheel = next(tmp_path.glob("cvcts_eval-*.whl"))
    names = set(zipfile.ZipFile(wheel).namelist())
    shipped = sorted(p.relative_to(ROOT).as_posix() for p in (ROOT / "scenes").rglob("*")
                     if p.is_file())
    assert "scenes/stress/thin_wall.toml" in shipped and "scenes/meshes/README.md" in shipped
    assert [rel for rel in shipped if f"cvcts_eval/{rel}" not in names] == []
    unpacked = tmp_path / "site"
    zipfile.ZipFile(wheel).extractall(unpacked)
    code = ("import sys; sys.path.insert(0, sys.argv[1]); from cvcts_eval import stress; "
            "from cvcts_eval.scene import load_scene; "
            "assert str(stress.WALL).startswith(sys.argv[1]), stress.WALL; "
            "print(load_scene(stress.WALL).config.name, load_scene(stress.BOX).config.name)")
    done = subprocess.run([sys.executable, "-c", code, str(unpacked)], capture_output=True,
                          text=True, cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    assert done.stdout.split() == ["thin_wall", "box_plane"]


@pytest.mark.parametrize("size", [stress.QUICK, stress.FULL], ids=["quick", "full"])
def test_every_case_builds_its_frames_at_both_sizes(size):
    """Every frame of every case is accepted by the scene reader at the small and the full size
    (no rendering), but the far-origin case's 1e13, which must be refused. At the full size the
    thin wall's dense R8 variants once asked for 3 cascades of 2048^3 (24 GB, over the memory
    budget) and stopped ``stress --full`` before its first frame."""
    refused = []
    for name, case in stress.CASES.items():
        for job in case.run(size):
            path = getattr(job, "path", stress.SEAMS)
            try:
                load_scene(path, list(job.overrides))
            except Exception as exc:   # noqa: BLE001 - any refusal is what is counted
                refused.append((name, str(exc)))
    assert [n for n, _ in refused] == ["far-origin"] and "1e+13" in refused[0][1]


def test_the_walls_light_scores_are_those_of_the_full_metrics(ctx):
    """mask_scores (the thin wall's scoring, no SSIM or FLIP) gives every one of SCORES exactly
    as compare's score_run does, on the same frame."""
    scene = load_scene(stress.WALL, [*stress.QUICK, *stress.ONE_FRAME,
                                     "objects.1.rotate_deg=[20.0,30.0,20.0]"])
    c = compare_scene(scene, soft_rays=0, voxel_truth=False, methods=("cvcts", "csm"))
    for m in ("cvcts", "csm"):
        light = stress.mask_scores(c.runs[m].buffers["shadow"], c.reference, c.gbuffer)
        assert {k: light[k] for k in stress.SCORES} == {k: c.metrics[m][k] for k in stress.SCORES}
        assert 0 < light["reference_shadowed"] and light["iou"] > 0.5


def test_depth_seam_distance_changes_sign_where_the_csm_pass_changes_cascade(ctx):
    """Every pixel depth_seam_distance puts before its nearest split (< 0) the CSM pass shaded from
    the finer cascade of that split, every pixel after it (> 0) from a coarser one; and CSM,
    without blending, shows no seam on the fence (the step across is 0 at 256 x 256 and
    1024^2 texels: its texels are far finer than the fence)."""
    scene = load_scene(stress.SEAMS, [*stress.QUICK, "render.width=256", "render.height=256",
                                      *stress.ONE_FRAME])
    c = compare_scene(scene, soft_rays=0, voxel_truth=False, methods=("csm",))
    cfg, st = scene.config, scene.config.csm
    cascades = fit_cascades(cfg.camera, 1.0, cfg.light.direction, scene.bounds,
                            count=st.cascade_count, split_lambda=st.split_lambda,
                            max_distance=st.resolved_max_distance(), resolution=st.resolution,
                            stable=st.stable)
    s = stress.depth_seam_distance(c.gbuffer["position"], cfg.camera, cascades)
    index = c.runs["csm"].buffers["cascade_index"]
    p = np.asarray(c.gbuffer["position"], np.float64)
    cam = np.asarray(cfg.camera.position)
    forward = np.subtract(cfg.camera.target, cam)
    depth = (p - cam) @ (forward / np.linalg.norm(forward))
    splits = np.stack([(depth - c.split_far) / c.texel_size for c in cascades[:-1]])
    nearest = np.argmin(np.where(np.isfinite(splits), np.abs(splits), np.inf), axis=0)
    sel = np.isfinite(s) & (np.abs(s) > 0.5) & (index >= 0)
    assert np.count_nonzero(sel & (s < 0)) > 1000 and np.count_nonzero(sel & (s > 0)) > 1000
    assert np.array_equal(index[sel] > nearest[sel], s[sel] > 0)
    rows = _rows("seams", blends={"csm": (0.0,)})
    assert stress.seam_jump(rows) == 0.0


def test_scaled_overrides_scale_a_point_lights_position_and_radius():
    """A spherical point light's radius is a length too (issue 26): scaled with its position, so
    the light subtends the same angle from the scaled scene."""
    from _scenes import config
    cfg = config(light={"type": "point", "position": [1.0, 8.0, 2.0], "radius": 0.5})
    over = dict(o.split("=", 1) for o in stress.scaled_overrides(cfg, 1e3))
    assert math.isclose(float(over["light.radius"]), 500.0, rel_tol=1e-12)
    assert [float(v) for v in over["light.position"].strip("[]").split(",")] == [1e3, 8e3, 2e3]
    assert "light.radius" not in dict(o.split("=", 1) for o in stress.scaled_overrides(
        config(), 1e3))   # a directional light has none
