"""A perspective camera and a walk towards it (issue 14): the weak-perspective solve with the
known focal length is not biased by the changing depth (benchmarks/VIDEO_RESULTS.md,
"Perspective"). Numbers in the comments: the session knowledge base, 40 frames of CMU 02_01,
pfv with K = 512."""

from dataclasses import replace

import numpy as np
import pytest

from core.body.projection import view_direction
from core.errors import InputError
from core.evaluation.metrics import mean_joint_error_cm
from core.evaluation.synthetic import project_perspective
from core.solve.config import load_solver_config
from core.solve.video import solve_motion

PFV = load_solver_config("pfv").with_k(512)
AZ, EL, DISTANCE = 0.0, 10.0, 3.5  # the walk comes towards the camera


def test_pinhole_projection():
    f, d = 1000.0, 5.0
    # azimuth 0 looks along +Y: right is +X, up is +Z (elevation 0); depth = d + y
    points = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, 5.0, 0.0], [0.0, -2.5, 1.0]])
    px = project_perspective(points, 0.0, 0.0, f, d, (640.0, 360.0))
    np.testing.assert_allclose(px, [[640, 360], [840, 360], [740, 360], [640, 360 - 400]])
    with pytest.raises(InputError, match="expected the figure in front of the camera, got a joint"):
        project_perspective(np.array([[0.0, -4.9, 0.0]]), 0.0, 0.0, f, d, (640.0, 360.0))


def test_a_walk_towards_the_camera_is_not_biased(solver_kb, held_out):
    root = held_out.positions[:, 0] - held_out.positions[:, 0].mean(axis=0)
    true_depth = (root - root[0]) @ view_direction(AZ, EL)
    assert true_depth[-1] < -1.2  # metres nearer; root depth 4.2 m -> 2.8 m
    ortho = solve_motion(solver_kb, held_out.tracks(AZ, EL), PFV)
    tracks = held_out.tracks(AZ, EL, model="perspective", distance=DISTANCE)
    focal = tracks.meta["camera"]["focal_px"]
    persp = solve_motion(solver_kb, tracks, replace(PFV, focal_px=focal))
    e_ortho = mean_joint_error_cm(ortho.normalised, held_out.truth)
    e_persp = mean_joint_error_cm(persp.normalised, held_out.truth)
    assert e_persp < 1.15 * e_ortho  # measured 3.34 vs 3.32 cm
    el = float(np.median(persp.camera[:, 1]))
    solved = (persp.root_trajectory - persp.root_trajectory[0]) @ view_direction(0.0, el)
    # measured -1.26 m against the true -1.45 m: 13 % short (24 % while the scale was smoothed
    # by a Gaussian held at the ends, which pulled both ends of the ramp inwards);
    # VIDEO_RESULTS.md, "Perspective"
    assert solved[-1] == pytest.approx(true_depth[-1], rel=0.2)
    rms = float(np.sqrt(np.mean((solved - true_depth) ** 2)))
    assert rms < 0.16  # metres; measured 0.11 (0.18 with the Gaussian)


def test_trend_smooth_keeps_a_ramp_to_its_ends_and_smooths_noise():
    from scipy.ndimage import gaussian_filter1d

    from core.solve.root_path import trend_smooth

    t = np.arange(84.0)
    ramp = 6.2 - 3.2 * t / 83  # metres: a walk from 6.2 m to 3.0 m
    np.testing.assert_allclose(trend_smooth(ramp, 6.0), ramp, atol=1e-9)
    held = gaussian_filter1d(ramp, 6.0, mode="nearest")  # the old smoothing: both ends pulled in
    assert held[0] - held[-1] < 0.95 * (ramp[0] - ramp[-1])
    noisy = ramp + np.random.default_rng(0).normal(0.0, 0.05, ramp.shape)
    assert np.abs(trend_smooth(noisy, 6.0) - ramp).max() < 0.5 * np.abs(noisy - ramp).max()
    two = np.column_stack([ramp, -ramp])  # (M, D) smooths each column alike
    np.testing.assert_allclose(trend_smooth(two, 6.0), two, atol=1e-9)
    np.testing.assert_array_equal(trend_smooth(ramp[:2], 6.0), ramp[:2])  # too short: unchanged
