"""The knowledge base: ``pose_from_video.build_kb`` and the session's cache of loaded ones.

A knowledge base is built from the MoCap library folders of the add-on's preferences into a
subfolder of the preference's cache folder named from a hash of the library paths and the
build settings, so each library gets its own cache. A quadruped's (the scene's species, seed
ch. 8) is built by ``core.quadruped.knowledge_base.load_or_build`` from each library folder's
``quadruped/`` subfolder (the folder itself if it has none) into ``quadruped_<set>_<hash>``. A
saved knowledge-base folder set on the scene (``scene.pose_from_video.kb_path``, human or
quadruped, from ``python -m core kb build``) is used as it is instead, never rebuilt.
``core.knowledge.knowledge_base.load_or_build`` rebuilds a cache when a file changed and writes
it atomically (a temp folder renamed into place), so a cancelled build leaves no half-written
cache. Loaded knowledge bases stay in memory per folder: repeated reconstructs do not reload
them.
"""

import hashlib
import json
import threading
from dataclasses import asdict, replace
from pathlib import Path

import bpy

from ...core.errors import InputError
from ...core.knowledge.features import load_feature_sets
from ...core.knowledge.knowledge_base import (
    KBSettings,
    KnowledgeBase,
    load_knowledge_base,
    load_or_build,
)
from ...core.quadruped.knowledge_base import (
    QuadrupedKB,
    QuadrupedKBSettings,
    load_quadruped_kb,
)
from ...core.quadruped.knowledge_base import load_or_build as load_or_build_quadruped
from .. import preferences
from ..jobs import JobOperator, Progress
from . import marker_sets, properties

_LOADED: dict[Path, KnowledgeBase | QuadrupedKB] = {}
_STATUS: dict[Path, dict] = {}
_LOCK = threading.Lock()


def kb_settings(tracked=()) -> KBSettings:
    """The build settings of the add-on's knowledge bases (core defaults: 30 fps, F5), with the
    F14 feature set as well when the ``tracked`` joint names cover it: a clip with 14 or more
    markers is then retrieved on all of them (21-26% lower error on the shared data,
    README), at the cost of a larger knowledge base of its own."""
    settings = KBSettings()
    f14 = load_feature_sets()["F14"]
    if set(f14) <= set(tracked):
        settings = replace(settings, features=(*settings.features, "F14"))
    return settings


def library_dirs(context: bpy.types.Context) -> list[Path]:
    """The MoCap library folders of the add-on's preferences; InputError if unset."""
    prefs = preferences.get(context)
    if prefs is None:
        raise InputError(
            "expected Pose from Video enabled as an add-on (its preferences hold the MoCap "
            "library), got it registered without preferences"
        )
    dirs = preferences.mocap_dirs(prefs)
    if not dirs:
        raise InputError(
            "expected a MoCap library folder in the add-on's preferences, got none "
            "(Preferences > Add-ons > Pose from Video > MoCap Libraries)"
        )
    return dirs


def kb_location(
    context: bpy.types.Context, tracked=(), create: bool = True
) -> tuple[list[Path], Path, KBSettings]:
    """(MoCap folders, cache subfolder, settings) from the preferences for a clip tracking the
    ``tracked`` joints (:func:`kb_settings`); InputError if unset or if the cache folder is no
    folder. With a saved human knowledge-base folder on the scene: (None, that folder, None).
    The cache folder is made unless ``create`` is False (polls and panels)."""
    folder = _scene_kb(context, marker_sets.HUMAN)
    if folder is not None:
        return None, folder, None
    dirs = library_dirs(context)
    settings = kb_settings(tracked)
    cache = preferences.kb_cache_dir(preferences.get(context), create=create)
    return dirs, kb_folder(cache, dirs, settings), settings


def _scene_kb(context: bpy.types.Context, marker_set: str) -> Path | None:
    """The scene's saved knowledge-base folder, checked to be of ``marker_set``; None if unset."""
    settings = getattr(context.scene, "pose_from_video", None)
    folder = properties.kb_folder_of(settings) if settings is not None else None
    if folder is None:
        return None
    found = marker_sets.kb_marker_set(folder)
    if found != marker_set:
        raise InputError(
            f"expected a {marker_set} knowledge base, got the {found} knowledge base {folder} "
            "(the scene's Knowledge Base folder)"
        )
    return folder


def quadruped_library(mocap_dirs: list[Path]) -> list[Path]:
    """The quadruped folders of MoCap libraries: each one's ``quadruped/`` if it has one."""
    return [d / "quadruped" if (d / "quadruped").is_dir() else d for d in mocap_dirs]


def quadruped_kb_location(
    context: bpy.types.Context, marker_set: str, create: bool = True
) -> tuple[list[Path] | None, Path, QuadrupedKBSettings | None]:
    """(quadruped folders, cache subfolder, settings) of ``marker_set``'s knowledge base: the
    scene's saved folder (None, folder, None), else built from the preferences' libraries
    (``quadruped_library``); InputError if neither is set. ``create`` as for ``kb_location``."""
    folder = _scene_kb(context, marker_set)
    if folder is not None:
        return None, folder, None
    library = quadruped_library(library_dirs(context))
    settings = QuadrupedKBSettings(marker_set=marker_set)
    cache_dir = preferences.kb_cache_dir(preferences.get(context), create=create)
    cache = kb_folder(cache_dir, library, settings)
    return library, cache.with_name(f"quadruped_{marker_set}_{cache.name[3:]}"), settings


def location_for(context: bpy.types.Context, marker_set: str, tracked=(), create: bool = True):
    """The knowledge-base location of ``marker_set`` (``kb_location`` for humans)."""
    if marker_sets.is_quadruped(marker_set):
        return quadruped_kb_location(context, marker_set, create=create)
    return kb_location(context, tracked, create=create)


def _corrupt(folder: Path, built_from_library: bool, e: Exception) -> InputError:
    """core's loader refuses most corrupt folders itself; what it misses (a meta.json that is no
    JSON object, say) is still one line, not a traceback."""
    cache = " (a corrupt cache: delete it to rebuild)" if built_from_library else ""
    return InputError(
        f"{folder}: expected a knowledge base saved by Pose from Video{cache}, got "
        f"{type(e).__name__}: {e}"
    )


# What a corrupt folder raises past core's own checks (InputError is a ValueError: re-raised).
_CORRUPT = (ValueError, TypeError, KeyError, AttributeError, IndexError, OSError)


def quadruped_knowledge_base(
    dirs: list[Path] | None,
    folder: Path,
    settings: QuadrupedKBSettings | None,
    refresh: bool = False,
) -> QuadrupedKB:
    """The quadruped knowledge base of ``folder``: from memory, else loaded (``dirs`` None) or
    loaded-or-built by core. Thread-safe."""

    def load():
        if dirs is None:
            kb, built = load_quadruped_kb(folder), False
        else:
            kb, built = load_or_build_quadruped(dirs, folder, settings)
        return kb, built, kb.meta.get("skipped", [])

    return _remembered(folder, dirs is not None, refresh, load)


def _remembered(folder: Path, from_library: bool, refresh: bool, load):
    """The knowledge base of ``folder`` from memory, else ``load()`` -> (kb, built, skipped
    files), remembered with its panel status; what a corrupt folder raises past core's checks
    becomes one line (``_corrupt``). Thread-safe."""
    with _LOCK:
        if not refresh and folder in _LOADED:
            return _LOADED[folder]
        try:
            kb, built, skipped = load()
        except InputError:
            raise
        except _CORRUPT as e:
            raise _corrupt(folder, from_library, e) from None
        _LOADED[folder] = kb
        _STATUS[folder] = {
            "n_poses": int(kb.n_poses),
            "n_clips": len(kb.clips),
            "built": bool(built),
            "skipped": [list(s) for s in skipped],
        }
        return kb


def kb_folder(cache_dir: Path, mocap_dirs: list[Path], settings) -> Path:
    """The cache subfolder of a library and its settings: ``kb_<hash>`` in ``cache_dir``."""
    key = {
        "mocap": sorted(str(Path(d).resolve()) for d in mocap_dirs),
        "settings": asdict(settings),
    }
    text = json.dumps(key, sort_keys=True)
    digest = hashlib.sha1(text.encode()).hexdigest()[:16]
    return Path(cache_dir) / f"kb_{digest}"


def knowledge_base(
    mocap_dirs: list[Path] | None,
    folder: Path,
    settings: KBSettings | None,
    progress: Progress | None = None,
    refresh: bool = False,
) -> KnowledgeBase:
    """The knowledge base of ``folder``: from memory, else loaded or built by core.

    mocap_dirs None: ``folder`` is a saved knowledge base (``python -m core kb build``), loaded
    as it is, never rebuilt; ``settings`` is unused then.
    refresh: ask core whether the library changed (rebuilding if so) even when one is in memory.
    Thread-safe; ``progress`` may raise to cancel a build.
    """

    def load():
        if mocap_dirs is None:
            kb = load_knowledge_base(folder)
            return kb, False, kb.meta.get("skipped", [])
        return load_or_build(mocap_dirs, folder, settings, progress=progress)

    return _remembered(folder, mocap_dirs is not None, refresh, load)


def status(context: bpy.types.Context) -> str:
    """One line for the panel: the state of the knowledge base of the scene's species (or its
    saved folder)."""
    try:
        marker_set = properties.active_marker_set(context.scene.pose_from_video)
        _, folder, _ = location_for(context, marker_set, create=False)
    except InputError as e:  # in full as the Build button's poll message
        text = str(e)
        if "preferences" in text:
            return "Set the MoCap library and its cache in the preferences"
        return text
    info = _STATUS.get(folder)
    if info is not None:
        return f"{info['n_poses']} poses, {info['n_clips']} clips, {len(info['skipped'])} skipped"
    if (folder / "meta.json").is_file():
        return "Cached on disk, not loaded yet"
    return "Not built yet"


def kb_problem(context: bpy.types.Context) -> str | None:
    """Why no knowledge base of the scene's species can be had (no library set, a cache path
    that is a file, a saved folder of another species), else None. Creates nothing: for polls
    and panels."""
    try:
        marker_set = properties.active_marker_set(context.scene.pose_from_video)
        location_for(context, marker_set, create=False)
    except InputError as e:
        return str(e)
    return None


def poll_kb(cls, context: bpy.types.Context) -> bool:
    """``poll`` of an operator that needs the knowledge base: False with the reason as the
    operator's poll message."""
    problem = kb_problem(context)
    if problem is not None:
        cls.poll_message_set(problem)
    return problem is None


def forget() -> None:
    """Drop the knowledge bases held in memory (tests; after changing the library)."""
    with _LOCK:
        _LOADED.clear()
        _STATUS.clear()


class POSE_FROM_VIDEO_OT_build_kb(JobOperator, bpy.types.Operator):
    """Build the knowledge base from the MoCap libraries (or load it from its cache)"""

    bl_idname = "pose_from_video.build_kb"
    bl_label = "Build Knowledge Base"
    bl_options = {"REGISTER"}

    @classmethod
    def poll(cls, context: bpy.types.Context) -> bool:
        return poll_kb(cls, context)

    def prepare(self, context: bpy.types.Context):
        marker_set = properties.active_marker_set(context.scene.pose_from_video)
        dirs, folder, settings = location_for(context, marker_set)
        self._folder = folder
        if marker_sets.is_quadruped(marker_set):
            return lambda progress: quadruped_knowledge_base(dirs, folder, settings, refresh=True)

        def work(progress: Progress | None):
            return knowledge_base(dirs, folder, settings, progress=progress, refresh=True)

        return work

    def finish(self, context: bpy.types.Context, kb: KnowledgeBase) -> set[str]:
        info = _STATUS[self._folder]
        how = "built" if info["built"] else "loaded from its cache"
        skipped = info["skipped"]
        self.report(
            {"INFO"},
            f"Knowledge base {how}: {info['n_poses']} poses from {info['n_clips']} clips, "
            f"{_files(len(skipped))} skipped",
        )
        if skipped:
            shown = "; ".join(f"{Path(p).name}: {why}" for p, why in skipped[:3])
            self.report({"WARNING"}, f"Skipped {_files(len(skipped))}: {shown}")
        return {"FINISHED"}


def _files(n: int) -> str:
    return f"{n} file" if n == 1 else f"{n} files"


CLASSES = (POSE_FROM_VIDEO_OT_build_kb,)
