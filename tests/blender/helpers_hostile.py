"""What a hostile-input test compares before and after an operator: the whole scene as plain
Python data, and how many undo steps an operator left.

``scene_state`` covers what an operator of the add-on may create or change: objects (type,
transform, custom property keys, the action they play), actions (their F-Curves and every key),
armatures (bones and their rest heads and tails), Movie Clips (every track's markers and weight,
the clip's custom properties: key frames, known poses), the scene's frame range, current frame
and frame rate, and the add-on's scene settings that operators write (the last result's name,
the Retarget panel's bone map rows).

Import bpy inside functions only: conftest.py must set BLENDER_USER_RESOURCES first.
"""

import numpy as np


def _rounded(values, digits: int = 6) -> tuple:
    """A tuple of floats rounded for comparison; NaN kept as the text 'nan' (NaN != NaN)."""
    a = np.asarray(values, dtype=np.float64).ravel()
    return tuple("nan" if np.isnan(v) else round(float(v), digits) for v in a)


def _action_state(action) -> dict:
    curves = {}
    for layer in action.layers:
        for strip in layer.strips:
            for bag in strip.channelbags:
                for fc in bag.fcurves:
                    co = np.empty(2 * len(fc.keyframe_points), np.float32)
                    fc.keyframe_points.foreach_get("co", co)
                    curves[f"{bag.slot.identifier}:{fc.data_path}[{fc.array_index}]"] = _rounded(co)
    return {"slots": sorted(s.identifier for s in action.slots), "fcurves": curves}


def _clip_state(clip) -> dict:
    tracks = {}
    for obj in clip.tracking.objects:
        for t in obj.tracks:
            markers = [(m.frame, _rounded(m.co), bool(m.mute)) for m in t.markers]
            tracks[f"{obj.name}/{t.name}"] = {"markers": markers, "weight": round(t.weight, 6)}
    props = {
        k: repr(clip[k].to_list() if hasattr(clip[k], "to_list") else clip[k]) for k in clip.keys()
    }
    action = (
        clip.animation_data.action.name
        if clip.animation_data and clip.animation_data.action
        else None
    )
    return {"tracks": tracks, "props": props, "action": action, "frame_start": clip.frame_start}


def scene_state() -> dict:
    """The scene and its data, as comparable plain data."""
    import bpy

    scene = bpy.context.scene
    objects = {}
    for o in bpy.data.objects:
        anim = o.animation_data
        objects[o.name] = {
            "type": o.type,
            "data": o.data.name if o.data is not None else None,
            "matrix": _rounded(o.matrix_world),
            "props": sorted(o.keys()),
            "action": anim.action.name if anim and anim.action else None,
            "mode": o.mode,
        }
    armatures = {
        a.name: {b.name: (_rounded(b.head_local), _rounded(b.tail_local)) for b in a.bones}
        for a in bpy.data.armatures
    }
    settings = getattr(scene, "pose_from_video", None)
    retarget = getattr(scene, "pose_from_video_retarget", None)
    return {
        "objects": objects,
        "actions": {a.name: _action_state(a) for a in bpy.data.actions},
        "armatures": armatures,
        "clips": {c.name: _clip_state(c) for c in bpy.data.movieclips},
        "scene": (
            scene.frame_start,
            scene.frame_end,
            scene.frame_current,
            scene.render.fps,
            round(scene.render.fps_base, 9),
            scene.active_clip.name if scene.active_clip else None,
        ),
        "active": bpy.context.view_layer.objects.active.name
        if bpy.context.view_layer.objects.active
        else None,
        "result_name": settings.result_name if settings is not None else None,
        "bone map": None
        if retarget is None
        else (retarget.mapping_target, [(r.bone, r.joint) for r in retarget.mapping]),
    }


def differences(before: dict, after: dict, path: str = "") -> list[str]:
    """Where two ``scene_state`` values differ, as readable paths (empty when equal)."""
    if isinstance(before, dict) and isinstance(after, dict):
        out = []
        for k in sorted(set(before) | set(after), key=str):
            if k not in before:
                out.append(f"{path}/{k}: added")
            elif k not in after:
                out.append(f"{path}/{k}: removed")
            else:
                out += differences(before[k], after[k], f"{path}/{k}")
        return out
    return [] if before == after else [f"{path}: {str(before)[:80]} -> {str(after)[:80]}"]


def undo_steps_of(call) -> int:
    """How many undo steps ``call()`` pushed: 0 or 1 (or more), measured headless.

    A sentinel object is added and pushed as its own undo step; ``call`` runs; then one
    ``ed.undo``. If ``call`` pushed nothing, that undo takes the sentinel away (0 steps); if
    it pushed a step, the undo only goes back to the sentinel's step, which keeps it (1 or
    more steps: a second undo then removes it)."""
    import bpy

    sentinel = "undo_sentinel"
    bpy.ops.ed.undo_push(message="before the sentinel")
    bpy.context.scene.collection.objects.link(bpy.data.objects.new(sentinel, None))
    bpy.ops.ed.undo_push(message="the sentinel")
    call()
    undos = 0
    while sentinel in bpy.data.objects and undos < 4:
        bpy.ops.ed.undo()
        undos += 1
    return undos - 1
