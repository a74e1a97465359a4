"""The root's path in the world from a static scaled orthographic camera's per-frame estimate.

A video solve knows, per frame, where the root projects (``root_px``, image (right, up) pixels)
and the scale (pixels per metre at the subject). The world is the frame of the camera turned to
azimuth 0 (the camera looks along +y, tilted down by its elevation):

- across the image: the root's image offset from the image centre, divided by the scale, along
  the camera's image axes;
- along the view: a scaled orthographic camera is a pinhole camera far away, scale = focal /
  depth, so depth = focal / scale; its change from the first frame moves the root along the view
  direction. The depth is smoothed first (its per-frame estimate from the scale is noisy: a
  subject 5 m away with a 1 % scale error is 5 cm off) by a local linear fit with Gaussian
  weights (``trend_smooth``), which keeps a steady walk towards the camera straight to its
  ends: a plain Gaussian held at the ends pulled each end back by about 0.8 sigma of the motion,
  which made an 84-frame walk's depth path 12 % short and a 40-frame one 24 %.

Used by the human video solve (``video._assemble``) and the quadruped one
(``core.quadruped.placement.world_motion``).
"""

import numpy as np
from scipy.ndimage import gaussian_filter1d

from ..body.projection import camera_axes, view_direction

DEFAULT_FOCAL_WIDTHS = 1.2
"""Focal length in image widths when none is given (about a 45 degree lens)."""
SCALE_SMOOTHING_FRAMES = 6.0
"""Gaussian sigma (frames) of the local linear fit of the depth."""


def trend_smooth(values: np.ndarray, sigma: float) -> np.ndarray:
    """Local linear regression with Gaussian weights: smooths noise, keeps linear trends.

    At every frame a line is fitted to the values with weights exp(-dt^2 / 2 sigma^2) (the
    Gaussian truncated at 4 sigma, nothing beyond the clip's ends) and evaluated there. Inside a
    long clip this is a Gaussian filter; near an end the fit is one-sided, so a ramp is not
    pulled back towards the inside as a filter held at the ends pulls it.

    Parameters
    ----------
    values : (M,) or (M, D) samples along axis 0.
    sigma : Gaussian sigma in samples; <= 0 returns a copy.

    Returns
    -------
    Smoothed values, the shape of ``values``.
    """
    x = np.asarray(values, dtype=float)
    if sigma <= 0 or len(x) < 3:
        return x.copy()
    flat = x.reshape(len(x), -1)
    t = np.arange(len(x), dtype=float)

    def g(a: np.ndarray) -> np.ndarray:
        return gaussian_filter1d(a, sigma, axis=0, mode="constant", cval=0.0, truncate=4.0)

    # weighted sums about each frame t0: S_k = sum w (t - t0)^k, from sums about the origin
    s0, s1, s2 = g(np.ones_like(t)), g(t), g(t * t)
    sx, stx = g(flat), g(t[:, None] * flat)
    s1c = s1 - t * s0
    s2c = s2 - 2 * t * s1 + t * t * s0
    stxc = stx - t[:, None] * sx
    det = s0 * s2c - s1c * s1c
    ok = det > 1e-12 * np.maximum(s0 * s2c, 1e-300)
    fit = np.where(
        ok[:, None],
        (s2c[:, None] * sx - s1c[:, None] * stxc) / np.where(ok, det, 1.0)[:, None],
        sx / s0[:, None],
    )
    return fit.reshape(x.shape)


def root_path(
    root_px: np.ndarray,
    scale: np.ndarray,
    elevation_deg: np.ndarray,
    image_size: tuple[float, float],
    focal_px: float | None = None,
    smooth_frames: float = 1.0,
) -> np.ndarray:
    """The root's world path, metres, in the frame of the camera at azimuth 0.

    Parameters
    ----------
    root_px : (M, 2) image (right, up) pixels where the root projects.
    scale : (M,) pixels per metre at the subject.
    elevation_deg : (M,) the camera's elevation per frame (one static camera: the median counts).
    image_size : (width, height) pixels; the principal point is the image centre.
    focal_px : the focal length in pixels; None: ``DEFAULT_FOCAL_WIDTHS`` x the width.
    smooth_frames : Gaussian sigma (frames) of the path (0: none).

    Returns
    -------
    (M, 3) the root path: across the view from the image offset, along it from the change of
    depth since frame 0 (0 on frame 0), Z up, before any ground height.
    """
    el = float(np.median(elevation_deg))
    axes = camera_axes(0.0, el)
    view = view_direction(0.0, el)
    w, h = image_size
    focal = focal_px or DEFAULT_FOCAL_WIDTHS * w
    raw = focal / np.asarray(scale, dtype=float)
    depth = np.clip(trend_smooth(raw, SCALE_SMOOTHING_FRAMES), 0.5 * raw.min(), 2.0 * raw.max())
    scale = focal / depth
    lateral = (root_px - np.array([0.5 * w, 0.5 * h])) / scale[:, None]
    root = lateral @ axes + (depth - depth[0])[:, None] * view
    if smooth_frames > 0:
        root = gaussian_filter1d(root, smooth_frames, axis=0, mode="nearest")
    return root


def ground_height(heights: np.ndarray) -> float:
    """The ground's height under feet heights (M, n_feet): the 5th percentile over the frames of
    the lowest foot (a foot lifted in every frame, or an outlier frame, does not set it)."""
    return float(np.percentile(np.asarray(heights).min(axis=1), 5))
