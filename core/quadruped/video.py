"""A quadruped track file solved end to end: the one path of ``solve video --kb DOG_KB`` and of
Blender's *Reconstruct Motion* on a quadruped clip.

``solve_video`` reads what a ``Tracks`` holds (the points with the marker set's virtual markers
added, ``placement.with_virtual_2d``; the key frames; the known 3D poses, ``known_poses``), solves
(``reconstruction.solve_quadruped``) and places the result in the image (``placement``) and in a
world with its root trajectory (``placement.world_motion``).
"""

from dataclasses import dataclass

import numpy as np

from ..formats.tracks import Tracks
from . import placement
from .knowledge_base import QuadrupedKB
from .known_poses import QuadrupedKnownPoses, known_poses
from .reconstruction import (
    QuadrupedSolverConfig,
    QuadrupedSolveResult,
    control_tracks,
    solve_quadruped,
)


@dataclass(frozen=True, eq=False)
class QuadrupedVideoResult:
    """solve: the normalised solve; world: (M, n_markers, 3) world poses and root_trajectory
    (M, 3) the withers' path, metres, Z up (``placement.world_motion``); image: (M, n_markers,
    2) every marker in the image, (right, up) units; residual: (M,) mean distance of the tracked
    points from it (NaN where none); known: the known poses used, or None."""

    solve: QuadrupedSolveResult
    world: np.ndarray
    root_trajectory: np.ndarray
    image: np.ndarray
    residual: np.ndarray
    known: QuadrupedKnownPoses | None


def solve_video(
    kb: QuadrupedKB, tracks: Tracks, config: QuadrupedSolverConfig | None = None
) -> QuadrupedVideoResult:
    """Solve quadruped ``tracks`` (its marker set the knowledge base's, checked by the caller)
    with their key frames and known poses, placed in the image and in a world.

    Raises
    ------
    InputError as ``solve_quadruped`` and ``known_poses.known_poses`` do (naming the field, not
    the file: the caller knows it).
    """
    config = config or QuadrupedSolverConfig()
    ms = kb.marker_set
    points, names = placement.with_virtual_2d(tracks.image_up(), tracks.joint_names, ms)
    known = known_poses(kb, points, names, tracks.known_frames, tracks.known_positions)
    result = solve_quadruped(kb, points, names, config, tracks.fps, tracks.keyframes, known)
    # The markers of the solve's control term place it in the image and the world.
    ctrl, cidx = control_tracks(kb, points, names, config)
    world = placement.world_motion(
        result, ctrl, cidx, ms, tracks.image_size, config.focal_px, known
    )
    image = placement.image_points(result, ctrl, cidx)
    residual = placement.residuals(image[:, ms.index(names)], points)
    return QuadrupedVideoResult(
        result, world.positions, world.root_trajectory, image, residual, known
    )
