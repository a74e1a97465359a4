"""Result armatures and their actions: a core ``SolveResult`` as a new armature with a new
layered action, and back. Shared by the features: video (reconstruct, export), image (one frame
keyed on a result armature) and retarget (a result armature as the source).

A result armature is a new armature object on the canonical skeleton (metres, Z up) with a new
layered action keyed on every frame. The solve itself lives on the object, so it survives
saving the .blend: ``obj[RESULT_KEY]`` holds the summary (frames, fps, residual, preset, clip,
key frame mapping) and ``obj[ARRAYS_KEY]`` the SolveResult arrays (flat, with their shapes),
from which ``result_from_armature`` rebuilds the SolveResult the BVH export writes.

Nothing existing is changed: an armature, its object and its action are always new. Bulk data
moves with ``foreach_get`` / ``foreach_set``; the scene-time helpers (``fps_from_scene``,
``key_frames``) map a result's 0-based frames onto scene frames.
"""

import bpy
import numpy as np

from ..core import checks
from ..core.body import quaternion as quat
from ..core.errors import InputError
from ..core.solve.result import SolveResult
from .compat import new_fcurve

RESULT_KEY = "pose_from_video"
"""Custom property with the result's summary (a dict)."""

ARRAYS_KEY = "pose_from_video_result"
"""Custom property with the SolveResult arrays: name -> flat array, plus ``shapes``."""

_RESULT_ARRAYS = (
    "positions",
    "rotations",
    "root_relative",
    "normalised",
    "root_trajectory",
    "offsets",
    "residual_px",
    "camera",
)

# Each bone points at its primary child; leaves continue their parent's direction.
_PRIMARY_CHILD = {
    "pelvis": "spine",
    "spine": "chest",
    "chest": "neck",
    "neck": "head",
    "left_shoulder": "left_elbow",
    "left_elbow": "left_wrist",
    "right_shoulder": "right_elbow",
    "right_elbow": "right_wrist",
    "left_hip": "left_knee",
    "left_knee": "left_ankle",
    "left_ankle": "left_foot",
    "right_hip": "right_knee",
    "right_knee": "right_ankle",
    "right_ankle": "right_foot",
}
_MIN_BONE = 0.05  # metres: the shortest leaf bone, and the fallback for a degenerate bone


def enum_value(struct: type, prop: str, identifier: str) -> int:
    return struct.bl_rna.properties[prop].enum_items[identifier].value


def rest_heads_from_offsets(parents: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    """Rest joint positions (J, 3): offsets summed down the tree (the root's is its position)."""
    heads = np.array(offsets, dtype=np.float64)
    for j, p in enumerate(parents):
        if p >= 0:
            heads[j] = heads[p] + offsets[j]
    return heads


def rest_tails(names, parents: np.ndarray, heads: np.ndarray) -> np.ndarray:
    """Bone tails (J, 3): at the primary child, or (leaves) half the parent bone further on.

    A bone shorter than 5 cm (leaves) or of zero length (degenerate data) gets 5 cm; Blender
    deletes zero-length bones.
    """
    tails = np.empty_like(heads)
    for j, name in enumerate(names):
        child = _PRIMARY_CHILD.get(name)
        if child in names:
            vec = heads[names.index(child)] - heads[j]
        elif parents[j] >= 0:
            vec = 0.5 * (heads[j] - heads[parents[j]])
        else:
            vec = np.array([0.0, 0.0, _MIN_BONE])
        length = np.linalg.norm(vec)
        if length < 1e-6:
            vec, length = np.array([0.0, 0.0, _MIN_BONE]), _MIN_BONE
        if child not in names and length < _MIN_BONE:
            vec = vec * (_MIN_BONE / length)
        tails[j] = heads[j] + vec
    return tails


def pose_from_canonical(
    rotations: np.ndarray, root_positions: np.ndarray, bone_rest: np.ndarray, root_head: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Pose-bone quaternions and root location from canonical local rotations.

    Canonical rest frames all equal the world frame; a Blender bone's rest frame B_j (armature
    space, Y along the bone) does not, so the local rotation R_j becomes the pose-bone rotation
    L_j = B_j^T R_j B_j, and the root position p the pose location l = B_root^T (p - head_root).

    Parameters
    ----------
    rotations : (F, J, 4) canonical local w-x-y-z quaternions.
    root_positions : (F, 3) root joint positions, armature space.
    bone_rest : (J, 3, 3) rest rotation of each bone in armature space (``Bone.matrix_local``).
    root_head : (3,) rest head of the root bone.

    Returns
    -------
    quaternions : (F, J, 4) pose-bone ``rotation_quaternion``, sign-continuous over frames.
    location : (F, 3) the root pose bone's ``location``.
    """
    b = quat.from_matrix(bone_rest)  # (J, 4)
    local = quat.multiply(quat.multiply(quat.conjugate(b), rotations), b)
    location = (np.asarray(root_positions) - root_head) @ bone_rest[0]  # row-vector B^T v
    return quat.canonical_hemisphere(quat.normalize(local), axis=0), location


def key_frames(
    n_frames: int, frame_start: float, fps: float, scene_fps: float | None
) -> np.ndarray:
    """Scene frames (n_frames,) of a result's frames: ``frame_start + t * scene_fps / fps``."""
    step = 1.0 if scene_fps is None else scene_fps / fps
    return frame_start + step * np.arange(n_frames, dtype=np.float64)


def fps_from_scene(scene: bpy.types.Scene) -> float:
    """The scene's frame rate (``fps / fps_base``)."""
    return scene.render.fps / scene.render.fps_base


def create_result_armature(
    context: bpy.types.Context,
    result: SolveResult,
    name: str = "PoseFromVideo",
    frame_start: float = 1,
    scene_fps: float | None = None,
    meta: dict | None = None,
) -> bpy.types.Object:
    """A new armature object and a new action animating it with ``result`` (a SolveResult).

    Nothing existing is reused or changed: the armature, its object and its action are new
    (Blender adds ``.001`` suffixes to taken names). The object is linked to the active
    collection at the world origin; the user's mode, active object and selection are restored.

    Parameters
    ----------
    result : a core SolveResult, F frames of J canonical joints.
    frame_start : scene frame of the result's frame 0.
    scene_fps : the scene's frame rate; if it differs from ``result.fps`` frames are time-mapped
        (``frame_start + t * scene_fps / result.fps``). None keys one result frame per scene frame.
    meta : extra summary entries stored in ``obj[RESULT_KEY]`` (preset, k, clip, ...).
    """
    names = list(result.joint_names)
    heads = rest_heads_from_offsets(result.parents, result.offsets)
    tails = rest_tails(names, result.parents, heads)
    obj = _new_armature(context, name, names, result.parents, heads, tails)
    bone_rest = bone_rest_rotations(obj.data, names)
    quats, location = pose_from_canonical(
        result.rotations, result.root_trajectory, bone_rest, heads[0]
    )
    frames = key_frames(len(result.rotations), frame_start, result.fps, scene_fps)
    _new_action(obj, names, quats, location, frames)
    _store_result(obj, result, frames, meta or {})
    return obj


class _ModeGuard:
    """Leave the user's mode for object mode; restore mode, active object and selection after."""

    def __init__(self, context: bpy.types.Context):
        self.view_layer = context.view_layer

    def __enter__(self):
        objects = self.view_layer.objects
        self.active = objects.active
        self.mode = self.active.mode if self.active is not None else "OBJECT"
        if self.mode != "OBJECT":
            bpy.ops.object.mode_set(mode="OBJECT")
        self.selected = [o for o in objects if o.select_get()]
        for o in self.selected:
            o.select_set(False)  # edit mode would take selected armatures along
        return self

    def __exit__(self, *exc) -> None:
        objects = self.view_layer.objects
        if objects.active is not None and objects.active.mode != "OBJECT":
            bpy.ops.object.mode_set(mode="OBJECT")
        for o in objects:
            o.select_set(False)
        for o in self.selected:
            o.select_set(True)
        objects.active = self.active
        if self.active is not None and self.mode != "OBJECT":
            bpy.ops.object.mode_set(mode=self.mode)


def _new_armature(context, name, names, parents, heads, tails) -> bpy.types.Object:
    data = bpy.data.armatures.new(name)
    obj = bpy.data.objects.new(name, data)
    (context.collection or context.scene.collection).objects.link(obj)
    with _ModeGuard(context) as guard:
        guard.view_layer.objects.active = obj
        bpy.ops.object.mode_set(mode="EDIT")
        bones = [data.edit_bones.new(n) for n in names]
        for j, bone in enumerate(bones):
            bone.head, bone.tail, bone.roll = heads[j], tails[j], 0.0
            if parents[j] >= 0:
                bone.parent = bones[parents[j]]
                bone.use_connect = False
        bpy.ops.object.mode_set(mode="OBJECT")
    pose_bones = obj.pose.bones
    quaternion = enum_value(bpy.types.PoseBone, "rotation_mode", "QUATERNION")
    pose_bones.foreach_set("rotation_mode", np.full(len(pose_bones), quaternion, np.int32))
    return obj


def bone_rest_rotations(data: bpy.types.Armature, names) -> np.ndarray:
    """Rest rotations (J, 3, 3) of the bones named ``names``, armature space."""
    flat = np.empty(16 * len(data.bones), np.float32)
    data.bones.foreach_get("matrix_local", flat)
    mats = flat.reshape(-1, 4, 4).transpose(0, 2, 1)  # foreach_get is column-major
    order = [data.bones.find(n) for n in names]
    return mats[order, :3, :3].astype(np.float64)


def _new_action(obj, names, quats, location, frames) -> bpy.types.Action:
    """A new layered action with keys on ``frames`` for every bone's quaternion and the root's
    location, assigned to ``obj`` through a new slot."""
    action = bpy.data.actions.new(f"{obj.name}Action")
    slot = action.slots.new(id_type="OBJECT", name=obj.name)
    strip = action.layers.new("Layer").strips.new(type="KEYFRAME")
    channels = strip.channelbag(slot, ensure=True)
    linear = enum_value(bpy.types.Keyframe, "interpolation", "LINEAR")
    co = np.empty((len(frames), 2), np.float32)
    co[:, 0] = frames
    interpolation = np.full(len(frames), linear, np.int32)

    def add(path: str, index: int, group: str, values: np.ndarray) -> None:
        fcurve = new_fcurve(channels, path, index, group)
        fcurve.keyframe_points.add(len(frames))
        co[:, 1] = values
        fcurve.keyframe_points.foreach_set("co", co.ravel())
        fcurve.keyframe_points.foreach_set("interpolation", interpolation)
        fcurve.update()

    for j, name in enumerate(names):
        path = f'pose.bones["{bpy.utils.escape_identifier(name)}"]'
        if j == 0:
            for i in range(3):
                add(f"{path}.location", i, name, location[:, i])
        for i in range(4):
            add(f"{path}.rotation_quaternion", i, name, quats[:, j, i])
    obj.animation_data_create()
    obj.animation_data.action = action
    obj.animation_data.action_slot = slot
    return action


def _store_result(obj, result: SolveResult, frames: np.ndarray, meta: dict) -> None:
    residual = np.asarray(result.residual_px, dtype=np.float64)
    finite = residual[np.isfinite(residual)]
    step = float(frames[1] - frames[0]) if len(frames) > 1 else 1.0
    obj[RESULT_KEY] = {
        "frames": len(frames),
        "fps": float(result.fps),
        "frame_start": float(frames[0]),
        "frame_step": step,
        "mean_residual_px": float(finite.mean()) if finite.size else float("nan"),
        **meta,
    }
    arrays = {k: np.ascontiguousarray(getattr(result, k), dtype=np.float64) for k in _RESULT_ARRAYS}
    obj[ARRAYS_KEY] = {
        **{k: a.ravel() for k, a in arrays.items()},
        "shapes": {k: list(a.shape) for k, a in arrays.items()},
        "parents": np.asarray(result.parents, dtype=np.int32),
        "joint_names": list(result.joint_names),
        "fps": float(result.fps),
    }


def is_result_armature(obj: bpy.types.Object | None) -> bool:
    """Whether ``obj`` is an armature made by ``create_result_armature``."""
    return obj is not None and obj.type == "ARMATURE" and ARRAYS_KEY in obj and RESULT_KEY in obj


def result_summary(obj: bpy.types.Object) -> dict:
    """The summary stored on a result armature (frames, fps, mean_residual_px, preset, ...)."""
    return obj[RESULT_KEY].to_dict()


def result_from_armature(obj: bpy.types.Object) -> SolveResult:
    """The SolveResult stored on a result armature (as solved, not as edited since).

    InputError naming the object and its property when the stored arrays are not what
    ``create_result_armature`` writes: each of its shape, F frames of J joints alike, finite
    (residuals may be NaN) and within ``checks.MAX_METRES``; J names and parents; 1-1000 fps.
    """
    if not is_result_armature(obj):
        raise InputError(
            f"expected an armature made by Pose from Video, got {obj.name if obj else None!r}"
        )
    what = f"object {obj.name!r} property {ARRAYS_KEY!r}"
    try:
        stored = obj[ARRAYS_KEY]
        shapes = stored["shapes"].to_dict()
        arrays = {k: _stored_array(stored, shapes, k, what) for k in _RESULT_ARRAYS}
        names = tuple(str(n) for n in stored["joint_names"])
        parents = np.array(stored["parents"], dtype=np.int64)
        fps = checks.fps_number(stored["fps"], f"{what} 'fps'")
    except (KeyError, TypeError, AttributeError) as e:
        raise InputError(
            f"expected {what} as a stored result, got {type(e).__name__}: {e}"
        ) from None
    n_frames, n_joints = arrays["positions"].shape[:2] if arrays["positions"].ndim == 3 else (0, 0)
    expected = {
        "positions": (n_frames, n_joints, 3),
        "rotations": (n_frames, n_joints, 4),
        "root_relative": (n_frames, n_joints, 3),
        "normalised": (n_frames, n_joints, 3),
        "root_trajectory": (n_frames, 3),
        "offsets": (n_joints, 3),
        "residual_px": (n_frames,),
        "camera": (n_frames, 5),
    }
    for k, shape in expected.items():
        if arrays[k].shape != shape or n_frames < 1:
            raise InputError(f"expected {what} {k!r} of shape {shape}, got {arrays[k].shape}")
    if len(names) != n_joints or parents.shape != (n_joints,):
        raise InputError(
            f"expected {what} 'joint_names' and 'parents' of {n_joints} joints, got "
            f"{len(names)} and {parents.shape}"
        )
    return SolveResult(**arrays, joint_names=names, parents=parents, fps=fps, seconds={})


def _stored_array(stored, shapes: dict, key: str, what: str) -> np.ndarray:
    """One stored array reshaped, its numbers finite (residuals may be NaN) and in metres'
    range."""
    try:
        a = np.array(stored[key], dtype=np.float64).reshape(shapes[key])
    except ValueError as e:
        raise InputError(f"expected {what} {key!r} as numbers of its shape, got {e}") from None
    if key == "residual_px":  # NaN where nothing was tracked
        checks.finite_array(np.where(np.isnan(a), 0.0, a), f"{what} {key!r}", checks.MAX_PIXELS)
        return a
    return checks.finite_array(a, f"{what} {key!r}", checks.MAX_METRES)


def residual_frames(obj: bpy.types.Object) -> tuple[np.ndarray, np.ndarray]:
    """Scene frames (F,) of a result armature's keys and their residuals (F,) in pixels;
    InputError when the stored summary's first frame or step is not a finite number (a
    positive step)."""
    what = f"object {obj.name!r} property {RESULT_KEY!r}"
    summary = obj[RESULT_KEY]
    try:
        start = checks.finite_number(summary.get("frame_start"), f"{what} 'frame_start'", -1e6, 1e6)
        step = checks.finite_number(summary.get("frame_step"), f"{what} 'frame_step'", 1e-6, 1e6)
        residual = np.array(obj[ARRAYS_KEY]["residual_px"], dtype=np.float64).ravel()
    except (KeyError, TypeError, AttributeError, ValueError) as e:
        if isinstance(e, InputError):
            raise
        raise InputError(
            f"expected {what} as a stored result, got {type(e).__name__}: {e}"
        ) from None
    frames = start + step * np.arange(len(residual))
    return frames, residual


def positions_from_armature(
    obj: bpy.types.Object, frames, scene: bpy.types.Scene | None = None
) -> np.ndarray:
    """World head positions (F, J, 3) of the evaluated pose bones on ``frames`` (scene frames,
    fractions allowed), joints in the order of the stored result (or of ``obj.pose.bones``).

    Sets the scene's frame for each and restores it after.
    """
    scene = scene or bpy.context.scene
    bones = obj.pose.bones
    names = list(obj[ARRAYS_KEY]["joint_names"]) if ARRAYS_KEY in obj else bones.keys()
    order = [bones.find(n) for n in names]
    before = (scene.frame_current, scene.frame_subframe)
    flat = np.empty(3 * len(bones), np.float32)
    out = np.empty((len(frames), len(names), 3))
    try:
        for i, frame in enumerate(np.asarray(frames, dtype=np.float64)):
            whole = int(np.floor(frame))
            scene.frame_set(whole, subframe=float(frame - whole))
            bones.foreach_get("head", flat)
            world = np.asarray(obj.matrix_world, dtype=np.float64)
            head = flat.reshape(-1, 3)[order].astype(np.float64)
            out[i] = head @ world[:3, :3].T + world[:3, 3]
    finally:
        scene.frame_set(before[0], subframe=before[1])
    return out


def rekey_result(obj: bpy.types.Object, result: SolveResult, first: int, end: int) -> None:
    """Set the keys of result frames first..end-1 on a result armature's action from ``result``
    (a re-solve of the stored one), store ``result`` on the object; the other keys stay.

    InputError, before anything is changed, when the action is not the result's own (no
    assigned slot, a bone's channel or a window frame's key missing). Quaternion keys keep the
    sign of the keys they replace, so the curves stay continuous into the unchanged frames.
    """
    names = list(result.joint_names)
    frames = residual_frames(obj)[0][first:end]
    curves = _result_curves(obj, names, frames)
    heads = rest_heads_from_offsets(result.parents, result.offsets)
    quats, location = pose_from_canonical(
        result.rotations[first:end],
        result.root_trajectory[first:end],
        bone_rest_rotations(obj.data, names),
        heads[0],
    )
    for j, name in enumerate(names):
        rot = curves[name, "rotation_quaternion"]
        old = np.stack([co[idx, 1] for _, co, idx in rot], axis=-1)
        sign = np.where(np.sum(old * quats[:, j], axis=-1) < 0, -1.0, 1.0)
        for i, (fcurve, co, idx) in enumerate(rot):
            _set_keys(fcurve, co, idx, sign * quats[:, j, i])
        if j == 0:
            for i, (fcurve, co, idx) in enumerate(curves[name, "location"]):
                _set_keys(fcurve, co, idx, location[:, i])
    summary = result_summary(obj)
    summary.pop("mean_residual_px", None)  # the new result's
    _store_result(obj, result, residual_frames(obj)[0], summary)


def _result_curves(obj: bpy.types.Object, names: list[str], frames: np.ndarray) -> dict:
    """(bone, "rotation_quaternion" | "location") -> [(fcurve, keys (n, 2), indices of
    ``frames``' keys)] per component, from the action's channels of the object's slot."""
    what = f"object {obj.name!r}'s action"
    ad = obj.animation_data
    action = None if ad is None else ad.action
    if action is None or ad.action_slot is None or not action.layers:
        raise InputError(f"expected {what} to be the result's own keyed action, got none")
    bag = action.layers[0].strips[0].channelbag(ad.action_slot) if action.layers[0].strips else None
    if bag is None:
        raise InputError(f"expected {what} keyed in its slot, got no channels")
    out = {}
    for j, name in enumerate(names):
        path = f'pose.bones["{bpy.utils.escape_identifier(name)}"]'
        props = (("rotation_quaternion", 4),) + ((("location", 3),) if j == 0 else ())
        for prop, n in props:
            out[name, prop] = [_keys_at(bag, f"{path}.{prop}", i, frames, what) for i in range(n)]
    return out


def _keys_at(bag, data_path: str, index: int, frames: np.ndarray, what: str):
    fcurve = bag.fcurves.find(data_path, index=index)
    if fcurve is None:
        raise InputError(f"expected {what} to have the channel {data_path}[{index}], got none")
    co = np.empty(2 * len(fcurve.keyframe_points), np.float32)
    fcurve.keyframe_points.foreach_get("co", co)
    co = co.reshape(-1, 2)
    idx = np.searchsorted(co[:, 0], frames - 1e-3)
    found = (idx < len(co)) & (np.abs(co[np.minimum(idx, len(co) - 1), 0] - frames) < 1e-3)
    if not found.all():
        missing = float(frames[np.flatnonzero(~found)[0]])
        raise InputError(
            f"expected {what} to have a key of {data_path}[{index}] on frame {missing:g}, got none"
        )
    return fcurve, co, idx


def _set_keys(fcurve, co: np.ndarray, idx: np.ndarray, values: np.ndarray) -> None:
    co[idx, 1] = values
    fcurve.keyframe_points.foreach_set("co", co.ravel())
    fcurve.update()
