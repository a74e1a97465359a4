"""Retarget a quadruped result (a marker armature) onto an animal rig: Blender data <-> core.

The source is an armature made by ``armature.create_marker_armature``, read back as marker
positions from its *evaluated* pose (so edits to its action count) on the scene frames it was
keyed for; the target is any armature, mapped by a quadruped rig preset
(``presets/quadruped/rigs``), detected by its bones, or by name patterns. Core computes the pose
(``core.quadruped.retarget``); the human retarget's bake writes it as a *new* action (the
target's own action stays as it was, referenced by the new one).
"""

from dataclasses import dataclass

import bpy
import numpy as np

from ...core.errors import InputError
from ...core.quadruped.markers import MarkerSet
from ...core.quadruped.retarget import retarget_quadruped
from ...core.quadruped.rig_map import (
    QuadrupedBoneMap,
    auto_quadruped_map,
    load_quadruped_rig_presets,
)
from ...core.retarget.transfer import RetargetConfig, RetargetResult
from ..armature import fps_from_scene
from ..retarget import bake, bridge
from . import armature


@dataclass(frozen=True)
class QuadrupedSource:
    """A quadruped motion to retarget: marker positions (F, n_markers, 3) in world space, the
    marker set, its frame rate, the scene frames (F,) and a name for the action."""

    positions: np.ndarray
    marker_set: MarkerSet
    fps: float
    frames: np.ndarray
    name: str


def quadruped_source(
    obj: bpy.types.Object | None, scene=None, evaluated: bool = True
) -> QuadrupedSource:
    """The markers of a quadruped result armature on the frames it was keyed for, from its
    first to its last solved frame.

    ``evaluated``: read from the armature's evaluated pose (edits to its action count, unsolved
    frames are read as Blender interpolates them); else the markers as solved, unsolved frames
    interpolated linearly (for an armature linked from another file, not in the scene).
    """
    if not armature.is_quadruped_armature(obj):
        raise InputError(
            "expected a quadruped result armature made by Pose from Video as the source, got "
            f"{obj.name if obj else None!r}"
        )
    scene = scene or bpy.context.scene
    marker_set = armature.marker_set_of(obj)
    stored, frames = armature.stored_marker_positions(obj)
    solved = np.isfinite(stored).all(axis=(1, 2))
    if not solved.any():
        raise InputError(f"expected {obj.name!r} with a solved frame, got none")
    first, last = np.flatnonzero(solved)[[0, -1]]
    frames, stored, solved = (x[first : last + 1] for x in (frames, stored, solved))
    if evaluated:
        positions = armature.marker_positions_from_armature(obj, frames, scene)
    else:
        positions = stored.copy()
        for m in range(positions.shape[1]):
            for axis in range(3):
                positions[~solved, m, axis] = np.interp(
                    frames[~solved], frames[solved], stored[solved, m, axis]
                )
    step = float(np.median(np.diff(frames))) if len(frames) > 1 else 1.0
    fps = float(obj[armature.MARKERS_KEY]["meta"].get("fps", fps_from_scene(scene) / step))
    return QuadrupedSource(positions, marker_set, fps, frames, obj.name)


def quadruped_bone_map_for(obj: bpy.types.Object, preset: str = "auto") -> QuadrupedBoneMap:
    """The armature's quadruped bone map: ``preset`` by name, the detected preset, or names."""
    bridge.check_target(obj)
    rig = bridge.target_rig_from_armature(obj)
    return auto_quadruped_map(
        rig.names, rig.parents, load_quadruped_rig_presets(), preset, repr(obj.name)
    )


def retarget_quadruped_onto(
    source: QuadrupedSource,
    target: bpy.types.Object,
    config: RetargetConfig | None = None,
    preset: str = "auto",
) -> tuple[bpy.types.Action, RetargetResult, QuadrupedBoneMap]:
    """Bake a quadruped ``source``'s motion onto ``target`` as a new action (its own action is
    kept, referenced by the new one).

    Everything is read and checked before anything is written: bad input raises InputError
    and leaves the scene as it was.
    """
    if target.name == source.name:
        raise InputError(f"expected a target other than the source, got {target.name!r} twice")
    bone_map = quadruped_bone_map_for(target, preset)
    rig = bridge.target_rig_from_armature(target, world=True)
    result = retarget_quadruped(
        source.positions, source.fps, source.marker_set, rig, bone_map, config
    )
    info = {
        "source": source.name,
        "marker_set": source.marker_set.name,
        "preset": bone_map.preset,
        "skate_cm": {leg: list(pair) for leg, pair in result.skate_cm.items()},
        "unmapped_parts": list(result.unmapped_joints),
        "root_scale": float(result.scale),
    }
    action = bake.bake_action(
        target, result, source.frames, f"{target.name}_{source.name}", info, bone_map.properties
    )
    return action, result, bone_map


def quadruped_preset_names() -> list[str]:
    """The quadruped rig presets' names (presets/quadruped/rigs)."""
    return sorted(load_quadruped_rig_presets())


def summary(result: RetargetResult, source: str, target: str, action: str) -> str:
    """One line for the report: the new action, the root scale and the paws' slide."""
    skate = ", ".join(
        f"{''.join(w[0].upper() for w in leg.split('_'))} {before:.1f} -> {after:.1f} cm"
        for leg, (before, after) in result.skate_cm.items()
    )
    return (
        f"Retargeted '{source}' onto '{target}' as action '{action}' "
        f"({result.rotations.shape[0]} frames, root scale {result.scale:.2f}); paw slide {skate}"
    )
