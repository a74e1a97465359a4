"""The root's path in the world from a static scaled orthographic camera's per-frame estimate.

A video solve knows, per frame, where the root projects (``root_px``, image (right, up) pixels)
and the scale (pixels per metre at the subject). The world is the frame of the camera turned to
azimuth 0 (the camera looks along +y, tilted down by its elevation):

- across the image: the root's image offset from the image centre, divided by the scale, along
  the camera's image axes;
- along the view: a scaled orthographic camera is a pinhole camera far away, scale = focal /
  depth, so depth = focal / scale; its change from the first frame moves the root along the view
  direction. The scale is smoothed first (its per-frame estimate is noisy, the depth it gives
  is not: a subject 5 m away with a 1 % scale error is 5 cm off).

Used by the human video solve (``video._assemble``) and the quadruped one
(``core.quadruped.placement.world_motion``).
"""

import numpy as np
from scipy.ndimage import gaussian_filter1d

from ..body.projection import camera_axes, view_direction

DEFAULT_FOCAL_WIDTHS = 1.2
"""Focal length in image widths when none is given (about a 45 degree lens)."""
SCALE_SMOOTHING_FRAMES = 6.0
"""Gaussian sigma (frames) of the scale before it becomes depth."""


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
    scale = gaussian_filter1d(scale, SCALE_SMOOTHING_FRAMES, mode="nearest")
    depth = focal / scale
    lateral = (root_px - np.array([0.5 * w, 0.5 * h])) / scale[:, None]
    root = lateral @ axes + (depth - depth[0])[:, None] * view
    if smooth_frames > 0:
        root = gaussian_filter1d(root, smooth_frames, axis=0, mode="nearest")
    return root


def ground_height(heights: np.ndarray) -> float:
    """The ground's height under feet heights (M, n_feet): the 5th percentile over the frames of
    the lowest foot (a foot lifted in every frame, or an outlier frame, does not set it)."""
    return float(np.percentile(np.asarray(heights).min(axis=1), 5))
