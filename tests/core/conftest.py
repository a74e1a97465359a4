"""Shared fixtures for the video-solver tests: one small knowledge base per session and a held-out
walking clip (CMU 02_01) that the knowledge base does not contain."""

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from core.body.canonical import CANONICAL_JOINTS
from core.evaluation.synthetic import SyntheticConfig, synthesize_tracks
from core.evaluation.video import normalised_truth
from core.formats.tracks import Tracks
from core.ingest.mocap import load_clip, load_library
from core.knowledge.knowledge_base import KBSettings, KnowledgeBase, build_knowledge_base
from tests.dog_clips import DOG_KB_CLIPS

DATA = Path(__file__).resolve().parents[2].parent / "shared" / "data"
HELD_OUT = DATA / "cmu_bvh" / "daz" / "02_01.bvh"
N_FRAMES = 40  # frames of the held-out clip the solver tests reconstruct
FIRST = 1  # the cgspeed Daz conversions begin with a T-pose frame, not part of the motion


@dataclass(frozen=True)
class HeldOutClip:
    """N_FRAMES of a held-out clip: world positions (F, 19, 3) and the truth as
    knowledge-base poses (F, 19, 3)."""

    positions: np.ndarray
    truth: np.ndarray
    fps: float

    def tracks(
        self, azimuth: float, elevation: float, rng: np.random.Generator | None = None, **fields
    ) -> Tracks:
        """Synthetic F5 pixel tracks of the clip seen from (azimuth, elevation) degrees;
        ``fields`` are other ``SyntheticConfig`` fields (noise_px, model, ...)."""
        config = SyntheticConfig(
            azimuth_deg=azimuth, elevation_deg=elevation, fps=self.fps, **fields
        )
        return synthesize_tracks(self.positions, CANONICAL_JOINTS, config, rng)


@pytest.fixture(scope="session")
def solver_kb() -> KnowledgeBase:
    """DeepMimic + CMU Daz clips without 02_01 on a 20 x 15 degree camera grid (seed: 10 x 15)."""
    if not (DATA / "deepmimic").is_dir() or not HELD_OUT.is_file():
        pytest.skip(f"MoCap data not found under {DATA}")
    clips, _ = load_library([DATA / "deepmimic", DATA / "cmu_bvh" / "daz"], exclude=["cmu_02_01"])
    return build_knowledge_base(clips, KBSettings(az_step=20, el_step=15))


@pytest.fixture(scope="session")
def held_out(solver_kb: KnowledgeBase) -> HeldOutClip:
    clip = load_clip(HELD_OUT)
    assert clip.meta["clip_id"] not in {c["clip_id"] for c in solver_kb.clips}
    frames = slice(FIRST, FIRST + N_FRAMES)
    truth = normalised_truth(solver_kb, clip)[frames]
    return HeldOutClip(clip.positions[frames], truth, clip.fps)


MANN = DATA / "quadruped" / "mann_dog_bvh"


@pytest.fixture(scope="session")
def dog_small_kb():
    """Six real MANN clips on a 20 x 20 degree camera grid up to 60 degrees (the quadruped
    solve tests' knowledge base; D1_009_KAN01_001 is held out of it)."""
    from core.quadruped.knowledge_base import QuadrupedKBSettings, build_quadruped_kb
    from core.quadruped.readers import read_quadruped

    if not MANN.is_dir():
        pytest.skip(f"MANN dog data not found at {MANN}")
    clips = [read_quadruped(MANN / f"{name}.bvh") for name in DOG_KB_CLIPS]
    return build_quadruped_kb(clips, QuadrupedKBSettings(az_step=20.0, el_step=20.0, el_max=60.0))


def walk_image_kb(features: tuple[str, ...]) -> KnowledgeBase:
    """DeepMimic + CMU Daz without 02_01 at 15 fps on a 30 x 15 degree grid, with ``features``:
    the image tests' knowledge base (skipped without the MoCap data)."""
    if not (DATA / "deepmimic").is_dir() or not HELD_OUT.is_file():
        pytest.skip(f"MoCap data not found under {DATA}")
    clips, _ = load_library(
        [DATA / "deepmimic", DATA / "cmu_bvh" / "daz"], fps=15.0, exclude=["cmu_02_01"]
    )
    return build_knowledge_base(
        clips, KBSettings(fps=15.0, az_step=30, el_step=15, features=features)
    )


def f14_image(pose: np.ndarray, az: float, el: float, scale: float = 300.0) -> np.ndarray:
    """(14, 2) the F14 joints of a normalised pose (19, 3) seen by camera (az, el), image (right,
    up) pixels around (640, 360)."""
    from core.body.projection import camera_axes
    from core.knowledge.features import load_feature_sets

    idx = [CANONICAL_JOINTS.index(j) for j in load_feature_sets()["F14"]]
    return scale * pose[idx] @ camera_axes(az, el).T + np.array([640.0, 360.0])
