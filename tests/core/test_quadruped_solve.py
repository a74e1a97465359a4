"""Quadruped reconstruction from 2D tracks (ch. 8.4) and the evaluation protocol (ch. 8.5.2.1) on
a small knowledge base of real MANN clips; bad input."""

from pathlib import Path

import cv2
import numpy as np
import pytest

from core.body.canonical import CANONICAL_JOINTS
from core.errors import InputError
from core.formats.tracks import Tracks
from core.quadruped.evaluation import (
    check_held_out,
    error_grid,
    evaluate_quadruped,
    per_frame_error_cm,
    synthetic_tracks,
    write_heatmap,
)
from core.quadruped.marker_model import fit_marker_model
from core.quadruped.normalisation import normalise_poses
from core.quadruped.readers import read_quadruped
from core.quadruped.reconstruction import QuadrupedSolverConfig, naive_baseline, solve_quadruped

MANN = Path(__file__).resolve().parents[2].parent / "shared" / "data" / "quadruped" / "mann_dog_bvh"
needs_data = pytest.mark.skipif(not MANN.is_dir(), reason=f"MANN dog data not found at {MANN}")
VIEWS = ((30.0, 20.0), (0.0, 0.0), (60.0, 40.0), (150.0, 10.0))  # off the knowledge base's grid


@pytest.fixture(scope="module")
def small_kb(dog_small_kb):
    return dog_small_kb  # conftest.py: six MANN clips, D1_009_KAN01_001 not among them


@pytest.fixture(scope="module")
def held_out():
    """The first 150 frames (5 s of walking and trotting) of dog_walk03, not in the kb."""
    clip = read_quadruped(MANN / "D1_009_KAN01_001.bvh")
    return type(clip)(clip.positions[:150], clip.marker_names, clip.fps, clip.name, clip.meta)


def test_the_model_size_and_control_sigma_follow_the_tracked_markers():
    config = QuadrupedSolverConfig()
    assert (config.n_components, config.control_sigma_m) == (None, None)
    f5 = config.resolved(5, 5)
    every = config.resolved(17, 5)
    assert (f5.n_components, f5.control_sigma_m) == (6, 0.03)
    assert (every.n_components, every.control_sigma_m) == (14, 0.01)
    seed = QuadrupedSolverConfig(control="features").resolved(17, 5)
    assert (seed.n_components, seed.control_sigma_m) == (6, 0.03)
    given = QuadrupedSolverConfig(n_components=8, control_sigma_m=0.02).resolved(17, 5)
    assert (given.n_components, given.control_sigma_m) == (8, 0.02)
    with pytest.raises(InputError, match=r"expected control 'tracked' or 'features', got 'all'"):
        QuadrupedSolverConfig(control="all")
    with pytest.raises(InputError, match=r"expected n_components a whole number >= 1, got 0"):
        QuadrupedSolverConfig(n_components=0)


def test_marker_model_round_trip():
    rng = np.random.default_rng(0)
    poses = rng.normal(size=(40, 17, 3))
    model = fit_marker_model(poses, rng.uniform(size=40), n_components=6)
    assert model.basis.shape == (6, 51)
    np.testing.assert_allclose(model.basis @ model.basis.T, np.eye(6), atol=1e-10)
    inside = model.pose(np.array([0.3, -0.2, 0.1, 0.0, 0.05, 0.0]))
    np.testing.assert_allclose(model.pose(model.coefficients(inside)), inside, atol=1e-12)


@needs_data
@pytest.mark.parametrize(
    ("control", "motion_window", "at_most", "worst_cm", "view_deg"),
    # Measured (sums over the four views, cm): features, the current frame only (the seed's
    # solve) 11.67 against 15.08 for the baseline (23 % better), tracked (all 17 markers,
    # reranked) 6.65 (56 %); the worst view 5.36 and 1.94 cm. Features with the default motion
    # window (motion_match.py) 13.74 (9 %), worst view 7.15 cm, view off by up to 16.4 degrees
    # (median per view): on this knowledge base of 6 clips few candidates share the held-out
    # walk's motion, and the window loses; on the benchmark's 37 clips it wins (F5 tracked,
    # benchmarks/QUADRUPED_RESULTS.md).
    [
        ("features", 0, 0.85, 6.0, 12.0),
        ("features", None, 0.95, 8.0, 18.0),
        ("tracked", None, 0.55, 2.5, 12.0),
    ],
)
def test_the_solve_beats_the_naive_baseline_on_a_held_out_clip(
    small_kb, held_out, control, motion_window, at_most, worst_cm, view_deg
):
    truth = normalise_poses(held_out.positions, small_kb.marker_set)[0]
    config = QuadrupedSolverConfig(control=control, motion_window=motion_window)
    solve, base = [], []
    for az, el in VIEWS:
        tracks = synthetic_tracks(truth, az, el, noise_px=1.0, rng=np.random.default_rng(0))
        result = solve_quadruped(small_kb, tracks, small_kb.marker_names, config, fps=30.0)
        assert result.solved.all()
        d_az = np.abs((result.azimuth - az + 180.0) % 360.0 - 180.0)
        assert np.median(d_az) < view_deg  # the view is voted right
        solve.append(per_frame_error_cm(result.positions, truth).mean())
        base.append(
            per_frame_error_cm(
                naive_baseline(small_kb, tracks, small_kb.marker_names), truth
            ).mean()
        )
    assert sum(solve) <= at_most * sum(base), (solve, base)
    assert max(solve) < worst_cm


@needs_data
def test_gaps_are_bridged_and_the_protocol_reports_per_gait(small_kb, held_out, tmp_path: Path):
    truth = normalise_poses(held_out.positions, small_kb.marker_set)[0][:60]
    tracks = synthetic_tracks(truth, 20.0, 10.0)
    tracks[20:26, small_kb.marker_names.index("left_hind_paw")] = np.nan  # tracker lost a paw
    result = solve_quadruped(small_kb, tracks, small_kb.marker_names)
    assert np.flatnonzero(~result.solved).tolist() == list(range(20, 26))
    assert np.isfinite(result.positions).all()
    mid = result.positions[19] + (result.positions[26] - result.positions[19]) * 3 / 7
    # linear across the gap (to 1 mm: the final normalisation turns the bridged poses a little)
    np.testing.assert_allclose(result.positions[22], mid, atol=1e-3)
    short = type(held_out)(held_out.positions[:60], held_out.marker_names, 30.0, "w", held_out.meta)
    report = evaluate_quadruped(small_kb, [short], azimuths=(0.0, 90.0), elevations=(0.0, 30.0))
    assert len(report["rows"]) == 4
    summary = report["summary"]
    assert summary["all"]["frames"] == 4 * 60 and summary["fps"] > 0
    assert sum(summary[g]["frames"] for g in summary if g not in ("all", "fps")) == 240
    grid = error_grid(report["rows"], (0.0, 90.0), (0.0, 30.0))
    assert grid.shape == (2, 2) and np.isfinite(grid).all()
    png = tmp_path / "heat.png"
    write_heatmap(grid, (0.0, 90.0), (0.0, 30.0), png, "test")
    assert cv2.imread(str(png)).shape == (2 * 20 + 70, 2 * 20 + 150, 3)
    with pytest.raises(InputError, match=r"expected a grid of shape \(2, 3\)"):
        write_heatmap(grid, (0.0, 90.0, 180.0), (0.0, 30.0), png)


def test_azimuth_zero_sees_the_right_side():
    pose = np.zeros((1, 17, 3))
    pose[0, 0] = [0.3, 0.0, 0.1]  # the head in front of the withers
    pose[0, 3] = [-0.4, 0.0, 0.0]  # the sacrum behind
    right, left = synthetic_tracks(pose, 0.0, 0.0), synthetic_tracks(pose, 180.0, 0.0)
    assert right[0, 0, 0] > right[0, 3, 0] and left[0, 0, 0] < left[0, 3, 0]  # head right / left


@needs_data
def test_bad_tracks_get_one_clear_message(small_kb, held_out):
    points = np.random.default_rng(0).uniform(100.0, 600.0, (5, 19, 2))  # spread, not degenerate
    human = Tracks(points, CANONICAL_JOINTS, 30.0, (1280, 720))
    with pytest.raises(InputError, match=r"expected tracks of the dog feature set F5 \['head', "):
        solve_quadruped(small_kb, human.image_up(), human.joint_names)
    with pytest.raises(InputError, match=r"missing \['right_front_paw', 'left_hind_paw', "):
        solve_quadruped(small_kb, np.zeros((5, 2, 2)), ("head", "left_front_paw"))
    names = small_kb.marker_names
    with pytest.raises(InputError, match=r"expected 2D tracks of shape \(n_frames, 17, 2\)"):
        solve_quadruped(small_kb, np.zeros((5, 17, 3)), names)
    with pytest.raises(InputError, match=r"expected tracks at the knowledge base's 30 fps, got 60"):
        solve_quadruped(small_kb, np.zeros((5, 17, 2)), names, fps=60.0)
    with pytest.raises(InputError, match=r"with every feature marker \[.head., .left_front_paw"):
        solve_quadruped(small_kb, np.full((5, 17, 2), np.nan), names)
    with pytest.raises(InputError, match=r"clip ids \['D1_009_KAN01_002'\] in it"):
        check_held_out(small_kb, [read_quadruped(MANN / "D1_009_KAN01_002.bvh")])
    with pytest.raises(InputError, match=r"expected n_components a whole number >= 1, got 0"):
        QuadrupedSolverConfig(n_components=0)


@needs_data
def test_rerank_puts_the_pose_whose_every_marker_fits_first(small_kb):
    from core.quadruped.reconstruction import control_tracks, rerank_neighbours, retrieve_neighbours

    config = QuadrupedSolverConfig()
    pose, camera = 1234, 17  # a knowledge-base pose seen by one of its own cameras
    az, el = small_kb.cameras[camera]
    truth = np.asarray(small_kb.positions[pose : pose + 1], dtype=np.float64)
    tracks = synthetic_tracks(truth, az, el)
    feat = tracks[:, small_kb.marker_set.index(small_kb.feature_joints["F5"])]
    poses, cameras, _, valid = retrieve_neighbours(small_kb, feat, 512)
    ctrl, cidx = control_tracks(small_kb, tracks, small_kb.marker_names, config)
    assert len(cidx) == 17
    p, c, d = rerank_neighbours(small_kb, ctrl, cidx, poses, cameras, valid, 64)
    assert p.shape == (1, 64) and (p[0, 0], c[0, 0]) == (pose, camera)
    assert d[0, 0] < 1e-6 and np.all(np.diff(d[0]) >= 0)
    pairs = set(zip(poses[0].tolist(), cameras[0].tolist(), strict=True))
    assert set(zip(p[0].tolist(), c[0].tolist(), strict=True)) <= pairs
