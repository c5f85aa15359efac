"""The wrist camera's colour image is plausible against the scene's own colours: rendered in linear light and
encoded as sRGB, under a room's lighting, each object part and the table show their colour's hue at a plausible
brightness (the side of a bottle is not dark maroon when its colour is pink)."""

from __future__ import annotations

import colorsys

import mujoco
import numpy as np
import pytest

import rig  # noqa: F401  (sets MUJOCO_GL before mujoco loads)
from rig.config import load_config
from rig.episode.runner import EpisodeRunner
from rig.sensing.camera import SRGB_ENCODE_U8, linear_to_srgb, srgb_to_linear


def _parts_seen(obj: str, seed: int = 0, placement: str = "upright"):
    """{geom name: (pixels seen, their median sRGB colour, the geom's own colour, 0..255)} at the episode's scan,
    the pixels found by the camera's ray cast (a ground-truth segmentation of the same view)."""
    runner = EpisodeRunner(load_config(None), obj, record_streams=False)
    try:
        runner.observe(placement=placement, scan_index=0, seed=seed)
        rig_ = runner.last_context.rig
        m, d, cam = rig_.scene.model, rig_.scene.data, rig_.camera
        colours = (m.geom_rgba.copy(), m.mat_rgba.copy(), m.tex_data.copy())
        rgb, _ = cam.render(d, depth=False)
        for before, after in zip(colours, (m.geom_rgba, m.mat_rgba, m.tex_data)):
            assert np.array_equal(before, after)          # the render leaves the model's colours as they were
        _, gid = cam.raycast(d)
        out = {}
        for g in np.unique(gid[gid >= 0]):
            name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, int(g)) or f"geom {g}"
            mat = int(m.geom_matid[g])
            default = np.array_equal(m.geom_rgba[g], np.float32([0.5, 0.5, 0.5, 1.0]))
            own = m.mat_rgba[mat, :3] if mat >= 0 and default else m.geom_rgba[g, :3]
            px = rgb[gid == g]
            out[name] = (len(px), np.median(px, axis=0), 255.0 * own)
        return out
    finally:
        runner.close()


def test_srgb_transfer_functions():
    x = np.linspace(0, 1, 101)
    np.testing.assert_allclose(linear_to_srgb(srgb_to_linear(x)), x, atol=1e-12)
    assert SRGB_ENCODE_U8[0] == 0 and SRGB_ENCODE_U8[255] == 255
    assert SRGB_ENCODE_U8[55] == 128                          # a fifth of full light (0.216) reads mid-grey
    assert np.all(np.diff(SRGB_ENCODE_U8.astype(int)) >= 0)


@pytest.mark.parametrize("obj", ["salt", "diced_tomatoes_can", "soap_box"])
def test_each_part_shows_its_colour_at_a_plausible_brightness(obj):
    seen = _parts_seen(obj)
    parts = {k: v for k, v in seen.items() if k.startswith("object_visual") and v[0] >= 500}
    assert parts, sorted(seen)
    for name, (_n, median, own) in parts.items():
        h_med, _, v_med = colorsys.rgb_to_hsv(*(median / 255.0))
        h_own, s_own, v_own = colorsys.rgb_to_hsv(*(own / 255.0))
        if s_own > 0.25:                                   # a coloured part keeps its hue
            dh = abs(h_med - h_own) * 360.0
            assert min(dh, 360.0 - dh) < 10.0, (name, median, own)
        # brightness: from a side lit by the room (0.65) to a top under the lights (1.0) of the part's own
        assert 0.65 <= v_med / v_own <= 1.03, (name, median, own)
    # the table top: its own colour within 6% (the exposure puts a lit white surface near full scale)
    n, median, own = seen["table"]
    assert n > 50_000
    np.testing.assert_allclose(median / own, 1.0, atol=0.06)
