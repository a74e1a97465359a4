"""Scene settings of Pose from Video (``scene.pose_from_video``) and their one conversion to the
frozen config core takes (``solver_config_from_settings``)."""

from pathlib import Path

import bpy
from bpy.props import BoolProperty, EnumProperty, IntProperty, StringProperty

from ...core.solve.config import SolverConfig, load_solver_config
from .. import preferences
from . import marker_sets

MARKER_SETS = (
    (
        "F5",
        "Head, Hands, Feet",
        "The five feature joints of the seed's video solver (a quadruped: head and paws)",
    ),
    (
        "F14",
        "14 Joints",
        "Head, neck, shoulders, elbows, wrists, hips, knees, ankles (a quadruped: every marker)",
    ),
    ("ALL", "All Joints", "Every canonical joint (a quadruped: every marker of its set)"),
)


TRACKING_METHODS = [
    ("BLENDER", "Blender Tracker", "Blender's own pattern tracker, frame by frame"),
    (
        "PRIOR",
        "Pose-Prior Tracker",
        "Image features weighed against the projected MoCap neighbours (seed ch. 5.2); forwards "
        "from a frame with every marker placed, re-acquires lost joints",
    ),
]


class PoseFromVideoSettings(bpy.types.PropertyGroup):
    """Per-scene settings: solver preset, retrieval size, markers and tracking."""

    solver_preset: EnumProperty(
        name="Solver Preset",
        description="Solver settings (presets/solver/*.toml)",
        items=preferences.SOLVER_PRESETS,
        default="pfv",
    )
    k: IntProperty(
        name="Neighbours",
        description="Poses retrieved per frame (0: the preset's value)",
        default=0,
        min=0,
        soft_max=8192,
    )
    marker_set: EnumProperty(
        name="Markers",
        description="Which joints get markers",
        items=MARKER_SETS,
        default="F5",
    )
    species: EnumProperty(
        name="Species",
        description=(
            "Whose joints Add Joint Markers places and which knowledge base Reconstruct "
            "builds (a knowledge-base folder, if set, decides instead)"
        ),
        items=marker_sets.SPECIES_ITEMS,
        default=marker_sets.HUMAN,
    )
    kb_path: StringProperty(
        name="Knowledge Base",
        description=(
            "A saved knowledge-base folder (python -m core kb build), human or quadruped: its "
            "species decides the markers. Empty: built from the add-on's MoCap libraries"
        ),
        subtype="DIR_PATH",
        default="",
    )
    pattern_size: IntProperty(
        name="Pattern Size",
        description="Marker pattern size in pixels (0: from the clip's resolution)",
        default=0,
        min=0,
        soft_max=200,
    )
    search_size: IntProperty(
        name="Search Size",
        description="Marker search area in pixels (0: from the clip's resolution)",
        default=0,
        min=0,
        soft_max=600,
    )
    tracking_method: EnumProperty(
        name="Method",
        description="How Track Joint Markers follows the markers (the pose-prior tracker, "
        "where it can: human markers, forwards, every marker placed; else Blender's tracker)",
        items=TRACKING_METHODS,
        default="PRIOR",
    )
    track_backwards: BoolProperty(
        name="Backwards",
        description="Track from the current frame backwards instead of forwards",
        default=False,
    )
    result_name: StringProperty(
        name="Result",
        description="Name of the last reconstructed armature",
        default="",
    )


def kb_folder_of(settings: PoseFromVideoSettings) -> Path | None:
    """The scene's saved knowledge-base folder (absolute), or None when unset."""
    text = settings.kb_path.strip()
    return Path(bpy.path.abspath(text)) if text else None


def active_marker_set(settings: PoseFromVideoSettings) -> str:
    """The marker set new markers get: the knowledge-base folder's species if one is set,
    else the scene's species; InputError if the folder is no knowledge base."""
    folder = kb_folder_of(settings)
    return marker_sets.kb_marker_set(folder) if folder else settings.species


def solver_config_from_settings(settings: PoseFromVideoSettings) -> SolverConfig:
    """The core SolverConfig for these scene settings (the one place they are converted)."""
    return load_solver_config(settings.solver_preset).with_k(settings.k or None)


CLASSES = (PoseFromVideoSettings,)


def register_properties() -> None:
    bpy.types.Scene.pose_from_video = bpy.props.PointerProperty(type=PoseFromVideoSettings)


def unregister_properties() -> None:
    if hasattr(bpy.types.Scene, "pose_from_video"):
        del bpy.types.Scene.pose_from_video
