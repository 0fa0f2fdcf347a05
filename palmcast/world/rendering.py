"""Offscreen RGB and RGB-D renders of a MuJoCo model from one camera (headless: ``MUJOCO_GL=egl``).

The robot world's images (`palmcast.world.robot.RobotScene`) come from here. On the
software rasteriser (llvmpipe) a render costs what its vertices cost: the Panda's
visual meshes hold about 134,000 triangles, so a pass costs about the same at any
image size or content. Two choices follow, neither of which changes a pixel:

- :func:`render_rgbd` reads colour **and** depth from **one** pass. MuJoCo's
  ``Renderer`` makes a second pass for depth in segmentation mode (flat ID colours);
  its depth buffer is the same as the colour pass's, bit for bit (the same triangles,
  transforms and depth test; no translucent geom in the robot world), so reading both
  from the colour pass halves the cost of an RGB-D image. The depth buffer is turned
  into metric depth with exactly the arithmetic of ``mujoco.Renderer.render``
  (:func:`linear_depth`). `tests/robot/test_rendering.py` checks both against
  the two-pass reference (:func:`render_rgbd_two_pass`) on every object kind.
- :func:`make_renderer` builds the context with MuJoCo's smallest font: the fonts
  only draw overlay text, which these images never carry, and the default (150%)
  font atlas costs 0.15 s of the 0.22 s a context takes to build.
"""

from __future__ import annotations

import mujoco
import numpy as np

__all__ = ["linear_depth", "make_renderer", "render_rgb", "render_rgbd", "render_rgbd_two_pass"]


def make_renderer(model: mujoco.MjModel, height: int, width: int) -> mujoco.Renderer:
    """An offscreen renderer of ``model`` (its scene flags are set per render by the functions below)."""
    return mujoco.Renderer(model, height, width, font_scale=mujoco.mjtFontScale.mjFONTSCALE_50)


def _update(r: mujoco.Renderer, data: mujoco.MjData, camera: str) -> None:
    r.update_scene(data, camera=camera)
    r.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = False  # shadows cost 25x on llvmpipe
    r.scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = False


def render_rgb(r: mujoco.Renderer, data: mujoco.MjData, camera: str) -> np.ndarray:
    """RGB (H, W, 3) uint8 from ``camera``: one pass."""
    _update(r, data, camera)
    return r.render().copy()


def linear_depth(r: mujoco.Renderer, buffer: np.ndarray) -> np.ndarray:
    """Metric z-depth float32 from the raw depth buffer, as ``mujoco.Renderer.render`` computes it.

    The same float32 constants and float64 arithmetic, step by step (mujoco 4.0.1's
    ``rendering/classic/renderer.py``), so the result is identical to the Renderer's
    depth image, bit for bit.
    """
    m = r.model
    extent = m.stat.extent
    zfar = np.float32(m.vis.map.zfar * extent)
    znear = np.float32(m.vis.map.znear * extent)
    out_64 = buffer.astype(np.float64)
    if r.scene.camera[0].orthographic:
        out_64 = zfar - out_64 * (zfar - znear)
    else:
        c_coef = -(zfar + znear) / (zfar - znear)
        d_coef = -(np.float32(2) * zfar * znear) / (zfar - znear)
        c_coef = np.float32(-0.5) * c_coef - np.float32(0.5)
        d_coef = np.float32(-0.5) * d_coef
        out_64 = d_coef / (out_64 + c_coef)
    return out_64.astype(np.float32)


def render_rgbd(r: mujoco.Renderer, data: mujoco.MjData, camera: str) -> tuple[np.ndarray, np.ndarray]:
    """RGB (H, W, 3) uint8 and metric z-depth (H, W) float32 from ``camera``, both from one pass."""
    _update(r, data, camera)
    # the Renderer's own steps of render(), reading both buffers: its context must be current
    # (each object kind has its own), and EGL images come bottom row first
    gl = r._gl_context  # noqa: SLF001 (mujoco's Renderer has no public one-pass RGB-D read)
    if gl is not None:
        gl.make_current()
    rgb = np.empty((r.height, r.width, 3), np.uint8)
    raw = np.empty((r.height, r.width), np.float32)
    mujoco.mjr_render(r._rect, r.scene, r._mjr_context)  # noqa: SLF001
    mujoco.mjr_readPixels(rgb, raw, r._rect, r._mjr_context)  # noqa: SLF001
    if gl is not None:
        rgb, raw = np.flipud(rgb), np.flipud(raw)
    return np.ascontiguousarray(rgb), np.ascontiguousarray(linear_depth(r, raw))


def render_rgbd_two_pass(r: mujoco.Renderer, data: mujoco.MjData, camera: str) -> tuple[np.ndarray, np.ndarray]:
    """The reference: MuJoCo's colour pass, then its segmentation-mode depth pass (twice the cost)."""
    rgb = render_rgb(r, data, camera)
    r.enable_depth_rendering()
    r.update_scene(data, camera=camera)
    depth = r.render().astype(np.float32)
    r.disable_depth_rendering()
    return rgb, depth
