"""The paper's point-cloud preprocessing and PCD files, on a rendered box scene and on synthetic clouds."""

from __future__ import annotations

import dataclasses
import struct

import mujoco
import numpy as np
import pytest
from box_scene import BOX_POS_M as _BOX_POS
from box_scene import BOX_SIZE_M as _BOX_SIZE  # noqa: E402
from box_scene import BOX_YAW_DEG, box_scene
from scipy.spatial.transform import Rotation

import rig  # noqa: F401  (sets MUJOCO_GL before mujoco loads)
from rig.config import CameraConfig, CloudConfig
from rig.errors import InputError
from rig.io.pcd import read_pcd, write_pcd
from rig.sensing.camera import DepthCamera
from rig.sensing.cloud import (
    crop_mask,
    estimate_normals,
    orient_away_from,
    preprocess,
    ransac_plane,
    statistical_outliers,
)

BOX_SIZE_M = np.array(_BOX_SIZE)
BOX_POS_M = np.array(_BOX_POS)


@pytest.fixture(scope="module")
def scan():
    """A noisy D435 frame of a box on the table (two side faces and the top in view) + ground-truth labels."""
    cfg = CameraConfig()
    m, d = box_scene(cfg)
    cam = DepthCamera(m, "oblique", cfg)
    cap = cam.capture(d, np.random.default_rng(7))
    cloud = cap.cloud()
    _, geom = cam.raycast(d)
    box_geom = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "object_visual")
    is_box = (geom.reshape(-1) == box_geom)[cloud.pixel_index]        # per cloud point, ground truth
    table_only = DepthCamera(m, "top", cfg).capture(d, np.random.default_rng(8), rgb=False).cloud(False)
    cam.close()
    return cloud, is_box, table_only


def box_face_normals(points: np.ndarray) -> np.ndarray:
    """Outward normal of the box face nearest to each point (world)."""
    R = Rotation.from_euler("z", BOX_YAW_DEG, degrees=True).as_matrix()
    q = (points - BOX_POS_M - [0, 0, BOX_SIZE_M[2] / 2]) @ R
    axis = np.argmax(np.abs(q) / (BOX_SIZE_M / 2), axis=1)
    n_box = np.zeros_like(q)
    n_box[np.arange(len(q)), axis] = np.sign(q[np.arange(len(q)), axis])
    return n_box @ R.T


def test_box_scene_preprocessing(scan):
    cloud, is_box, _ = scan
    cfg = CloudConfig(downsample_points=10_000_000)          # keep everything to count survivors
    out = preprocess(cloud.points, cloud.colors, cfg, np.random.default_rng(0))
    st = out.stats
    assert st["input"] >= st["finite"] >= st["cropped"] >= st["above_plane"] >= st["sor_kept"] == st["output"]
    # The table plane is found: z = 0 within 0.2 deg and 1 mm, normal towards the object.
    a, b, c, d = out.plane
    assert np.degrees(np.arccos(c)) < 0.2 and abs(d) < 1e-3
    # Hardly anything of the table is left.
    assert (np.abs(out.points[:, 2]) <= CloudConfig().ransac_distance_m).mean() <= 0.01
    assert is_box[out.indices].mean() >= 0.99
    # The object's visible surface survives. Plane removal takes the bottom 7.5 mm by construction; crop and
    # plane removal keep all of the rest. The paper's statistical outlier removal (20, 1.5) then removes the
    # sparsest object points (the far, lower parts of the side faces): measured 93% kept in this view.
    box_idx = np.flatnonzero(is_box)
    above_band = box_idx[cloud.points[box_idx, 2] > 2 * CloudConfig().ransac_distance_m]
    kept = np.isin(above_band, out.indices)
    before_sor = preprocess(cloud.points, None, dataclasses.replace(cfg, sor_std_ratio=100.0),
                            np.random.default_rng(0))
    assert np.isin(above_band, before_sor.indices).mean() >= 0.995
    assert kept.mean() >= 0.90
    # Normals are unit and outward (the true face normal) for >= 95 %.
    assert np.allclose(np.linalg.norm(out.normals, axis=1), 1.0)
    on_box = is_box[out.indices]
    dots = np.einsum("ij,ij->i", out.normals[on_box], box_face_normals(out.points[on_box]))
    assert (dots > 0).mean() >= 0.95
    assert (dots > 0.9).mean() >= 0.8                        # and mostly close to it, not just the right side
    # Colours travel with their points.
    assert np.array_equal(out.colors, cloud.colors[out.indices])
    assert np.array_equal(out.points, cloud.points[out.indices])


def test_default_downsampling_and_normals_do_not_depend_on_it(scan):
    cloud, _, _ = scan
    full = preprocess(cloud.points, None, CloudConfig(downsample_points=10_000_000), np.random.default_rng(0))
    small = preprocess(cloud.points, None, CloudConfig(), np.random.default_rng(0))
    assert len(small) == 1024 < len(full)
    assert len(np.unique(small.indices)) == 1024 and np.isin(small.indices, full.indices).all()
    pos = np.searchsorted(full.indices, small.indices)
    assert np.allclose(small.normals, full.normals[pos], atol=1e-9)
    again = preprocess(cloud.points, None, CloudConfig(), np.random.default_rng(0))
    assert np.array_equal(again.indices, small.indices)
    few = preprocess(cloud.points, None, CloudConfig(downsample_points=len(full) + 5), np.random.default_rng(0))
    assert len(few) == len(full)                             # fewer points than the target: all kept


def test_nan_points_are_dropped(scan):
    cloud, _, _ = scan
    pts = cloud.points.copy()
    bad = np.random.default_rng(1).choice(len(pts), 5000, replace=False)
    pts[bad, np.random.default_rng(2).integers(0, 3, bad.size)] = np.nan
    out = preprocess(pts, None, CloudConfig(downsample_points=10_000_000), np.random.default_rng(0))
    assert out.stats["finite"] == len(pts) - 5000
    assert np.isfinite(out.points).all() and not np.isin(bad, out.indices).any()
    assert len(out) > 10000
    # the crop it reports is the workspace box's, NaN rows outside; the same with and without NaNs
    inside = crop_mask(pts, CloudConfig())
    assert np.array_equal(out.cropped, np.flatnonzero(inside)) and out.stats["cropped"] == inside.sum()
    clean = preprocess(cloud.points, None, CloudConfig(), np.random.default_rng(0))
    assert np.array_equal(clean.cropped, np.flatnonzero(crop_mask(cloud.points, CloudConfig())))
    assert np.isin(clean.indices, clean.cropped).all() and not np.isin(bad, out.cropped).any()


def test_nothing_above_the_table_gives_an_empty_cloud(scan):
    _, _, table_only = scan
    out = preprocess(table_only.points, None, CloudConfig(crop_x_m=(-0.7, -0.3), crop_y_m=(-0.5, -0.1)),
                     np.random.default_rng(0))
    assert out.stats["cropped"] > 10000
    assert len(out) <= 10                                    # only stray noise, if anything
    for pts in (np.zeros((0, 3)), np.full((100, 3), np.nan), np.array([[5.0, 5.0, 5.0]]),
                table_only.points[np.abs(table_only.points[:, 2]) < 1e-3]):
        empty = preprocess(pts, None, CloudConfig(), np.random.default_rng(0))
        assert empty.empty and empty.points.shape == (0, 3) and empty.normals.shape == (0, 3)
        assert empty.indices.shape == (0,) and empty.stats["output"] == 0
    with pytest.raises(InputError, match="shape"):
        preprocess(np.zeros((10, 2)))


def test_building_blocks_on_synthetic_clouds():
    rng = np.random.default_rng(0)
    # RANSAC finds a tilted plane among 30 % clutter.
    n = np.array([0.1, -0.2, 1.0]) / np.linalg.norm([0.1, -0.2, 1.0])
    u = np.cross(n, [1, 0, 0])
    u /= np.linalg.norm(u)
    v = np.cross(n, u)
    st = rng.uniform(-0.2, 0.2, (7000, 2))
    plane_pts = st[:, :1] * u + st[:, 1:] * v + 0.3 * n + rng.normal(0, 0.001, (7000, 1)) * n
    clutter = rng.uniform(-0.2, 0.2, (3000, 3)) + [0, 0, 0.5]
    pts = np.vstack([plane_pts, clutter])
    plane, inl = ransac_plane(pts, 0.0075, 200, rng)
    assert abs(abs(plane[:3] @ n) - 1) < 1e-4 and abs(abs(plane[3]) - 0.3) < 1e-3
    assert inl[:7000].mean() > 0.99 and inl[7000:].mean() < 0.1
    # Statistical outlier removal drops isolated points, keeps a dense grid.
    g = np.stack(np.meshgrid(np.arange(60), np.arange(60)), -1).reshape(-1, 2) * 0.002
    grid = np.column_stack([g, np.zeros(len(g))])
    far = rng.uniform(-0.1, 0.2, (20, 3)) + [0, 0, 0.05]
    keep = statistical_outliers(np.vstack([grid, far]), 20, 1.5)
    assert keep[:len(grid)].mean() > 0.97 and not keep[len(grid):].any()
    # Normals of a sphere point radially outward once oriented away from its centre.
    d = rng.normal(size=(3000, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    sphere = 0.05 * d + [0.1, 0.2, 0.3]
    normals, ok = estimate_normals(sphere, sphere, 0.1, 30)
    oriented = orient_away_from(sphere, normals, np.array([0.1, 0.2, 0.3]))
    assert ok.all() and (np.einsum("ij,ij->i", oriented, d) > 0.98).mean() > 0.99


def test_pcd_round_trip(tmp_path):
    rng = np.random.default_rng(0)
    pts = rng.uniform(-1, 1, (500, 3))
    pts[3] = np.nan
    cols = rng.integers(0, 256, (500, 3)).astype(np.uint8)
    nrm = rng.normal(size=(500, 3))
    for binary in (True, False):
        path = tmp_path / f"c_{binary}.pcd"
        write_pcd(path, pts, cols, nrm, binary=binary)
        got = read_pcd(path)
        assert np.allclose(got.points, pts.astype(np.float32), equal_nan=True, atol=0)
        assert np.array_equal(got.colors, cols)
        assert np.allclose(got.normals, nrm.astype(np.float32), atol=0)
        assert (got.width, got.height) == (500, 1)
        assert not list(tmp_path.glob("*.tmp"))
    write_pcd(tmp_path / "plain.pcd", pts[:10])
    plain = read_pcd(tmp_path / "plain.pcd")
    assert plain.colors is None and plain.normals is None and plain.points.shape == (10, 3)


def test_pcd_other_writers_layouts(tmp_path):
    # PCL's ascii writer prints a packed float rgb as its integer value.
    text = ("VERSION 0.7\nFIELDS x y z rgb\nSIZE 4 4 4 4\nTYPE F F F F\nCOUNT 1 1 1 1\nWIDTH 2\nHEIGHT 1\n"
            "VIEWPOINT 0 0 0 1 0 0 0\nPOINTS 2\nDATA ascii\n0.1 0.2 0.3 16711680\n-1 nan 2 65280\n")
    (tmp_path / "pcl.pcd").write_text(text)
    got = read_pcd(tmp_path / "pcl.pcd")
    assert got.colors.tolist() == [[255, 0, 0], [0, 255, 0]]
    assert np.isnan(got.points[1, 1]) and got.points[0].tolist() == pytest.approx([0.1, 0.2, 0.3])
    # binary_compressed: field-major data, LZF-compressed (here: literal runs only, a valid LZF stream).
    xyz = np.array([[1.0, 2.0, 3.0], [4.0, 5.0, 6.0], [7.0, 8.0, 9.0]], np.float32)
    raw = xyz.T.copy().tobytes()                             # x x x y y y z z z
    comp = b"".join(bytes([len(raw[i:i + 32]) - 1]) + raw[i:i + 32] for i in range(0, len(raw), 32))
    header = (b"VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 3\nHEIGHT 1\nPOINTS 3\n"
              b"DATA binary_compressed\n")
    (tmp_path / "comp.pcd").write_bytes(header + struct.pack("<II", len(comp), len(raw)) + comp)
    assert np.array_equal(read_pcd(tmp_path / "comp.pcd").points, xyz)
    # an LZF back reference (overlapping copy): "abc" then 6 bytes from offset 3 back, as three U1 fields
    u8_header = header.replace(b"SIZE 4 4 4\nTYPE F F F", b"SIZE 1 1 1\nTYPE U U U")
    for name, stream in (("lzf", bytes([2]) + b"abc" + bytes([(4 << 5), 2])),
                         ("bad_lzf", bytes([2]) + b"abc" + bytes([(4 << 5), 9]))):
        (tmp_path / f"{name}.pcd").write_bytes(u8_header + struct.pack("<II", len(stream), 9) + stream)
    assert read_pcd(tmp_path / "lzf.pcd").points.tolist() == [[97, 97, 97], [98, 98, 98], [99, 99, 99]]
    with pytest.raises(InputError, match="bad_lzf.pcd"):
        read_pcd(tmp_path / "bad_lzf.pcd")
    # malformed files name themselves
    (tmp_path / "bad.pcd").write_text("VERSION 0.7\nFIELDS x y\nDATA ascii\n")
    with pytest.raises(InputError, match="bad.pcd"):
        read_pcd(tmp_path / "bad.pcd")
    (tmp_path / "short.pcd").write_bytes(header.replace(b"binary_compressed", b"binary") + b"\0" * 10)
    with pytest.raises(InputError, match="short.pcd"):
        read_pcd(tmp_path / "short.pcd")
    with pytest.raises(InputError, match="missing.pcd"):
        read_pcd(tmp_path / "missing.pcd")


def test_pcd_compressed_clouds_and_pcl_colours(tmp_path):
    from pypcd4 import Encoding, PointCloud
    # a full 640x480 binary_compressed cloud as a depth camera gives it (a smooth surface quantised to 1 mm,
    # holes, blocks of colour), so that the LZF stream is a real one with many back references
    rng = np.random.default_rng(1)
    v, u = np.mgrid[0:480, 0:640]
    z = np.round(0.6 + 0.1 * np.sin(u / 80.0) + 0.05 * v / 480.0, 3)
    xyz = np.stack([(u - 320) / 615.0 * z, (v - 240) / 615.0 * z, z], -1).reshape(-1, 3).astype(np.float32)
    xyz[rng.random(len(xyz)) < 0.05] = np.nan
    cols = (np.stack([u // 64, v // 48, np.zeros_like(u)], -1).reshape(-1, 3) * 20).astype(np.uint8)
    PointCloud.from_points([xyz[:, 0], xyz[:, 1], xyz[:, 2], PointCloud.encode_rgb(cols)], ("x", "y", "z", "rgb"),
                           [np.float32] * 4).save(tmp_path / "full.pcd", encoding=Encoding.BINARY_COMPRESSED)
    assert b"\nDATA binary_compressed\n" in (tmp_path / "full.pcd").read_bytes()[:300]
    got = read_pcd(tmp_path / "full.pcd")
    np.testing.assert_array_equal(got.points, xyz.astype(np.float64))
    assert np.array_equal(got.colors, cols) and (got.width, got.height) == (640 * 480, 1)
    # PCL's ascii writer prints a packed float colour with its alpha byte (0xFF123456): read exactly;
    # COUNT may be left out (1 each), values may be separated by any whitespace
    text = ("VERSION 0.7\nFIELDS x y z rgb\nSIZE 4 4 4 4\nTYPE F F F F\nWIDTH 1\nHEIGHT 1\nPOINTS 1\n"
            f"DATA ascii\n0.1  0.2 0.3 {0xFF123456}\n")
    (tmp_path / "alpha.pcd").write_text(text)
    assert read_pcd(tmp_path / "alpha.pcd").colors.tolist() == [[0x12, 0x34, 0x56]]


def test_the_neighbour_queries_equal_scipys_exactly():
    """rig.sensing.neighbours (pykdtree, one thread) gives scipy's cKDTree answer bit for bit: the distances
    and, for distinct distances, the neighbours and their order; a neighbour missing within the radius is
    (inf, N)."""
    from scipy.spatial import cKDTree

    from rig.sensing.neighbours import NeighbourTree
    rng = np.random.default_rng(4)
    support = rng.normal(0.0, 0.05, (20000, 3)) + [0.4, -0.1, 0.05]
    query = support[rng.choice(len(support), 500, replace=False)] + rng.normal(0, 1e-3, (500, 3))
    query[:5] = [5.0, 5.0, 5.0]                              # nothing within the radius
    tree = NeighbourTree(support)
    for k, radius in ((20, np.inf), (30, 0.01), (1, 0.02)):
        d, i = tree.query(query, k, radius)
        ds, is_ = cKDTree(support).query(query, k=k, distance_upper_bound=radius)
        ds, is_ = ds.reshape(d.shape), is_.reshape(i.shape)
        assert d.shape == i.shape == (500, k) and i.dtype == np.int64
        assert np.array_equal(d, ds)
        assert np.array_equal(i, is_)
    d, i = tree.query(query[:5], 3, 0.1)
    assert np.isinf(d).all() and (i == len(support)).all()
    with pytest.raises(ValueError, match="k = 20001"):
        tree.query(query, 20001)
