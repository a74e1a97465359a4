"""*Reconstruct Motion* on a clip of quadruped markers (seed ch. 8): a new marker armature.

``QuadrupedSolveRequest`` is what the job needs, read from Blender on the main thread: the clip's
tracks (a quadruped marker set's, with the clip's key frames and known 3D poses), the knowledge
base's location and the frames. Its ``run`` touches core only: the quadruped knowledge base
(from memory, a saved folder or built from the libraries), then ``core.quadruped.video.
solve_video``, the same solve as ``python -m core solve video --kb DOG_KB``: normalised poses,
world poses with the root trajectory (depth from the change of scale, paws on the ground, or the
known poses' world) and the markers in the image. ``create`` makes a new armature with a new
baked action of the world poses (``pose_from_video/quadruped/armature.py``'s
``create_marker_armature``), linked to the clip with its projected markers (the Clip Editor
overlay) and per-frame residuals (*Next Large Residual*).
"""

from dataclasses import dataclass, field
from pathlib import Path

import bpy
import numpy as np

from ...core.errors import InputError
from ...core.formats.tracks import Tracks
from ...core.quadruped import placement
from ...core.quadruped.knowledge_base import QuadrupedKB, QuadrupedKBSettings
from ...core.quadruped.markers import MarkerSet
from ...core.quadruped.reconstruction import QuadrupedSolverConfig
from ...core.quadruped.video import QuadrupedVideoResult, solve_video
from ..jobs import Progress
from ..quadruped.armature import MARKERS_KEY, create_marker_armature
from . import bridge, kb, marker_sets, result_link


@dataclass
class QuadrupedSolveRequest:
    """What a quadruped solve needs; ``run`` touches core only."""

    tracks: Tracks
    marker_set: MarkerSet
    kb_location: tuple[list[Path] | None, Path, QuadrupedKBSettings | None]
    clip_name: str
    frame_start: float  # scene frame of the tracks' frame 0
    scene_fps: float
    config: QuadrupedSolverConfig = field(default_factory=QuadrupedSolverConfig)

    def run(self, progress: Progress | None = None) -> tuple[QuadrupedKB, QuadrupedVideoResult]:
        dirs, folder, settings = self.kb_location
        if progress is not None:
            progress(0.0, "knowledge base")
        knowledge = kb.quadruped_knowledge_base(dirs, folder, settings)
        if progress is not None:
            progress(0.2, "solving")
        return knowledge, solve_video(knowledge, self.tracks, self.config)

    def create(self, context: bpy.types.Context, value) -> bpy.types.Object:
        """The new armature of a solve, linked to the clip with its projection and residuals."""
        knowledge, solved = value
        ms = knowledge.marker_set
        result, world, image, residual = solved.solve, solved.world, solved.image, solved.residual
        step = self.scene_fps / self.tracks.fps
        frames = self.frame_start + step * np.arange(len(world))
        meta = {
            "clip": self.clip_name,
            "fps": float(self.tracks.fps),
            "clip_fps": float(self.tracks.fps),
            "scene_fps": float(self.scene_fps),
            "knowledge_base": str(knowledge.meta.get("folder", "")),
            "kb_poses": int(knowledge.n_poses),
            "markers": list(self.tracks.joint_names),
            "view_azimuth_deg": float(np.median(result.azimuth)),
            "view_elevation_deg": float(np.median(result.elevation)),
            "frames_solved": int(result.solved.sum()),
            "frames_known": 0 if solved.known is None else len(solved.known.frames),
            "mean_residual_px": float(np.nanmean(residual)),
        }
        obj = create_marker_armature(context, f"PoseFromVideo_{ms.name}", ms, world, frames, meta)
        clip = bpy.data.movieclips.get(self.clip_name)
        if clip is not None:
            result_link.link_result(obj, clip)
        height = self.tracks.image_size[1]
        result_link.store_projection(
            obj, np.stack([image[..., 0], height - image[..., 1]], axis=-1), ms.markers
        )
        obj[result_link.RESIDUAL_PROP] = np.nan_to_num(residual, nan=0.0).tolist()
        return obj

    def report(self, obj: bpy.types.Object) -> str:
        """The one line *Reconstruct Motion* reports for the new armature."""
        meta = obj[MARKERS_KEY]["meta"]
        return (
            f"'{obj.name}': {len(self.tracks.points)} frames of {self.marker_set.name} markers, "
            f"knowledge base of {meta.get('kb_poses', '?')} poses, mean residual "
            f"{meta.get('mean_residual_px', float('nan')):.1f} px"
        )


def quadruped_request(
    context: bpy.types.Context, clip: bpy.types.MovieClip, marker_set: str
) -> QuadrupedSolveRequest:
    """The request to solve ``clip``'s ``marker_set`` tracks; InputError when the knowledge base
    is of another species or the tracks lack the knowledge base's feature markers."""
    from .. import armature

    ms = marker_sets.quadruped(marker_set)
    location = kb.quadruped_kb_location(context, marker_set)
    tracks = bridge.tracks_from_clip(clip)
    names = placement.with_virtual_2d(tracks.image_up()[:1], tracks.joint_names, ms)[1]
    wanted = ms.features["F5"]
    missing = [m for m in wanted if m not in names]
    if missing:
        raise InputError(
            f"expected tracks of the {marker_set} feature set F5 {list(wanted)} on clip "
            f"{clip.name!r}, got markers {list(tracks.joint_names)}: missing {missing}"
        )
    return QuadrupedSolveRequest(
        tracks=tracks,
        marker_set=ms,
        kb_location=location,
        clip_name=clip.name,
        frame_start=float(clip.frame_start),
        scene_fps=armature.fps_from_scene(context.scene),
    )
