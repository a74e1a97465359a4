"""A Movie Clip's key frames and known 3D poses: the frames a person vouches for, stored on the
clip as custom properties (the clip's joint tracks are ``bridge``'s, its marker set
``marker_sets``').

Frames are core's, 0-based from the clip's first frame (``bridge.clip_frame_index``):
  clip["pose_from_video_keyframes"]        key frames a person verified (ints)
  clip["pose_from_video_known_3d"]         known 3D poses: JSON {"frames", "points"} (every
                                           point of the clip's marker set: 19 joints, 17 dog)
"""

import json

import bpy
import numpy as np

from ...core import checks
from ...core.errors import InputError
from ...core.formats.marker_sets import marker_names
from ...core.formats.tracks import Tracks
from .marker_sets import HUMAN, clip_marker_set

KEYFRAMES_PROP = "pose_from_video_keyframes"
KNOWN_3D_PROP = "pose_from_video_known_3d"


def keyframes_of_clip(clip: bpy.types.MovieClip) -> tuple[int, ...]:
    """The clip's key frames (0-based, sorted, unique); () if none are set."""
    value = clip.get(KEYFRAMES_PROP)
    if value is None:
        return ()
    try:
        return tuple(sorted({int(v) for v in value}))
    except (TypeError, ValueError):
        return ()


def set_keyframes(clip: bpy.types.MovieClip, frames) -> None:
    """Replace the clip's key frames by ``frames`` (0-based ints)."""
    clip[KEYFRAMES_PROP] = sorted({int(f) for f in frames})


def toggle_keyframe(clip: bpy.types.MovieClip, frame: int) -> bool:
    """Make 0-based ``frame`` a key frame or take it out; True if it is one afterwards."""
    keys = set(keyframes_of_clip(clip))
    now = frame not in keys
    keys.symmetric_difference_update({int(frame)})
    set_keyframes(clip, keys)
    return now


def known_3d_of_clip(
    clip: bpy.types.MovieClip, n_frames: int
) -> tuple[tuple[int, ...], np.ndarray | None]:
    """The clip's known 3D poses inside its first ``n_frames`` frames: (frames, (n, n_set, 3)
    metres; every point of the clip's marker set, 19 canonical joints for a person) or ((),
    None). A property that is not JSON of that shape (whole frames, finite metres within
    ``checks.MAX_METRES``, one pose per frame) is an input error."""
    text = clip.get(KNOWN_3D_PROP)
    if not text:
        return (), None
    what = f"clip {clip.name!r} property {KNOWN_3D_PROP!r}"
    try:
        d = json.loads(text) if isinstance(text, str) else None
    except (ValueError, RecursionError) as e:
        raise InputError(
            f"expected {what} as JSON with 'frames' and 'points', got {type(e).__name__}: {e}"
        ) from None
    if not isinstance(d, dict) or not isinstance(d.get("frames"), list):
        raise InputError(
            f"expected {what} as JSON with 'frames' and 'points', got {checks.show(d)}"
        )
    frames = [checks.bounded_int(f, f"{what} frames", 0, checks.MAX_FRAMES) for f in d["frames"]]
    points = checks.number_array(d.get("points"), f"{what} points (metres)", checks.MAX_METRES)
    n_set = len(marker_names(clip_marker_set(clip)))
    if points.shape != (len(frames), n_set, 3):
        raise InputError(
            f"expected {what} points of shape ({len(frames)}, {n_set}, 3), got {points.shape}"
        )
    keep = [i for i, f in enumerate(frames) if f < n_frames]
    if not keep:
        return (), None
    return tuple(frames[i] for i in keep), points[keep]


def set_known_3d(clip: bpy.types.MovieClip, tracks: Tracks) -> None:
    """Store ``tracks``' known 3D poses on the clip (or remove them when it has none)."""
    _store_known_3d(clip, tracks.known_frames, tracks.known_positions)


def _store_known_3d(clip: bpy.types.MovieClip, frames, points) -> None:
    """The clip's known 3D poses become frames (n,) with points (n, n_set, 3); none removes the
    property."""
    if len(frames):
        clip[KNOWN_3D_PROP] = json.dumps(
            {"frames": [int(f) for f in frames], "points": np.asarray(points).tolist()}
        )
    elif KNOWN_3D_PROP in clip:
        del clip[KNOWN_3D_PROP]


def known_pose_frames(clip: bpy.types.MovieClip) -> tuple[int, ...]:
    """0-based frames of the clip that have a known 3D pose; () also when the clip's property is
    unreadable (for drawing: solving and editing report that)."""
    try:
        return known_3d_of_clip(clip, int(clip.frame_duration))[0]
    except InputError:
        return ()


def set_known_pose(clip: bpy.types.MovieClip, frame: int, positions: np.ndarray) -> None:
    """Make ``positions`` (19, 3; metres, Z up, world) the known pose of 0-based ``frame``
    (replacing one already there)."""
    marker_set = clip_marker_set(clip)
    if marker_set != HUMAN:
        raise InputError(
            f"expected a clip of human joint markers for a known 3D pose, got {marker_set} "
            f"markers on clip {clip.name!r}"
        )
    positions = np.asarray(positions, dtype=np.float64)
    if positions.shape != (19, 3) or not np.isfinite(positions).all():
        raise InputError(f"expected 19 finite joint positions (19, 3), got {positions.shape}")
    frames, points = known_3d_of_clip(clip, int(clip.frame_duration))
    keep = [i for i, f in enumerate(frames) if f != frame]
    new_points = [points[i] for i in keep] + [positions]
    _store_known_3d(clip, [frames[i] for i in keep] + [int(frame)], new_points)


def remove_known_pose(clip: bpy.types.MovieClip, frame: int) -> bool:
    """Forget the known pose of 0-based ``frame``; True if there was one."""
    frames, points = known_3d_of_clip(clip, int(clip.frame_duration))
    if frame not in frames:
        return False
    keep = [i for i, f in enumerate(frames) if f != frame]
    _store_known_3d(clip, [frames[i] for i in keep], points[keep])
    return True
