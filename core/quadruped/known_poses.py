"""Known marker poses of a quadruped video: frames whose whole 3D pose the user gives.

As for humans (``core.solve.known_poses``, whose camera correction and world placement this
reuses), a known frame's 3D markers (every marker of the set, metres, any Z-up world frame;
withers-rooted normalised poses are such a frame too) are used three ways:

- **camera**: each known frame's markers and its 2D tracks fix a scaled orthographic camera
  (``core.solve.camera.fit_orthographic_view``); its azimuth relative to the animal is the world
  azimuth minus the animal's heading (``normalisation.headings``). The voted camera is corrected
  to agree at the known frames, linearly in between (``core.solve.known_poses.anchored_camera``),
  faded out away from them (``anchored_view``);
- **pose**: a known frame's result is the known pose, normalised; the smoothness term of the
  frames after it starts from it;
- **world**: the world motion is turned and shifted so that the known frames' withers land where
  the user has them (``core.solve.known_poses.positions_in_user_world``).

``QuadrupedKnownPoses`` has the fields those two functions read (frames, azimuth, elevation,
scale, root_px, world_azimuth, roots).
"""

from dataclasses import dataclass

import numpy as np

from ..body.projection import camera_axes
from ..errors import InputError
from ..solve.camera import VideoCamera, fit_orthographic_view
from ..solve.known_poses import anchored_camera
from .knowledge_base import QuadrupedKB
from .normalisation import normalise_poses


@dataclass(frozen=True, eq=False)
class QuadrupedKnownPoses:
    """Known frames, shapes (n,) unless stated.

    frames: video frames; normalised: (n, n_markers, 3) the known poses normalised (withers at
    the origin, heading removed); azimuth: the camera azimuth relative to the animal, degrees;
    elevation, scale (image units per metre), root_px (n, 2): the fitted camera, root_px where
    the withers projects; world_azimuth: the camera's azimuth in the user's world (the circular
    mean), degrees; roots: (n, 3) the known withers positions in the user's world, metres.
    """

    frames: np.ndarray
    normalised: np.ndarray
    azimuth: np.ndarray
    elevation: np.ndarray
    scale: np.ndarray
    root_px: np.ndarray
    world_azimuth: float
    roots: np.ndarray


def known_poses(
    kb: QuadrupedKB, points: np.ndarray, marker_names, frames, positions
) -> QuadrupedKnownPoses | None:
    """Known marker poses prepared for the quadruped solve; None when ``frames`` is empty.

    Parameters
    ----------
    kb : the knowledge base (its marker set and mean size).
    points : (M, n, 2) the tracks, image (right, up) units, NaN where missing.
    marker_names : the n tracked markers.
    frames : (k,) distinct 0-based frames of the known poses.
    positions : (k, n_markers, 3) the known poses, every marker of the set in its order, metres.

    Raises
    ------
    InputError naming the field (``known_3d``) and the frame: a wrong shape (another marker set,
    a human pose), non-finite values, a pose not in metres (3x larger or smaller than the
    knowledge base's animals), a frame outside the clip or with fewer than 3 tracked markers.
    """
    ms = kb.marker_set
    f = np.asarray(frames)
    if f.size == 0:
        return None
    p = np.asarray(positions, dtype=np.float64)
    m = len(points)
    if p.shape != (len(f), ms.n_markers, 3):
        raise InputError(
            f"expected known_3d points of shape ({len(f)}, {ms.n_markers}, 3) (every "
            f"{ms.name} marker {list(ms.markers)}), got {p.shape}"
        )
    whole = np.issubdtype(f.dtype, np.integer) and f.ndim == 1
    if not whole or len(set(f.tolist())) != len(f) or f.min() < 0 or f.max() >= m:
        raise InputError(
            f"expected known_3d frames distinct whole numbers in [0, {m - 1}], got {f.tolist()}"
        )
    bad = np.argwhere(~np.isfinite(p))
    if bad.size:
        i, j = bad[0, :2]
        raise InputError(
            f"known frame {int(f[i])}: expected finite known_3d points, got "
            f"{p[i, j].tolist()} for marker {ms.markers[j]!r}"
        )
    _check_size(kb, f, p)
    normalised, roots, heading = normalise_poses(p, ms)
    pts = np.asarray(points, dtype=np.float64)
    cols = ms.index(tuple(marker_names))
    root = ms.markers.index(ms.root)
    n = len(f)
    az_w, el, scale, root_px = np.zeros(n), np.zeros(n), np.zeros(n), np.zeros((n, 2))
    for i, t in enumerate(f):
        seen = np.isfinite(pts[t]).all(axis=-1)
        try:
            az_w[i], el[i], scale[i], origin = fit_orthographic_view(p[i, cols[seen]], pts[t, seen])
        except InputError as e:
            raise InputError(f"known frame {int(t)}: {e}") from None
        root_px[i] = origin + scale[i] * camera_axes(az_w[i], el[i]) @ p[i, root]
    rad = np.radians(az_w)
    mean_w = np.degrees(np.arctan2(np.sin(rad).mean(), np.cos(rad).mean()))
    order = np.argsort(f, kind="stable")
    return QuadrupedKnownPoses(
        frames=f[order].astype(np.int64),
        normalised=normalised[order],
        azimuth=((az_w - np.degrees(heading)) % 360.0)[order],
        elevation=el[order],
        scale=scale[order],
        root_px=root_px[order],
        world_azimuth=float(mean_w % 360.0),
        roots=roots[order],
    )


def _check_size(kb: QuadrupedKB, frames: np.ndarray, positions: np.ndarray) -> None:
    """InputError naming the frame when a known pose is 3x larger or smaller than the knowledge
    base's mean pose (centimetres, inches, another animal) or has every marker in one point."""
    mean = np.asarray(kb.positions[:: max(1, kb.n_poses // 256)], dtype=np.float64).mean(axis=0)
    ref = np.sqrt(((mean - mean.mean(axis=0)) ** 2).sum(axis=-1).mean())
    size = np.sqrt(((positions - positions.mean(axis=1, keepdims=True)) ** 2).sum(-1).mean(-1))
    ratio = size / ref
    odd = np.flatnonzero((ratio > 3.0) | (ratio < 1.0 / 3.0))
    if odd.size:
        i = odd[0]
        raise InputError(
            f"known frame {int(frames[i])}: expected known_3d points in metres (a "
            f"{kb.marker_set.name} about the knowledge base's size), got one {ratio[i]:.2f}x "
            "its size"
        )


def anchored_view(
    azimuth: np.ndarray,
    elevation: np.ndarray,
    scale: np.ndarray,
    known: QuadrupedKnownPoses,
    blend_frames: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The voted camera (M,) x 3 corrected to agree with the known frames exactly.

    The human correction (``core.solve.known_poses.anchored_camera``: interpolated linearly
    between known frames, held beyond them) faded out with the distance from the nearest known
    frame, a raised cosine over ``blend_frames`` (0: no fading). Far from a known frame the
    voted view stays: its neighbours were retrieved (and gated, ``view_window_deg``) for it, and
    a corrected view can drop them (on the tests' 20-degree knowledge-base grid a 0.7 degree
    elevation correction from 29.4 to 30.2 swapped the neighbours of every frame).
    """
    m = len(azimuth)
    cam = anchored_camera(VideoCamera(azimuth, elevation, scale, np.zeros((m, 2))), known)
    if blend_frames <= 0:
        return cam.azimuth, cam.elevation, cam.scale
    gap = np.abs(np.arange(m)[:, None] - known.frames[None, :]).min(axis=1)
    w = np.where(gap < blend_frames, 0.5 + 0.5 * np.cos(np.pi * gap / blend_frames), 0.0)
    d_az = (cam.azimuth - azimuth + 180.0) % 360.0 - 180.0
    az = (azimuth + w * d_az) % 360.0
    el = elevation + w * (cam.elevation - elevation)
    s = scale * np.exp(w * np.log(cam.scale / scale))
    return az, el, s
