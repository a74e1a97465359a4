"""Shared set-up of the quadruped retarget tests and benchmark: a MANN dog walk as a marker
armature, the target rigs built with the real bpy, and the measures (paw error, paw slide).

- ``build_rig``: Rigify's wolf / horse / cat metarigs (the rigify add-on must be enabled), a rig
  Rigify generates from the wolf (its face left out: most of the generation time), or the MANN
  dog skeleton imported from another clip with Blender's BVH importer (with its own action).
- ``paw_errors``: how far each rig paw is from the source paw mapped onto the rig (metres).
- ``slide_cm``: the paws' horizontal travel over their contacts.

Import bpy inside functions only: conftest.py must set BLENDER_USER_RESOURCES first.
"""

import os
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[2]
DATA = Path(os.environ.get("POSE_FROM_VIDEO_MOCAP") or REPO.parent / "shared" / "data")
MANN = DATA / "quadruped" / "mann_dog_bvh"
SKELETON = MANN / "D1_001_KAN01_001.bvh"  # the target skeleton's clip (and its own action)
LEGS = ("left_front", "right_front", "left_hind", "right_hind")
RIGS = ("wolf", "horse", "cat", "wolf_generated", "mann_dog")


def marker_armature(positions, fps, name="Dog"):
    """The markers (F, 17, 3) of the dog marker set as a new marker armature from frame 1."""
    import bpy

    from core.quadruped.markers import load_marker_set
    from pose_from_video.quadruped.armature import create_marker_armature

    frames = 1.0 + np.arange(len(positions))
    return create_marker_armature(
        bpy.context, name, load_marker_set("dog"), positions, frames, {"fps": fps}
    )


def build_rig(kind: str):
    """A target rig: a Rigify animal metarig, one generated from the wolf, or the MANN dog
    skeleton (with the BVH's own action, the user's)."""
    import bpy

    if kind == "mann_dog":
        bpy.ops.import_anim.bvh(filepath=str(SKELETON), global_scale=0.01)
        return bpy.context.active_object
    getattr(bpy.ops.object, f"armature_{kind.split('_')[0]}_metarig_add")()
    meta = bpy.context.active_object
    if kind != "wolf_generated":
        return meta
    bpy.ops.object.mode_set(mode="EDIT")  # no face: it is most of the generation time
    bones = meta.data.edit_bones
    for bone in [bones["face"], *bones["face"].children_recursive]:
        bones.remove(bone)
    bpy.ops.object.mode_set(mode="OBJECT")
    before = set(bpy.data.objects)
    assert bpy.ops.pose.rigify_generate() == {"FINISHED"}
    (rig,) = [o for o in set(bpy.data.objects) - before if o.type == "ARMATURE"]
    return rig


def retarget(source_obj, target, **config):
    from core.retarget.transfer import RetargetConfig
    from pose_from_video.quadruped import retarget as qr

    source = qr.quadruped_source(source_obj)
    action, result, bone_map = qr.retarget_quadruped_onto(source, target, RetargetConfig(**config))
    return source, action, result, bone_map


def evaluated_legs(target, bone_map, frames) -> tuple[np.ndarray, np.ndarray]:
    """World positions (F, 4, 3) of the rig's leg roots and paws, evaluated."""
    from pose_from_video.retarget import bridge

    heads, tails = bridge.evaluated_heads_tails(target, frames)
    world = np.asarray(target.matrix_world)
    heads, tails = (x @ world[:3, :3].T + world[:3, 3] for x in (heads, tails))
    names = target.data.bones.keys()
    roots = heads[:, [names.index(bone_map.legs[leg][0][0]) for leg in LEGS]]
    paws = tails[:, [names.index(bone_map.legs[leg][2][-1]) for leg in LEGS]]
    return roots, paws


def leg_lengths(target, bone_map) -> np.ndarray:
    """(4,) each rig leg's elbow (stifle) -> wrist (hock) -> paw length, rest pose."""
    bones = target.data.bones
    out = []
    for leg in LEGS:
        upper, middle, lower = bone_map.legs[leg]
        points = [bones[middle[0]].head_local, bones[lower[0]].head_local]
        points = np.array([*points, bones[lower[-1]].tail_local])
        out.append(np.linalg.norm(np.diff(points, axis=0), axis=1).sum())
    return np.array(out) * target.matrix_world.to_scale()[0]


def source_legs(source):
    """The source's leg roots centre (F, 3), paws (F, 4, 3) and elbow-to-paw length."""
    ms = source.marker_set
    chains = [ms.index(ms.chains[leg]) for leg in LEGS]
    p = source.positions
    centre = 0.25 * sum(p[:, c[0]] for c in chains)
    paws = np.stack([p[:, c[-1]] for c in chains], axis=1)
    length = sum(
        np.median(np.linalg.norm(np.diff(p[:, c[1:]], axis=1), axis=-1), 0).sum() for c in chains
    )
    return centre, paws, length


def paw_errors(source, target, bone_map) -> np.ndarray:
    """(F, 4) how far (metres) each rig paw is from the source paw mapped onto the rig.

    Horizontal: the paw relative to the rig's leg-root centre against the source paw relative
    to the source's centre, scaled by the legs' ratio, in the source's heading frame (sacrum to
    withers), less its median there (the rig's leg roots sit elsewhere along the body than the
    withers and sacrum); vertical: heights above each one's lowest paw, the source's scaled.
    """
    roots, paws = evaluated_legs(target, bone_map, source.frames)
    centre, src_paws, src_length = source_legs(source)
    ratio = leg_lengths(target, bone_map).sum() / src_length
    horizontal = (paws - roots.mean(axis=1, keepdims=True))[..., :2]
    horizontal -= ratio * (src_paws - centre[:, None])[..., :2]
    ms = source.marker_set
    forward = (
        source.positions[:, ms.index(ms.root)[0]] - source.positions[:, ms.index(ms.heading)[0]]
    )
    heading = np.arctan2(forward[:, 1], forward[:, 0])
    c, s = np.cos(heading)[:, None], np.sin(heading)[:, None]
    along = c * horizontal[..., 0] + s * horizontal[..., 1]
    across = -s * horizontal[..., 0] + c * horizontal[..., 1]
    horizontal = np.stack([along, across], axis=-1)
    horizontal -= np.median(horizontal, axis=0)
    vertical = (paws[..., 2] - np.percentile(paws[..., 2], 2)) - ratio * (
        src_paws[..., 2] - np.percentile(src_paws[..., 2], 2)
    )
    return np.hypot(np.linalg.norm(horizontal, axis=-1), vertical)


def slide_cm(paws: np.ndarray, contacts: np.ndarray) -> np.ndarray:
    """(4,) mean horizontal travel (cm) of each paw (F, 4, 3) over its contact runs."""
    from core.retarget.foot_lock import foot_skate_cm

    return np.array([foot_skate_cm(paws[:, k], contacts[:, k]) for k in range(4)])
