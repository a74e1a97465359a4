"""What a result armature keeps of the Movie Clip it was solved from: the link to the clip, the
projected joints the Clip Editor overlay draws, and the per-frame residuals that *Next Large
Residual* steps through.

Custom properties (frames 0-based from the clip's first frame):
  obj["pose_from_video_clip"]              the Movie Clip a result armature was solved from
  obj["pose_from_video_projected_px"]      (F*J*2,) projected joints, pixels y down, NaN missing
  obj["pose_from_video_projected_joints"]  (J,) joint names of those columns
  obj["pose_from_video_residual_px"]       (F,) per-frame reconstruction residual in pixels
"""

import bpy
import numpy as np

from ...core.body.canonical import CANONICAL_JOINTS
from ...core.errors import InputError
from ...core.solve.result import SolveResult
from ..armature import RESULT_KEY, is_result_armature, residual_frames
from .bridge import scene_frame_of

CLIP_PROP = "pose_from_video_clip"
PROJECTION_PROP = "pose_from_video_projected_px"
PROJECTION_JOINTS_PROP = "pose_from_video_projected_joints"
RESIDUAL_PROP = "pose_from_video_residual_px"


def link_result(obj: bpy.types.Object, clip: bpy.types.MovieClip) -> None:
    """Record on a result armature the clip it was reconstructed from."""
    obj[CLIP_PROP] = clip


def result_for_clip(
    scene: bpy.types.Scene, clip: bpy.types.MovieClip, active: bpy.types.Object | None = None
) -> bpy.types.Object | None:
    """The result armature of ``clip`` in ``scene``: ``active`` if it is one, else the one named
    by ``scene.pose_from_video.result_name``, else any; None if the clip has no result."""
    results = [obj for obj in scene.objects if _linked_clip(obj) == clip.name]
    if not results:
        return None
    if active is not None and active in results:
        return active
    settings = getattr(scene, "pose_from_video", None)
    named = [obj for obj in results if settings is not None and obj.name == settings.result_name]
    return (named or results)[0]


def store_projection(
    obj: bpy.types.Object,
    projected_px: np.ndarray,
    joint_names: tuple[str, ...] | list[str] | None = None,
) -> None:
    """Store a result's projected joints for the Clip Editor overlay.

    Parameters
    ----------
    obj : the result armature object.
    projected_px : (n_frames, n_joints, 2) pixels y down, frame 0 = the clip's first frame,
        NaN where a joint is not drawn.
    joint_names : (n_joints,) canonical names of the columns; None means all 19 canonical joints.
    """
    names = tuple(CANONICAL_JOINTS if joint_names is None else joint_names)
    p = np.asarray(projected_px, dtype=np.float64)
    if p.ndim != 3 or p.shape[1:] != (len(names), 2):
        raise InputError(
            f"expected projected_px of shape (n_frames, {len(names)}, 2), got {p.shape}"
        )
    obj[PROJECTION_PROP] = p.ravel().tolist()
    obj[PROJECTION_JOINTS_PROP] = list(names)


def projection_at(obj: bpy.types.Object, frame: int) -> tuple[np.ndarray, tuple[str, ...]] | None:
    """The stored projection at 0-based ``frame``: ((n_joints, 2) pixels y down, joint names),
    or None if ``obj`` has none (or none for that frame)."""
    names = obj.get(PROJECTION_JOINTS_PROP)
    values = obj.get(PROJECTION_PROP)
    if names is None or values is None:
        return None
    names = tuple(str(n) for n in names)
    n = 2 * len(names)
    try:
        size = len(values)
        # Only this frame's slice: the overlay asks on every redraw.
        p = np.asarray(values[frame * n : (frame + 1) * n], dtype=np.float64) if n else None
    except (TypeError, ValueError):
        return None
    if not n or size % n or not 0 <= frame < size // n or p.shape != (n,):
        return None
    return p.reshape(len(names), 2), names


def residuals_of(
    obj: bpy.types.Object, clip: bpy.types.MovieClip
) -> tuple[np.ndarray, np.ndarray] | None:
    """Scene frames (F,) and per-frame reconstruction residuals (F,) in pixels of a result, or
    None if it stores none: ``obj[RESIDUAL_PROP]`` (0-based from ``clip``'s first frame) or the
    stored SolveResult of ``create_result_armature``."""
    values = obj.get(RESIDUAL_PROP)
    if values is not None:
        try:
            r = np.asarray(values, dtype=np.float64).ravel()
        except (TypeError, ValueError):
            return None
        return (scene_frame_of(clip, 0) + np.arange(r.size), r) if r.size else None
    if is_result_armature(obj):
        frames, r = residual_frames(obj)
        return (frames, r) if r.size else None
    return None


def next_large_residual_frame(
    obj: bpy.types.Object,
    clip: bpy.types.MovieClip,
    frame: float,
    threshold_px: float | None = None,
) -> int | None:
    """The first scene frame after ``frame`` whose residual is above ``threshold_px`` (None:
    twice the mean residual), wrapping round to the first; None if no frame is (or ``obj``
    stores no residuals)."""
    found = residuals_of(obj, clip)
    if found is None:
        return None
    frames, residual = found
    if threshold_px is None:
        finite = residual[np.isfinite(residual)]
        threshold_px = 2.0 * finite.mean() if finite.size else np.inf
    above = np.nan_to_num(residual, nan=-np.inf) > threshold_px
    hits = np.flatnonzero(above & (frames > frame + 1e-6))
    if not hits.size:
        hits = np.flatnonzero(above)
    return int(round(frames[hits[0]])) if hits.size else None


def _linked_clip(obj: bpy.types.Object) -> str | None:
    """Name of the clip ``obj`` was solved from: ``obj[CLIP_PROP]`` or the result summary's."""
    value = obj.get(CLIP_PROP)
    if value is None and obj.get(RESULT_KEY) is not None and hasattr(obj[RESULT_KEY], "get"):
        value = obj[RESULT_KEY].get("clip")
    if isinstance(value, bpy.types.MovieClip):
        return value.name
    return value if isinstance(value, str) else None


def projected_px_from_result(result: SolveResult, image_size: tuple[int, int]) -> np.ndarray:
    """The result's joints (F, J, 2) in the clip's pixels (y down): ``SolveResult.projected_px``;
    good enough to draw, not to measure."""
    return result.projected_px(image_size)
