"""PCD reading: ASCII, binary and LZF-compressed; missing fields and NaN points."""

from __future__ import annotations

import numpy as np
import pytest
from pypcd4 import Encoding, PointCloud

from cod_core.errors import CodInputError
from cod_datasets.pcd import read_pcd, write_pcd


def _cloud(n=500, seed=0):
    rng = np.random.default_rng(seed)
    pts = np.zeros((n, 4), np.float32)
    pts[:, :3] = np.round(rng.normal(0, 10, (n, 3)), 2)  # compressible, exact in ASCII
    pts[:, 3] = np.round(rng.random(n), 2)
    return pts


@pytest.mark.parametrize("encoding", [Encoding.ASCII, Encoding.BINARY, Encoding.BINARY_COMPRESSED])
def test_every_encoding_reads_back(tmp_path, encoding):
    pts = _cloud()
    path = tmp_path / "cloud.pcd"
    PointCloud.from_xyzi_points(pts).save(path, encoding=encoding)
    points, info = read_pcd(path)
    np.testing.assert_allclose(points, pts, atol=1e-6)
    assert info["intensity_field"] == "intensity"


def test_writer_round_trip_is_lzf(tmp_path):
    pts = _cloud(2000)
    write_pcd(tmp_path / "c.pcd", pts)
    assert b"DATA binary_compressed" in (tmp_path / "c.pcd").read_bytes()[:400]
    np.testing.assert_array_equal(read_pcd(tmp_path / "c.pcd")[0], pts)


def test_pcd_without_xyz_is_an_error(tmp_path):
    path = tmp_path / "abc.pcd"
    PointCloud.from_points(np.ones((3, 3), np.float32), ("a", "b", "c"), (np.float32,) * 3).save(
        path
    )
    with pytest.raises(CodInputError, match=r"abc\.pcd: PCD has no x/y/z field"):
        read_pcd(path)


def test_nan_points_raise_or_are_dropped(tmp_path):
    pts = _cloud(50)
    pts[7, 1] = np.nan
    path = tmp_path / "nan.pcd"
    PointCloud.from_xyzi_points(pts).save(path, encoding=Encoding.BINARY)
    with pytest.raises(CodInputError, match=r"nan\.pcd: 1 of 50 points have NaN"):
        read_pcd(path)
    points, info = read_pcd(path, drop_invalid=True)
    assert len(points) == 49 and info["dropped_invalid"] == 1


def test_not_a_pcd(tmp_path):
    path = tmp_path / "junk.pcd"
    path.write_bytes(b"\x00\x01garbage")
    with pytest.raises(CodInputError, match=r"junk\.pcd: not a PCD file"):
        read_pcd(path)
