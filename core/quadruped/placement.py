"""A quadruped solve put back into the image and into a world: projection, residuals, world poses.

``reconstruction.solve_quadruped`` returns normalised poses (withers at the origin, heading
removed) and, per frame, the voted view (azimuth, elevation) and the scale (image units per
metre) of a scaled orthographic camera. Its control term compares the projected markers with
the tracked ones after centring both, so the image translation is the one that puts the
projected markers' centroid on the tracked markers' centroid (``image_offsets``, over the
markers of the control term: every tracked one, or the feature markers; a frame with some of
them lost takes the mean offset of the others, one with none the offset interpolated from the
frames around it).

World poses (``world_motion``): a pose seen from azimuth a looks like the pose turned by -a
about the vertical seen from azimuth 0 (``reconstruction.aligned_neighbours``), so every frame
is turned into the frame of one fixed camera at azimuth 0 (looking along +y, image right = +x)
and its withers put on the root path of the human solve (``core.solve.root_path``): across the
view where it was tracked (the animal crosses the image along x), along the view from the
change of scale (depth = focal / scale: an animal that grows in the image comes nearer). The
paws then touch z = 0; with known poses the motion is put into their world instead.
"""

from dataclasses import dataclass

import numpy as np

from ..body.projection import camera_axes
from ..errors import InputError
from ..solve.known_poses import positions_in_user_world
from ..solve.root_path import ground_height, root_path
from .known_poses import QuadrupedKnownPoses
from .markers import MarkerSet
from .normalisation import rotation_z
from .reconstruction import QuadrupedSolveResult


def _checked(result: QuadrupedSolveResult, tracked_up: np.ndarray) -> np.ndarray:
    p = np.asarray(tracked_up, dtype=np.float64)
    m = len(result.positions)
    if p.ndim != 3 or p.shape[0] != m or p.shape[2] != 2:
        raise InputError(f"expected tracks of shape ({m}, n_tracked, 2), got {p.shape}")
    return p


def projected_up(result: QuadrupedSolveResult) -> np.ndarray:
    """(M, n_markers, 2) the normalised poses through each frame's camera, image units, before
    the translation (``image_offsets``)."""
    axes = camera_axes(result.view_azimuth, result.elevation)  # (M, 2, 3)
    return np.einsum("mnk,mdk->mnd", result.positions, axes) * result.scale[:, None, None]


def image_offsets(
    result: QuadrupedSolveResult, tracked_up: np.ndarray, tracked_index: np.ndarray
) -> np.ndarray:
    """(M, 2) the image translation of each frame: tracked minus projected markers, averaged.

    Parameters
    ----------
    result : the solve.
    tracked_up : (M, C, 2) the tracked markers of the control term, image (right, up), NaN
        where missing.
    tracked_index : (C,) their columns in the marker set.
    """
    feat = _checked(result, tracked_up)
    proj = projected_up(result)[:, np.asarray(tracked_index)]
    # A frame with some markers lost: the mean over the ones tracked (exact for an exact fit,
    # where an interpolation from other frames would miss the legs' motion).
    seen = np.isfinite(feat).all(axis=2)  # (M, C)
    if not seen.any():
        raise InputError("expected a frame with a tracked marker, got none")
    some = seen.any(axis=1)
    diff = np.where(seen[..., None], feat - proj, 0.0).sum(axis=1)
    out = np.full((len(feat), 2), np.nan)
    out[some] = diff[some] / seen[some].sum(axis=1)[:, None]
    frames = np.arange(len(feat))
    for d in range(2):
        out[:, d] = np.interp(frames, frames[some], out[some, d])
    return out


def image_points(
    result: QuadrupedSolveResult, tracked_up: np.ndarray, tracked_index: np.ndarray
) -> np.ndarray:
    """(M, n_markers, 2) every marker of the solve in the image, (right, up) image units
    (``image_offsets``' arguments)."""
    offsets = image_offsets(result, tracked_up, tracked_index)
    return projected_up(result) + offsets[:, None, :]


def residuals(points_up: np.ndarray, tracked_up: np.ndarray) -> np.ndarray:
    """(M,) per frame the mean distance (image units) of tracked points (M, n, 2) to the
    solve's image points (M, n, 2) of the same markers; NaN in frames with none tracked."""
    d = np.linalg.norm(np.asarray(points_up) - np.asarray(tracked_up), axis=-1)
    seen = np.isfinite(d)
    total = np.where(seen, d, 0.0).sum(axis=1)
    count = seen.sum(axis=1)
    return np.where(count > 0, total / np.maximum(count, 1), np.nan)


@dataclass(frozen=True, eq=False)
class WorldMotion:
    """A quadruped solve in a world: positions (M, n_markers, 3) and root_trajectory (M, 3)
    (the withers' path), metres, Z up."""

    positions: np.ndarray
    root_trajectory: np.ndarray


def world_motion(
    result: QuadrupedSolveResult,
    tracked_up: np.ndarray,
    tracked_index: np.ndarray,
    marker_set: MarkerSet,
    image_size: tuple[float, float],
    focal_px: float | None = None,
    known: QuadrupedKnownPoses | None = None,
) -> WorldMotion:
    """World poses and root trajectory of a solve, as the human video solve places its result.

    Parameters
    ----------
    result, tracked_up, tracked_index : as ``image_offsets`` (tracks in image (right, up)
        units, the pixels of an image of ``image_size``).
    marker_set : gives the root (withers) and the paws.
    image_size : (width, height) of the image; its centre is the principal point.
    focal_px : the focal length, image units (None: 1.2 x the width): the depth is focal /
        scale, and its change moves the withers along the view.
    known : known poses: the motion is then put into their world (the known frames' withers
        where the user has them), not on the ground plane.

    Returns
    -------
    WorldMotion in the frame of the camera turned to azimuth 0 (looking along +y, image right
    = +x): each normalised pose turned by minus its view azimuth (``result.view_azimuth``),
    the withers on the path ``core.solve.root_path.root_path`` gives (not smoothed: the poses
    project onto their tracks exactly), moved down so that the paws touch z = 0
    (``root_path.ground_height``, the 5th percentile of the lowest paw).
    """
    offsets = image_offsets(result, tracked_up, tracked_index)
    root = root_path(
        offsets, result.scale, result.elevation, image_size, focal_px, smooth_frames=0.0
    )
    turn = rotation_z(np.radians(-result.view_azimuth))
    turned = np.einsum("mij,mnj->mni", turn, result.positions)
    world = turned + root[:, None, :]
    ground = ground_height(world[:, marker_set.index(marker_set.paws), 2])
    world[..., 2] -= ground
    root[:, 2] -= ground
    if known is not None:
        world, root = positions_in_user_world(world, root, known)
    return WorldMotion(world, root)


def with_virtual_2d(points: np.ndarray, names, marker_set) -> tuple[np.ndarray, tuple[str, ...]]:
    """2D tracks with the marker set's virtual markers added where their parts are tracked.

    A virtual marker (the horse's forehead, the mean of the two facial-crest markers) is a
    fixed mix of others, and orthographic projection keeps such mixes, so its 2D track is the
    same mix of its parts' tracks.

    Parameters
    ----------
    points : (M, n, 2) tracks of markers ``names``, NaN where missing.
    names : the n marker names.
    marker_set : the MarkerSet.

    Returns
    -------
    (M, n + v, 2) points and their names: ``names`` then each virtual marker not among them
    whose parts all are (NaN where a part is).
    """
    from .markers import mapped_positions

    names = tuple(names)
    p = np.asarray(points, dtype=np.float64)
    extra = [
        m
        for m, spec in marker_set.virtual.items()
        if m not in names and set(_parts(spec)) <= set(names)
    ]
    if not extra:
        return p, names
    padded = np.concatenate([p, np.zeros(p.shape[:2] + (1,))], axis=-1)  # (M, n, 3)
    specs = {m: marker_set.virtual[m] for m in extra}
    virtual = mapped_positions(padded, names, specs, extra, marker_set.name)[..., :2]
    return np.concatenate([p, virtual], axis=1), names + tuple(extra)


def _parts(spec) -> list[str]:
    return [spec] if isinstance(spec, str) else list(spec.get("between", spec.get("mean", [])))
