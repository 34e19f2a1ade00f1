"""Sweeps: grid files, point expansion, validation before anything runs, resume, failure rows,
kill safety (real SIGKILLs), the Dask executor, the shipped grids, and the ``copies`` object key.

Most tests run the sweep machinery against a fake points module (``tests/_sweep_fake_points.py``:
real scene validation, no GL); the kill test on llvmpipe and one shipped-grid check use the real
:mod:`cvcts_eval.points`.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import signal
import subprocess
import sys
import textwrap
import time
import zipfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

import _sweep_fake_points
import cvcts_eval.scene as scene_module
from cvcts_eval import files, points, records, sweep
from cvcts_eval.cli import build_parser
from cvcts_eval.config import load_scene_config, parse_override
from cvcts_eval.errors import ConfigError
from cvcts_eval.methods import method_module
from cvcts_eval.records import read_records
from cvcts_eval.scene import load_scene
from cvcts_eval.sweep import plan as sweep_plan
from cvcts_eval.sweep.lock import sweep_lock

ROOT = Path(__file__).resolve().parents[1]
TESTS = Path(__file__).resolve().parent
DRAGON = ROOT / "scenes" / "dragon_plane.toml"

BOX_SCENE = """\
name = "boxes"
[camera]
position = [0.0, 10.0, 20.0]
target = [0.0, 0.0, 0.0]
[light]
type = "directional"
direction = [0.3, 1.0, 0.2]
[render]
width = 32
height = 32
[[objects]]
primitive = "box"
extents = [2.0, 1.0, 4.0]
place_on_ground = true
translate = [1.0, 0.0, -1.0]
{extra}
[[objects]]
primitive = "plane"
size = [100.0, 100.0]
[cvcts]
cascade_count = 1
cascade_size = 16.0
cascade_resolution = 16
"""


def write(path: Path, text: str) -> Path:
    path.write_text(textwrap.dedent(text))
    return path


@pytest.fixture
def fake(monkeypatch):
    """The fake points module in place of cvcts_eval.points, with its switches reset."""
    fp = _sweep_fake_points
    for name, value in (("SLEEP", 0.0), ("FAIL", ()), ("FAIL_ONCE", ()), ("FAIL_ONCE_DIR", None),
                        ("RUN", [])):
        monkeypatch.setattr(fp, name, value)
    monkeypatch.setattr(sweep_plan, "points_module", lambda: fp)
    return fp


@pytest.fixture
def scene(tmp_path):
    return write(tmp_path / "boxes.toml", BOX_SCENE.format(extra=""))


def grid_file(tmp_path, text, name="grid.toml") -> Path:
    return write(tmp_path / name, text)


SMALL = """\
name = "small"
protocol = "quick"
[cvcts]
cascade_resolution = [16, 32]
cone_aperture_deg = [2.0, 4.0]
[csm]
resolution = [512]
[fixed]
"render.width" = 16
"""


def lines_of(path: Path) -> list[dict]:
    """Every line of a records file, strictly: each must be whole JSON."""
    data = path.read_bytes()
    assert data.endswith(b"\n"), "the record file must end with a whole line"
    return [json.loads(line) for line in data.decode().splitlines()]


# --------------------------------------------------------------------------------------------
# grid files


def test_grid_parses(tmp_path):
    grid = sweep.load_grid(grid_file(tmp_path, """\
        name = "g"
        description = "d"
        thesis_experiment = "cascade_count"
        protocol = "scene"
        [[cvcts]]
        cascade_count = [1, 2]
        "render.width" = [64, 128]
        [[cvcts]]
        voxelization = ["raster"]
        [csm]
        [fixed]
        "render.height" = 64
        timing.frames = 7
        [presets.main]
        method = "cvcts"
        cascade_resolution = 512
        "light.direction" = [0.0, 1.0, 0.0]
        """))
    assert grid.name == "g" and grid.description == "d"
    assert grid.thesis_experiment == "cascade_count" and grid.protocol == "scene"
    assert grid.methods == ("cvcts", "csm")
    assert [p.label for p in grid.products] == ["cvcts[0]", "cvcts[1]", "csm"]
    assert grid.products[0].axes == (("cvcts.cascade_count", (1, 2)), ("render.width", (64, 128)))
    assert grid.products[2].axes == ()
    assert grid.fixed == (("render.height", 64), ("timing.frames", 7))
    assert grid.presets[0].method == "cvcts"
    assert grid.presets[0].settings == (("cvcts.cascade_resolution", 512),
                                        ("light.direction", [0.0, 1.0, 0.0]))
    assert "name = \"g\"" in grid.text


GRID_ERRORS = [
    ('name = "g"\ncolour = 1\n[cvcts]\n', "colour", "unknown key"),
    ('name = "g"\n[cvtcs]\ncascade_count = [1]\n', "cvtcs", "unknown shadow method; known: "
                                                            "cvcts, csm (did you mean 'cvcts'?)"),
    ('name = "g"\nmethods = ["cvcts", "vsm"]\n[cvcts]\n', "methods", "unknown shadow method 'vsm'"),
    ('name = "g"\nmethods = ["cvcts"]\n[csm]\n', "methods", "does not list 'csm'"),
    ('name = "g"\nmethods = []\n', "methods", "expected a non-empty list"),
    ('name = "g"\n[cvcts]\ncascade_count = 2\n', "cvcts.cascade_count",
     "expected a list of values (one point each), got the number 2; a single value is [2]"),
    ('name = "g"\n[cvcts]\ncascade_count = []\n', "cvcts.cascade_count", "empty list: no points"),
    ('name = "g"\n[cvcts]\ncascade_size = [16, 16.0]\n', "cvcts.cascade_size",
     "lists the value 16.0 twice"),
    ('name = "g"\n[cvcts]\ncascade_count = [{a = 1}]\n', "cvcts.cascade_count",
     "a table is not a setting value"),
    ('name = "g"\n[cvcts]\n"csm.resolution" = [512]\n', "cvcts.csm.resolution",
     "is a setting of method 'csm'"),
    ('name = "g"\n[cvcts]\ncascade_count = [1]\n"cvcts.cascade_count" = [2]\n',
     "cvcts.cvcts.cascade_count", "sets 'cvcts.cascade_count' again"),
    ('name = "g"\n[cvcts]\n"render..width" = [1]\n', "cvcts.render..width",
     "is not a section.key path"),
    ('name = "g"\n[cvcts]\n[fixed]\nwidth = 3\n', "fixed.width", "expected a section.key path"),
    ('name = "g"\n[cvcts]\ncascade_count = [1, 2]\n[fixed]\n"cvcts.cascade_count" = 3\n',
     "cvcts.cascade_count", "is both swept here and set in [fixed]"),
    ('description = "no name"\n[cvcts]\n', "name", "missing (required)"),
    ('name = ""\n[cvcts]\n', "name", "expected a non-empty string"),
    ('name = "g"\nthesis_experiment = "table_9"\n[cvcts]\n', "thesis_experiment",
     "must be one of"),
    ('name = "g"\nprotocol = "fast"\n[cvcts]\n', "protocol", "must be one of"),
    ('name = "g"\n[presets.p]\ncascade_count = 2\n', "presets.p.method", "missing (required)"),
    ('name = "g"\n[presets.p]\nmethod = "vsm"\n', "presets.p.method", "unknown shadow method"),
    ('name = "g"\n[presets.p]\nmethod = "cvcts"\n"csm.filter" = "none"\n', "presets.p.csm.filter",
     "is a setting of method 'csm'"),
    ('name = "g"\npresets = 3\n', "presets", "expected tables [presets.NAME]"),
    ('name = "g"\ncvcts = 3\n', "cvcts", "expected a table [cvcts] or tables [[cvcts]]"),
    ('name = "g"\n', "-", "the grid has no points"),
    ('name = "g"\n[cvcts\n', "-", "invalid TOML"),
]


@pytest.mark.parametrize("text,key,reason", GRID_ERRORS)
def test_grid_errors_are_one_line(tmp_path, text, key, reason):
    path = grid_file(tmp_path, text)
    with pytest.raises(ConfigError) as info:
        sweep.load_grid(path)
    exc = info.value
    assert exc.source == str(path)
    assert exc.key == key
    assert reason in exc.reason
    assert "\n" not in str(exc)


def test_unknown_grid_name_lists_the_shipped_ones():
    with pytest.raises(ConfigError) as info:
        sweep.load_grid("thesis-cuont")
    assert info.value.source == "--grid" and "thesis-count" in info.value.reason


def test_shipped_grids_are_found_by_name_and_by_path():
    names = sweep.shipped_grids()
    assert {"thesis-count", "thesis-defaults", "thesis-size", "thesis-resolution",
            "thesis-vertices", "thesis-texture-size", "cvcts-vs-csm", "quick"} <= set(names)
    by_name = sweep.load_grid("thesis-count")
    assert by_name.source == "experiments/thesis-count.toml"
    by_path = sweep.load_grid(ROOT / "cvcts_eval" / "experiments" / "thesis-count.toml")
    assert by_path.products == by_name.products


_scalars = (st.booleans() | st.integers(-2**63, 2**63 - 1)
            | st.floats(allow_nan=False) | st.text())


@given(st.one_of(_scalars, st.lists(_scalars, max_size=4),
                 st.lists(st.lists(st.floats(allow_nan=False), max_size=3), max_size=3)))
def test_values_round_trip_through_set(value):
    """A grid value becomes --set text that parses back to the very same value."""
    path, parsed = parse_override(f"cvcts.key={sweep.toml_value(value)}")
    assert path == ["cvcts", "key"]
    assert parsed == value
    assert type(parsed) is type(value)


def test_toml_value_forms():
    assert sweep.toml_value(True) == "true"
    assert sweep.toml_value("msaa") == '"msaa"'
    assert sweep.toml_value([0, 1.0, -2.5]) == "[0, 1.0, -2.5]"
    assert sweep.toml_value([[1, 2], [3, 4]]) == "[[1, 2], [3, 4]]"
    assert sweep.toml_value(1e20) == "1e+20"
    assert sweep.toml_value(float("-inf")) == "-inf"


# --------------------------------------------------------------------------------------------
# expansion and validation


def test_expansion_products_presets_and_order(tmp_path, scene):
    grid = sweep.load_grid(grid_file(tmp_path, """\
        name = "g"
        [cvcts]
        cascade_resolution = [16, 32]
        render.width = [8, 16]
        [csm]
        [fixed]
        "render.height" = 24
        "timing.frames" = 4
        [presets.wide]
        method = "csm"
        resolution = 1024
        """))
    points = sweep.expand_points(grid, [scene], overrides=["camera.fov_y_deg=40"])
    assert [(p.method, p.own_text, p.preset) for p in points] == [
        ("cvcts", "cvcts.cascade_resolution=16 render.width=8", ""),
        ("cvcts", "cvcts.cascade_resolution=16 render.width=16", ""),
        ("cvcts", "cvcts.cascade_resolution=32 render.width=8", ""),
        ("cvcts", "cvcts.cascade_resolution=32 render.width=16", ""),
        ("csm", "", ""),
        ("csm", "csm.resolution=1024", "wide"),
    ]
    # protocol first, then [fixed], then --set, then the point's own values
    assert points[0].overrides == (*sweep.THESIS_PROTOCOL, "render.height=24", "timing.frames=4",
                                   "camera.fov_y_deg=40", "cvcts.cascade_resolution=16",
                                   "render.width=8")
    quick = sweep.expand_points(grid, [scene, scene], quick=True)
    assert len(quick) == 12
    assert quick[0].overrides[:3] == sweep.QUICK_PROTOCOL
    # [fixed] comes after the protocol: its timing.frames wins
    cfg = load_scene_config(scene, list(quick[0].overrides))
    assert (cfg.timing.frames, cfg.timing.warmup, cfg.timing.repeats) == (4, 1, 1)


def test_grid_protocols(tmp_path, scene):
    for protocol, expect in (("thesis", sweep.THESIS_PROTOCOL), ("quick", sweep.QUICK_PROTOCOL),
                             ("scene", ())):
        grid = sweep.load_grid(grid_file(tmp_path, f'name = "g"\nprotocol = "{protocol}"\n[csm]\n'))
        (point,) = sweep.expand_points(grid, [scene])
        assert point.overrides == expect
        (point,) = sweep.expand_points(grid, [scene], quick=True)
        assert point.overrides == sweep.QUICK_PROTOCOL


def test_vector_settings_and_union_of_tables(tmp_path, scene, fake):
    grid = sweep.load_grid(grid_file(tmp_path, """\
        name = "g"
        [[cvcts]]
        "light.direction" = [[0.0, 1.0, 0.0], [1, 1, 0]]
        [[cvcts]]
        cascade_count = [1, 2]
        """))
    points = sweep.prepare_points(grid, sweep.expand_points(grid, [scene]))
    assert [p.own_text for p in points] == ["light.direction=[0.0, 1.0, 0.0]",
                                            "light.direction=[1, 1, 0]",
                                            "cvcts.cascade_count=1", "cvcts.cascade_count=2"]
    cfg = load_scene_config(scene, list(points[1].overrides))
    assert cfg.light.direction == pytest.approx((2 ** -0.5, 2 ** -0.5, 0.0))
    assert not any(p.error for p in points)


def test_set_cannot_fix_a_swept_key(tmp_path, scene):
    grid = sweep.load_grid(grid_file(tmp_path, SMALL))
    with pytest.raises(ConfigError) as info:
        sweep.expand_points(grid, [scene], overrides=["cvcts.cascade_resolution=64"])
    assert info.value.source == "--set" and info.value.key == "cvcts.cascade_resolution"


def test_equal_points_are_merged_keeping_the_preset(tmp_path, scene, fake):
    grid = sweep.load_grid(grid_file(tmp_path, """\
        name = "g"
        [cvcts]
        cascade_resolution = [16, 32]
        [presets.main]
        method = "cvcts"
        cascade_resolution = 32
        [presets.same]
        method = "cvcts"
        "cvcts.cascade_resolution" = 32
        cascade_size = 16   # the scene's own value: the same resolved settings
        """))
    points = sweep.prepare_points(grid, sweep.expand_points(grid, [scene, scene]))
    assert len(points) == 2   # the same scene twice, and both presets equal a product point
    assert [p.preset for p in points] == ["", "main+same"]


@pytest.mark.parametrize("text,key,reason", [
    ('[cvcts]\ncascade_resolutoin = [16]\n', "cvcts.cascade_resolutoin", "unknown key"),
    ('[cvcts]\ncascade_resolution = ["big"]\n', "cvcts.cascade_resolution",
     "expected an integer, got the string 'big'"),
    ('[cvcts]\n"light.direction" = [0.5, 1.0, 0.2]\n', "cvcts.light.direction",
     "expected a list of 3 numbers"),
    ('[cvcts]\n"objects.7.color" = [[1, 0, 0]]\n', "cvcts", "no such object"),
    ('[cvcts]\n[fixed]\n"render.width" = 0\n', "fixed.render.width", "must be >= 8"),
    ('[cvcts]\n[fixed]\n"render.depth" = 3\n', "fixed.render.depth", "unknown key"),
])
def test_file_mistakes_stop_the_sweep_before_it_runs(tmp_path, scene, fake, text, key, reason):
    path = grid_file(tmp_path, 'name = "g"\n' + text)
    out = tmp_path / "out"
    with pytest.raises(ConfigError) as info:
        sweep.run_sweep([scene], path, out)
    assert (info.value.source, info.value.key) == (str(path), key)
    assert reason in info.value.reason and "\n" not in str(info.value)
    assert not out.exists() and fake.RUN == []


def test_bad_set_and_bad_scene_stop_the_sweep(tmp_path, scene, fake):
    path = grid_file(tmp_path, SMALL)
    with pytest.raises(ConfigError) as info:
        sweep.run_sweep([scene], path, tmp_path / "out", overrides=["render.height=-3"])
    assert (info.value.source, info.value.key) == ("--set", "render.height")
    with pytest.raises(ConfigError) as info:
        sweep.run_sweep([scene, tmp_path / "missing.toml"], path, tmp_path / "out")
    assert info.value.source == str(tmp_path / "missing.toml")
    assert fake.RUN == [] and not (tmp_path / "out").exists()


def test_refused_value_is_a_failed_row_and_the_sweep_goes_on(tmp_path, scene, fake):
    path = grid_file(tmp_path, """\
        name = "g"
        [cvcts]
        cascade_resolution = [16, 4096, 32]
        cascade_count = [8]
        [fixed]
        "cvcts.voxel_format" = "r8"   # 8 x 4096^3 bytes: over the budget
        """)
    out = tmp_path / "out"
    summary = sweep.run_sweep([scene], path, out)
    assert (summary.points, summary.done, summary.failed) == (3, 2, 1)
    rows = lines_of(out / "records.jsonl")
    (failed,) = [r for r in rows if r["status"] == "failed"]
    assert "memory_budget_mb" in failed["error"] and "4096" in failed["error"]
    assert failed["point"] == "cvcts.cascade_resolution=4096 cvcts.cascade_count=8"
    assert failed["record_id"]
    # a refusal is recorded once: a rerun re-validates it, fails again, and adds no line
    again = sweep.run_sweep([scene], path, out)
    assert (again.skipped, again.failed, again.done) == (2, 1, 0)
    assert len(lines_of(out / "records.jsonl")) == 3


# --------------------------------------------------------------------------------------------
# running, resuming, failing


def test_sweep_writes_records_csv_grid_and_extras(tmp_path, scene, fake):
    path = grid_file(tmp_path, SMALL + '[presets.p]\nmethod = "csm"\nresolution = 1024\n')
    out = tmp_path / "out"
    summary = sweep.run_sweep([scene], path, out, soft_rays=3)
    assert summary.line() == (f"6 points: 6 done, 0 skipped (already in records), 0 failed; "
                              f"records: {out / 'records.jsonl'}")
    rows = lines_of(out / "records.jsonl")
    assert len(rows) == 6 and len({r["record_id"] for r in rows}) == 6
    assert {r["grid"] for r in rows} == {"small"} and {r["soft_rays"] for r in rows} == {3}
    assert [r["point_name"] for r in rows] == ["", "", "", "", "", "p"]
    assert rows[1]["point"] == "cvcts.cascade_resolution=16 cvcts.cone_aperture_deg=4.0"
    assert all(r["pid"] == os.getpid() for r in rows)
    assert (out / "grid.toml").read_text() == path.read_text()
    with open(out / "records.csv") as fh:
        table = list(csv.DictReader(fh))
    assert [r["record_id"] for r in table] == [r["record_id"] for r in rows]
    # images: the first point of each (scene, method) and every preset
    with_images = [r["point"] for r in rows if r.get("images_dir")]
    assert with_images == ["cvcts.cascade_resolution=16 cvcts.cone_aperture_deg=2.0",
                           "csm.resolution=512", "csm.resolution=1024"]
    assert all(Path(r["images_dir"]) == (out / "images" / r["record_id"]).resolve()
               for r in rows if r.get("images_dir"))


@pytest.mark.parametrize("images,count", [("all", 5), ("none", 0)])
def test_image_choices(tmp_path, scene, fake, images, count):
    out = tmp_path / "out"
    sweep.run_sweep([scene], grid_file(tmp_path, SMALL), out, images=images)
    assert sum(bool(r.get("images_dir")) for r in lines_of(out / "records.jsonl")) == count


def test_rerun_skips_everything(tmp_path, scene, fake):
    path, out = grid_file(tmp_path, SMALL), tmp_path / "out"
    first = sweep.run_sweep([scene], path, out)
    ran = list(fake.RUN)
    second = sweep.run_sweep([scene], path, out)
    assert (first.done, second.done, second.skipped) == (5, 0, 5)
    assert fake.RUN == ran
    assert len(lines_of(out / "records.jsonl")) == 5


def test_failed_point_is_recorded_and_retried_on_rerun(tmp_path, scene, fake, monkeypatch):
    monkeypatch.setattr(fake, "FAIL_ONCE", ("cascade_resolution=32 cvcts.cone_aperture_deg=4.0",))
    monkeypatch.setattr(fake, "FAIL_ONCE_DIR", str(tmp_path))
    monkeypatch.setattr(fake, "FAIL", ("csm.resolution=512",))
    path, out = grid_file(tmp_path, SMALL), tmp_path / "out"
    first = sweep.run_sweep([scene], path, out)
    assert (first.done, first.failed) == (3, 2)
    rows = lines_of(out / "records.jsonl")
    errors = sorted(r["error"] for r in rows if r["status"] == "failed")
    assert errors[0].startswith("RuntimeError: fake failure of ")
    assert errors[1].startswith("RuntimeError: fake first-time failure of ")
    second = sweep.run_sweep([scene], path, out)
    assert (second.skipped, second.done, second.failed) == (3, 1, 1)
    rows = lines_of(out / "records.jsonl")
    assert len(rows) == 5 + 2   # both failures were retried; one succeeded
    table = records.latest_rows(rows)
    assert len(table) == 5
    assert sorted(r["status"] for r in table) == ["failed", "ok", "ok", "ok", "ok"]


def test_csv_is_derived_from_the_whole_record_file(tmp_path, scene, fake):
    out = tmp_path / "out"
    sweep.run_sweep([scene], grid_file(tmp_path, 'name = "a"\n[cvcts]\ncascade_count = [1, 2]\n',
                                       "a.toml"), out)
    sweep.run_sweep([scene], grid_file(tmp_path, 'name = "b"\n[csm]\ncascade_count = [1, 2]\n',
                                       "b.toml"), out)
    with open(out / "records.csv") as fh:
        table = list(csv.DictReader(fh))
    assert [r["grid"] for r in table] == ["a", "a", "b", "b"]
    assert 'name = "b"' in (out / "grid.toml").read_text()


def test_ctrl_c_keeps_what_is_written(tmp_path, scene, fake, monkeypatch):
    calls = []
    real = fake.run_point

    def interrupted_second_time(spec, **kw):
        calls.append(spec)
        if len(calls) == 2:
            raise KeyboardInterrupt
        return real(spec, **kw)

    monkeypatch.setattr(fake, "run_point", interrupted_second_time)
    path, out = grid_file(tmp_path, SMALL), tmp_path / "out"
    with pytest.raises(sweep.SweepInterrupted) as info:
        sweep.run_sweep([scene], path, out)
    assert info.value.summary.done == 1 and info.value.summary.interrupted
    assert len(lines_of(out / "records.jsonl")) == 1
    assert len((out / "records.csv").read_text().splitlines()) == 2
    monkeypatch.setattr(fake, "run_point", real)
    summary = sweep.run_sweep([scene], path, out)
    assert (summary.skipped, summary.done) == (1, 4)


def test_one_driver_per_folder(tmp_path, scene, fake):
    out = tmp_path / "out"
    out.mkdir()
    files.stamp(out, "sweep")   # a sweep's folder, as the sweep holding the lock made it
    with sweep_lock(out):
        with pytest.raises(ConfigError, match="another sweep is writing records"):
            sweep.run_sweep([scene], grid_file(tmp_path, SMALL), out)


def test_dry_run_writes_nothing(tmp_path, scene, fake):
    out = tmp_path / "out"
    summary = sweep.run_sweep([scene], grid_file(tmp_path, SMALL), out, dry_run=True)
    assert summary.line().startswith("5 points: 5 to run, 0 skipped")
    assert [state for state, _ in summary.plan] == ["run"] * 5
    assert not out.exists() and fake.RUN == []


def _parser():
    parser = argparse.ArgumentParser(prog="cvcts-eval")
    sweep.add_sweep_parser(parser.add_subparsers(dest="command", required=True))
    return parser


def test_command_line(tmp_path, scene, fake, capsys, monkeypatch):
    path, out = grid_file(tmp_path, SMALL), tmp_path / "out"
    args = _parser().parse_args(["sweep", str(scene), "--grid", str(path), "--out", str(out),
                                 "--quick", "--soft-rays", "0", "--images", "none",
                                 "--set", "camera.fov_y_deg=45"])
    assert args.func(args) == 0
    assert capsys.readouterr().out.strip() == (f"5 points: 5 done, 0 skipped (already in "
                                               f"records), 0 failed; records: "
                                               f"{out / 'records.jsonl'}")
    rows = lines_of(out / "records.jsonl")
    assert all("camera.fov_y_deg=45" in r["overrides"] for r in rows)
    monkeypatch.setattr(fake, "FAIL", ("csm",))
    args = _parser().parse_args(["sweep", str(scene), "--grid", str(path), "--out",
                                 str(tmp_path / "out2")])
    assert args.func(args) == 1   # a point failed: recorded, reported, exit status 1
    captured = capsys.readouterr()
    assert "failed: boxes csm csm.resolution=512: RuntimeError: fake failure" in captured.err
    assert "4 done, 0 skipped (already in records), 1 failed" in captured.out


def test_executor_arguments_are_checked(tmp_path, scene, fake):
    path = grid_file(tmp_path, SMALL)
    for kw, where in ((dict(images="some"), "--images"), (dict(executor="ray"), "--executor"),
                      (dict(scheduler="tcp://x:1"), "--scheduler"),
                      (dict(executor="dask"), "--scheduler"), (dict(soft_rays=-1), "--soft-rays")):
        with pytest.raises(ConfigError) as info:
            sweep.run_sweep([scene], path, tmp_path / "out", **kw)
        assert info.value.source == where
    assert fake.RUN == []


# --------------------------------------------------------------------------------------------
# the record file


def test_repair_tail(tmp_path):
    f = tmp_path / "r.jsonl"
    assert records.repair_tail(f) == 0   # no file
    f.write_bytes(b'{"a": 1}\n{"b": 2}\n')
    assert records.repair_tail(f) == 0
    f.write_bytes(b'{"a": 1}\n{"b": 2}\n{"c": ')
    assert records.repair_tail(f) == 6 and f.read_bytes() == b'{"a": 1}\n{"b": 2}\n'
    f.write_bytes(b'{"partial')
    assert records.repair_tail(f) == 9 and f.read_bytes() == b""
    f.write_bytes(b'{"a": 1}\n' + b"x" * 200_000)   # a partial line longer than one read
    assert records.repair_tail(f) == 200_000 and f.read_bytes() == b'{"a": 1}\n'


def test_append_record_writes_whole_lines(tmp_path):
    f = tmp_path / "r.jsonl"
    records.append_record(f, {"record_id": "a", "x": np.float32(0.5), "p": Path("/q"),
                            "nan": float("nan")})
    records.append_record(f, {"record_id": "b", "text": "line\nbreak"})
    assert f.read_bytes().count(b"\n") == 2
    assert read_records(f) == [{"record_id": "a", "x": 0.5, "p": "/q", "nan": None},
                               {"record_id": "b", "text": "line\nbreak"}]


def test_partial_last_line_is_cut_before_appending(tmp_path, scene, fake):
    path, out = grid_file(tmp_path, SMALL), tmp_path / "out"
    sweep.run_sweep([scene], path, out)
    rows = lines_of(out / "records.jsonl")
    # drop the last record and leave half of it, as a kill mid-write would
    data = (out / "records.jsonl").read_bytes()
    last = data.rstrip(b"\n").rfind(b"\n") + 1
    (out / "records.jsonl").write_bytes(data[:last] + data[last:last + 40])
    summary = sweep.run_sweep([scene], path, out)
    assert summary.repaired_bytes == 40 and (summary.skipped, summary.done) == (4, 1)
    again = lines_of(out / "records.jsonl")
    assert [r["record_id"] for r in again] == [r["record_id"] for r in rows]


# --------------------------------------------------------------------------------------------
# real kills


FAKE_DRIVER = """\
import sys
sys.path.insert(0, {tests!r})
import _sweep_fake_points as fake
from cvcts_eval import sweep
from cvcts_eval.sweep import plan
plan.points_module = lambda: fake
print(sweep.run_sweep([{scene!r}], {grid!r}, {out!r}, progress=False).line())
"""


def _run_until_first_record(cmd, records: Path, env=None, timeout=60.0) -> int:
    """Start ``cmd``, SIGKILL it as soon as one whole record line is in ``records``; return how
    many whole lines there were at the kill."""
    proc = subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE)
    deadline = time.monotonic() + timeout
    try:
        while time.monotonic() < deadline:
            if records.exists() and b"\n" in records.read_bytes():
                break
            if proc.poll() is not None:
                out, err = proc.communicate()
                pytest.fail(f"the sweep ended before it could be killed: {err.decode()[-2000:]}")
            time.sleep(0.01)
        else:
            pytest.fail("no record appeared in time")
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        proc.stdout.close()
        proc.stderr.close()
    assert proc.returncode == -signal.SIGKILL
    return records.read_bytes().count(b"\n")


def test_sigkill_then_rerun_records_every_point_once(tmp_path, scene):
    grid = grid_file(tmp_path, SMALL)
    out = tmp_path / "out"
    records = out / "records.jsonl"
    code = FAKE_DRIVER.format(tests=str(TESTS), scene=str(scene), grid=str(grid), out=str(out))
    env = {**os.environ, "FAKE_SLEEP": "0.5"}
    at_kill = _run_until_first_record([sys.executable, "-c", code], records, env=env)
    assert 1 <= at_kill < 5
    # a kill in the middle of a write leaves part of a line: simulate one on top of the real kill
    with open(records, "ab") as fh:
        fh.write(b'{"record_id": "half-writ')
    env["FAKE_SLEEP"] = "0"
    done = subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=env, capture_output=True,
                          text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert f"5 points: {5 - at_kill} done, {at_kill} skipped" in done.stdout
    rows = lines_of(records)
    assert len(rows) == 5 and len({r["record_id"] for r in rows}) == 5
    assert all(r["status"] == "ok" for r in rows)


def _cli_command() -> list[str]:
    """``python -m cvcts_eval sweep`` once the CLI has the subcommand; until then a driver that
    builds the same parser with :func:`sweep.add_sweep_parser`."""
    try:
        build_parser().parse_args(["sweep", "x", "--grid", "g", "--out", "o"])
        return [sys.executable, "-m", "cvcts_eval", "sweep"]
    except SystemExit:
        code = ("import argparse, sys\nfrom cvcts_eval import sweep\n"
                "p = argparse.ArgumentParser()\nsweep.add_sweep_parser(p.add_subparsers())\n"
                "a = p.parse_args(sys.argv[1:])\nsys.exit(a.func(a))\n")
        return [sys.executable, "-c", code, "sweep"]


@pytest.mark.slow
def test_real_cli_sigkill_on_llvmpipe(tmp_path, ctx, capfd):
    """The real points (G-buffer, CVCTS/CSM, Embree, metrics) through the command line: killed
    after its first record, rerun to completion, every point exactly once."""
    grid = grid_file(tmp_path, """\
        name = "tiny"
        [cvcts]
        cascade_resolution = [16, 32]
        cascade_count = [1, 2]
        [csm]
        resolution = [512]
        [fixed]
        "render.width" = 32
        "render.height" = 32
        """)
    out = tmp_path / "out"
    records = out / "records.jsonl"
    cmd = _cli_command() + [str(DRAGON), "--grid", str(grid), "--out", str(out), "--quick",
                            "--soft-rays", "0", "--images", "first"]
    at_kill = _run_until_first_record(cmd, records)
    assert 1 <= at_kill < 5
    done = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert f"5 points: {5 - at_kill} done, {at_kill} skipped" in done.stdout
    rows = lines_of(records)
    assert len(rows) == 5 and len({r["record_id"] for r in rows}) == 5
    assert [r["status"] for r in rows] == ["ok"] * 5
    assert {r["timing.frames"] for r in rows} == {2}
    assert all(r["metric.iou"] is not None for r in rows)
    with open(out / "records.csv") as fh:
        assert len(list(csv.DictReader(fh))) == 5
    galleries = sorted(p.name for p in (out / "images").iterdir())
    assert len(galleries) == 2   # the first cvcts and the first csm point
    for rid in galleries:
        assert (out / "images" / rid / "image_reference.png").stat().st_size > 0


# --------------------------------------------------------------------------------------------
# Dask


def test_dask_executor_on_a_local_cluster(tmp_path, scene, fake, monkeypatch):
    distributed = pytest.importorskip("distributed", reason="install cvcts_eval[distributed]")

    # The workers are fresh processes that import the fake module themselves: they find it
    # through PYTHONPATH and get its switches from the environment. One point fails the first
    # time (a marker file that the workers see), so the retry goes through Dask too.
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join([str(TESTS), os.environ.get("PYTHONPATH",
                                                                                  "")]))
    monkeypatch.setenv("FAKE_FAIL_ONCE", "csm")
    monkeypatch.setenv("FAKE_FAIL_ONCE_DIR", str(tmp_path))
    path, out = grid_file(tmp_path, SMALL), tmp_path / "out"
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster:
        summary = sweep.run_sweep([scene], path, out, executor="dask",
                                  scheduler=cluster.scheduler_address)
        rows = lines_of(out / "records.jsonl")
        assert (summary.done, summary.failed) == (4, 1)
        assert len(rows) == 5 and len({r["record_id"] for r in rows}) == 5
        ok = [r for r in rows if r["status"] == "ok"]
        # run in the workers, written by the driver (this process): one line each
        assert all(r["pid"] != os.getpid() for r in ok)
        (failed,) = [r for r in rows if r["status"] == "failed"]
        assert failed["pid"] == os.getpid()
        assert "RuntimeError: fake first-time failure" in failed["error"]
        again = sweep.run_sweep([scene], path, out, executor="dask",
                                scheduler=cluster.scheduler_address)
        assert (again.skipped, again.done, again.failed) == (4, 1, 0)
    rows = lines_of(out / "records.jsonl")
    assert len(rows) == 6 and len(records.latest_rows(rows)) == 5
    assert fake.RUN == []   # nothing ran in this process


@pytest.mark.slow
@pytest.mark.gl
def test_dask_workers_render_real_points_with_their_own_gl_context(tmp_path, gl_ctx):
    """No fake: worker processes, each making its own GL context on first use, render and score
    real points; the driver writes the records, each once, equal to a local run's ids. Two
    workers on a software renderer; on a GPU one (two on one GPU are refused: their timings
    would share it: ``test_two_workers_on_one_gpu_are_refused_and_software_renderers_may_share``
    in test_gpu_cluster.py)."""
    from cvcts_eval.gl.context import is_software_renderer

    distributed = pytest.importorskip("distributed", reason="install cvcts_eval[distributed]")
    workers = 2 if is_software_renderer(gl_ctx.info["GL_RENDERER"]) else 1
    grid = tmp_path / "g.toml"
    grid.write_text('name = "tiny"\nprotocol = "quick"\n[cvcts]\ncascade_resolution = [16, 32]\n'
                    '[csm]\nresolution = [512]\n[fixed]\n"render.width" = 32\n'
                    '"render.height" = 32\n')
    out, local = tmp_path / "out", tmp_path / "local"
    with distributed.LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster:
        summary = sweep.run_sweep([DRAGON], grid, out, executor="dask", soft_rays=0,
                                  scheduler=cluster.scheduler_address, images="none")
    assert (summary.done, summary.failed) == (3, 0)
    rows = lines_of(out / "records.jsonl")
    assert len(rows) == 3 and {r["status"] for r in rows} == {"ok"}
    assert all(0 <= r["metric.iou"] <= 1 and r["frames_timed"] == 2 for r in rows)
    sweep.run_sweep([DRAGON], grid, local, soft_rays=0, images="none")
    assert sorted(r["record_id"] for r in rows) == sorted(
        r["record_id"] for r in lines_of(local / "records.jsonl"))


def test_dask_workers_must_have_one_thread(tmp_path, scene, fake):
    distributed = pytest.importorskip("distributed", reason="install cvcts_eval[distributed]")
    out = tmp_path / "out"
    with distributed.LocalCluster(n_workers=1, threads_per_worker=2, processes=False,
                                  dashboard_address=None) as cluster:
        with pytest.raises(ConfigError) as info:
            sweep.run_sweep([scene], grid_file(tmp_path, SMALL), out, executor="dask",
                            scheduler=cluster.scheduler_address)
    assert info.value.source == "--scheduler" and "--nthreads 1" in info.value.reason
    assert not (out / "grid.toml").exists() and not (out / "records.jsonl").exists()


def test_dask_missing_is_one_line(tmp_path, scene, fake, monkeypatch):
    monkeypatch.setitem(sys.modules, "distributed", None)   # import distributed -> ImportError
    with pytest.raises(ConfigError) as info:
        sweep.run_sweep([scene], grid_file(tmp_path, SMALL), tmp_path / "out", executor="dask",
                        scheduler="tcp://127.0.0.1:1")
    assert "install cvcts_eval[distributed]" in info.value.reason


# --------------------------------------------------------------------------------------------
# the shipped grids


SHIPPED_POINTS = {"thesis-count": 3, "thesis-defaults": 1, "thesis-size": 5,
                  "thesis-resolution": 4, "thesis-vertices": 9, "thesis-texture-size": 4,
                  "cvcts-vs-csm": 47, "quick": 9, "accuracy": 8, "start-rule": 15,
                  "sun-elevation": 10, "perf": 40,
                  "defaults-vs-thesis": 4, "compact": 6, "cone-lod": 5, "moonshot": 5,
                  "soft": 5, "surface": 9}


def _memory_mb(cfg, method) -> float:
    return method_module(method).theoretical_memory_bytes(cfg) / 2**20


@pytest.mark.parametrize("name", sorted(SHIPPED_POINTS))
def test_shipped_grid_expands_on_the_default_scene(name, fake):
    grid = sweep.load_grid(name)
    assert grid.name == name
    if name.startswith("thesis-"):
        assert grid.thesis_experiment in sweep.THESIS_EXPERIMENTS and grid.protocol == "thesis"
    points = sweep.prepare_points(grid, sweep.expand_points(grid, [DRAGON]))
    assert len(points) == SHIPPED_POINTS[name]
    assert not [p.error for p in points if p.error]
    for method in grid.methods:
        assert sum(p.method == method for p in points) <= 40
    configs = [(p, load_scene_config(DRAGON, list(p.overrides))) for p in points]
    if name == "thesis-vertices":
        assert [c.objects[0].copies for _, c in configs] == list(range(1, 10))
    if name == "cvcts-vs-csm":
        for method in ("cvcts", "csm"):
            memory = [_memory_mb(c, method) for p, c in configs if p.method == method]
            assert min(memory) <= 4 and 200 <= max(memory) <= 400
        assert sorted(p.preset for p in points if p.preset) == [
            "csm_default", "csm_poisson", "cvcts_cone", "cvcts_default", "cvcts_thesis"]
        variants = {c.cvcts.voxelization for p, c in configs if p.method == "cvcts"}
        assert variants == {"raster", "msaa", "conservative", "compute"}
    if name in ("cvcts-vs-csm", "defaults-vs-thesis", "perf"):
        # the defaults are one of the points, and the grid's named default is that point
        from cvcts_eval.methods.cvcts.settings import CvctsConfig

        default = [p for p, c in configs if p.method == "cvcts" and c.cvcts == CvctsConfig()]
        assert default
        if name != "perf":
            assert "cvcts_default" in {p.preset for p in default}
    if name in ("cvcts-vs-csm", "accuracy"):
        # the thesis's algorithm is one of the points, with every one of its settings
        from cvcts_eval.methods.cvcts import THESIS_ALGORITHM

        assert any(all(getattr(c.cvcts, k) == v for k, v in THESIS_ALGORITHM.items())
                   for p, c in configs if p.method == "cvcts")
    if name == "quick":
        _check_the_quick_grid(configs)


def _check_the_quick_grid(configs) -> None:
    """The main job (`make report`): both methods' defaults and CVCTS's thesis preset, named,
    and each default's resolution swept, memory from about 1 MB to CSM's default 64 MB; one
    frame of 360x360 a point (llvmpipe does the 9 in about a minute)."""
    from cvcts_eval.methods.csm.settings import CsmConfig
    from cvcts_eval.methods.cvcts import PRESETS, THESIS_ALGORITHM
    from cvcts_eval.methods.cvcts.settings import CvctsConfig

    assert all((c.render.width, c.render.height, c.timing.frames, c.timing.warmup)
               == (360, 360, 1, 0) for _, c in configs)
    named = {p.preset: (p, c) for p, c in configs if p.preset}
    assert sorted(named) == ["csm_default", "cvcts_default", "cvcts_thesis"]
    assert named["cvcts_default"][1].cvcts == CvctsConfig()
    assert named["csm_default"][1].csm == CsmConfig()
    assert named["cvcts_default"][1].render.preset == named["csm_default"][1].render.preset \
        == "optimized"
    thesis = named["cvcts_thesis"][1]
    assert thesis.render.preset == "thesis"
    assert all(getattr(thesis.cvcts, k) == v for k, v in {**THESIS_ALGORITHM,
                                                          **PRESETS["thesis"]}.items())
    for method, top in (("cvcts", 63), ("csm", 64)):
        memory = sorted(_memory_mb(c, method) for p, c in configs
                        if p.method == method and p.preset != "cvcts_thesis")
        assert memory[0] <= 1.0 and memory[-1] == top and len(memory) == 4, memory
        assert _memory_mb(named[f"{method}_default"][1], method) == top


def test_shipped_grids_with_the_real_points_module():
    """The real prepare_point (no GL) accepts the first point of every shipped grid."""
    for name in sweep.shipped_grids():
        grid = sweep.load_grid(name)
        first = sweep.expand_points(grid, [DRAGON])[0]
        spec = points.prepare_point(first.scene_path, first.method, first.overrides)
        assert spec.method == first.method and len(spec.record_id) == 20


@pytest.mark.slow
def test_the_wheel_carries_the_grids(tmp_path):
    """Shipped grids are found through importlib.resources inside an installed wheel."""
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation",
                    "-q", "-w", str(tmp_path), str(ROOT)], check=True, capture_output=True)
    wheel = next(tmp_path.glob("cvcts_eval-*.whl"))
    names = set(zipfile.ZipFile(wheel).namelist())
    shipped = sorted((ROOT / "cvcts_eval" / "experiments").glob("*.toml"))
    assert shipped and all(f"cvcts_eval/experiments/{p.name}" in names for p in shipped)
    code = ("import sys; sys.path.insert(0, sys.argv[1]); from cvcts_eval import sweep; "
            "assert sweep.__file__.startswith(sys.argv[1]), sweep.__file__; "
            "print(len(sweep.shipped_grids()), sweep.load_grid('quick').name)")
    done = subprocess.run([sys.executable, "-c", code, str(wheel)], capture_output=True,
                          text=True, cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    assert done.stdout.split() == [str(len(shipped)), "quick"]


# --------------------------------------------------------------------------------------------
# objects.N.copies


def _box_scene(tmp_path, extra="", overrides=()):
    return load_scene(write(tmp_path / "b.toml", BOX_SCENE.format(extra=extra)), list(overrides))


@pytest.mark.parametrize("copies,columns,rows", [(1, 1, 1), (2, 2, 1), (3, 2, 2), (4, 2, 2),
                                                 (5, 3, 2), (9, 3, 3), (10, 4, 3), (64, 8, 8)])
def test_copies_layout(tmp_path, copies, columns, rows):
    one = _box_scene(tmp_path).objects[0]
    many = _box_scene(tmp_path, overrides=[f"objects.0.copies={copies}"]).objects[0]
    assert len(many.faces) == copies * len(one.faces)
    assert len(many.vertices) == copies * len(one.vertices)
    assert many.faces.max() == len(many.vertices) - 1
    spacing = 1.25 * 4.0   # the box's largest horizontal extent is z = 4
    lo, hi = one.vertices.min(0), one.vertices.max(0)
    assert many.vertices.min(0) == pytest.approx([lo[0], lo[1], lo[2] - (rows - 1) * spacing])
    assert many.vertices.max(0) == pytest.approx([hi[0] + (columns - 1) * spacing, hi[1], hi[2]])
    np.testing.assert_array_equal(many.vertices[:len(one.vertices)], one.vertices)
    np.testing.assert_array_equal(many.normals[-len(one.normals):], one.normals)


def test_copy_spacing(tmp_path):
    scene = _box_scene(tmp_path, "copies = 4\ncopy_spacing = 10.0")
    v = scene.objects[0].vertices
    assert (v[:, 0].max() - v[:, 0].min(), v[:, 2].max() - v[:, 2].min()) == pytest.approx(
        (10.0 + 2.0, 10.0 + 4.0))


def test_nine_dragons(tmp_path):
    one = load_scene(DRAGON)
    nine = load_scene(DRAGON, ["objects.0.copies=9"])
    assert nine.objects[0].faces.shape[0] == 9 * one.objects[0].faces.shape[0]
    assert nine.triangle_count == 9 * one.objects[0].faces.shape[0] + one.objects[1].faces.shape[0]
    assert nine.vertex_count == 9 * one.objects[0].vertices.shape[0] + len(one.objects[1].vertices)


@pytest.mark.parametrize("text,key,reason", [
    ("copies = 0", "objects[0].copies", "must be >= 1, got 0"),
    ("copies = 65", "objects[0].copies", "must be <= 64, got 65"),
    ("copies = 2.5", "objects[0].copies", "expected an integer, got the number 2.5"),
    ('copies = "3"', "objects[0].copies", "expected an integer"),
    ("copies = true", "objects[0].copies", "expected an integer, got a boolean"),
    ("copy_spacing = 0.0", "objects[0].copy_spacing", "must be > 0"),
    ("copy_spacing = -1.0", "objects[0].copy_spacing", "must be > 0"),
])
def test_copies_validation(tmp_path, text, key, reason):
    with pytest.raises(ConfigError) as info:
        _box_scene(tmp_path, text)
    assert info.value.key == key and reason in info.value.reason
    assert "\n" not in str(info.value)


def test_copies_override_names_set(tmp_path):
    with pytest.raises(ConfigError) as info:
        _box_scene(tmp_path, overrides=["objects.0.copies=65"])
    assert (info.value.source, info.value.key) == ("--set", "objects[0].copies")


def test_copies_change_the_record_id():
    a = points.prepare_point(DRAGON, "cvcts", ["objects.0.copies=1"])
    b = points.prepare_point(DRAGON, "cvcts", ["objects.0.copies=2"])
    c = points.prepare_point(DRAGON, "cvcts", [])
    assert a.record_id != b.record_id and a.record_id == c.record_id


def test_records_written_before_presets_are_read_with_todays_columns(tmp_path):
    f = tmp_path / "records.jsonl"
    f.write_text(json.dumps({"record_id": "old", "grid": "g", "preset": "csm_default"}) + "\n"
                 + json.dumps({"record_id": "new", "grid": "g", "preset": "thesis",
                               "render.preset": "thesis", "point_name": ""}) + "\n")
    old, new = read_records(f)
    assert old == {"record_id": "old", "grid": "g", "preset": "", "point_name": "csm_default"}
    assert new["preset"] == "thesis" and new["point_name"] == ""


ONE_POINT = """\
    name = "g"
    protocol = "quick"
    [cvcts]
    "camera.near" = [0.1]
    """


def test_a_runs_log_line_names_the_renderer_its_records_name(tmp_path, scene, ctx):
    """A real point's record names the GL renderer (``gl_renderer``); the run's line in
    sweep_runs.jsonl names the same, so a GPU run's log says which card made it."""
    out = tmp_path / "out"
    sweep.run_sweep([scene], grid_file(tmp_path, ONE_POINT), out, soft_rays=0,
                    voxel_truth=False, images="none")
    (row,) = lines_of(out / "records.jsonl")
    assert row["gl_renderer"] == ctx.info["GL_RENDERER"]
    assert lines_of(out / sweep.RUNS_FILE)[-1]["renderers"] == [row["gl_renderer"]]


def test_a_run_whose_records_name_no_renderer_logs_none(tmp_path, scene, fake):
    """The twin: the log's renderers come from the records, so a run of the fake points (their
    rows name no renderer) names none."""
    out = tmp_path / "out"
    sweep.run_sweep([scene], grid_file(tmp_path, ONE_POINT), out, soft_rays=0,
                    voxel_truth=False, images="none")
    assert "gl_renderer" not in lines_of(out / "records.jsonl")[0]
    assert lines_of(out / sweep.RUNS_FILE)[-1]["renderers"] == []


@pytest.mark.parametrize("refuse_at_load", [True, False])
def test_a_point_float32_cannot_hold_is_a_failed_row(tmp_path, scene, ctx, monkeypatch,
                                                     refuse_at_load):
    """A near plane of 1e-30 in a real sweep: refused (at load, naming the key), or, with that
    refusal off, failed after its frame by the G-buffer check (status 3's error; the depth
    buffer resolves nothing on llvmpipe and NVIDIA alike); the sweep records it as failed and
    goes on, and the ordinary point is scored."""
    if not refuse_at_load:
        monkeypatch.setattr(scene_module, "check_precision", lambda s: None)
    path = grid_file(tmp_path, """\
        name = "g"
        protocol = "quick"
        [cvcts]
        "camera.near" = [0.1, 1e-30]
        """)
    summary = sweep.run_sweep([scene], path, tmp_path / "out", soft_rays=0, voxel_truth=False,
                              images="none")
    assert (summary.points, summary.done, summary.failed) == (2, 1, 1)
    rows = lines_of(tmp_path / "out" / "records.jsonl")
    (failed,) = [r for r in rows if r["status"] == "failed"]
    (ok,) = [r for r in rows if r["status"] == "ok"]
    assert ok["metric.iou"] is not None
    assert ("camera.near" if refuse_at_load else "reference.gbuffer_check") in failed["error"]
