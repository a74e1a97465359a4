"""Shared set-up of the quadruped Blender tests: a small dog knowledge base of real MANN clips
(saved, as ``python -m core kb build --species dog`` writes one), dog tracks of a held-out MANN
walk, and a Movie Clip holding them.

Import this module from test modules only and bpy inside functions (conftest.py must set
BLENDER_USER_RESOURCES first).
"""

from pathlib import Path

import numpy as np
import pytest

from pose_from_video.paths import shared_data_dir
from tests.dog_clips import DOG_KB_CLIPS

MANN = shared_data_dir() / "quadruped" / "mann_dog_bvh"
needs_mann = pytest.mark.skipif(not MANN.is_dir(), reason=f"MANN dog data not found at {MANN}")
# The knowledge base of tests/core/test_quadruped_solve.py (tests/dog_clips.py).
KB_CLIPS = DOG_KB_CLIPS
HELD_OUT = "D1_007_KAN01_001"  # dog_walk00, not in the knowledge base
FIRST, N_FRAMES = 60, 24
IMAGE_SIZE = (320, 180)
VIEW = (20.0, 10.0)  # azimuth from the right side, elevation (degrees)
SCALE_PX_PER_M = 150.0


@pytest.fixture(scope="session")
def dog_kb(tmp_path_factory) -> Path:
    """A saved dog knowledge base folder (az 20 x el 20 up to 60 degrees: 72 cameras)."""
    from core.quadruped.knowledge_base import (
        QuadrupedKBSettings,
        build_quadruped_kb,
        save_quadruped_kb,
    )
    from core.quadruped.readers import read_quadruped

    folder = tmp_path_factory.mktemp("dog_kb") / "kb"
    clips = [read_quadruped(MANN / f"{name}.bvh") for name in KB_CLIPS]
    settings = QuadrupedKBSettings(az_step=20.0, el_step=20.0, el_max=60.0)
    save_quadruped_kb(build_quadruped_kb(clips, settings), folder)
    return folder


def held_out_truth() -> np.ndarray:
    """(N_FRAMES, 17, 3) the held-out walk's markers (metres, Z up)."""
    from core.quadruped.readers import read_quadruped

    return read_quadruped(MANN / f"{HELD_OUT}.bvh").positions[FIRST : FIRST + N_FRAMES]


def dog_tracks(names=None):
    """Tracks (marker_set "dog") of the held-out walk's normalised poses seen from VIEW,
    in pixels (y down) of an IMAGE_SIZE frame; ``names``: the markers kept (default all)."""
    from core.formats.tracks import Tracks
    from core.quadruped.evaluation import synthetic_tracks
    from core.quadruped.markers import load_marker_set
    from core.quadruped.normalisation import normalise_poses

    ms = load_marker_set("dog")
    normalised = normalise_poses(held_out_truth(), ms)[0]
    up = synthetic_tracks(normalised, *VIEW, scale=SCALE_PX_PER_M)  # (right, up)
    up = up - up.reshape(-1, 2).mean(axis=0)  # the dog in the middle of the frame
    width, height = IMAGE_SIZE
    px = np.stack([width / 2 + up[..., 0], height / 2 - up[..., 1]], axis=-1)
    names = tuple(names or ms.markers)
    return Tracks(px[:, ms.index(names)], names, 30.0, IMAGE_SIZE, marker_set="dog")


def dog_clip(folder: Path, tracks=None, n_frames: int = N_FRAMES):
    """A Movie Clip of flat frames with ``tracks`` imported (none: no tracks, ``n_frames``
    frames), the scene's active clip."""
    import bpy

    from pose_from_video.video import bridge
    from tests.blender.helpers_result import write_frames

    n_frames = tracks.n_frames if tracks is not None else n_frames
    first = write_frames(folder, n_frames, "png")
    clip = bpy.data.movieclips.load(str(first))
    if tracks is not None:
        bridge.clip_from_tracks(clip, tracks)
    scene = bpy.context.scene
    scene.active_clip = clip
    scene.frame_start, scene.frame_end = 1, n_frames
    scene.render.fps, scene.render.fps_base = 30, 1.0
    scene.frame_set(1)
    return clip
