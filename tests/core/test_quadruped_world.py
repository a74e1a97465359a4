"""The quadruped solve in a world (root trajectory, depth from scale, paws on the ground), key
frames and known marker poses, on a held-out real MANN clip (D1_009_KAN01_001, 150 frames of
walk and trot) and the small knowledge base of six other clips (``conftest.dog_small_kb``).
The views avoid the knowledge base's grid midpoints (its cameras are 20 degrees apart, the
solve keeps neighbours within 10 degrees of the voted view)."""

import numpy as np
import pytest

from core.body.projection import camera_axes, view_direction
from core.errors import InputError
from core.quadruped.evaluation import (
    IMAGE_SIZE,
    camera_distance,
    per_frame_error_cm,
    root_error_cm,
    synthetic_tracks,
    view_root_path,
)
from core.quadruped.known_poses import known_poses
from core.quadruped.normalisation import normalise_poses, rotation_z
from core.quadruped.placement import image_points, residuals, world_motion
from core.quadruped.readers import read_quadruped
from core.quadruped.reconstruction import QuadrupedSolverConfig, control_tracks, solve_quadruped

from .conftest import MANN


@pytest.fixture(scope="module")
def walk() -> np.ndarray:
    """(150, 17, 3) world marker positions of the held-out clip."""
    if not MANN.is_dir():
        pytest.skip(f"MANN dog data not found at {MANN}")
    return read_quadruped(MANN / "D1_009_KAN01_001.bvh").positions[:150]


def _moving_solve(kb, walk, azimuth, elevation):
    """Tracks of the walk following its withers path through a weak perspective camera,
    solved with that camera's focal length; (truth path, world motion, solve)."""
    ms = kb.marker_set
    truth = normalise_poses(walk, ms)[0]
    root = view_root_path(walk, ms, azimuth)
    distance = camera_distance(root, elevation)
    rng = np.random.default_rng(0)
    tracks = synthetic_tracks(
        truth, azimuth, elevation, noise_px=1.0, rng=rng, root=root, distance=distance
    )
    config = QuadrupedSolverConfig(focal_px=600.0 * distance)
    result = solve_quadruped(kb, tracks, kb.marker_names, config)
    ctrl, cidx = control_tracks(kb, tracks, kb.marker_names, config)
    motion = world_motion(result, ctrl, cidx, ms, IMAGE_SIZE, config.focal_px)
    return root, motion, result


@pytest.mark.parametrize(
    ("azimuth", "towards"),
    # Measured: truth -2.245 m (towards) / +2.245 m (away) along the view, the solve -2.323 /
    # +2.309 (root trajectory errors 12.2 / 20.5 cm).
    [(95.0, True), (275.0, False)],
)
def test_the_depth_follows_a_dog_walking_towards_or_away_from_the_camera(
    dog_small_kb, walk, azimuth, towards
):
    root, motion, _ = _moving_solve(dog_small_kb, walk, azimuth, 25.0)
    view = view_direction(0.0, 25.0)
    true_depth = (root[-1] - root[0]) @ view
    solved_depth = (motion.root_trajectory[-1] - motion.root_trajectory[0]) @ view
    assert (true_depth < -2.0) if towards else (true_depth > 2.0)  # 10 m from the camera
    assert np.sign(solved_depth) == np.sign(true_depth)
    assert abs(solved_depth - true_depth) < 0.3 * abs(true_depth), (solved_depth, true_depth)


def test_a_dog_walking_across_the_image_has_its_lateral_path_and_paws_on_the_ground(
    dog_small_kb, walk
):
    ms = dog_small_kb.marker_set
    root, motion, _ = _moving_solve(dog_small_kb, walk, 5.0, 25.0)
    axes = camera_axes(0.0, 25.0)
    true_x = root[-1, 0] - root[0, 0]
    solved_x = motion.root_trajectory[-1, 0] - motion.root_trajectory[0, 0]
    assert true_x > 2.0  # the walk crosses 2.5 m of the image from left to right
    assert abs(solved_x - true_x) < 0.05 * true_x, (solved_x, true_x)  # 2.470 against 2.477 m
    across = (motion.root_trajectory - root) @ axes.T
    assert np.abs(across - across.mean(axis=0)).max() < 0.06  # metres, in the image plane
    # depth from scale is the noisy part: -0.89 m along the view against -0.36 (20.9 cm mean)
    assert root_error_cm(motion.root_trajectory, root).mean() < 25.0
    lowest = motion.positions[:, ms.index(ms.paws), 2].min(axis=1)
    # The paws touch z = 0: the lowest within 3.4 cm on half the frames (measured). The rest
    # drifts up to 17 cm by the end: the depth from scale is tens of cm off (the scale fitted
    # against the neighbours' mean pose is a few per cent off), and the view's tilt turns a
    # depth error of d into d sin(elevation) of height.
    assert np.median(np.abs(lowest)) < 0.05
    np.testing.assert_allclose(
        motion.positions[:, ms.markers.index("withers")], motion.root_trajectory
    )


def _user_world(truth: np.ndarray, azimuth: float) -> np.ndarray:
    """The normalised truth in a world where the camera sits at ``azimuth``, shifted."""
    return np.einsum("ij,fmj->fmi", rotation_z(np.radians(-azimuth)), truth) + [1.0, 2.0, 0.5]


@pytest.mark.parametrize("tracked", ["F5", "all"])
def test_a_known_pose_pins_its_frame_and_helps_the_frames_around_it(dog_small_kb, walk, tracked):
    kb, ms = dog_small_kb, dog_small_kb.marker_set
    truth = normalise_poses(walk, ms)[0]
    names = kb.marker_names if tracked == "all" else tuple(ms.features["F5"])
    az, el = 35.0, 25.0
    tracks = synthetic_tracks(truth, az, el, noise_px=1.0, rng=np.random.default_rng(0))
    tracks = tracks[:, ms.index(names)]
    without = per_frame_error_cm(solve_quadruped(kb, tracks, names).positions, truth)
    world = _user_world(truth, az)
    known = known_poses(kb, tracks, names, np.array([40]), world[[40]])
    result = solve_quadruped(kb, tracks, names, known=known)
    with_known = per_frame_error_cm(result.positions, truth)
    assert with_known[40] < 1e-9 and result.solved[40]
    around = np.r_[30:40, 41:51]
    assert with_known[around].mean() < without[around].mean(), (with_known, without)
    d_az = (result.azimuth[40] - az + 180.0) % 360.0 - 180.0
    assert abs(d_az) < 1.0 and abs(result.elevation[40] - el) < 1.0  # the known frame's camera
    ctrl, cidx = control_tracks(kb, tracks, names, QuadrupedSolverConfig())
    motion = world_motion(result, ctrl, cidx, ms, IMAGE_SIZE, known=known)
    np.testing.assert_allclose(motion.positions[40], world[40], atol=1e-6)  # the user's world


def test_a_key_frame_follows_its_tracks_more_closely(dog_small_kb, walk):
    kb, ms = dog_small_kb, dog_small_kb.marker_set
    truth = normalise_poses(walk, ms)[0][:60]
    tracks = synthetic_tracks(truth, 35.0, 25.0, noise_px=2.0, rng=np.random.default_rng(1))
    config = QuadrupedSolverConfig()
    ctrl, cidx = control_tracks(kb, tracks, kb.marker_names, config)
    res = []
    for keys in ((), (30,)):
        result = solve_quadruped(kb, tracks, kb.marker_names, config, keyframes=keys)
        res.append(residuals(image_points(result, ctrl, cidx), tracks)[30])
    assert res[1] < 0.85 * res[0], res  # measured 6.59 against 8.39 px


def test_bad_known_poses_get_one_clear_message(dog_small_kb, walk):
    kb, ms = dog_small_kb, dog_small_kb.marker_set
    truth = normalise_poses(walk, ms)[0][:20]
    tracks = synthetic_tracks(truth, 35.0, 25.0)
    names = kb.marker_names
    with pytest.raises(
        InputError,
        match=r"expected known_3d points of shape \(1, 17, 3\) \(every dog marker \[.*\]\), "
        r"got \(1, 19, 3\)",
    ):
        known_poses(kb, tracks, names, [3], np.zeros((1, 19, 3)))
    bad = truth[[3]].copy()
    bad[0, 2, 1] = np.nan
    with pytest.raises(
        InputError,
        match=r"known frame 3: expected finite known_3d points, got \[.*nan.*\] for marker "
        r"'withers'",
    ):
        known_poses(kb, tracks, names, [3], bad)
    with pytest.raises(
        InputError,
        match=r"known frame 3: expected known_3d points in metres \(a dog about the knowledge "
        r"base's size\), got one 1\d\d\.\d\dx its size",
    ):
        known_poses(kb, tracks, names, [3], 100.0 * truth[[3]])
    with pytest.raises(
        InputError,
        match=r"expected known_3d frames distinct whole numbers in \[0, 19\], got \[20\]",
    ):
        known_poses(kb, tracks, names, [20], truth[[3]])
    few = tracks.copy()
    few[3, 2:] = np.nan
    with pytest.raises(
        InputError,
        match=r"known frame 3: expected at least 3 tracked points not on one line for the "
        r"camera fit, got 2",
    ):
        known_poses(kb, few, names, [3], truth[[3]])
