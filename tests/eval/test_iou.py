"""IoU properties (hypothesis) and agreement with shapely's polygon intersection."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from shapely.geometry import Polygon

from cod_eval import iou_2d, iou_3d, iou_bev
from cod_eval.iou import bev_corners, iou_2d_paired, iou_3d_paired, iou_bev_paired

coord = st.floats(-20, 20, allow_nan=False)
size = st.floats(0.1, 6, allow_nan=False)
angle = st.floats(-math.pi, math.pi, allow_nan=False)


@st.composite
def box3d(draw) -> np.ndarray:
    """A camera box (x, y, z, h, w, l, ry)."""
    return np.array(
        [
            draw(coord),
            draw(st.floats(-2, 2)),
            draw(coord),
            draw(size),
            draw(size),
            draw(size),
            draw(angle),
        ]
    )


@st.composite
def near_pair(draw) -> tuple[np.ndarray, np.ndarray]:
    """Two boxes close enough to overlap often."""
    a = draw(box3d())
    b = a.copy()
    b[[0, 1, 2]] += [draw(st.floats(-2, 2)), draw(st.floats(-1, 1)), draw(st.floats(-2, 2))]
    b[3:6] = [draw(size), draw(size), draw(size)]
    b[6] = draw(angle)
    return a, b


@st.composite
def box2d(draw) -> np.ndarray:
    x1, y1 = draw(st.floats(0, 500)), draw(st.floats(0, 300))
    return np.array([x1, y1, x1 + draw(st.floats(1, 200)), y1 + draw(st.floats(1, 200))])


def _shapely_bev_iou(a: np.ndarray, b: np.ndarray) -> float:
    pa, pb = Polygon(bev_corners(a[None])[0]), Polygon(bev_corners(b[None])[0])
    inter = pa.intersection(pb).area
    return inter / (pa.area + pb.area - inter)


@settings(max_examples=300, deadline=None)
@given(near_pair())
def test_bev_iou_equals_shapely(pair: tuple[np.ndarray, np.ndarray]) -> None:
    a, b = pair
    got = iou_bev_paired(a[None], b[None])[0]
    assert got == pytest.approx(_shapely_bev_iou(a, b), abs=1e-6)


def test_bev_iou_equals_shapely_on_many_random_boxes() -> None:
    rng = np.random.default_rng(7)
    n = 3000
    a = np.column_stack(
        [
            rng.uniform(-3, 3, n),
            rng.uniform(-1, 1, n),
            rng.uniform(-3, 3, n),
            rng.uniform(0.2, 5, (n, 3)),
            rng.uniform(-4, 4, n),
        ]
    )
    b = np.column_stack(
        [
            rng.uniform(-3, 3, n),
            rng.uniform(-1, 1, n),
            rng.uniform(-3, 3, n),
            rng.uniform(0.2, 5, (n, 3)),
            rng.uniform(-4, 4, n),
        ]
    )
    got = iou_bev_paired(a, b)
    ref = np.array([_shapely_bev_iou(a[i], b[i]) for i in range(n)])
    assert (ref > 0).mean() > 0.3  # the test exercises real overlaps
    np.testing.assert_allclose(got, ref, atol=1e-6, rtol=0)


@settings(max_examples=200, deadline=None)
@given(near_pair())
def test_3d_iou_is_bev_intersection_times_height_overlap(
    pair: tuple[np.ndarray, np.ndarray],
) -> None:
    a, b = pair
    pa, pb = Polygon(bev_corners(a[None])[0]), Polygon(bev_corners(b[None])[0])
    # y points down and the location is the bottom centre: the box spans [y - h, y]
    dy = max(0.0, min(a[1], b[1]) - max(a[1] - a[3], b[1] - b[3]))
    inter = pa.intersection(pb).area * dy
    ref = inter / (a[3] * a[4] * a[5] + b[3] * b[4] * b[5] - inter)
    assert iou_3d_paired(a[None], b[None])[0] == pytest.approx(ref, abs=1e-6)


@settings(max_examples=200, deadline=None)
@given(near_pair())
def test_symmetric_and_bounded(pair: tuple[np.ndarray, np.ndarray]) -> None:
    a, b = pair
    for fn in (iou_bev_paired, iou_3d_paired):
        ab, ba = fn(a[None], b[None])[0], fn(b[None], a[None])[0]
        assert ab == pytest.approx(ba, abs=1e-12)
        assert 0.0 <= ab <= 1.0


@settings(max_examples=200, deadline=None)
@given(box3d(), box2d())
def test_identical_boxes_give_exactly_one(box: np.ndarray, box2: np.ndarray) -> None:
    assert iou_bev_paired(box[None], box[None])[0] == 1.0
    assert iou_3d_paired(box[None], box[None])[0] == 1.0
    assert iou_2d_paired(box2[None], box2[None])[0] == 1.0


@settings(max_examples=200, deadline=None)
@given(box3d(), st.floats(0.01, 5))
def test_disjoint_boxes_give_zero(box: np.ndarray, gap: float) -> None:
    far = box.copy()
    reach = 0.5 * (math.hypot(box[4], box[5]) + math.hypot(far[4], far[5]))
    far[0] += reach + gap  # beyond both bounding circles
    assert iou_bev_paired(box[None], far[None])[0] == 0.0
    above = box.copy()
    above[1] -= box[3] + gap  # stacked above (y points down): no vertical overlap
    assert iou_3d_paired(box[None], above[None])[0] == 0.0
    assert iou_bev_paired(box[None], above[None])[0] == 1.0


@settings(max_examples=200, deadline=None)
@given(near_pair(), angle, st.floats(-50, 50), st.floats(-50, 50), st.floats(-3, 3))
def test_invariant_to_a_common_rotation_and_translation(
    pair: tuple[np.ndarray, np.ndarray], phi: float, tx: float, tz: float, ty: float
) -> None:
    a, b = pair

    def move(box: np.ndarray) -> np.ndarray:
        out = box.copy()
        # rotating the x-z plane so that every heading turns by phi (devkit convention:
        # heading direction (cos ry, -sin ry)) maps (x, z) to (x c + z s, -x s + z c)
        c, s = math.cos(phi), math.sin(phi)
        out[0], out[2] = box[0] * c + box[2] * s + tx, -box[0] * s + box[2] * c + tz
        out[1] += ty
        out[6] += phi
        return out

    for fn in (iou_bev_paired, iou_3d_paired):
        before = fn(a[None], b[None])[0]
        after = fn(move(a)[None], move(b)[None])[0]
        assert after == pytest.approx(before, abs=1e-9)


def test_heading_convention_matches_the_devkit() -> None:
    # ry = 0: length along camera x; ry = pi/2: length along -z (devkit toPolygon)
    corners = bev_corners(np.array([[0, 0, 0, 1, 2, 4, 0.0], [0, 0, 0, 1, 2, 4, math.pi / 2]]))
    np.testing.assert_allclose(np.ptp(corners[0], axis=0), [4, 2], atol=1e-12)
    np.testing.assert_allclose(np.ptp(corners[1], axis=0), [2, 4], atol=1e-12)


def test_2d_iou_by_hand_and_devkit_criteria() -> None:
    a = np.array([[0, 0, 10, 10]])
    b = np.array([[5, 0, 15, 10], [10, 0, 20, 10], [20, 20, 30, 30]])
    np.testing.assert_allclose(iou_2d(a, b), [[50 / 150, 0.0, 0.0]])
    np.testing.assert_allclose(iou_2d(a, b, criterion="a"), [[0.5, 0.0, 0.0]])
    small = np.array([[2, 2, 4, 4]])
    assert iou_2d(small, a, criterion="a")[0, 0] == 1.0  # inside a DontCare region


def test_matrix_forms_match_the_paired_forms() -> None:
    rng = np.random.default_rng(3)
    a = np.column_stack(
        [rng.uniform(-2, 2, (5, 3)), rng.uniform(0.5, 3, (5, 3)), rng.uniform(-3, 3, 5)]
    )
    b = np.column_stack(
        [rng.uniform(-2, 2, (4, 3)), rng.uniform(0.5, 3, (4, 3)), rng.uniform(-3, 3, 4)]
    )
    bev, d3 = iou_bev(a, b), iou_3d(a, b)
    assert bev.shape == d3.shape == (5, 4)
    for i in range(5):
        for j in range(4):
            assert bev[i, j] == iou_bev_paired(a[i : i + 1], b[j : j + 1])[0]
            assert d3[i, j] == iou_3d_paired(a[i : i + 1], b[j : j + 1])[0]
    assert iou_bev(np.zeros((0, 7)), b).shape == (0, 4)


def test_contained_box_gives_the_area_ratio() -> None:
    big = np.array([[0, 1, 10, 2, 4, 8, 0.3]])
    small = np.array([[0, 1, 10, 1, 2, 4, 0.3]])  # same centre and heading, half each side
    assert iou_bev_paired(big, small)[0] == pytest.approx(0.25, abs=1e-12)
    # heights: small spans [0, 1], big spans [-1, 1] -> volume ratio 1/8
    assert iou_3d_paired(big, small)[0] == pytest.approx(1 / 8, abs=1e-12)


def test_bad_shapes_are_clear_errors() -> None:
    with pytest.raises(ValueError, match=r"expected an \(N, 7\) array"):
        iou_bev(np.zeros((3, 5)), np.zeros((3, 7)))
    with pytest.raises(ValueError, match="unknown criterion"):
        iou_2d(np.zeros((1, 4)), np.zeros((1, 4)), criterion="min")  # type: ignore[arg-type]
