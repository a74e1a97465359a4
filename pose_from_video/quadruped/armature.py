"""Quadruped result armatures: solved marker positions as a new armature with a new baked action,
and the marker positions back from its evaluated pose.

The armature's bones are the marker set's ``[bones]`` (``presets/quadruped/<set>.toml``) plus a
root bone at the withers carrying the root motion; the arithmetic (rest pose from median marker
distances, aim rotations) is ``core.quadruped.marker_skeleton``'s. Frames with an unsolved
(NaN) marker get no key. The object is tagged ``obj[QUADRUPED_KEY] = marker set name`` and keeps
the marker positions as solved (``obj[MARKERS_KEY]``), so retargeting and export can recover
them even if the armature's action is edited later.

Nothing existing is changed: the armature, its object and its action are always new, the
user's mode, active object and selection are restored.
"""

import bpy
import numpy as np

from ...core.errors import InputError
from ...core.quadruped.marker_skeleton import (
    ROOT_BONE,
    MarkerSkeleton,
    check_marker_positions,
    marker_pose,
    marker_skeleton,
    markers_from_bones,
    solved_frames,
)
from ...core.quadruped.markers import MarkerSet, load_marker_set
from ...core.retarget.transfer import TargetRig, pose_basis
from ..armature import _new_armature, bone_rest_rotations
from ..retarget.bake import _Channels
from ..retarget.bridge import evaluated_heads_tails

QUADRUPED_KEY = "pose_from_video_quadruped"
"""Custom property of a quadruped result armature: its marker set's name."""

MARKERS_KEY = "pose_from_video_quadruped_markers"
"""Custom property with the solved markers: positions (flat) and shape, frames, marker names,
the marker set's file, and the caller's ``meta``."""


def create_marker_armature(
    context: bpy.types.Context,
    name: str,
    marker_set: MarkerSet,
    positions: np.ndarray,
    frames: np.ndarray,
    meta: dict | None = None,
) -> bpy.types.Object:
    """A new armature object whose new action puts its bones on the solved markers.

    Parameters
    ----------
    context : gives the collection the object is linked to (the active one).
    name : the object's, armature's and (with ``Action``) the action's name.
    marker_set : a marker set with a ``[bones]`` table (``load_marker_set``).
    positions : (n_frames, n_markers, 3) metres, Blender world space (Z up), markers in
        ``marker_set.markers`` order; a frame with a NaN physical marker is unsolved (no key).
    frames : (n_frames,) scene frame numbers, increasing.
    meta : summary entries stored in ``obj[MARKERS_KEY]["meta"]`` (clip, fps, knowledge base).

    Returns
    -------
    The new object at the world origin (armature space = world space).
    """
    p = check_marker_positions(positions, marker_set)
    frames = _checked_frames(frames, len(p))
    solved = solved_frames(p, marker_set)
    skeleton = marker_skeleton(marker_set, p)  # InputError without a [bones] table or solve
    obj = _new_armature(
        context,
        name,
        list(skeleton.names),
        skeleton.parents,
        skeleton.rest_heads,
        skeleton.rest_tails,
    )
    rest = _target_rig(obj, skeleton)
    pose = marker_pose(skeleton, marker_set, p[solved], rest.rest[:, :3, :3])
    rotations, locations = pose_basis(rest, pose)
    action = bpy.data.actions.new(f"{obj.name}Action")
    slot = action.slots.new(id_type="OBJECT", name=obj.name)
    strip = action.layers.new("Markers").strips.new(type="KEYFRAME")
    channels = _Channels(strip.channelbag(slot, ensure=True), frames[solved])
    for b, bone in enumerate(skeleton.names):
        channels.set(bone, "rotation_quaternion", rotations[:, b])
        channels.set(bone, "location", locations[:, b])
    obj.animation_data_create()
    obj.animation_data.action = action
    obj.animation_data.action_slot = slot
    obj[QUADRUPED_KEY] = marker_set.name
    obj[MARKERS_KEY] = {
        "positions": np.nan_to_num(p, nan=np.inf).ravel(),  # IDProperties hold no NaN reliably
        "shape": list(p.shape),
        "frames": frames,
        "markers": list(marker_set.markers),
        "marker_set_path": marker_set.path,
        "meta": dict(meta or {}),
    }
    return obj


def _checked_frames(frames, n_frames: int) -> np.ndarray:
    f = np.asarray(frames, dtype=np.float64)
    if f.shape != (n_frames,):
        raise InputError(f"expected scene frames of shape ({n_frames},), got {f.shape}")
    if not np.isfinite(f).all() or (n_frames > 1 and np.any(np.diff(f) <= 0)):
        raise InputError("expected finite, increasing scene frames, got " + str(f[:6].tolist()))
    return f


def _target_rig(obj: bpy.types.Object, skeleton: MarkerSkeleton) -> TargetRig:
    """The new armature's rest pose in ``skeleton``'s bone order."""
    rotations = bone_rest_rotations(obj.data, skeleton.names)
    rest = np.zeros((len(skeleton.names), 4, 4))
    rest[:, :3, :3] = rotations
    rest[:, :3, 3] = skeleton.rest_heads
    rest[:, 3, 3] = 1.0
    return TargetRig(skeleton.names, skeleton.parents, rest, skeleton.lengths)


def is_quadruped_armature(obj: bpy.types.Object | None) -> bool:
    """Whether ``obj`` is an armature made by ``create_marker_armature``."""
    return (
        obj is not None and obj.type == "ARMATURE" and QUADRUPED_KEY in obj and MARKERS_KEY in obj
    )


def marker_set_of(obj: bpy.types.Object) -> MarkerSet:
    """The marker set a quadruped result armature was made with (its file, else its name)."""
    if not is_quadruped_armature(obj):
        raise InputError(
            f"expected a quadruped result armature made by Pose from Video, got "
            f"{obj.name if obj else None!r}"
        )
    path = obj[MARKERS_KEY].get("marker_set_path", "")
    try:
        marker_set = load_marker_set(path) if path else load_marker_set(obj[QUADRUPED_KEY])
    except InputError:
        marker_set = load_marker_set(obj[QUADRUPED_KEY])
    if list(marker_set.markers) != list(obj[MARKERS_KEY]["markers"]):
        raise InputError(
            f"{obj.name}: expected the markers of set {marker_set.name!r} "
            f"{list(marker_set.markers)}, got {list(obj[MARKERS_KEY]['markers'])}"
        )
    return marker_set


def stored_marker_positions(obj: bpy.types.Object) -> tuple[np.ndarray, np.ndarray]:
    """The marker positions (F, n_markers, 3) as solved (NaN for unsolved) and their scene
    frames (F,), from a quadruped result armature."""
    marker_set_of(obj)
    stored = obj[MARKERS_KEY]
    p = np.array(stored["positions"], dtype=np.float64).reshape(list(stored["shape"]))
    return np.where(np.isinf(p), np.nan, p), np.array(stored["frames"], dtype=np.float64)


def marker_positions_from_armature(obj: bpy.types.Object, frames, scene=None) -> np.ndarray:
    """World marker positions (F, n_markers, 3) of the armature's evaluated pose on ``frames``
    (scene frames, fractions allowed): bone heads and tails as ``markers_from_bones`` reads
    them. The scene's frame is restored after."""
    marker_set = marker_set_of(obj)
    names = [n for n in obj.data.bones.keys()]
    skeleton = _skeleton_of(obj, marker_set, names)
    heads, tails = evaluated_heads_tails(obj, np.atleast_1d(frames), scene)
    world = np.asarray(obj.matrix_world, dtype=np.float64)
    heads, tails = (x @ world[:3, :3].T + world[:3, 3] for x in (heads, tails))
    order = [names.index(n) for n in skeleton.names]
    return markers_from_bones(skeleton, marker_set, heads[:, order], tails[:, order])


def _skeleton_of(obj, marker_set: MarkerSet, names) -> MarkerSkeleton:
    """The bone-to-marker table of the armature (rest pose from its bones)."""
    wanted = [ROOT_BONE, *(b.name for b in marker_set.bones)]
    missing = [n for n in wanted if n not in names]
    if missing:
        raise InputError(
            f"{obj.name}: expected the bones of marker set {marker_set.name!r}, missing {missing}"
        )
    bones = obj.data.bones
    index = {m: i for i, m in enumerate(marker_set.markers)}
    return MarkerSkeleton(
        names=tuple(wanted),
        parents=np.array([-1, *(wanted.index(b.parent or ROOT_BONE) for b in marker_set.bones)]),
        head_markers=np.array([index[marker_set.root], *(index[b.head] for b in marker_set.bones)]),
        tail_markers=np.array([-1, *(index[b.tail] for b in marker_set.bones)]),
        rest_heads=np.array([bones[n].head_local for n in wanted], dtype=np.float64),
        rest_tails=np.array([bones[n].tail_local for n in wanted], dtype=np.float64),
    )
