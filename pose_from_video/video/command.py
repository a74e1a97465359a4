"""The ``reconstruct`` sub-command of the headless CLI (``pose_from_video/cli.py``)::

    .venv/bin/python pose_from_video/cli.py reconstruct --clip VIDEO \\
        (--tracks TRACKS.json | --markers MARKERS.json [--tracker blender|prior]) \\
        (--kb KB | --mocap DIR...) \\
        --out OUT.blend [--bvh OUT.bvh] [--fbx OUT.fbx] [--preset pfv|ch5|ch4] [--k K]

Loads a video (a movie file, or the first PNG/JPG of an image sequence) as a Movie Clip, gets
its 2D joint tracks — from a ``pose_from_video.tracks/1`` file (``--tracks``), or by placing the
markers of a ``pose_from_video.markers/1`` file (``core/formats/markers.py``) on their frame and
following them (``--markers``) with Blender's tracker (``--tracker blender``, the default) or the
pose-prior tracker (``--tracker prior``: ``core.tracking``, forwards from the markers' frame;
frames before it go to Blender's tracker, backwards) — solves them against a knowledge base
(``--kb``, saved by ``python -m core kb build``, or built from and cached for ``--mocap``
folders) and saves a .blend holding the clip, its tracks and a new result armature with its
action; optionally BVH and FBX too. It works in an empty scene: a .blend given to Blender before
``-P`` is not changed.

It is the add-on's own workflow (the operators and bridge of the Clip Editor panel), run from a
script: ``check`` reads and checks every input before Blender is touched, ``run`` does the work
and returns the JSON summary (``cli.main`` runs the two).
"""

import argparse
from dataclasses import dataclass
from pathlib import Path

import bpy
import numpy as np

from ...core.errors import InputError
from ...core.formats.marker_sets import HUMAN
from ...core.formats.markers import Markers, read_markers
from ...core.formats.tracks import Tracks, read_tracks
from ...core.knowledge.knowledge_base import KBSettings
from ...core.outputs import outputs
from ...core.solve.config import SolverConfig, load_solver_config
from .. import armature, paths
from ..batch import existing_path, output_path, run_operator, save_blend, say
from ..jobs import Progress
from ..preferences import SOLVER_PRESETS
from ..reports import captured_stderr
from . import bridge, export, kb, prior_tracking, reconstruct


def add_parser(subparsers) -> None:
    """The ``reconstruct`` sub-command and its options."""
    p = subparsers.add_parser(
        "reconstruct",
        help="video + 2D tracks (or first-frame markers) -> .blend with an animated armature",
        description="Reconstruct 3D motion from a video's joint tracks into a new armature.",
    )
    _add_inputs(p)
    _add_outputs(p)
    _add_solver_options(p)
    p.set_defaults(check=check, run=run)


def _add_inputs(p: argparse.ArgumentParser) -> None:
    p.add_argument("--clip", required=True, help="video file or first image of a sequence")
    source = p.add_mutually_exclusive_group(required=True)
    source.add_argument("--tracks", help="pose_from_video.tracks/1 JSON of the clip's frames")
    source.add_argument(
        "--markers", help="pose_from_video.markers/1 JSON: joints on one frame, tracked from there"
    )
    p.add_argument(
        "--tracker",
        default="blender",
        choices=("blender", "prior"),
        help="how --markers are followed: Blender's tracker or the pose-prior tracker (blender)",
    )
    knowledge = p.add_mutually_exclusive_group(required=True)
    knowledge.add_argument("--kb", help="a saved knowledge base folder (python -m core kb build)")
    knowledge.add_argument("--mocap", nargs="+", help="MoCap folders to build (and cache) one from")
    p.add_argument(
        "--kb-cache",
        default=None,
        help="cache folder for --mocap knowledge bases (default: the add-on's)",
    )


def _add_outputs(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", required=True, help="the .blend to write")
    p.add_argument("--bvh", default=None, help="also write the motion as BVH (Y up, metres)")
    p.add_argument("--fbx", default=None, help="also write the armature as FBX")


def _add_solver_options(p: argparse.ArgumentParser) -> None:
    presets = [item[0] for item in SOLVER_PRESETS]
    p.add_argument("--preset", default="pfv", choices=presets, help="solver preset (pfv)")
    p.add_argument("--k", type=int, default=None, help="poses retrieved per frame (preset's)")
    p.add_argument(
        "--fps",
        type=float,
        default=30.0,
        help="frame rate of an image sequence without --tracks (movies have their own; 30)",
    )


@dataclass(frozen=True)
class Request:
    """The command line checked, its files read: what ``run`` needs."""

    clip: Path
    kb: Path | None  # a saved knowledge base, or None to build one from ``mocap``
    mocap: list[Path]
    kb_cache: Path | None  # None: the add-on's default cache folder
    out: Path
    bvh: Path | None
    fbx: Path | None
    config: SolverConfig
    tracks: Tracks | None
    markers: Markers | None
    fps: float  # of an image sequence without tracks
    tracker: str = "blender"  # "blender" or "prior", for markers


def check(args: argparse.Namespace) -> Request:
    """Every path and file of ``reconstruct`` checked and read before Blender is touched, so a
    bad input fails fast."""
    clip = existing_path(args.clip, "video")
    tracks = existing_path(args.tracks, "tracks")
    markers = existing_path(args.markers, "markers")
    kb_path = existing_path(args.kb, "knowledge-base", folder=True)
    if kb_path is not None and not (kb_path / "meta.json").is_file():
        raise InputError(f"expected a knowledge-base folder with meta.json, got {args.kb!r}")
    if args.k is not None and args.k < 1:
        raise InputError(f"expected --k of at least 1, got {args.k}")
    if not args.fps > 0:
        raise InputError(f"expected a positive --fps, got {args.fps}")
    if args.tracker != "blender" and markers is None:
        raise InputError(f"expected --markers with --tracker {args.tracker}, got --tracks")
    tracks_read = read_tracks(tracks) if tracks else None
    markers_read = read_markers(markers) if markers else None
    inputs = (("--tracks", tracks, tracks_read), ("--markers", markers, markers_read))
    for what, path, data in inputs:
        if data is not None and data.marker_set != HUMAN:
            raise InputError(
                f"{path}: expected human joints for {what} (the batch command solves people), "
                f"got marker_set {data.marker_set!r}: reconstruct it in the Clip Editor panel "
                "or with python -m core solve video --kb DOG_KB"
            )
    return Request(
        clip=clip,
        kb=kb_path,
        mocap=[existing_path(d, "MoCap", folder=True) for d in args.mocap or ()],
        kb_cache=Path(args.kb_cache) if args.kb_cache else None,
        out=output_path(args.out, ".blend", ".blend"),
        bvh=output_path(args.bvh, "BVH", ".bvh"),
        fbx=output_path(args.fbx, "FBX", ".fbx"),
        config=load_solver_config(args.preset).with_k(args.k),
        tracks=tracks_read,
        markers=markers_read,
        fps=float(args.fps),
        tracker=args.tracker,
    )


def run(request: Request) -> dict:
    """Clip -> tracks -> solve -> new armature -> files, in an empty scene; the summary."""
    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
    context = bpy.context
    clip, tracks = _clip_tracks(context, request)
    solve = reconstruct.SolveRequest(
        tracks=tracks,
        config=request.config,
        kb_location=_kb_location(request, tracks.joint_names),
        clip_name=clip.name,
        frame_start=float(clip.frame_start),
        scene_fps=armature.fps_from_scene(context.scene),
        keep=False,
    )
    config = solve.config
    say(f"solving {tracks.n_frames} frames with preset {config.name} (k {config.k})")
    result = solve.run(_progress_printer())
    obj = solve.create(context, result)
    context.scene.pose_from_video.result_name = obj.name
    reconstruct.make_active(context, obj)
    summary = armature.result_summary(obj)
    say(f"'{obj.name}': mean residual {summary['mean_residual_px']:.2f} px")
    write_outputs(context, obj, request)
    return _report(request, obj.name, summary, tracks, config)


def write_outputs(context: bpy.types.Context, obj: bpy.types.Object, request: Request) -> None:
    """The BVH, the FBX and the .blend, all or none (``core.outputs``: each written to a
    temporary file beside it, renamed into place when every one is written); InputError naming
    the output that failed."""
    finals = (request.out, request.bvh, request.fbx)
    with outputs(finals, "output") as (out, bvh, fbx):
        if bvh is not None:
            try:
                armature.result_from_armature(obj).save_bvh(bvh)
            except OSError as e:
                raise InputError(f"{request.bvh}: expected to write the BVH, got {e}") from None
        if fbx is not None:
            export.ensure_fbx_exporter()
            with captured_stderr():
                export.export_fbx(context, obj, fbx, shown=request.fbx)
        save_blend(out, shown=request.out)
    for path in finals:
        if path is not None:
            say(f"wrote {path}")


def _report(
    request: Request, name: str, summary: dict, tracks: Tracks, config: SolverConfig
) -> dict:
    """The JSON summary: the files written, the armature, the frames and how they fit."""
    names = tracks.joint_names
    return {
        "out": str(request.out),
        "bvh": str(request.bvh) if request.bvh else None,
        "fbx": str(request.fbx) if request.fbx else None,
        "armature": name,
        "n_frames": int(summary["frames"]),
        "fps": float(summary["fps"]),
        "joints": list(names),
        "frames_missing": {
            n: int(np.isnan(tracks.points[:, j, 0]).sum()) for j, n in enumerate(names)
        },
        "tracker": request.tracker if request.markers is not None else None,
        "preset": config.name,
        "k": int(config.k),
        "mean_residual_px": float(summary["mean_residual_px"]),
    }


def _clip_tracks(
    context: bpy.types.Context, request: Request
) -> tuple[bpy.types.MovieClip, Tracks]:
    """(the new Movie Clip, its joint tracks): from the tracks file, or from the markers tracked
    by Blender's tracker."""
    clip = _load_clip(request.clip, context.scene)
    width, height = clip.size
    say(f"clip {request.clip.name}: {clip.frame_duration} frames of {width} x {height}")
    file_tracks, markers = request.tracks, request.markers
    if file_tracks is not None:
        fps = _tracks_into_clip(clip, file_tracks)
        names = file_tracks.joint_names
    else:
        fps = clip.fps if clip.fps > 0 else request.fps
        names = markers.joint_names
    _set_scene_time(context.scene, clip, fps)
    if markers is not None and request.tracker == "prior":
        _prior_track_from_markers(context, clip, markers, request)
    elif markers is not None:
        _track_from_markers(context, clip, markers)
    return clip, bridge.tracks_from_clip(clip, names, fps=fps)


def _kb_location(request: Request, tracked=()) -> tuple[list[Path] | None, Path, KBSettings | None]:
    """(MoCap folders or None, knowledge-base folder, settings) for ``SolveRequest`` of a clip
    tracking the ``tracked`` joints."""
    if request.kb is not None:
        return None, request.kb, None
    settings = kb.kb_settings(tracked)
    cache = request.kb_cache or _default_kb_cache()
    return request.mocap, kb.kb_folder(cache, request.mocap, settings), settings


def _load_clip(path: Path, scene: bpy.types.Scene) -> bpy.types.MovieClip:
    """The video as a new Movie Clip, the scene's active clip; InputError if Blender cannot
    read it."""
    try:
        clip = bpy.data.movieclips.load(str(path.resolve()))
    except RuntimeError as e:
        reason = str(e).strip().splitlines()[-1] if str(e).strip() else type(e).__name__
        raise InputError(
            f"expected a video Blender can read, got {str(path)!r}: {reason}"
        ) from None
    if clip.frame_duration < 1 or clip.size[0] <= 0 or clip.size[1] <= 0:
        bpy.data.movieclips.remove(clip)
        raise InputError(
            f"expected a video Blender can read (a movie or the first image of a sequence), "
            f"got {str(path)!r} with no frames"
        )
    clip.frame_start = 1
    scene.active_clip = clip
    return clip


def _tracks_into_clip(clip: bpy.types.MovieClip, tracks: Tracks) -> float:
    """Write file tracks into the clip (checked against its frames and shape); their fps."""
    if tracks.n_frames != clip.frame_duration:
        raise InputError(
            f"expected tracks of {clip.frame_duration} frames (the clip's), got {tracks.n_frames}"
        )
    w, h = (int(v) for v in clip.size)
    tw, th = tracks.image_size
    if abs((w / h) / (tw / th) - 1.0) > 0.01:
        raise InputError(
            f"expected tracks of a {w} x {h} video (or its aspect ratio), "
            f"got image_size {tw} x {th}"
        )
    bridge.clip_from_tracks(clip, tracks)
    return float(tracks.fps)


def _set_scene_time(scene: bpy.types.Scene, clip: bpy.types.MovieClip, fps: float) -> None:
    """Scene frames 1.. cover the clip, at the clip's frame rate (no time mapping)."""
    scene.frame_start = int(clip.frame_start)
    scene.frame_end = int(clip.frame_start) + int(clip.frame_duration) - 1
    scene.render.fps = max(1, int(round(fps)))
    scene.render.fps_base = scene.render.fps / fps


def _track_from_markers(
    context: bpy.types.Context, clip: bpy.types.MovieClip, markers: Markers
) -> None:
    """Place the markers on their frame and track forwards to the clip's end, then backwards
    to its start, with the add-on's tracking operator."""
    n = int(clip.frame_duration)
    if markers.frame >= n:
        raise InputError(
            f"expected the markers' frame in 0..{n - 1} (the clip's frames), got {markers.frame}"
        )
    bridge.add_joint_tracks(
        clip,
        markers.joint_names,
        markers.frame,
        markers.points_for(tuple(clip.size)),
        bridge.TrackerSettings(markers.pattern_size, markers.search_size, markers.channels),
    )
    for backwards, frames in ((False, n - 1 - markers.frame), (True, markers.frame)):
        if frames <= 0:
            continue
        way = "backwards" if backwards else "forwards"
        say(f"tracking {len(markers.joint_names)} markers {frames} frames {way}")
        context.scene.frame_set(bridge.scene_frame_of(clip, markers.frame))
        run_operator(bpy.ops.pose_from_video.track, backwards=backwards, method="BLENDER")
    missing = [
        f"{name} from frame {int(np.flatnonzero(lost)[0])}"
        for name, lost in _lost_frames(clip, markers.joint_names).items()
        if lost.any()
    ]
    say("tracked every marker to the end" if not missing else f"lost: {', '.join(missing)}")


def _prior_track_from_markers(
    context: bpy.types.Context, clip: bpy.types.MovieClip, markers: Markers, request: Request
) -> None:
    """Place the markers on their frame and follow them forwards with the pose-prior tracker
    (``prior_tracking``); frames before the markers' frame with Blender's tracker, backwards."""
    n = int(clip.frame_duration)
    if markers.frame >= n - 1:
        raise InputError(
            f"expected the markers' frame in 0..{n - 2} for the pose-prior tracker (it tracks "
            f"forwards), got {markers.frame}"
        )
    names = markers.joint_names
    points = markers.points_for(tuple(clip.size))
    bridge.add_joint_tracks(
        clip,
        names,
        markers.frame,
        points,
        bridge.TrackerSettings(markers.pattern_size, markers.search_size, markers.channels),
    )
    job = prior_tracking.PriorTrackRequest(
        video=request.clip.resolve(),
        clip_name=clip.name,
        start=markers.frame,
        stop=n,
        joint_names=names,
        points=np.asarray(points, dtype=np.float64),
        config=request.config,
        kb_location=_kb_location(request, names),
    )
    say(f"tracking {len(names)} markers {n - 1 - markers.frame} frames with the pose prior")
    result = job.run(_progress_printer())
    prior_tracking.write_after(clip, names, markers.frame, result)
    if markers.frame > 0:
        say(f"tracking {len(names)} markers {markers.frame} frames backwards (Blender)")
        context.scene.frame_set(bridge.scene_frame_of(clip, markers.frame))
        run_operator(bpy.ops.pose_from_video.track, backwards=True, method="BLENDER")
    lost = result.lost[1:].mean(axis=0)
    say(
        "pose-prior tracker lost: "
        + ", ".join(f"{nm} {100 * f:.0f}%" for nm, f in zip(names, lost, strict=True))
    )


def _lost_frames(clip: bpy.types.MovieClip, names) -> dict[str, np.ndarray]:
    tracks = bridge.tracks_from_clip(clip, names, fps=1.0)
    return {n: np.isnan(tracks.points[:, j, 0]) for j, n in enumerate(names)}


def _default_kb_cache() -> Path:
    folder = Path(paths.default_kb_cache_dir())
    folder.mkdir(parents=True, exist_ok=True)
    return folder


def _progress_printer() -> Progress:
    """A progress callback printing a line on stderr every 10%."""
    shown = [-1]

    def progress(fraction: float, message: str) -> None:
        step = int(fraction * 10)
        if step > shown[0]:
            shown[0] = step
            say(f"[{fraction:4.0%}] {message}")

    return progress
