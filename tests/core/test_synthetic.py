"""Synthetic 2D tracks from MoCap positions: camera convention, pixel flip, noise, drops."""

import numpy as np
import pytest

from core.body.projection import project
from core.errors import InputError
from core.evaluation.synthetic import (
    F5,
    SyntheticConfig,
    project_pose,
    random_cameras,
    synthesize_tracks,
)
from core.formats.tracks import TRACK_JOINTS, read_tracks, write_tracks

# An upright canonical pose (metres, Z up) facing -Y with its left side at +X.
REST = {
    "pelvis": (0.0, 0.0, 1.0),
    "spine": (0.0, 0.0, 1.15),
    "chest": (0.0, 0.0, 1.3),
    "neck": (0.0, 0.0, 1.5),
    "head": (0.0, -0.02, 1.7),
    "left_shoulder": (0.2, 0.0, 1.45),
    "left_elbow": (0.25, 0.0, 1.15),
    "left_wrist": (0.3, -0.05, 0.9),
    "right_shoulder": (-0.2, 0.0, 1.45),
    "right_elbow": (-0.25, 0.0, 1.15),
    "right_wrist": (-0.3, -0.05, 0.9),
    "left_hip": (0.1, 0.0, 0.95),
    "left_knee": (0.1, 0.0, 0.5),
    "left_ankle": (0.1, 0.0, 0.08),
    "left_foot": (0.1, -0.12, 0.02),
    "right_hip": (-0.1, 0.0, 0.95),
    "right_knee": (-0.1, 0.0, 0.5),
    "right_ankle": (-0.1, 0.0, 0.08),
    "right_foot": (-0.1, -0.12, 0.02),
}
NAMES = TRACK_JOINTS
POSE = np.array([REST[n] for n in NAMES])


def _clip(n_frames: int = 40, step=(0.02, 0.0, 0.0), jitter: float = 0.05) -> np.ndarray:
    """The rest pose moving by ``step`` per frame, limbs jittered so poses differ."""
    rng = np.random.default_rng(0)
    moves = np.arange(n_frames)[:, None, None] * np.asarray(step)
    return POSE + moves + rng.normal(0.0, jitter, size=(n_frames, len(NAMES), 3))


def test_pixels_are_the_core_projection_up_to_scale_and_translation():
    p = _clip()
    t = synthesize_tracks(
        p, NAMES, SyntheticConfig(joints=NAMES, azimuth_deg=37.0, elevation_deg=22.0)
    )
    cam = np.array([[37.0, 22.0]])
    root = NAMES.index("pelvis")
    expected = project(p - p[:, root : root + 1], cam)[:, 0]  # (F, J, 2) metres, (right, up)
    up = t.image_up()
    got = up - up[:, root : root + 1]
    s = np.sum(got * expected) / np.sum(expected**2)
    np.testing.assert_allclose(got, s * expected, atol=1e-9)
    assert s == pytest.approx(t.meta["camera"]["scale"], rel=1e-12)
    # the clip's mean root projects onto the principal point (the image centre)
    np.testing.assert_allclose(up[:, root].mean(axis=0), [640.0, 360.0], atol=1e-9)


def test_pixel_y_points_down_and_the_front_view_shows_left_on_the_right():
    t = synthesize_tracks(POSE[None], NAMES, SyntheticConfig(azimuth_deg=0.0, elevation_deg=0.0))
    head, lw, rw, la, ra = (t.points[0, F5.index(n)] for n in F5)
    assert head[1] < la[1] and head[1] < ra[1]
    assert lw[0] > rw[0]  # seen from the front, the figure's left (+X) is on the image right
    assert t.joint_names == F5


def test_fitted_scale_fills_seventy_percent_of_the_height_and_keeps_translation():
    p = _clip(step=(0.01, 0.0, 0.0), jitter=0.0)
    t = synthesize_tracks(p, NAMES, SyntheticConfig(joints=NAMES))
    y = t.points[..., 1]
    assert (y.max() - y.min()) / 720 == pytest.approx(0.7, rel=1e-9)
    x_root = t.points[:, NAMES.index("pelvis"), 0]
    assert np.all(np.diff(x_root) > 0)  # walking towards +X moves right across the image


def test_explicit_scale_is_pixels_per_metre():
    t = synthesize_tracks(
        POSE[None], NAMES, SyntheticConfig(joints=("head", "left_ankle"), scale=200.0)
    )
    head, ankle = t.points[0]
    assert ankle[1] - head[1] == pytest.approx(200.0 * (1.7 - 0.08))
    assert t.meta["camera"] == {
        "azimuth_deg": 0.0,
        "elevation_deg": 0.0,
        "scale": 200.0,
        "model": "orthographic",
        "centre": [640.0, 360.0],
        "origin": [0.0, 0.0, 1.0],
    }


def test_synthetic_tracks_survive_a_file_round_trip(tmp_path):
    t = synthesize_tracks(
        _clip(), NAMES, SyntheticConfig(azimuth_deg=20.0, drop_rate=0.1, keyframes=(0, 10))
    )
    write_tracks(tmp_path / "clip.json", t)
    back = read_tracks(tmp_path / "clip.json")
    np.testing.assert_array_equal(back.points, t.points)
    assert back.meta == t.meta and back.keyframes == (0, 10)


def test_noise_std_matches_the_request():
    p = _clip(n_frames=2000)
    clean = synthesize_tracks(p, NAMES)
    noisy = synthesize_tracks(p, NAMES, SyntheticConfig(noise_px=2.5), rng=np.random.default_rng(0))
    diff = noisy.points - clean.points
    assert diff.std() == pytest.approx(2.5, rel=0.03)
    assert abs(diff.mean()) < 0.1


def test_drop_rate_matches_the_request_and_drops_whole_points():
    t = synthesize_tracks(
        _clip(n_frames=2000), NAMES, SyntheticConfig(drop_rate=0.2), rng=np.random.default_rng(0)
    )
    missing = np.isnan(t.points)
    np.testing.assert_array_equal(missing[..., 0], missing[..., 1])
    assert missing[..., 0].mean() == pytest.approx(0.2, abs=0.01)


def test_occlusion_spans_are_inclusive():
    t = synthesize_tracks(_clip(), NAMES, SyntheticConfig(occlusions=[("left_wrist", 5, 9)]))
    j = F5.index("left_wrist")
    missing = np.isnan(t.points[:, :, 0])
    assert np.flatnonzero(missing[:, j]).tolist() == [5, 6, 7, 8, 9]
    assert missing.sum() == 5
    with pytest.raises(InputError, match=r"expected an occluded joint of \['head', .*got 'neck'"):
        synthesize_tracks(_clip(), NAMES, SyntheticConfig(occlusions=[("neck", 0, 1)]))
    with pytest.raises(InputError, match=r"within 0..39, got 30..40"):
        synthesize_tracks(_clip(), NAMES, SyntheticConfig(occlusions=[("head", 30, 40)]))
    with pytest.raises(InputError, match=r"within 0..39, got 3.0..5"):
        synthesize_tracks(_clip(), NAMES, SyntheticConfig(occlusions=[("head", 3.0, 5)]))


def test_weak_perspective_scale_follows_depth():
    # azimuth 0 looks along +Y, so walking towards +Y moves away from the camera
    p = _clip(n_frames=30, step=(0.0, 0.1, 0.0), jitter=0.0)
    joints = ("head", "left_ankle")
    weak = synthesize_tracks(
        p, NAMES, SyntheticConfig(joints=joints, model="weak_perspective", scale=100.0)
    )
    ortho = synthesize_tracks(p, NAMES, SyntheticConfig(joints=joints, scale=100.0))
    h_weak = weak.points[:, 1, 1] - weak.points[:, 0, 1]
    h_ortho = ortho.points[:, 1, 1] - ortho.points[:, 0, 1]
    np.testing.assert_allclose(h_ortho, 100.0 * 1.62)
    assert np.all(np.diff(h_weak) < 0)
    depth = 6.0 + (p[:, 0, 1] - p[:, 0, 1].mean())
    np.testing.assert_allclose(h_weak * depth, 100.0 * 1.62 * 6.0)
    assert weak.meta["camera"]["model"] == "weak_perspective"
    assert weak.meta["camera"]["distance"] == 6.0


def test_weak_perspective_rejects_a_figure_behind_the_camera():
    p = _clip(n_frames=2, step=(0.0, -20.0, 0.0), jitter=0.0)
    with pytest.raises(InputError, match=r"expected the figure in front of the camera"):
        synthesize_tracks(p, NAMES, SyntheticConfig(model="weak_perspective", distance=6.0))


def test_bad_inputs_are_rejected():
    with pytest.raises(InputError, match=r"expected positions of shape \(n_frames, n_joints, 3\)"):
        synthesize_tracks(POSE, NAMES)
    with pytest.raises(InputError, match=r"expected 19 joint names, got 5"):
        synthesize_tracks(POSE[None], F5)
    with pytest.raises(InputError, match=r"expected tracked joints of .*got \['nose'\]"):
        synthesize_tracks(POSE[None], NAMES, SyntheticConfig(joints=("head", "nose")))
    with pytest.raises(InputError, match=r"expected a model of .*got 'fisheye'"):
        synthesize_tracks(POSE[None], NAMES, SyntheticConfig(model="fisheye"))
    with pytest.raises(InputError, match=r"expected drop_rate in \[0, 1\], got 1.5"):
        synthesize_tracks(POSE[None], NAMES, SyntheticConfig(drop_rate=1.5))
    with pytest.raises(InputError, match=r"expected a positive scale"):
        synthesize_tracks(POSE[None], NAMES, SyntheticConfig(scale=-1.0))
    with pytest.raises(InputError, match=r"expected image_size"):
        synthesize_tracks(POSE[None], NAMES, SyntheticConfig(image_size=(1280, 0)))
    bad = POSE[None].copy()
    bad[0, 3, 2] = np.nan
    with pytest.raises(InputError, match=r"expected finite positions, got NaN"):
        synthesize_tracks(bad, NAMES)


def test_project_pose_single_and_per_frame_scale():
    px = project_pose(POSE, 90.0, 0.0, 100.0, (50.0, 60.0))
    assert px.shape == (19, 2)
    # azimuth 90 sees the figure's left side: image right is world +Y
    np.testing.assert_allclose(px[:, 0], 50.0 + 100.0 * POSE[:, 1])
    np.testing.assert_allclose(px[:, 1], 60.0 - 100.0 * POSE[:, 2])
    both = project_pose(np.stack([POSE, POSE]), 90.0, 0.0, np.array([100.0, 50.0]), (0.0, 0.0))
    np.testing.assert_allclose(both[1], 0.5 * both[0])
    with pytest.raises(InputError, match=r"expected a scale number or \(2,\) per frame"):
        project_pose(np.stack([POSE, POSE]), 0.0, 0.0, np.ones(3), (0.0, 0.0))
    with pytest.raises(InputError, match=r"expected centre of shape \(2,\), got \(3,\)"):
        project_pose(POSE, 0.0, 0.0, 1.0, (0.0, 0.0, 0.0))


def test_random_cameras_are_seeded_and_in_range():
    cams = random_cameras(500, np.random.default_rng(0), el_range=(0.0, 45.0))
    again = random_cameras(500, np.random.default_rng(0), el_range=(0.0, 45.0))
    np.testing.assert_array_equal(cams, again)
    assert cams.shape == (500, 3)
    assert cams[:, 0].min() >= 0 and cams[:, 0].max() < 360 and cams[:, 0].max() > 350
    assert cams[:, 1].min() >= 0 and cams[:, 1].max() <= 45
    assert cams[:, 2].min() >= 150 and cams[:, 2].max() <= 350
    with pytest.raises(InputError, match=r"expected el_range \(low, high\) with low <= high"):
        random_cameras(3, np.random.default_rng(0), el_range=(90.0, 0.0))
    with pytest.raises(InputError, match=r"expected a non-negative number of cameras, got -1"):
        random_cameras(-1, np.random.default_rng(0))
