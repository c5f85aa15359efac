"""The wrist RealSense D435: RGB-D capture on a MuJoCo camera, colour in linear light, the GL context.

The pinhole model (intrinsics, frames, back-projection) is :mod:`rig.sensing.pinhole`, the depth noise model
:mod:`rig.sensing.depth_noise`. Depth images hold z-depth along the optical axis (not the distance along the
ray), in metres as float32 and in millimetres as uint16 (the z16 convention, depth scale 0.001; facts §5);
0 = no return in both.
"""

from __future__ import annotations

import os
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

os.environ.setdefault("MUJOCO_GL", "egl")
if os.environ.get("MUJOCO_GL") == "egl":
    os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

import mujoco  # noqa: E402

from rig.config import CameraConfig  # noqa: E402
from rig.errors import InputError  # noqa: E402
from rig.sensing.depth_noise import StereoErrors, apply_depth_noise, depth_to_mm  # noqa: E402
from rig.sensing.pinhole import Cloud, Intrinsics, backproject, camera_id, world_T_optical  # noqa: E402

#: Geom groups a real camera sees by default: visual geoms. Group 3 holds collision-only hulls.
DEFAULT_VISIBLE_GROUPS: tuple[int, ...] = (0, 1, 2)


# --------------------------------------------------------------------------------------------------------
# Colour: linear light, sRGB out
# --------------------------------------------------------------------------------------------------------


def srgb_to_linear(c):
    """sRGB-encoded values in 0..1 -> linear light (IEC 61966-2-1)."""
    c = np.asarray(c, np.float64)
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


def linear_to_srgb(c):
    """Linear light in 0..1 -> sRGB-encoded values (IEC 61966-2-1)."""
    c = np.clip(np.asarray(c, np.float64), 0.0, 1.0)
    return np.where(c <= 0.0031308, 12.92 * c, 1.055 * c ** (1 / 2.4) - 0.055)


#: An 8-bit level of linear light -> the 8-bit sRGB level a colour camera delivers.
SRGB_ENCODE_U8 = np.round(255.0 * linear_to_srgb(np.arange(256) / 255.0)).astype(np.uint8)

# --------------------------------------------------------------------------------------------------------
# Capture
# --------------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Capture:
    """One RGB-D frame of the wrist camera.

    ``rgb`` (H, W, 3) uint8; ``depth_m`` (H, W) float32 z-depth, 0 = no return; ``depth_mm`` (H, W) uint16,
    0 = no return; ``world_T_optical`` 4x4 (the pose the back-projection uses); ``noise`` describes the depth
    model that was applied (``{"enabled", "seed_state", ...}``); ``timings_s`` per stage.
    """

    rgb: np.ndarray
    depth_m: np.ndarray
    depth_mm: np.ndarray
    world_T_optical: np.ndarray
    intrinsics: Intrinsics
    noise: dict[str, Any] = field(default_factory=dict)
    timings_s: dict[str, float] = field(default_factory=dict)

    def cloud(self, with_color: bool = True) -> Cloud:
        """The frame's point cloud in the world frame."""
        return backproject(self.depth_m, self.intrinsics, self.world_T_optical,
                           self.rgb if with_color else None)


def gl_initialised() -> bool:
    """Whether this process holds OpenGL state that a forked child could not use: an EGL display set up by
    MuJoCo's EGL context class (the rig's cameras, ``mujoco.Renderer``) or by dm_control's renderer. The child
    would inherit the initialised display without the GL driver's threads (Mesa's rasteriser and shader-cache
    threads), and a render there could hang. Another ``MUJOCO_GL`` backend (GLFW, OSMesa) counts as initialised:
    there is no cheap check of its state."""
    if os.environ.get("MUJOCO_GL", "egl") != "egl":
        return True
    egl = sys.modules.get("mujoco.egl")
    if egl is not None and getattr(egl, "EGL_DISPLAY", None) is not None:
        return True
    return "dm_control._render.pyopengl.egl_renderer" in sys.modules


def _gl_context_class() -> type:
    """MuJoCo's GL context class; EGL when there is no display even if mujoco was imported before MUJOCO_GL."""
    from mujoco import gl_context

    cls = gl_context.GLContext
    if cls is None or (not os.environ.get("DISPLAY") and "glfw" in getattr(cls, "__module__", "")):
        os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
        from mujoco import egl
        cls = egl.GLContext
    return cls


def _linearise_textures(m: mujoco.MjModel) -> None:
    """The colour channels of the model's RGB and RGBA textures, in place, from sRGB to linear light."""
    lut = np.round(255.0 * srgb_to_linear(np.arange(256) / 255.0)).astype(np.uint8)
    for t in range(m.ntex):
        nc = int(m.tex_nchannel[t])
        if nc < 3:
            continue
        a = int(m.tex_adr[t])
        n = int(m.tex_width[t]) * int(m.tex_height[t])
        px = m.tex_data[a:a + n * nc].reshape(n, nc)
        px[:, :3] = lut[px[:, :3]]


def _group_mask(groups: Sequence[int]) -> np.ndarray:
    mask = np.zeros(6, np.uint8)
    for g in groups:
        if not 0 <= int(g) < 6:
            raise InputError(f"geom group {g}: expected 0..5")
        mask[int(g)] = 1
    return mask


class DepthCamera:
    """A simulated D435 on a MuJoCo camera: RGB + z-depth in one render pass, the noise model, point clouds.

    The GL context, ``MjrContext`` and ``MjvScene`` are created once and reused (headless EGL by default).
    One ``mjr_render`` serves both images: colour and the depth buffer are read from the same frame, the depth
    buffer is linearised to z-depth in metres. The scene is updated twice before it: one ``mjv_updateScene``
    leaves float32 traces (one ulp of depth, one level of colour) of the scene it updated before, so a
    render would depend on what the camera saw last (a resumed or moved campaign stream would then differ
    from an uninterrupted one); the second update of the same state gives the same scene whatever came
    before. Only geoms in ``visible_groups`` are seen (visual geoms; collision-only hulls live in group 3);
    sites, frames and the skybox are hidden.

    Colour is rendered in linear light and delivered in sRGB, as a colour camera does: the scene's colours (geom
    and material colours, and the textures when the GL context uploads them) are sRGB values, so they go into
    the render as linear light (:func:`srgb_to_linear`; the model's own arrays are restored right after), the
    lights add up linearly, and each 8-bit level read back is encoded to sRGB (:data:`SRGB_ENCODE_U8`). With the
    sRGB values multiplied by the light as they are, a side in 45% of the top's light showed 45% of its colour's
    value (a pink bottle dark maroon); in linear light it shows about 73% of it, as a camera would.
    The exposure is fixed: a white surface facing the scene's lights reads near full scale (the table top
    shows its own colour within a few percent; ``tests/test_colour_image.py``). Depth is untouched: the
    colours do not enter the depth buffer.

    With ``cfg.depth_backend == "raycast"`` depth comes from ``mj_multiRay`` instead (GL-free, the same
    z-depth; ``exclude_body`` may name one body whose geoms the rays ignore). RGB needs GL: ``capture(...,
    rgb=False)`` with the raycast backend never touches GL.

    The model's offscreen buffer and near clip plane are enlarged / lowered in place if the image size or
    ``cfg.min_range_m`` require it (visualisation fields only; physics are untouched).
    """

    def __init__(self, model: mujoco.MjModel, camera: int | str, cfg: CameraConfig,
                 visible_groups: Sequence[int] = DEFAULT_VISIBLE_GROUPS, shadows: bool = False,
                 exclude_body: int | str | None = None) -> None:
        cfg.validate()
        self.model = model
        self.cfg = cfg
        self.camera_id = camera_id(model, camera)
        self.intrinsics = Intrinsics.from_config(cfg)
        rendered = Intrinsics.from_model(model, self.camera_id)
        if (rendered.width, rendered.height) != (self.intrinsics.width, self.intrinsics.height) or not np.allclose(
                rendered.K, self.intrinsics.K, atol=1e-3):
            raise InputError(f"camera {camera!r}: model intrinsics {rendered} differ from the configuration "
                             f"{self.intrinsics}; build the camera with rig.sensing.pinhole.apply_intrinsics")
        self.visible_groups = tuple(int(g) for g in visible_groups)
        self._geomgroup = _group_mask(self.visible_groups)
        self.shadows = bool(shadows)
        if exclude_body is None:
            self.exclude_body = -1
        elif isinstance(exclude_body, str):
            self.exclude_body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, exclude_body)
            if self.exclude_body < 0:
                raise InputError(f"body {exclude_body!r}: not in the model")
        else:
            self.exclude_body = int(exclude_body)
        self._rays_optical = self.intrinsics.rays_optical().reshape(-1, 3)
        self._gl: Any = None                                  # the GL context (its class: _gl_context_class)
        self._con: mujoco.MjrContext | None = None
        self._scn: mujoco.MjvScene | None = None
        self._opt: mujoco.MjvOption | None = None

    # -- GL ------------------------------------------------------------------------------------------------
    def _ensure_gl(self) -> None:
        if self._con is not None:
            return
        m, w, h = self.model, self.intrinsics.width, self.intrinsics.height
        m.vis.global_.offwidth = max(int(m.vis.global_.offwidth), w)
        m.vis.global_.offheight = max(int(m.vis.global_.offheight), h)
        near = float(m.vis.map.znear) * float(m.stat.extent)
        if near > 0.5 * self.cfg.min_range_m:
            m.vis.map.znear = 0.5 * self.cfg.min_range_m / float(m.stat.extent)
        far = float(m.vis.map.zfar) * float(m.stat.extent)
        if far < 1.5 * self.cfg.max_range_m:
            m.vis.map.zfar = 1.5 * self.cfg.max_range_m / float(m.stat.extent)
        self._gl = _gl_context_class()(w, h)
        self._gl.make_current()
        # No multisampling: a resolved multisample depth buffer holds one sub-pixel sample, which biases depth
        # on slanted surfaces and mixes foreground and background depth at edges. The context reads the
        # sample count from the model when it is made; the model's own setting is restored right after.
        samples = int(m.vis.quality.offsamples)
        m.vis.quality.offsamples = 0
        textures = m.tex_data.copy()
        try:
            _linearise_textures(m)          # uploaded once, here: the textures in linear light (class docstring)
            self._con = mujoco.MjrContext(m, mujoco.mjtFontScale.mjFONTSCALE_100.value)
        finally:
            m.vis.quality.offsamples = samples
            m.tex_data[:] = textures
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN.value, self._con)
        self._con.readDepthMap = mujoco.mjtDepthMap.mjDEPTH_ZEROFAR
        self._scn = mujoco.MjvScene(m, maxgeom=max(1000, 2 * m.ngeom + 100))
        self._scn.flags[mujoco.mjtRndFlag.mjRND_SKYBOX] = False
        self._scn.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = False
        self._scn.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = self.shadows
        self._opt = mujoco.MjvOption()
        self._opt.geomgroup[:] = self._geomgroup
        self._opt.sitegroup[:] = 0
        self._opt.tendongroup[:] = 0
        self._opt.flexgroup[:] = 0
        self._opt.skingroup[:] = 0
        self._cam = mujoco.MjvCamera()
        self._cam.type = mujoco.mjtCamera.mjCAMERA_FIXED
        self._cam.fixedcamid = self.camera_id
        self._rect = mujoco.MjrRect(0, 0, w, h)
        self._rgb_buf = np.empty((h, w, 3), np.uint8)
        # a geom of MuJoCo's default colour with a material shows the material's colour: kept as it is
        default_rgba = np.array([0.5, 0.5, 0.5, 1.0], np.float32)
        self._geom_keeps_rgba = (m.geom_matid >= 0) & np.all(m.geom_rgba == default_rgba, axis=1)
        self._depth_buf = np.empty((h, w), np.float32)

    def close(self) -> None:
        """Free the GL resources (also done when the object is collected)."""
        if self._con is not None:
            if self._gl is not None:
                self._gl.make_current()
            self._con.free()
            self._con = None
        if self._gl is not None:
            self._gl.free()
            self._gl = None

    def __del__(self) -> None:  # pragma: no cover - interpreter shutdown order varies
        try:
            self.close()
        except Exception:
            pass

    def render(self, data: mujoco.MjData, depth: bool = True, rgb: bool = True
               ) -> tuple[np.ndarray | None, np.ndarray | None]:
        """Render the ideal images: (rgb uint8 HxWx3 or None, z-depth float32 HxW in m, 0 = no return, or None)."""
        self._ensure_gl()
        self._gl.make_current()
        m = self.model
        geom_rgba, mat_rgba = m.geom_rgba.copy(), m.mat_rgba.copy()
        try:                    # the scene takes its colours in linear light (class docstring)
            m.geom_rgba[:, :3] = np.where(self._geom_keeps_rgba[:, None], geom_rgba[:, :3],
                                          srgb_to_linear(geom_rgba[:, :3]))
            m.mat_rgba[:, :3] = srgb_to_linear(mat_rgba[:, :3])
            for _ in range(2):  # twice: the second update does not depend on the scene before (class docstring)
                mujoco.mjv_updateScene(m, data, self._opt, None, self._cam, mujoco.mjtCatBit.mjCAT_ALL.value,
                                       self._scn)
        finally:
            m.geom_rgba[:], m.mat_rgba[:] = geom_rgba, mat_rgba
        mujoco.mjr_render(self._rect, self._scn, self._con)
        mujoco.mjr_readPixels(self._rgb_buf if rgb else None, self._depth_buf if depth else None,
                              self._rect, self._con)
        out_rgb = SRGB_ENCODE_U8[np.flipud(self._rgb_buf)] if rgb else None      # linear light -> sRGB
        out_depth = None
        if depth:
            extent = float(m.stat.extent)
            # Clip planes as the GL projection holds them (float32).
            n = float(np.float32(float(m.vis.map.znear) * extent))
            f = float(np.float32(float(m.vis.map.zfar) * extent))
            # MuJoCo renders with reverse Z: window depth d = 1 at the near plane, 0 at the far plane and where
            # nothing was drawn; inverting the perspective map gives z = n f / (n + d (f - n)).
            d = np.flipud(self._depth_buf).astype(np.float64)
            z = (n * f) / (n + d * (f - n))
            z[d <= 0.0] = 0.0
            out_depth = z.astype(np.float32)
        return out_rgb, out_depth

    def raycast(self, data: mujoco.MjData) -> tuple[np.ndarray, np.ndarray]:
        """Ideal z-depth and geom ids by ``mj_multiRay`` from the camera centre, GL-free.

        Returns (depth float32 HxW in m, 0 = no return; geom id int32 HxW, -1 = no return). Rays have unit
        optical z-component, so ``mj_multiRay``'s distance (in multiples of the ray vector) is the z-depth
        itself. Same geom groups as the renderer; the geoms of ``exclude_body`` are skipped. The geom ids are
        a ground-truth segmentation of the ideal image.
        """
        T = world_T_optical(self.model, data, self.camera_id)
        vec = self._rays_optical @ T[:3, :3].T
        n = vec.shape[0]
        dist = np.empty(n)
        geomid = np.empty(n, np.int32)
        mujoco.mj_multiRay(self.model, data, np.ascontiguousarray(T[:3, 3]), vec.reshape(-1), self._geomgroup,
                           True, self.exclude_body, geomid, dist, None, n, float(self.cfg.max_range_m) * 2.0)
        dist[geomid < 0] = 0.0
        shape = (self.intrinsics.height, self.intrinsics.width)
        return dist.reshape(shape).astype(np.float32), geomid.reshape(shape)

    def raycast_depth(self, data: mujoco.MjData) -> np.ndarray:
        """Ideal z-depth (float32 HxW, m, 0 = no return) by ``mj_multiRay``; see :meth:`raycast`."""
        return self.raycast(data)[0]

    def capture(self, data: mujoco.MjData, rng: np.random.Generator | None = None, rgb: bool = True,
                stereo: StereoErrors | None = None) -> Capture:
        """One frame: ideal images, then the D435 noise model (if ``cfg.noise``; draws from ``rng``; the stereo
        errors ``stereo`` on top).

        ``data`` must have had ``mj_forward`` / ``mj_kinematics`` run. ``rng`` is required when noise is on.
        With ``rgb=False`` no colour image is rendered (``Capture.rgb`` is then all zeros).
        """
        if self.cfg.noise and rng is None:
            raise InputError("camera noise is on: pass a numpy Generator (rng) to capture()")
        t0 = time.perf_counter()
        if self.cfg.depth_backend == "raycast":
            image = self.render(data, depth=False)[0] if rgb else None
            t1 = time.perf_counter()
            ideal = self.raycast_depth(data)
        else:
            image, rendered = self.render(data, depth=True, rgb=rgb)
            t1 = time.perf_counter()
            assert rendered is not None                  # depth=True: the depth image is rendered
            ideal = rendered
        t2 = time.perf_counter()
        noise_info: dict[str, Any] = {"enabled": bool(self.cfg.noise), "model": "d435_axial_edge_range"}
        if self.cfg.noise and rng is not None:          # (noise without rng was refused above)
            noise_info["rng_state"] = rng.bit_generator.state
        depth = apply_depth_noise(ideal, self.cfg, rng if rng is not None else np.random.default_rng(0), stereo)
        t3 = time.perf_counter()
        if image is None:
            image = np.zeros((self.intrinsics.height, self.intrinsics.width, 3), np.uint8)
        return Capture(rgb=image, depth_m=depth, depth_mm=depth_to_mm(depth),
                       world_T_optical=world_T_optical(self.model, data, self.camera_id),
                       intrinsics=self.intrinsics, noise=noise_info,
                       timings_s={"render_s": t1 - t0, "raycast_s": t2 - t1, "noise_s": t3 - t2})
