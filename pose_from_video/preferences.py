"""The add-on's preferences: where MoCap libraries and knowledge-base caches live."""

import os
from pathlib import Path

import bpy
from bpy.props import EnumProperty, StringProperty

from ..core.checks import output_folder
from ..core.errors import InputError
from . import paths

SOLVER_PRESETS = (
    (
        "pfv",
        "Pose from Video",
        "The ch. 5 solver weighted towards the 2D evidence, looking ahead in the clip and keeping "
        "the body from flipping over (pfv.toml; the most accurate)",
    ),
    ("ch5", "Chapter 5", "The seed's ch. 5 solver, online frame by frame (ch5.toml)"),
    ("ch4", "Chapter 4", "The seed's ch. 4 solver: kNN and a Mahalanobis prior (ch4.toml)"),
)


class PoseFromVideoPreferences(bpy.types.AddonPreferences):
    """Folders and defaults shared by every scene."""

    bl_idname = paths.ADDON_PACKAGE

    mocap_dirs: StringProperty(
        name="MoCap Libraries",
        description=(
            "Folder with MoCap libraries; several folders separated by "
            f"'{os.pathsep}'. Default: ${paths.MOCAP_ENV}"
        ),
        subtype="DIR_PATH",
        default=paths.default_mocap_dirs(),
    )
    kb_cache_dir: StringProperty(
        name="Knowledge-Base Cache",
        description="Folder for cached knowledge bases built from the MoCap libraries",
        subtype="DIR_PATH",
        default=paths.default_kb_cache_dir(),
    )
    solver_preset: EnumProperty(
        name="Solver Preset",
        description="Solver settings new scenes start from",
        items=SOLVER_PRESETS,
        default="pfv",
    )

    def draw(self, context: bpy.types.Context) -> None:
        layout = self.layout
        layout.use_property_split = True
        layout.prop(self, "mocap_dirs")
        layout.prop(self, "kb_cache_dir")
        layout.prop(self, "solver_preset")


CLASSES = (PoseFromVideoPreferences,)


def get(context: bpy.types.Context | None = None) -> PoseFromVideoPreferences | None:
    """The add-on's preferences, or None when it is registered but not enabled as an add-on."""
    addon = (context or bpy.context).preferences.addons.get(paths.ADDON_PACKAGE)
    return addon.preferences if addon is not None else None


def mocap_dirs(prefs: PoseFromVideoPreferences) -> list[Path]:
    """The MoCap library folders, absolute ('//' is relative to the blend file)."""
    parts = prefs.mocap_dirs.split(os.pathsep)
    return [Path(bpy.path.abspath(part.strip())) for part in parts if part.strip()]


def kb_cache_dir(prefs: PoseFromVideoPreferences, create: bool = True) -> Path:
    """The knowledge-base cache folder, created if missing (``create``); InputError if it is a
    file or cannot be made (``checks.output_folder``), checked without ``create`` too."""
    folder = Path(bpy.path.abspath(prefs.kb_cache_dir or paths.default_kb_cache_dir()))
    output_folder(folder, "knowledge-base cache")
    if create:
        try:
            folder.mkdir(parents=True, exist_ok=True)
        except OSError as e:
            raise InputError(
                f"{folder}: expected a knowledge-base cache folder it can make, got "
                f"{e.strerror or e}"
            ) from None
    return folder
