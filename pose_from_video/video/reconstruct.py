"""From a Movie Clip's joint tracks to a new, animated armature.

``pose_from_video.reconstruct`` solves the active clip's tracks (tracks named with canonical
joint names) against the knowledge base and makes a new armature with a new action; running it
again makes another. ``pose_from_video.resolve`` solves a result's source clip again with
another solver preset, also into a new armature. ``pose_from_video.resolve_around_frame``
solves the frames around the current one again and re-keys them.

Each human solve keeps its ``core.solve.resolve_cache.ResolveCache`` here (the last
``CACHES_KEPT``), so that *Re-solve Around Frame* queries and fits again only what the edited
markers reach. A cache is never trusted: it serves a re-solve only when the result stored on
the armature is one it made (a digest of the arrays: after an undo, redo, or a result solved
elsewhere, it is not, unless it made that one too) and the knowledge base and settings are its
own; it compares the tracks frame by frame. Otherwise the window is solved without it.
"""

import threading
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import bpy
import numpy as np
from bpy.props import EnumProperty, IntProperty

from ...core.body.canonical import CANONICAL_JOINTS
from ...core.errors import InputError
from ...core.formats.tracks import Tracks
from ...core.knowledge.knowledge_base import KBSettings
from ...core.solve.config import SolverConfig, load_solver_config
from ...core.solve.resolve import DEFAULT_WINDOW, resolve_window, window_span
from ...core.solve.resolve_cache import ResolveCache, solve_with_cache
from ...core.solve.result import SolveResult
from ...core.solve.video import solve_motion
from .. import armature, preferences
from ..jobs import JobOperator, Progress, scaled
from . import bridge, kb, marker_sets, properties, result_link
from .markers import clip_from_context, poll_clip
from .quadruped_reconstruct import quadruped_request

CACHES_KEPT = 2
"""Solves whose caches are kept for re-solves (each about 160 KiB per frame at k = 4096)."""
_CACHES: list[ResolveCache] = []  # newest last
_CACHES_LOCK = threading.Lock()  # solves and re-solves run in a job's thread


def keep_cache(cache: ResolveCache | None) -> None:
    """Keep a solve's cache (the oldest goes when more than CACHES_KEPT are kept)."""
    if cache is None:
        return
    with _CACHES_LOCK:
        _CACHES.append(cache)
        del _CACHES[:-CACHES_KEPT]


def cache_for(result: SolveResult) -> ResolveCache | None:
    """The kept cache that made ``result`` (a solve or re-solve of it), if any."""
    with _CACHES_LOCK:
        caches = list(reversed(_CACHES))
    return next((c for c in caches if c.knows(result)), None)


@dataclass
class SolveRequest:
    """What a solve needs, read from Blender on the main thread; ``run`` touches core only."""

    tracks: Tracks
    config: SolverConfig
    kb_location: tuple[list[Path] | None, Path, KBSettings | None]  # as kb.knowledge_base takes
    clip_name: str
    frame_start: float  # scene frame of the tracks' frame 0
    scene_fps: float
    keep: bool = True  # keep the solve's cache for re-solves (not in a batch run)

    def run(self, progress: Progress | None = None) -> SolveResult:
        """The SolveResult (knowledge base from memory, the cache or a build, then the solve)."""
        dirs, folder, settings = self.kb_location
        knowledge = kb.knowledge_base(dirs, folder, settings, progress=scaled(progress, 0.0, 0.2))
        progress = scaled(progress, 0.2, 1.0)
        if not self.keep:
            return solve_motion(knowledge, self.tracks, self.config, progress=progress)
        result, cache = solve_with_cache(knowledge, self.tracks, self.config, progress=progress)
        keep_cache(cache)
        return result

    @property
    def time_mapped(self) -> bool:
        return abs(self.tracks.fps - self.scene_fps) > 1e-6

    def report(self, obj: bpy.types.Object) -> str:
        """The one line *Reconstruct Motion* reports for the new armature."""
        summary = armature.result_summary(obj)
        return (
            f"'{obj.name}': {summary['frames']} frames, preset {summary['preset']}, "
            f"mean residual {summary['mean_residual_px']:.1f} px"
        )

    def create(self, context: bpy.types.Context, result: SolveResult) -> bpy.types.Object:
        """The new result armature (time-mapped onto scene frames if the frame rates differ)."""
        meta = {
            "preset": self.config.name,
            "k": int(self.config.k),
            "clip": self.clip_name,
            "clip_fps": float(self.tracks.fps),
            "scene_fps": float(self.scene_fps),
            "tracks_frame_start": float(self.frame_start),
            "joints": list(self.tracks.joint_names),
        }
        obj = armature.create_result_armature(
            context,
            result,
            name="PoseFromVideo",
            frame_start=self.frame_start,
            scene_fps=self.scene_fps if self.time_mapped else None,
            meta=meta,
        )
        clip = bpy.data.movieclips.get(self.clip_name)
        if clip is not None:
            result_link.link_result(obj, clip)
        # The Clip Editor overlay draws the result over the clip's frames.
        result_link.store_projection(
            obj, result_link.projected_px_from_result(result, self.tracks.image_size)
        )
        return obj


def source_clip(obj: bpy.types.Object) -> bpy.types.MovieClip | None:
    """The Movie Clip a result armature was solved from (linked, else by its stored name)."""
    linked = obj.get(result_link.CLIP_PROP)
    if isinstance(linked, bpy.types.MovieClip):
        return linked
    return bpy.data.movieclips.get(armature.result_summary(obj).get("clip", ""))


def solve_request(context: bpy.types.Context, clip: bpy.types.MovieClip, preset: str | None = None):
    """The request to solve ``clip``'s tracks with the scene settings (and ``preset`` instead
    of the scene's, if given): a SolveRequest for human joints, a QuadrupedSolveRequest for a
    quadruped's markers. InputError if anything is missing or the clip's markers are not of
    the knowledge base's species (the scene's Knowledge Base folder, else its Species)."""
    marker_set = marker_sets.clip_marker_set(clip)
    kb_set = properties.active_marker_set(context.scene.pose_from_video)
    if marker_set != kb_set:
        folder = properties.kb_folder_of(context.scene.pose_from_video)
        which = f"the {kb_set} knowledge base {folder}" if folder else f"species {kb_set!r}"
        raise InputError(
            f"expected {kb_set} joint markers on clip {clip.name!r} for {which}, got "
            f"{marker_set} tracks {list(bridge.joint_tracks(clip))[:5]} (choose a {marker_set} "
            "knowledge base or species, or track the clip again)"
        )
    if marker_sets.is_quadruped(marker_set):
        return quadruped_request(context, clip, marker_set)
    joints = tuple(bridge.joint_tracks(clip))
    if not joints:
        canonical = list(CANONICAL_JOINTS)
        found = [t.name for t in clip.tracking.tracks]
        raise InputError(
            f"expected tracks of clip '{clip.name}' named with canonical joint names {canonical}, "
            f"got {found}"
        )
    settings = context.scene.pose_from_video
    config = properties.solver_config_from_settings(settings)
    if preset is not None and preset != config.name:
        config = load_solver_config(preset).with_k(settings.k or None)
    tracks = bridge.tracks_from_clip(clip, joints)
    return SolveRequest(
        tracks=tracks,
        config=config,
        kb_location=kb.kb_location(context, tracks.joint_names),
        clip_name=clip.name,
        frame_start=float(clip.frame_start),
        scene_fps=armature.fps_from_scene(context.scene),
    )


class _SolveOperator(JobOperator):
    """Shared by reconstruct and resolve: a SolveRequest, its run, a new armature."""

    bl_options = {"REGISTER", "UNDO"}
    _request = None  # the SolveRequest being run

    def request(self, context: bpy.types.Context) -> SolveRequest:
        raise NotImplementedError

    def prepare(self, context: bpy.types.Context) -> Callable[[Progress], object]:
        self._request = self.request(context)
        return self._request.run

    def finish(self, context: bpy.types.Context, result: SolveResult) -> set[str]:
        request = self._request
        obj = request.create(context, result)
        context.scene.pose_from_video.result_name = obj.name
        make_active(context, obj)
        self.report({"INFO"}, request.report(obj))
        if getattr(request, "time_mapped", False):
            self.report(
                {"INFO"},
                f"Clip at {request.tracks.fps:g} fps, scene at {request.scene_fps:g} fps: keys "
                f"placed every {armature.result_summary(obj)['frame_step']:g} scene frames",
            )
        return {"FINISHED"}


def make_active(context: bpy.types.Context, obj: bpy.types.Object) -> None:
    """Select the new result and make it active, as importers do (object mode only)."""
    view_layer = context.view_layer
    if view_layer.objects.active is not None and view_layer.objects.active.mode != "OBJECT":
        return
    for o in view_layer.objects:
        o.select_set(False)
    obj.select_set(True)
    view_layer.objects.active = obj


class POSE_FROM_VIDEO_OT_reconstruct(_SolveOperator, bpy.types.Operator):
    """Reconstruct a 3D motion from the clip's joint tracks into a new armature"""

    bl_idname = "pose_from_video.reconstruct"
    bl_label = "Reconstruct Motion"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context: bpy.types.Context) -> bool:
        clip = poll_clip(cls, context)
        if clip is None:
            return False
        if not bridge.joint_tracks(clip):
            cls.poll_message_set("Add tracks named with canonical joint names (e.g. head)")
            return False
        return kb.poll_kb(cls, context)

    def request(self, context: bpy.types.Context) -> SolveRequest:
        return solve_request(context, clip_from_context(context))


class POSE_FROM_VIDEO_OT_resolve(_SolveOperator, bpy.types.Operator):
    """Solve the active result's clip again with another solver preset, into a new armature"""

    bl_idname = "pose_from_video.resolve"
    bl_label = "Re-solve with Preset"
    bl_options = {"REGISTER", "UNDO"}

    preset: EnumProperty(
        name="Solver Preset",
        description="Solver settings for the new solve",
        items=preferences.SOLVER_PRESETS,
        default="ch4",
    )

    @classmethod
    def poll(cls, context: bpy.types.Context) -> bool:
        obj = context.active_object
        if not armature.is_result_armature(obj):
            cls.poll_message_set("Select an armature made by Reconstruct Motion")
            return False
        if source_clip(obj) is None:
            name = armature.result_summary(obj).get("clip")
            cls.poll_message_set(f"The result's Movie Clip '{name}' is not in this file")
            return False
        return kb.poll_kb(cls, context)

    def request(self, context: bpy.types.Context) -> SolveRequest:
        return solve_request(context, source_clip(context.active_object), preset=self.preset)


@dataclass
class WindowRequest:
    """A re-solve around one frame of a result armature, read on the main thread."""

    request: SolveRequest
    result: SolveResult
    object_name: str
    frame: int
    window: int
    cached: bool = False  # whether the run re-solved from a solve's cache

    def run(self, progress: Progress | None = None) -> SolveResult:
        dirs, folder, settings = self.request.kb_location
        knowledge = kb.knowledge_base(dirs, folder, settings, progress=scaled(progress, 0.0, 0.5))
        r, cache = self.request, cache_for(self.result)
        out = resolve_window(
            knowledge, r.tracks, self.result, self.frame, r.config, self.window, cache=cache
        )
        self.cached = cache is not None and cache.last.get("used", False)
        return out


def window_request(context: bpy.types.Context, window: int) -> WindowRequest:
    """The re-solve of the clip's result armature around the scene's current frame; InputError
    when there is no clip, no result armature linked to it, the frame is outside the clip, the
    clip's markers are not a person's or the result is not of this clip's frames."""
    clip = clip_from_context(context)
    if clip is None:
        raise InputError("expected an open Movie Clip to re-solve, got none")
    obj = result_link.result_for_clip(context.scene, clip, context.active_object)
    if obj is None or not armature.is_result_armature(obj):
        raise InputError(
            f"expected a result armature of clip {clip.name!r} (made by Reconstruct Motion), "
            "got none"
        )
    frame = bridge.clip_frame_index(clip, context.scene.frame_current)
    n = clip.frame_duration
    if not 0 <= frame < n:
        raise InputError(
            f"expected the current frame within clip {clip.name!r}'s frames "
            f"{bridge.scene_frame_of(clip, 0)}-{bridge.scene_frame_of(clip, n - 1)}, got "
            f"{context.scene.frame_current}"
        )
    summary = armature.result_summary(obj)
    request = solve_request(context, clip, preset=summary.get("preset"))
    if not isinstance(request, SolveRequest):
        raise InputError(f"expected human joint markers to re-solve, got {clip.name!r}'s")
    result = armature.result_from_armature(obj)
    if len(result.rotations) != request.tracks.n_frames:
        raise InputError(
            f"expected result {obj.name!r} of clip {clip.name!r}'s {request.tracks.n_frames} "
            f"frames, got {len(result.rotations)} (reconstruct the clip again)"
        )
    return WindowRequest(request, result, obj.name, frame, window)


class POSE_FROM_VIDEO_OT_resolve_around_frame(JobOperator, bpy.types.Operator):
    """Solve the frames around the current one again from the clip's markers (after fixing a
    marker) and re-key only those frames of the clip's result armature"""

    bl_idname = "pose_from_video.resolve_around_frame"
    bl_label = "Re-solve Around Frame"
    bl_options = {"REGISTER", "UNDO"}

    window: IntProperty(
        name="Window",
        description="Frames solved again around the current frame (clipped to the clip)",
        default=DEFAULT_WINDOW,
        min=3,
        soft_max=600,
    )
    _request = None  # the WindowRequest being run

    @classmethod
    def poll(cls, context: bpy.types.Context) -> bool:
        clip = poll_clip(cls, context)
        if clip is None:
            return False
        if result_link.result_for_clip(context.scene, clip, context.active_object) is None:
            cls.poll_message_set("Reconstruct Motion first: the clip has no result armature")
            return False
        return kb.poll_kb(cls, context)

    def prepare(self, context: bpy.types.Context) -> Callable[[Progress], object]:
        self._request = window_request(context, self.window)
        return self._request.run

    def finish(self, context: bpy.types.Context, result: SolveResult) -> set[str]:
        request = self._request
        obj = bpy.data.objects.get(request.object_name)
        if obj is None or not armature.is_result_armature(obj):
            raise InputError(f"expected result armature {request.object_name!r}, got none")
        first, end = window_span(len(result.rotations), request.frame, request.window)
        armature.rekey_result(obj, result, first, end)
        tracks = request.request.tracks
        result_link.store_projection(
            obj, result_link.projected_px_from_result(result, tracks.image_size)
        )
        clip = bpy.data.movieclips.get(request.request.clip_name)
        shown = (bridge.scene_frame_of(clip, first), bridge.scene_frame_of(clip, end - 1))
        self.report(
            {"INFO"},
            f"'{obj.name}': frames {shown[0]}-{shown[1]} re-solved in "
            f"{1000 * result.seconds['total']:.0f} ms, mean residual "
            f"{float(np.nanmean(result.residual_px[first:end])):.1f} px there"
            + (" (from the solve's cache)" if request.cached else ""),
        )
        return {"FINISHED"}


CLASSES = (
    POSE_FROM_VIDEO_OT_reconstruct,
    POSE_FROM_VIDEO_OT_resolve,
    POSE_FROM_VIDEO_OT_resolve_around_frame,
)
