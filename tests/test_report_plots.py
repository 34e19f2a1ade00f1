"""The report's pictures a user reads (issue 24): the per-pass bars draw the points that matter
under short labels, and the named points are labelled in every accuracy plot, each label inside
the figure and clear of the others. Each check has its twin with the feature off."""

from __future__ import annotations

import itertools

from matplotlib.text import Text
from test_report import H100, LLVMPIPE, cost_sweep, record, today_defaults, write_sweep

from cvcts_eval import report
from cvcts_eval.images import pyplot
from cvcts_eval.report import sections
from cvcts_eval.report.grouping import Palette, _scene_groups
from cvcts_eval.report.findings import pareto_front
from cvcts_eval.report.named import named_points, short_labels
from cvcts_eval.report.plots import MAX_PASS_BARS, _name_points, pass_bar_rows
from cvcts_eval.report.rows import IOU, TIME_COST


def _many_points():
    rows = [record("cvcts", {"cascade_resolution": r, "cone_aperture_deg": a}, minute=i)
            for i, (r, a) in enumerate(itertools.product((32, 64, 128, 256),
                                                         (0.5, 1.0, 2.0, 3.0, 4.0, 6.0)))]
    # a slow, poor named point: neither on the front nor among the fastest
    slow = record("cvcts", {"cascade_resolution": 512}, cvcts_iou_shift=-0.5,
                  point_name="cvcts_thesis", minute=40)
    return rows + [slow], slow


def test_pass_bars_draw_the_named_points_and_the_front_within_the_cap():
    rows, slow = _many_points()
    names = named_points(rows)
    assert names[id(slow)] == "CVCTS thesis"
    drawn = pass_bar_rows(rows, names)
    assert len(drawn) <= MAX_PASS_BARS < len(rows)
    assert any(r is slow for r in drawn)
    front = pareto_front([r[TIME_COST] for r in rows], [r[IOU.column] for r in rows])
    assert len(front) + 1 > MAX_PASS_BARS   # so the front is thinned, its ends kept
    drawn_ids = {id(r) for r in drawn}
    assert id(rows[front[0]]) in drawn_ids and id(rows[front[-1]]) in drawn_ids
    assert sum(id(rows[i]) in drawn_ids for i in front) == MAX_PASS_BARS - 1
    assert [r[TIME_COST] for r in drawn] == sorted(r[TIME_COST] for r in drawn)
    # the twin: without its name the slow point is not drawn
    assert not any(r is slow for r in pass_bar_rows(rows, {}))


def test_each_name_is_given_once_and_a_grids_default_gives_way_to_the_defaults():
    """Grids of one scene name the same points alike (cvcts-vs-csm and soft both have
    ``cvcts_thesis`` and ``csm_default``): each name labels one row, the first; a grid's
    ``default`` point is not named beside the method's defaults, which are named once."""
    csm_default = record("csm", today_defaults("csm"), point_name="csm_default", minute=1)
    thesis = record("cvcts", {"cascade_resolution": 512}, point_name="cvcts_thesis", minute=3)
    # the same points in another grid: the same record ids (a sweep's id holds no grid name)
    again = record("csm", today_defaults("csm"), point_name="csm_default", grid="soft",
                   minute=2) | {"record_id": csm_default["record_id"]}
    thesis_again = record("cvcts", {"cascade_resolution": 512}, point_name="cvcts_thesis",
                          grid="soft", minute=4) | {"record_id": thesis["record_id"]}
    names = named_points([csm_default, again, thesis, thesis_again])
    assert sorted(names.values()) == ["CSM defaults", "CVCTS thesis"]
    assert names[id(thesis)] == "CVCTS thesis" and id(thesis_again) not in names
    # one name, other settings: both keep it, each after its grid
    preset = record("cvcts", {"cascade_resolution": 512, "cone_trace_shader": "fragment"},
                    point_name="cvcts_thesis", grid="soft", minute=5)
    names = named_points([thesis, preset])
    assert names[id(thesis)] == "CVCTS thesis (cvcts-vs-csm)"
    assert names[id(preset)] == "CVCTS thesis (soft)"


def test_bar_labels_are_short_and_name_the_named_points():
    rows, slow = _many_points()
    names = named_points(rows)
    labels = short_labels(rows, names)
    assert all(len(t) <= 40 for t in labels)
    assert labels[-1] == "CVCTS thesis"
    assert labels[0] == "res=32, cone°=0.5"
    # the long labels it replaces: the point's overrides in full, over 40 characters
    assert all(len(r["point"]) > 40 for r in rows[:-1])
    other = record("cvcts", {"cascade_resolution": 32, "cone_aperture_deg": 0.5},
                   scene="box_plane")
    assert short_labels([rows[0], other], {})[1].startswith("box_plane: ")


def _label_boxes(spread: bool):
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(4.0, 3.0), layout="constrained")
    xs, ys = [1.0, 1.02, 1.04, 3.0], [0.96, 0.955, 0.95, 0.2]
    ax.scatter(xs, ys)
    ax.margins(0.08)
    fig.draw_without_rendering()
    _name_points(ax, [(x, y, f"point number {i}", "k") for i, (x, y) in enumerate(zip(xs, ys))],
                 spread=spread)
    renderer = fig.canvas.get_renderer()
    fig.draw(renderer)
    boxes = [Text.get_window_extent(t, renderer) for t in ax.texts]   # the text, not its arrow
    inside = all(fig.bbox.x0 <= b.x0 and b.x1 <= fig.bbox.x1 and fig.bbox.y0 <= b.y0
                 and b.y1 <= fig.bbox.y1 for b in boxes)
    overlaps = sum(a.overlaps(b) for a, b in itertools.combinations(boxes, 2))
    plt.close(fig)
    return len(boxes), inside, overlaps


def test_named_point_labels_stay_inside_and_clear_of_each_other():
    count, inside, overlaps = _label_boxes(spread=True)
    assert count == 4 and inside and overlaps == 0
    # the twin: labels of close points left where they start overlap
    assert _label_boxes(spread=False)[2] > 0


def test_the_headline_figure_follows_the_verdict_with_a_panel_per_scene_and_cost(
        tmp_path, monkeypatch):
    gpu = cost_sweep("dragon_plane") + [record("cvcts", today_defaults("cvcts")),
                                         record("csm", today_defaults("csm"))]
    rows = gpu + cost_sweep("sphere_plane", LLVMPIPE)
    panels = []
    real = sections._headline_plot
    monkeypatch.setattr(sections, "_headline_plot", lambda p: panels.extend(p) or real(p))
    plot = sections._headline(_scene_groups(rows), Palette(rows))
    assert plot is not None and plot.data.startswith(b"\x89PNG")
    # memory for both scenes, GPU time only for the scene an NVIDIA card timed
    assert [t for t, *_ in panels] == [
        "dragon_plane: IoU against memory",
        f"dragon_plane: IoU against GPU time ({H100})",
        "sphere_plane: IoU against memory"]
    assert sorted(panels[0][3].values()) == ["CSM defaults", "CVCTS defaults"]
    monkeypatch.undo()
    out = report.build_report([write_sweep(tmp_path / "s", rows)], tmp_path / "r")
    page = out.read_text()
    assert page.index('id="verdict"') < page.index('id="headline"') < page.index("<nav>")
    assert (tmp_path / "r" / "headline.png").is_file()
    assert "![IoU against cost, every scene" in (tmp_path / "r" / "index.md").read_text()
    # the twin: a scene of one point has no front to draw, so no headline figure
    one = [record("cvcts", today_defaults("cvcts"))]
    assert sections._headline(_scene_groups(one), Palette(one)) is None


def test_the_work_section_shows_the_counted_points_means_beside_time(tmp_path):
    counted = record("cvcts", {"cascade_resolution": 512}, **{
        "work.cvcts.cone.reads_per_traced": 2513.2, "work.cvcts.cone.samples_per_traced": 1042.0,
        "work.cvcts.cone.words": 7459315, "work.cvcts.cone.traced": 2968,
        "work.cvcts.voxelize.stores": 13211751, "work.cvcts.voxelize.stores.c0": 4645916})
    plain = record("cvcts", {"cascade_resolution": 256})
    out = report.build_report([write_sweep(tmp_path / "s", [counted, plain])], tmp_path / "r")
    page = out.read_text()
    section = page.split('<h2 id="work">')[1].split("<h2")[0]
    assert "<th>cone.reads_per_traced</th>" in section and "2,513.2" in section
    assert "13,211,751" in section and "stores.c0" not in section   # totals, not per cascade
    assert section.count("<tr><td>") == 1   # the counted point only
    assert "| CVCTS: point |" in (tmp_path / "r" / "index.md").read_text()
    # the twin: records that did not count have no work section
    out = report.build_report([write_sweep(tmp_path / "t", [plain])], tmp_path / "q")
    assert 'id="work"' not in out.read_text()
