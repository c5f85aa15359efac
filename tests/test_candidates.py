"""GPD-style candidates on synthetic object clouds: geometry, antipodality, ranking, counts, errors."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from rig.config import CandidateConfig
from rig.grasping.candidates import CandidateError, GraspCandidates, generate_candidates
from rig.grasping.hand import make_hand, profile_windows, window_minima
from rig.grasping.voxels import support_walls, voxelise

CFG = CandidateConfig()
CENTRE_XY = (-0.5, 0.0)
CAM_A = (-0.2, 0.3, 0.5)          # above and to the +x +y side of the object
CAM_B = (-0.8, -0.3, 0.5)         # the opposite side


# ----------------------------------------------------------------------------------------- synthetic clouds


def box_cloud(size, cams=(CAM_A,), spacing=0.003, noise_m=0.0005, seed=0):
    """Points on the faces of an axis-aligned box standing on z = 0 that a camera sees, outward normals."""
    rng = np.random.default_rng(seed)
    half = np.asarray(size, float) / 2
    centre = np.array([CENTRE_XY[0], CENTRE_XY[1], half[2]])
    pts, nrm = [], []
    for ax in range(3):
        for sgn in (-1.0, 1.0):
            if ax == 2 and sgn < 0:
                continue                                   # the bottom face is on the table
            o = [i for i in range(3) if i != ax]
            g0 = np.arange(-half[o[0]], half[o[0]] + 1e-9, spacing)
            g1 = np.arange(-half[o[1]], half[o[1]] + 1e-9, spacing)
            A, B = np.meshgrid(g0, g1, indexing="ij")
            P = np.zeros((A.size, 3))
            P[:, o[0]], P[:, o[1]], P[:, ax] = A.ravel(), B.ravel(), sgn * half[ax]
            P += centre
            n = np.zeros(3)
            n[ax] = sgn
            seen = np.zeros(len(P), bool)
            for cam in cams:
                seen |= (np.asarray(cam) - P) @ n > 0
            pts.append(P[seen])
            nrm.append(np.tile(n, (int(seen.sum()), 1)))
    P = np.concatenate(pts)
    return P + rng.normal(0.0, noise_m, P.shape), np.concatenate(nrm), centre, half


def cylinder_cloud(radius, height, cams=(CAM_A,), spacing=0.003, noise_m=0.0005, seed=0):
    """Points on the lateral surface and top of an upright cylinder on z = 0 that a camera sees."""
    rng = np.random.default_rng(seed)
    c = np.array([CENTRE_XY[0], CENTRE_XY[1], 0.0])
    na, nz = int(2 * np.pi * radius / spacing), int(height / spacing) + 1
    T, Z = np.meshgrid(np.arange(na) * 2 * np.pi / na, np.linspace(0, height, nz), indexing="ij")
    side_n = np.stack([np.cos(T.ravel()), np.sin(T.ravel()), np.zeros(T.size)], 1)
    side_p = side_n * radius + np.stack([np.zeros(T.size), np.zeros(T.size), Z.ravel()], 1) + c
    g = np.arange(-radius, radius + 1e-9, spacing)
    X, Y = np.meshgrid(g, g)
    m = X ** 2 + Y ** 2 <= radius ** 2
    top_p = np.stack([X[m], Y[m], np.full(m.sum(), height)], 1) + c
    P = np.concatenate([side_p, top_p])
    N = np.concatenate([side_n, np.tile([0.0, 0.0, 1.0], (int(m.sum()), 1))])
    seen = np.zeros(len(P), bool)
    for cam in cams:
        seen |= np.einsum("ij,ij->i", np.asarray(cam) - P, N) > 0
    P, N = P[seen], N[seen]
    return P + rng.normal(0.0, noise_m, P.shape), N, c


# ----------------------------------------------------------------------------------------- geometry helpers


def in_grasp_frame(T, P):
    return (P - T[:3, 3]) @ T[:3, :3]               # rows: (x approach, y thickness, z closing)


def hand_points_inside(T, P, cfg=CFG):
    """Cloud points inside the fingers or the base of the hand at grasp pose T (boxes of facts §6 geometry)."""
    x, y, z = in_grasp_frame(T, P).T
    tip, depth, od = cfg.tcp_behind_tips_m, cfg.hand_depth_m, cfg.hand_outer_diameter_m
    gap = od - 2 * cfg.finger_width_m
    slab = np.abs(y) <= cfg.hand_height_m / 2
    fingers = slab & (x >= tip - depth) & (x <= tip) & (np.abs(z) >= gap / 2) & (np.abs(z) <= od / 2)
    base = slab & (x >= tip - depth - cfg.base_depth_m) & (x <= tip - depth) & (np.abs(z) <= od / 2)
    return int((fingers | base).sum())


def hand_box_corners(T, cfg=CFG):
    """World corners of the two finger boxes and the base box."""
    tip, depth, od, fw = cfg.tcp_behind_tips_m, cfg.hand_depth_m, cfg.hand_outer_diameter_m, cfg.finger_width_m
    hh = cfg.hand_height_m / 2
    boxes = [((tip - depth, tip), (od / 2 - fw, od / 2)), ((tip - depth, tip), (-od / 2, -od / 2 + fw)),
             ((tip - depth - cfg.base_depth_m, tip - depth), (-od / 2, od / 2))]
    corners = [[x, y, z, 1.0] for xs, zs in boxes for x in xs for y in (-hh, hh) for z in zs]
    return (T @ np.array(corners).T).T[:, :3]


def closing_extremes(T, P, cfg=CFG):
    """The outermost cloud points along the closing axis between the fingers (world), or None."""
    x, y, z = in_grasp_frame(T, P).T
    gap = cfg.hand_outer_diameter_m - 2 * cfg.finger_width_m
    tip = cfg.tcp_behind_tips_m
    m = (x >= tip - cfg.hand_depth_m) & (x <= tip) & (np.abs(y) <= cfg.hand_height_m / 2) & (np.abs(z) < gap / 2)
    if not m.any():
        return None
    Q, zz = P[m], z[m]
    return Q[np.argmin(zz)], Q[np.argmax(zz)]


# ----------------------------------------------------------------------------------------- fixtures


@pytest.fixture(scope="module")
def box_two_views():
    P, N, centre, half = box_cloud((0.06, 0.09, 0.15), cams=(CAM_A, CAM_B))
    return P, N, centre, half, generate_candidates(P, N, CFG, np.random.default_rng(0))


@pytest.fixture(scope="module")
def box_one_view():
    P, N, centre, half = box_cloud((0.06, 0.09, 0.15))
    return P, N, centre, half, generate_candidates(P, N, CFG, np.random.default_rng(1))


# ----------------------------------------------------------------------------------------- tests


def test_top50_close_across_opposite_faces_within_friction_cone(box_two_views):
    P, _, centre, half, c = box_two_views
    assert c.n_found == 500
    for k in range(50):
        T = c.world_T_grasp[k]
        ext = closing_extremes(T, P)
        assert ext is not None
        lo, hi = ext[0] - centre, ext[1] - centre
        closing = T[:3, 2]
        ax = int(np.argmax(np.abs(closing)))
        assert ax != 2, "the box is 150 mm tall: no closing along z fits the 85 mm stroke"
        sgn = np.sign(closing[ax])
        # face normals: -sgn*e on the first finger's side, +sgn*e on the second: within the friction cone
        angle_deg = np.degrees(np.arccos(min(1.0, abs(closing[ax]))))
        assert angle_deg <= CFG.friction_cone_deg, (k, angle_deg)
        assert abs(lo[ax] + sgn * half[ax]) < 0.003, (k, lo, "first contact not on the face")
        assert abs(hi[ax] - sgn * half[ax]) < 0.003, (k, hi, "second contact not on the opposite face")
        assert 2 * half[ax] - 0.004 <= c.widths_m[k] <= CFG.max_aperture_m      # opens over the box


@pytest.mark.parametrize("which", ["box_two_views", "box_one_view"])
def test_no_hand_intersects_the_cloud_or_the_table(which, request):
    P, _, _, _, c = request.getfixturevalue(which)
    assert c.n_found == 500
    assert sum(hand_points_inside(T, P) for T in c.world_T_grasp) == 0
    lowest = min(hand_box_corners(T)[:, 2].min() for T in c.world_T_grasp)
    assert lowest >= -1e-9


def test_candidates_on_a_cylinder_do_not_intersect_it():
    P, N, _ = cylinder_cloud(0.037, 0.108)
    c = generate_candidates(P, N, CFG, np.random.default_rng(2))
    assert c.n_found == 500
    assert sum(hand_points_inside(T, P) for T in c.world_T_grasp) == 0


def test_output_conventions(box_one_view):
    _, _, centre, _, c = box_one_view
    assert isinstance(c, GraspCandidates)
    assert c.world_T_grasp.shape == (500, 4, 4) and c.scores.shape == (500,) and c.widths_m.shape == (500,)
    assert c.n_requested == CFG.n_candidates and c.n_found == len(c.scores)
    assert np.all(np.diff(c.scores) <= 0) and c.scores.min() >= 0 and c.scores.max() <= 1
    assert c.scores[0] > c.scores[-1]
    R = c.world_T_grasp[:, :3, :3]
    assert np.allclose(np.einsum("nji,njk->nik", R, R), np.eye(3), atol=1e-9)
    assert np.allclose(np.linalg.det(R), 1.0)
    assert np.allclose(c.world_T_grasp[:, 3], [0, 0, 0, 1])
    assert np.all(c.widths_m > 0) and np.all(c.widths_m <= CFG.max_aperture_m)
    # +x approaches into the object: the box centre lies ahead of the back of the hand base
    a = c.world_T_grasp[:, :3, 0]
    o = c.world_T_grasp[:, :3, 3]
    base_back = o + (CFG.tcp_behind_tips_m - CFG.hand_depth_m - CFG.base_depth_m) * a
    assert np.all(np.einsum("ij,ij->i", centre - base_back, a) > 0)
    # distinct hands
    key = np.round(np.concatenate([o / 0.001, a / 0.01, c.world_T_grasp[:, :3, 2] / 0.01], 1))
    assert len(np.unique(key, axis=0)) == 500


def test_centred_grasps_score_above_edge_grasps_on_a_cylinder():
    P, N, ctr = cylinder_cloud(0.037, 0.108, cams=(CAM_A, CAM_B))
    cfg = dataclasses.replace(CFG, n_candidates=100000)        # every hand found, not only the best 500
    c = generate_candidates(P, N, cfg, np.random.default_rng(3))
    o = c.world_T_grasp[:, :3, 3] - ctr
    a = c.world_T_grasp[:, :3, 0]
    k = np.array([0.0, 0.0, 1.0])
    ak = np.cross(a, k)
    nak = np.linalg.norm(ak, axis=1)
    # distance from the cylinder's axis to the approach line (origin + t * approach)
    d = np.where(nak > 1e-6, np.abs((o * ak).sum(1)) / np.maximum(nak, 1e-12), np.linalg.norm(o[:, :2], axis=1))
    centred, edge = d < 0.008, d > 0.02
    assert centred.sum() > 50 and edge.sum() > 50
    assert c.scores[centred].mean() > c.scores[edge].mean() + 0.2
    assert c.scores[centred].max() > c.scores[edge].max()
    assert np.all(d[:20] < 0.01)


def test_500_candidates_on_a_downsampled_single_view():
    P, N, _, _ = box_cloud((0.075, 0.075, 0.208))
    pick = np.random.default_rng(4).choice(len(P), 1024, replace=False)
    c = generate_candidates(P[pick], N[pick], CFG, np.random.default_rng(4), camera_position=CAM_A)
    assert c.n_found == 500 == len(c.world_T_grasp)
    assert c.stats["distinct"] == 500
    assert c.stats["samples"] >= CFG.num_samples or c.stats["samples"] == c.stats["voxels"]


def test_fewer_than_requested_are_reported_not_padded():
    P, N, _, _ = box_cloud((0.02, 0.02, 0.03), spacing=0.004)   # a small object: fewer than 500 hands exist
    c = generate_candidates(P, N, CFG, np.random.default_rng(5))
    assert 0 < c.n_found < CFG.n_candidates
    assert c.n_requested == CFG.n_candidates and c.n_found == len(c.scores) == len(c.world_T_grasp)
    assert c.stats["samples"] == c.stats["voxels"]       # every point was sampled before giving up
    assert sum(hand_points_inside(T, P) for T in c.world_T_grasp) == 0


def test_same_seed_same_candidates(box_one_view):
    P, N, _, _, c = box_one_view
    again = generate_candidates(P, N, CFG, np.random.default_rng(1))
    assert np.array_equal(again.world_T_grasp, c.world_T_grasp) and np.array_equal(again.scores, c.scores)
    other = generate_candidates(P, N, CFG, np.random.default_rng(99))
    assert not np.array_equal(other.world_T_grasp, c.world_T_grasp)


def test_estimated_normals_give_collision_free_candidates():
    P, _, _, _ = box_cloud((0.06, 0.09, 0.15))
    c = generate_candidates(P, None, CFG, np.random.default_rng(6), camera_position=CAM_A)
    assert c.n_found == 500
    assert sum(hand_points_inside(T, P) for T in c.world_T_grasp[:100]) == 0


def test_support_walls_complete_the_hidden_sides():
    P, N, centre, half = box_cloud((0.06, 0.09, 0.15))       # sees +x, +y and the top
    vox, _, _ = voxelise(P, N, 0.003)
    pts, nrm = support_walls(vox, 0.0, 0.006, 0.006)
    minus_x = nrm[:, 0] < -0.9
    minus_y = nrm[:, 1] < -0.9
    assert minus_x.sum() > 100 and minus_y.sum() > 100
    assert np.all(np.abs(pts[minus_x, 0] - (centre[0] - half[0])) < 0.004)
    assert np.all(np.abs(pts[minus_y, 1] - (centre[1] - half[1])) < 0.004)
    assert not np.any(nrm[:, 0] > 0.9) and not np.any(nrm[:, 1] > 0.9)    # the seen sides get none
    assert pts[:, 2].min() >= 0.0 and pts[:, 2].max() < 2 * half[2]


@pytest.mark.parametrize("points, normals, table, match", [
    (np.zeros((0, 3)), None, 0.0, "empty"),
    (np.array([[0.0, 0.0, 0.1], [np.nan, 0.0, 0.1]]), None, 0.0, "non-finite"),
    (np.array([[0.0, 0.0, 0.1], [0.01, 0.0, 0.1]]), np.array([[0.0, 0.0, 1.0], [np.nan, 0, 1]]), 0.0, "normals"),
    (np.array([[0.0, 0.0, -0.01], [0.01, 0.0, 0.0]]), None, 0.0, "above the table"),
])
def test_bad_clouds_raise_candidate_error(points, normals, table, match):
    with pytest.raises(CandidateError, match=match):
        generate_candidates(points, normals, CFG, np.random.default_rng(0), table_z_m=table)
    assert issubclass(CandidateError, ValueError)


def test_table_plane_can_be_disabled():
    P, N, _, _ = box_cloud((0.04, 0.04, 0.06))
    P = P - [0.0, 0.0, 0.2]                                   # the whole object below z = 0
    with pytest.raises(CandidateError):
        generate_candidates(P, N, CFG, np.random.default_rng(0))
    c = generate_candidates(P, N, CFG, np.random.default_rng(0), table_z_m=None)
    assert c.n_found > 0 and c.stats["wall_points"] == 0


@pytest.mark.parametrize("placements, outer_m, finger_m", [(10, 0.105, 0.01), (1, 0.105, 0.01), (7, 0.09, 0.02),
                                                           (25, 0.12, 0.005)])
def test_window_minima_equal_a_sliding_minimum_filter(placements, outer_m, finger_m):
    """The sparse-table window minima equal scipy's centred sliding minimum sampled at each placement (the
    definition of the profile windows), clipped windows at the profile's end included."""
    from scipy.ndimage import minimum_filter1d

    cfg = dataclasses.replace(CandidateConfig(), lateral_placements=placements, hand_outer_diameter_m=outer_m,
                              finger_width_m=finger_m)
    hand = make_hand(cfg, 0.003)
    rng = np.random.default_rng(4)
    prof = rng.uniform(-0.02, 0.05, size=(37, hand.n_bins)).astype(np.float32)
    prof[rng.random(prof.shape) < 0.6] = np.inf           # most bins empty, as in a real profile
    half_od = hand.od / 2
    spans = ((-half_od - hand.rho, -half_od + hand.fw + hand.rho), (half_od - hand.fw - hand.rho, half_od + hand.rho),
             (-half_od - hand.rho, half_od + hand.rho), (half_od, half_od + 0.2))   # the last runs off the end
    got = window_minima(prof, profile_windows(hand, prof.shape[1], spans))
    for (y0, y1), g in zip(spans, got):
        lo = max(math.floor((hand.offsets[0] + y0 - hand.y_lo) / hand.bin_m - 1e-9), 0)
        size = math.floor((hand.offsets[0] + y1 - hand.y_lo) / hand.bin_m + 1e-9) - lo + 1
        ref = minimum_filter1d(prof, size=size, axis=1, mode="constant", cval=np.inf)
        cols = np.minimum(lo + np.arange(hand.offsets.size) * hand.sub + size // 2, prof.shape[1] - 1)
        assert g.shape == (prof.shape[0], hand.offsets.size)
        np.testing.assert_array_equal(g, ref[:, cols])
