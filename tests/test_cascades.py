"""Cascade math (thesis 3.1, 3.4, 4): snapping, selection, memory. Pure float64, no GL."""

from __future__ import annotations

import csv
from fractions import Fraction
from pathlib import Path

import numpy as np
import pytest
from hypothesis import assume, example, given
from hypothesis import strategies as st

from cvcts_eval.methods.cvcts.cascades import (MIB, RECEIVER_SLACK_VOXELS, build_cascades,
                                 cascade_memory_bytes, cascade_sides, select_cascade,
                                 snap_to_grid, total_memory_bytes, voxel_index_of)

REFERENCE = Path(__file__).resolve().parents[1] / "reference"

coords = st.floats(min_value=-1e7, max_value=1e7, allow_nan=False, allow_infinity=False)
points = st.tuples(coords, coords, coords)
resolutions = st.sampled_from([4, 8, 16, 64, 128, 256, 512, 1024, 2048])
# Any positive size; dyadic ones (short binary mantissa) make every centre exactly representable.
sizes = st.floats(min_value=1e-2, max_value=1e4, allow_nan=False, allow_infinity=False)
dyadic_sizes = st.builds(lambda m, e: m * 2.0**e, st.integers(1, 4095), st.integers(-6, 6))
counts = st.integers(1, 8)


def exact(x) -> Fraction:
    return Fraction(float(x))


# -- snapping --------------------------------------------------------------------------------

@given(points, dyadic_sizes, resolutions)
@example((0.03125, 0.0, 0.0), 1.0, 32)  # exactly half-way: ties go up
@example((1e7, -1e7, 9999999.999), 32.0, 512)
def test_snap_is_grid_aligned_idempotent_and_within_half_a_voxel(p, size, res):
    voxel = size / res
    c = snap_to_grid(p, voxel)
    for axis in range(3):
        k = exact(c[axis]) / exact(voxel)
        assert k.denominator == 1, "centre is not a whole number of voxels"
        assert abs(exact(c[axis]) - exact(p[axis])) <= exact(voxel) / 2
    np.testing.assert_array_equal(snap_to_grid(c, voxel), c)


@given(points, sizes, resolutions)
def test_index_is_exact_for_any_size(p, size, res):
    voxel = size / res
    index = voxel_index_of(p, voxel)
    for axis in range(3):
        assert abs(index[axis] * exact(voxel) - exact(p[axis])) <= exact(voxel) / 2


def test_ties_go_up():
    assert voxel_index_of((0.5, -0.5, 1.5), 1.0) == (1, 0, 2)


@given(points, dyadic_sizes, resolutions, counts,
       st.tuples(*[st.floats(0, 1, exclude_max=True)] * 3))
def test_moving_inside_one_voxel_cell_changes_no_centre(p, size, res, count, frac):
    for cascade in build_cascades(p, size, count, res):
        v = exact(cascade.voxel_size)
        # the cell of points that snap to this centre is [c - v/2, c + v/2) per axis
        inside = [float(exact(cascade.center[a]) - v / 2 + exact(frac[a]) * v) for a in range(3)]
        assume(all(exact(inside[a]) - (exact(cascade.center[a]) - v / 2) < v for a in range(3)))
        moved = build_cascades(inside, size, count, res)[cascade.index]
        assert moved.center_index == cascade.center_index
        np.testing.assert_array_equal(moved.center, cascade.center)


@given(points, dyadic_sizes, resolutions, st.tuples(*[st.integers(-1000, 1000)] * 3))
def test_moving_by_k_voxels_moves_the_centre_by_k_voxels(p, size, res, k):
    voxel = size / res
    before = voxel_index_of(p, voxel)
    shifted = [float(exact(p[a]) + k[a] * exact(voxel)) for a in range(3)]
    # the shifted camera must be exactly representable for the statement to be exact
    assume(all(exact(shifted[a]) == exact(p[a]) + k[a] * exact(voxel) for a in range(3)))
    after = voxel_index_of(shifted, voxel)
    assert tuple(a - b for a, b in zip(after, before)) == tuple(k)
    c0, c1 = snap_to_grid(p, voxel), snap_to_grid(shifted, voxel)
    for a in range(3):
        assert exact(c1[a]) - exact(c0[a]) == k[a] * exact(voxel)


def test_without_snapping_a_sub_voxel_move_changes_the_centre():
    """The discriminating twin: with snapping off, a move inside one cell moves the boxes."""
    a = build_cascades((0.01, 0.0, 0.0), 32.0, 3, 512, snap=False)
    b = build_cascades((0.02, 0.0, 0.0), 32.0, 3, 512, snap=False)
    assert not np.array_equal(a[0].center, b[0].center)
    a = build_cascades((0.01, 0.0, 0.0), 32.0, 3, 512)
    b = build_cascades((0.02, 0.0, 0.0), 32.0, 3, 512)
    assert np.array_equal(a[0].center, b[0].center)


def test_sides_double_per_cascade():
    np.testing.assert_array_equal(cascade_sides(32.0, 4), [32.0, 64.0, 128.0, 256.0])
    cascades = build_cascades((1.0, 2.0, 3.0), 32.0, 3, 512)
    assert [c.voxel_size for c in cascades] == [0.0625, 0.125, 0.25]
    assert [c.label for c in cascades] == ["Cascade_1", "Cascade_2", "Cascade_3"]


# -- selection -------------------------------------------------------------------------------

@given(points, dyadic_sizes, st.sampled_from([4, 16, 64, 512]), counts,
       st.tuples(*[st.floats(-3, 3)] * 3))
def test_selection_is_the_lowest_containing_cascade(cam, size, res, count, rel):
    cascades = build_cascades(cam, size, count, res)
    top = cascades[-1].size
    point = np.array(cam) + np.array(rel) * top / 2
    chosen = int(select_cascade(point, cascades)[0])
    if chosen >= 0:
        assert cascades[chosen].contains(point)
    for lower in cascades[: chosen if chosen >= 0 else count]:
        assert not lower.contains(point)


@given(points, dyadic_sizes, st.sampled_from([4, 16, 64, 512]), st.sampled_from([0, 1, 2]),
       st.sampled_from([-1.0, 1.0]), st.floats(0.01, 0.99))
def test_a_receiver_within_the_slack_of_a_face_is_in_the_box(cam, size, res, axis, side, frac):
    """A point ``frac`` of the slack outside cascade 0's face selects cascade 0 with
    :data:`RECEIVER_SLACK_VOXELS` and none without (a lone cascade); a point past the slack
    selects none even with it."""
    (c,) = build_cascades(cam, size, 1, res)
    slack = RECEIVER_SLACK_VOXELS * c.voxel_size
    point = c.center.copy()
    point[axis] += side * (c.size / 2 + frac * slack)
    assume(not c.contains(point))   # rounding of the sum may land it on the face
    assert select_cascade(point, (c,), RECEIVER_SLACK_VOXELS)[0] == 0
    assert select_cascade(point, (c,))[0] == -1
    point[axis] += side * 1.02 * slack
    assert select_cascade(point, (c,), RECEIVER_SLACK_VOXELS)[0] == -1


@given(points, dyadic_sizes, st.sampled_from([4, 16, 64, 512]), counts,
       st.tuples(*[st.floats(-1, 1)] * 3))
def test_selection_never_decreases_along_a_ray_leaving_the_camera(cam, size, res, count, d):
    d = np.array(d)
    assume(np.linalg.norm(d) > 1e-3)
    cascades = build_cascades(cam, size, count, res)
    t = np.linspace(0.0, 2.0 * cascades[-1].size, 400)
    samples = np.array(cam)[None, :] + t[:, None] * (d / np.linalg.norm(d))[None, :]
    chosen = select_cascade(samples, cascades)
    assert chosen[0] == 0, "the camera itself lies in Cascade_1"
    outside = np.where(chosen < 0, count, chosen)  # "none" ranks above every cascade
    assert np.all(np.diff(outside) >= 0)


def test_cascades_are_nested():
    for res in (4, 64, 512):
        cascades = build_cascades((0.3, 10.7, -5.1), 32.0, 4, res)
        for inner, outer in zip(cascades, cascades[1:]):
            assert np.all(inner.box_min >= outer.box_min) and np.all(inner.box_max <= outer.box_max)


# -- memory ----------------------------------------------------------------------------------

@given(st.sampled_from([4, 8, 16, 32, 64, 128, 256, 512, 1024, 2048]), counts,
       st.sampled_from([1, 2, 4]))
def test_memory_matches_the_formula(res, count, bpv):
    assert cascade_memory_bytes(res, bpv) == res * res * res * bpv
    assert total_memory_bytes(count, res, bpv) == count * res**3 * bpv
    cascades = build_cascades((0, 0, 0), 32.0, count, res, bytes_per_voxel=bpv)
    assert sum(c.memory_bytes for c in cascades) == total_memory_bytes(count, res, bpv)


@given(st.sampled_from([32, 64, 128, 256, 512, 1024, 2048]), counts)
def test_one_bit_voxels_take_an_eighth(res, count):
    from fractions import Fraction

    from cvcts_eval.methods.cvcts.voxel_format import VOXEL_FORMATS

    bit = VOXEL_FORMATS["r1"]
    assert bit == Fraction(1, 8) and VOXEL_FORMATS["r8"] == 1
    assert cascade_memory_bytes(res, bit) * 8 == cascade_memory_bytes(res, 1) == res**3
    assert total_memory_bytes(count, res, bit) == count * res**3 // 8
    cascades = build_cascades((0, 0, 0), 32.0, count, res, bytes_per_voxel=bit)
    assert sum(c.memory_bytes for c in cascades) == total_memory_bytes(count, res, bit)
    assert all(isinstance(c.memory_bytes, int) for c in cascades)
    # 3 x 512^3 bits: the 48 MB of the issue, against 384 MB of bytes
    assert total_memory_bytes(3, 512, bit) == 48 * MIB


@given(st.sampled_from([8, 16, 32, 64, 128, 256, 512, 1024, 2048, 4096]), counts,
       st.one_of(st.none(), st.sampled_from([2 ** k for k in range(6, 25)])))
def test_sparse_bricks_memory_is_their_table(res, count, capacity):
    """voxel_format "bricks": capacity slots of a 4-byte key and 8^3 bits a cascade, whatever the
    resolution; "auto" leaves room for four layers of bricks across the cascade."""
    from fractions import Fraction

    from cvcts_eval.methods.cvcts.voxel_format import auto_brick_capacity, bytes_per_voxel

    slots = auto_brick_capacity(res) if capacity is None else capacity
    if capacity is None:
        assert slots & (slots - 1) == 0 and slots >= max(4 * (res // 8) ** 2, 1024)
        assert slots < 2 * max(4 * (res // 8) ** 2, 1024)
    bpv = bytes_per_voxel("bricks", res, capacity)
    assert bpv == Fraction(slots * 68, res**3)
    assert cascade_memory_bytes(res, bpv) == slots * 68
    assert total_memory_bytes(count, res, bpv) == count * slots * 68
    cascades = build_cascades((0, 0, 0), 32.0, count, res, bytes_per_voxel=bpv)
    assert sum(c.memory_bytes for c in cascades) == total_memory_bytes(count, res, bpv)
    assert all(isinstance(c.memory_bytes, int) for c in cascades)


def test_sparse_bricks_fit_2048_cubed_in_tens_of_mb():
    from cvcts_eval.methods.cvcts.voxel_format import bytes_per_voxel

    # 3 cascades of 2048^3 in 2^17 slots each (the compact grid's point): 25.5 MB, where r1
    # needs 3 GB and r8 24 GB
    assert total_memory_bytes(3, 2048, bytes_per_voxel("bricks", 2048, 2 ** 17)) == 3 * 2 ** 17 * 68
    assert total_memory_bytes(3, 2048, bytes_per_voxel("r1", 2048)) == 3 * 2 ** 30


def test_memory_per_cascade_matches_thesis_table_4_4():
    # Table 4.4 (cascade resolution experiment, three cascades)
    assert [cascade_memory_bytes(r) / MIB for r in (64, 128, 256, 512)] == [0.25, 2, 16, 128]


def test_memory_matches_every_row_of_the_thesis_tables():
    with open(REFERENCE / "thesis_tables.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 21
    for row in rows:
        total = total_memory_bytes(int(row["cascade_count"]), int(row["cascade_resolution"]))
        assert total / MIB == float(row["memory_mb"]), row


@pytest.mark.parametrize("bad", [0, 3, 100, -4])
def test_non_power_of_two_resolution_is_refused(bad):
    with pytest.raises(ValueError):
        build_cascades((0, 0, 0), 32.0, 3, bad)
