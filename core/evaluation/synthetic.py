"""Synthetic 2D inputs from MoCap positions, following the seed's test protocols.

Ch. 4/5 reconstruct "2D synthetic videos ... from the MoCap files using some random camera
parameters"; ch. 6 builds a synthetic image set "by random camera parameters". Here a clip of
global joint positions (metres, Z up) is seen by one virtual camera (``core.projection``
conventions: azimuth 0 sees a -Y-facing figure from the front), scaled to pixels, optionally
perturbed by Gaussian noise, random drop-outs and occlusion spans, and returned as ``Tracks``.
"""

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..body.projection import camera_axes, view_direction
from ..errors import InputError
from ..formats.tracks import Tracks

F5 = ("head", "left_wrist", "right_wrist", "left_ankle", "right_ankle")
MODELS = ("orthographic", "weak_perspective", "perspective")
FILL = 0.7  # share of the image the clip's extent fills when the scale is fitted


def camera_depths(
    points: np.ndarray, distance: float, azimuth_deg: float, elevation_deg: float, what: str
) -> np.ndarray:
    """Depths (...,) metres of points (..., 3) along the view of a camera ``distance`` metres
    from the origin. InputError for a non-positive distance, or for a point within 5 % of
    ``distance`` of the camera plane or behind it (``what`` names it in the message)."""
    if not (np.isfinite(distance) and distance > 0):
        raise InputError(f"expected a positive camera distance (metres), got {distance}")
    depth = distance + points @ view_direction(azimuth_deg, elevation_deg)
    if np.any(depth <= 0.05 * distance):
        raise InputError(
            f"expected the figure in front of the camera, got {what} {depth.min():.3f} m "
            f"with the camera {distance} m away"
        )
    return depth


def project_pose(
    positions: np.ndarray,
    azimuth_deg: float,
    elevation_deg: float,
    scale: float | np.ndarray,
    centre: Sequence[float],
) -> np.ndarray:
    """Orthographic projection of 3D points to pixels (x right, y down).

    Parameters
    ----------
    positions : (n_joints, 3) or (n_frames, n_joints, 3) metres, Z up; the point at the origin
        lands on ``centre``.
    azimuth_deg, elevation_deg : camera direction in degrees (``core.projection.camera_axes``).
    scale : pixels per metre, a number or (n_frames,) per-frame values (weak perspective).
    centre : (2,) pixel position of the origin.

    Returns
    -------
    Pixels of shape (..., n_joints, 2), same leading shape as ``positions``.
    """
    p = np.asarray(positions, dtype=np.float64)
    if p.ndim not in (2, 3) or p.shape[-1] != 3:
        raise InputError(
            f"expected positions of shape (n_joints, 3) or (n_frames, n_joints, 3), got {p.shape}"
        )
    s = np.asarray(scale, dtype=np.float64)
    if s.ndim == 1 and p.ndim == 3 and s.shape[0] == p.shape[0]:
        s = s[:, None]  # broadcasts against (n_frames, n_joints)
    elif s.ndim != 0:
        raise InputError(
            f"expected a scale number or ({p.shape[0] if p.ndim == 3 else 1},) per frame, "
            f"got shape {s.shape}"
        )
    c = np.asarray(centre, dtype=np.float64)
    if c.shape != (2,):
        raise InputError(f"expected centre of shape (2,), got {c.shape}")
    right_up = p @ camera_axes(azimuth_deg, elevation_deg).T  # (..., J, 2) metres (right, up)
    # pixel y grows downwards, so "up" is subtracted
    return np.stack([c[0] + s * right_up[..., 0], c[1] - s * right_up[..., 1]], axis=-1)


def project_perspective(
    positions: np.ndarray,
    azimuth_deg: float,
    elevation_deg: float,
    focal_px: float,
    distance: float,
    centre: Sequence[float],
) -> np.ndarray:
    """Pinhole projection of 3D points (..., n_joints, 3) metres, Z up, to pixels (..., n_joints,
    2), x right, y down: a camera ``distance`` metres from the origin against the view direction
    of (azimuth, elevation) degrees, focal length ``focal_px`` pixels, principal point
    ``centre``. InputError for a point within 5 % of ``distance`` of the camera plane or behind.
    """
    p = np.asarray(positions, dtype=np.float64)
    depth = camera_depths(p, distance, azimuth_deg, elevation_deg, "a joint at depth")
    right_up = p @ camera_axes(azimuth_deg, elevation_deg).T * (focal_px / depth)[..., None]
    c = np.asarray(centre, dtype=np.float64)
    return np.stack([c[0] + right_up[..., 0], c[1] - right_up[..., 1]], axis=-1)


def random_cameras(
    n: int,
    rng: np.random.Generator,
    az_range: tuple[float, float] = (0.0, 360.0),
    el_range: tuple[float, float] = (0.0, 90.0),
    scale_range: tuple[float, float] = (150.0, 350.0),
) -> np.ndarray:
    """Uniformly drawn cameras for the image protocol, shape (n, 3): azimuth, elevation (degrees),
    scale (pixels per metre).

    The default scale range maps a 1.7 m figure to roughly 250-600 pixels.
    """
    if isinstance(n, bool) or not isinstance(n, int | np.integer) or n < 0:
        raise InputError(f"expected a non-negative number of cameras, got {n!r}")
    cols = []
    for name, (lo, hi) in (("az", az_range), ("el", el_range), ("scale", scale_range)):
        if not (np.isfinite(lo) and np.isfinite(hi) and lo <= hi):
            raise InputError(f"expected {name}_range (low, high) with low <= high, got {lo, hi}")
        cols.append(rng.uniform(lo, hi, size=n))
    if scale_range[0] <= 0:
        raise InputError(f"expected a positive scale_range, got {scale_range}")
    return np.stack(cols, axis=1)


@dataclass(frozen=True)
class SyntheticConfig:
    """How one virtual camera sees a clip, and how its 2D tracks are degraded.

    ``synthesize_tracks`` checks the values (``InputError`` for bad ones).

    Attributes
    ----------
    joints : names of the tracked joints (canonical names), default the five end effectors F5.
    azimuth_deg, elevation_deg : camera direction in degrees (``core.projection`` conventions).
    scale : pixels per metre (at ``distance`` for weak perspective). None fits the scale so the
        extent of the whole figure over the clip fills 70% of the image height (or of the width,
        if that is the tighter fit).
    image_size : (width, height) pixels; the principal point is the image centre.
    model : "orthographic" (one scale), "weak_perspective" (per-frame scale ``f / depth``,
        with ``f = scale * distance`` and depth the root's distance from a camera placed
        ``distance`` metres in front of the clip's mean root along the view direction) or
        "perspective" (a pinhole camera at the same place with the same f: every joint at its
        own depth, ``f * (right, up) / depth``).
    distance : camera distance in metres for (weak) perspective.
    noise_px : standard deviation of Gaussian pixel noise added to each coordinate, pixels.
    drop_rate : probability that a point is missing (NaN), independently per point.
    occlusions : (joint name, first_frame, last_frame) spans, 0-based and inclusive, set to NaN.
    fps : frames per second, stored in the tracks.
    keyframes : 0-based frame indices, stored in the tracks.
    """

    joints: Sequence[str] = F5
    azimuth_deg: float = 0.0
    elevation_deg: float = 0.0
    scale: float | None = None
    image_size: tuple[int, int] = (1280, 720)
    model: str = "orthographic"
    distance: float = 6.0
    noise_px: float = 0.0
    drop_rate: float = 0.0
    occlusions: Sequence[tuple[str, int, int]] = ()
    fps: float = 30.0
    keyframes: Sequence[int] = ()


def synthesize_tracks(
    positions: np.ndarray,
    joint_names: Sequence[str],
    config: SyntheticConfig | None = None,
    rng: np.random.Generator | None = None,
) -> Tracks:
    """2D pixel tracks of a MoCap clip seen by one virtual camera.

    The root (``pelvis`` if present, else the first joint) averaged over the clip projects onto
    the image centre; global translation is kept, so the figure moves across the image.

    Parameters
    ----------
    positions : (n_frames, n_joints, 3) global positions, metres, Z up.
    joint_names : (n_joints,) names of the columns of ``positions``.
    config : camera, image, noise, drops, occlusions, fps; default ``SyntheticConfig()`` (the
        five end effectors F5 seen from the front, fitted scale, no noise).
    rng : random generator for noise and drops; None uses ``np.random.default_rng(0)``.

    Returns
    -------
    Tracks with ``meta["camera"]`` holding the true azimuth, elevation, scale and model.
    """
    config = config or SyntheticConfig()
    p = np.asarray(positions, dtype=np.float64)
    names = tuple(joint_names)
    width, height = _check_inputs(p, names, config)
    rng = np.random.default_rng(0) if rng is None else rng
    az, el = config.azimuth_deg, config.elevation_deg

    root = names.index("pelvis") if "pelvis" in names else 0
    origin = p[:, root].mean(axis=0)
    centred = p - origin
    scale = config.scale
    if scale is None:
        scale = _fitted_scale(centred, az, el, width, height)
    frame_scale: float | np.ndarray = scale
    if config.model in ("weak_perspective", "perspective"):
        frame_scale = _weak_perspective_scale(centred[:, root], scale, config.distance, az, el)

    sel = [names.index(x) for x in config.joints]
    if config.model == "perspective":
        pixels = project_perspective(
            centred[:, sel],
            az,
            el,
            scale * config.distance,
            config.distance,
            (width / 2, height / 2),
        )
    else:
        pixels = project_pose(centred[:, sel], az, el, frame_scale, (width / 2, height / 2))
    pixels = _degrade(pixels, config, rng)
    meta = {
        "source": "synthetic",
        "camera": _camera_meta(config, scale, (width, height), origin),
        "noise_px": float(config.noise_px),
        "drop_rate": float(config.drop_rate),
    }
    joints, keyframes = tuple(config.joints), tuple(config.keyframes)
    return Tracks(pixels, joints, config.fps, (width, height), keyframes, meta)


def _camera_meta(
    config: SyntheticConfig, scale: float, size: tuple[int, int], origin: np.ndarray
) -> dict:
    """The true camera for ``Tracks.meta["camera"]``: plain floats and lists (JSON-ready)."""
    camera = {
        "azimuth_deg": float(config.azimuth_deg),
        "elevation_deg": float(config.elevation_deg),
        "scale": float(scale),
        "model": config.model,
        "centre": [size[0] / 2, size[1] / 2],
        "origin": origin.tolist(),
    }
    if config.model in ("weak_perspective", "perspective"):
        camera["distance"] = float(config.distance)
        camera["focal_px"] = float(scale * config.distance)
    return camera


def _check_inputs(
    p: np.ndarray, names: tuple[str, ...], config: SyntheticConfig
) -> tuple[int, int]:
    """InputError for bad ``synthesize_tracks`` arguments; returns (width, height)."""
    if p.ndim != 3 or p.shape[-1] != 3 or p.shape[0] == 0:
        raise InputError(f"expected positions of shape (n_frames, n_joints, 3), got {p.shape}")
    if len(names) != p.shape[1]:
        raise InputError(f"expected {p.shape[1]} joint names, got {len(names)}")
    if not np.all(np.isfinite(p)):
        raise InputError("expected finite positions, got NaN or inf")
    missing = [x for x in config.joints if x not in names]
    if missing:
        raise InputError(f"expected tracked joints of {list(names)}, got {missing}")
    if config.model not in MODELS:
        raise InputError(f"expected a model of {MODELS}, got {config.model!r}")
    if not 0.0 <= config.drop_rate <= 1.0:
        raise InputError(f"expected drop_rate in [0, 1], got {config.drop_rate}")
    if not config.noise_px >= 0.0:
        raise InputError(f"expected noise_px >= 0, got {config.noise_px}")
    scale = config.scale
    if scale is not None and not (np.isfinite(scale) and scale > 0):
        raise InputError(f"expected a positive scale (pixels per metre), got {scale}")
    size = config.image_size
    if len(size) != 2 or not all(int(v) == v and v > 0 for v in size):
        raise InputError(f"expected image_size (width, height) positive integers, got {size}")
    return int(size[0]), int(size[1])


def _weak_perspective_scale(
    root: np.ndarray, scale: float, distance: float, azimuth_deg: float, elevation_deg: float
) -> np.ndarray:
    """Per-frame pixels per metre (n_frames,) for a root path (n_frames, 3) centred on its mean.

    Weak perspective: every joint of a frame takes the scale ``f / depth`` of the root, with
    ``f = scale * distance`` so the mean root depth has exactly ``scale``.
    """
    depth = camera_depths(root, distance, azimuth_deg, elevation_deg, "root depth")
    return scale * distance / depth


def _degrade(pixels: np.ndarray, config: SyntheticConfig, rng: np.random.Generator) -> np.ndarray:
    """Pixels (n_frames, n_joints, 2) with Gaussian noise, random drops and occlusion spans."""
    joints, noise_px, drop_rate = tuple(config.joints), config.noise_px, config.drop_rate
    n_frames = pixels.shape[0]
    spans = []
    for joint, first, last in config.occlusions:
        if joint not in joints:
            raise InputError(f"expected an occluded joint of {list(joints)}, got {joint!r}")
        ints = all(
            isinstance(v, int | np.integer) and not isinstance(v, bool) for v in (first, last)
        )
        if not (ints and 0 <= first <= last < n_frames):
            raise InputError(
                f"expected an occlusion span of frames within 0..{n_frames - 1}, "
                f"got {first!r}..{last!r}"
            )
        spans.append((joints.index(joint), int(first), int(last)))
    if noise_px > 0:
        pixels = pixels + rng.normal(0.0, noise_px, size=pixels.shape)
    if drop_rate > 0:
        pixels[rng.random(pixels.shape[:2]) < drop_rate] = np.nan
    for j, first, last in spans:
        pixels[first : last + 1, j] = np.nan
    return pixels


def _fitted_scale(
    centred: np.ndarray, azimuth_deg: float, elevation_deg: float, width: int, height: int
) -> float:
    """Pixels per metre at which the clip's projected extent fills ``FILL`` of the image."""
    right_up = centred.reshape(-1, 3) @ camera_axes(azimuth_deg, elevation_deg).T
    extent = right_up.max(axis=0) - right_up.min(axis=0)  # (right, up) metres
    fits = [FILL * size / e for size, e in zip((width, height), extent, strict=True) if e > 1e-9]
    if not fits:
        raise InputError("expected a figure with non-zero extent in the image, got a point")
    return float(min(fits))
