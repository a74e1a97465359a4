"""The knowledge base: ``pose_from_video.build_kb`` and the session's cache of loaded ones.

A knowledge base is built from the MoCap library folders of the add-on's preferences into a
subfolder of the preference's cache folder named from a hash of the library paths and the
build settings, so each library gets its own cache. ``core.knowledge.knowledge_base.load_or_build``
rebuilds it when a file changed and writes it atomically (a temp folder renamed into place), so
a cancelled build leaves no half-written cache. Loaded knowledge bases stay in memory per
folder: repeated reconstructs do not reload them.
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
from .. import preferences
from ..jobs import JobOperator, Progress

_LOADED: dict[Path, KnowledgeBase] = {}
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


def kb_location(
    context: bpy.types.Context, tracked=(), create: bool = True
) -> tuple[list[Path], Path, KBSettings]:
    """(MoCap folders, cache subfolder, settings) from the preferences for a clip tracking the
    ``tracked`` joints (:func:`kb_settings`); InputError if unset or if the cache folder is no
    folder. The cache folder is made unless ``create`` is False (polls and panels)."""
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
    settings = kb_settings(tracked)
    cache = preferences.kb_cache_dir(prefs, create=create)
    return dirs, kb_folder(cache, dirs, settings), settings


def kb_folder(cache_dir: Path, mocap_dirs: list[Path], settings: KBSettings) -> Path:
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
    with _LOCK:
        if not refresh and folder in _LOADED:
            return _LOADED[folder]
        try:
            if mocap_dirs is None:
                kb = load_knowledge_base(folder)
                built, skipped = False, kb.meta.get("skipped", [])
            else:
                kb, built, skipped = load_or_build(mocap_dirs, folder, settings, progress=progress)
        except InputError:
            raise
        except (ValueError, TypeError, KeyError, AttributeError, IndexError, OSError) as e:
            # core's loader refuses most corrupt folders itself; what it misses (a meta.json
            # that is no JSON object, say) is still one line here, not a traceback
            cache = "" if mocap_dirs is None else " (a corrupt cache: delete it to rebuild)"
            raise InputError(
                f"{folder}: expected a knowledge base saved by Pose from Video{cache}, got "
                f"{type(e).__name__}: {e}"
            ) from None
        _LOADED[folder] = kb
        _STATUS[folder] = {
            "n_poses": int(kb.n_poses),
            "n_clips": len(kb.clips),
            "built": bool(built),
            "skipped": [list(s) for s in skipped],
        }
        return kb


def status(context: bpy.types.Context) -> str:
    """One line for the panel: the knowledge base's state for the current preferences."""
    try:
        _, folder, _ = kb_location(context, create=False)
    except InputError:  # the reason in full is the Build button's poll message
        return "Set the MoCap library and its cache in the preferences"
    info = _STATUS.get(folder)
    if info is not None:
        return f"{info['n_poses']} poses, {info['n_clips']} clips, {len(info['skipped'])} skipped"
    if (folder / "meta.json").is_file():
        return "Cached on disk, not loaded yet"
    return "Not built yet"


def kb_problem(context: bpy.types.Context) -> str | None:
    """Why no knowledge base can be had (no library set, a cache path that is a file), else
    None. Creates nothing: for polls and panels."""
    try:
        kb_location(context, create=False)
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
        dirs, folder, settings = kb_location(context)
        self._folder = folder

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
