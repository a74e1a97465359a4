"""Motion matching of retrieved neighbours (``core/quadruped/motion_match.py``): a still dog is
told from a moving one that passes through its pose, the window is cut at the track's start and
at gaps, w = 0 is the single-frame feature distance; the solve's dispatch on a real small
knowledge base; bad input."""

from pathlib import Path

import numpy as np
import pytest

from core.body.projection import normalize_2d
from core.errors import InputError
from core.quadruped.clip import QuadrupedClip
from core.quadruped.evaluation import synthetic_tracks
from core.quadruped.knowledge_base import QuadrupedKBSettings, build_quadruped_kb
from core.quadruped.markers import load_marker_set
from core.quadruped.motion_match import motion_rerank, run_starts, window_offsets
from core.quadruped.normalisation import normalise_poses
from core.quadruped.readers import read_quadruped
from core.quadruped.reconstruction import (
    QuadrupedSolverConfig,
    control_tracks,
    rerank_neighbours,
    retrieve_neighbours,
    solve_neighbours,
)

SET = load_marker_set("dog")
F5 = SET.index(SET.features["F5"])
MANN = Path(__file__).resolve().parents[2].parent / "shared" / "data" / "quadruped" / "mann_dog_bvh"
needs_data = pytest.mark.skipif(not MANN.is_dir(), reason=f"MANN dog data not found at {MANN}")


def _base_pose() -> np.ndarray:
    base = np.zeros((SET.n_markers, 3))
    base[:, 2] = 0.3
    base[SET.markers.index("withers")] = [0.2, 0.0, 0.45]
    base[SET.markers.index("sacrum")] = [-0.2, 0.0, 0.45]
    base[SET.markers.index("head")] = [0.4, 0.0, 0.55]
    base[SET.index(SET.paws)] = [[0.2, 0.06, 0], [0.2, -0.06, 0], [-0.2, 0.06, 0], [-0.2, -0.06, 0]]
    return base


@pytest.fixture(scope="module")
def still_and_moving():
    """A knowledge base of a dog standing still (1 mm jitter) and one whose head and paws move
    steadily through that very pose (exactly at its frame 30); and the pose, normalised."""
    rng = np.random.default_rng(0)
    base = _base_pose()
    still = base + rng.normal(scale=0.001, size=(60, SET.n_markers, 3))
    swing = np.zeros((SET.n_markers, 3))
    swing[F5, 0] = [0.05, 0.12, -0.12, 0.12, -0.12]  # head and paws, forth and back
    swing[F5, 2] = [0.04, 0.03, 0.0, 0.0, 0.03]
    phase = ((np.arange(60) - 30) / 30.0)[:, None, None]  # through the pose at frame 30 only
    moving = base + phase * swing
    clips = [
        QuadrupedClip(still, SET.markers, 30.0, "still", {"clip_id": "still", "label": "stand"}),
        QuadrupedClip(moving, SET.markers, 30.0, "moving", {"clip_id": "moving", "label": "walk"}),
    ]
    kb = build_quadruped_kb(clips, QuadrupedKBSettings(az_step=30.0, el_step=30.0, el_max=30.0))
    return kb, normalise_poses(base[None], SET)[0][0]


def test_the_window_tells_a_still_dog_from_one_moving_through_its_pose(still_and_moving):
    kb, pose = still_and_moving
    camera = 4  # one of the knowledge base's own cameras
    az, el = kb.cameras[camera]
    tracks = synthetic_tracks(np.repeat(pose[None], 25, axis=0), az, el)[:, F5]
    poses, cameras, _, valid = retrieve_neighbours(kb, tracks, 400)
    moving = kb.pose_rows(1)[30]
    # one frame alone: the moving dog at its frame 30 is the pose exactly, so it comes first
    p0, c0, d0 = motion_rerank(kb, tracks, F5, poses, cameras, valid, 60, window=0)
    assert (p0[24, 0], c0[24, 0]) == (moving, camera) and d0[24, 0] < 1e-5
    # with the last 20 frames it falls behind every still frame seen from that camera
    p, c, d = motion_rerank(kb, tracks, F5, poses, cameras, valid, 60, window=20, step=5)
    still_here = (kb.clip_of_pose[p[24]] == 0) & (c[24] == camera)
    rank = np.flatnonzero((p[24] == moving) & (c[24] == camera))
    assert still_here[:40].all() and (len(rank) == 0 or rank[0] >= 50), (rank, still_here[:40])
    assert np.all(np.diff(d[24]) >= 0) and d[24, 0] < 0.05
    pairs = set(zip(poses[24].tolist(), cameras[24].tolist(), strict=True))
    assert set(zip(p[24].tolist(), c[24].tolist(), strict=True)) <= pairs


def test_window_zero_is_the_single_frame_feature_distance(still_and_moving):
    kb, pose = still_and_moving
    rng = np.random.default_rng(1)
    truth = pose + rng.normal(scale=0.01, size=(12, SET.n_markers, 3))
    tracks = synthetic_tracks(truth, 40.0, 10.0)[:, F5]
    poses, cameras, dist, valid = retrieve_neighbours(kb, tracks, 300)
    p, c, d = motion_rerank(kb, tracks, F5, poses, cameras, valid, 300, window=0)
    np.testing.assert_allclose(d, dist, atol=1e-5)  # the kd-tree's distances, float32 features
    rows = np.asarray(kb.features["F5"])[p[5] * kb.n_cameras + c[5]]
    target = normalize_2d(tracks[5], kb.normalisation).ravel()
    np.testing.assert_allclose(d[5], np.linalg.norm(rows - target, axis=1), atol=1e-5)


def test_the_window_is_cut_at_the_start_and_after_a_gap(still_and_moving):
    kb, pose = still_and_moving
    truth = np.repeat(pose[None], 30, axis=0)
    truth[:, F5[1], 0] += 0.004 * np.arange(30)  # the right front paw moves forward
    tracks = synthetic_tracks(truth, 30.0, 0.0)[:, F5]
    tracks[10:13, 2] = np.nan  # a lost paw: frames 10-12 have no retrieval
    poses, cameras, _, valid = retrieve_neighbours(kb, tracks, 200)
    assert run_starts(valid).tolist()[8:16] == [0, 0, 10, 11, 12, 13, 13, 13]
    single = motion_rerank(kb, tracks, F5, poses, cameras, valid, 100, window=0)
    window = motion_rerank(kb, tracks, F5, poses, cameras, valid, 100, window=20, step=5)
    for t in (0, 13):  # the first frame of a run stands in for its past, on both sides
        np.testing.assert_array_equal(window[0][t], single[0][t])
        np.testing.assert_allclose(window[2][t], np.sqrt(5) * single[2][t], atol=1e-9)
    assert not np.array_equal(window[2][20], single[2][20])  # later frames do have a past
    assert (window[0][10:13] == -1).all() and np.isinf(window[2][10:13]).all()


@needs_data
def test_the_solve_reranks_by_motion_when_only_the_feature_markers_are_tracked():
    clips = [read_quadruped(MANN / f"{n}.bvh") for n in ("D1_009_KAN01_002", "D1_010_KAN01_004")]
    kb = build_quadruped_kb(clips, QuadrupedKBSettings(az_step=30.0, el_step=30.0, el_max=60.0))
    held = read_quadruped(MANN / "D1_009_KAN01_001.bvh")
    truth = normalise_poses(held.positions[:40], kb.marker_set)[0]
    tracks = synthetic_tracks(truth, 30.0, 20.0)
    names, f5 = kb.marker_names, list(kb.feature_joints["F5"])
    config = QuadrupedSolverConfig()
    feat = tracks[:, F5]
    ctrl, cidx = control_tracks(kb, feat, f5, config)
    got = solve_neighbours(kb, feat, ctrl, cidx, config)
    pool = retrieve_neighbours(kb, feat, 1024)
    want = motion_rerank(kb, ctrl, cidx, pool[0], pool[1], pool[3], 256, 20, 5)
    for a, b in zip(got[:3], want, strict=True):
        np.testing.assert_array_equal(a, b)
    # every marker tracked: the current frame alone (rerank_neighbours), as before
    ctrl, cidx = control_tracks(kb, tracks, names, config)
    got = solve_neighbours(kb, feat, ctrl, cidx, config)
    want = rerank_neighbours(kb, ctrl, cidx, pool[0], pool[1], pool[3], 256)
    np.testing.assert_array_equal(got[0], want[0])
    # motion_window 0 with the head and paws alone: the 256 nearest on F5, no pool
    ctrl, cidx = control_tracks(kb, feat, f5, config)
    plain = solve_neighbours(kb, feat, ctrl, cidx, QuadrupedSolverConfig(motion_window=0))
    np.testing.assert_array_equal(plain[0], retrieve_neighbours(kb, feat, 256)[0])


def test_bad_settings_get_one_clear_message(still_and_moving):
    kb, pose = still_and_moving
    assert window_offsets(20, 5).tolist() == [0, 5, 10, 15, 20]
    assert window_offsets(7, 3).tolist() == [0, 3, 6]
    with pytest.raises(InputError, match=r"expected the motion step a whole number >= 1, got 0"):
        QuadrupedSolverConfig(motion_step=0)
    with pytest.raises(InputError, match=r"expected the motion window a whole number >= 0, got -5"):
        QuadrupedSolverConfig(motion_window=-5)
    tracks = synthetic_tracks(pose[None].repeat(3, 0), 0.0, 0.0)[:, F5]
    poses, cameras, _, valid = retrieve_neighbours(kb, tracks, 10)
    with pytest.raises(InputError, match=r"expected k between 1 and 10, got 11"):
        motion_rerank(kb, tracks, F5, poses, cameras, valid, 11)
    with pytest.raises(InputError, match=r"expected poses and cameras of shape \(3, P\), got"):
        motion_rerank(kb, tracks, F5, poses[:2], cameras[:2], valid, 5)
