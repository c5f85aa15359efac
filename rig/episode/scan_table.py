"""The four scan poses of the default camera geometry, as :func:`rig.episode.scan_poses.find_scan_poses`
finds them on the nominal rig: written by ``python -m rig.episode.scan_poses``, not by hand.

Regenerate it after a change to the arm, the tool stack, the camera's default geometry or the search;
tests/test_scan.py fails until then. A process takes these instead of searching (about 0.6 s of IK), as the real
rig replays four taught viewpoints.
"""

#: The camera settings the poses were found for (rig.episode.scan_poses.GEOMETRY_FIELDS).
CAMERA_GEOMETRY = {
    'width_px': 640,
    'height_px': 480,
    'fx_px': 615.0,
    'fy_px': 615.0,
    'cx_px': 319.5,
    'cy_px': 239.5,
    'min_range_m': 0.17,
    'max_range_m': 3.0,
}

#: One row per scan index: (azimuth_deg, elevation_deg, distance_m, the arm's joint angles in rad, shoulder_pan
#: to wrist_3). The camera pose follows from the first three (rig.episode.scan_poses.view_world_T_optical).
POSES = (
    (30.0, 45.0, 0.9000000000000004,
     (4.503586444206312, -2.1361903257925285, -0.24925413227687265,
      0.2252676150935239, -2.1244346307419426, -0.9044481811106918)),
    (-30.0, 45.0, 0.8250000000000003,
     (4.821289742560771, -1.5545710971610553, 0.8608669851839943,
      -0.34319084352512713, -2.1776919471638996, 0.8033669725944441)),
    (0.0, 75.0, 0.6500000000000001,
     (2.64183177790274, -1.8659762415175374, 0.926192179139494,
      -0.8619931751486366, -1.4464458140001029, -2.056113405769988)),
    (0.0, 45.0, 0.9000000000000004,
     (3.5080594075544584, -2.5869018173150673, 1.035741464033271,
      -0.7707073273833037, -1.8269585585583417, -1.3057891136069257)),
)
