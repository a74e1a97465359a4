"""Motion windows (core/knowledge/motion_window.py): the kNN rows of a frame reranked by how their
clip moves around it, on the session knowledge base (DeepMimic + CMU Daz without 02_01) and
tracks of a clip that is in it (its own rows must win) or held out of it (the walk 02_01)."""

from dataclasses import replace

import numpy as np
import pytest

from core.body.canonical import CANONICAL_JOINTS
from core.body.projection import project
from core.errors import InputError
from core.formats.tracks import Tracks
from core.knowledge.motion_window import (
    motion_rerank,
    motion_weights,
    normalise_windows,
    window_offsets,
)
from core.knowledge.retrieval import query_tracks
from core.solve.config import load_solver_config
from core.solve.neighbours import retrieve, retriever_for
from core.solve.video import solve_motion

F5 = ("head", "left_wrist", "right_wrist", "left_ankle", "right_ankle")
MOTION = replace(load_solver_config("pfv").with_k(512), motion_window=10, motion_step=5)


def test_window_offsets_one_sided_and_centred():
    np.testing.assert_array_equal(window_offsets(20, 5), [0, 5, 10, 15, 20])
    np.testing.assert_array_equal(window_offsets(10, 5, centred=True), [-10, -5, 0, 5, 10])
    np.testing.assert_array_equal(window_offsets(0, 5, centred=True), [0])
    with pytest.raises(InputError, match="expected the motion step a whole number >= 1, got 0"):
        window_offsets(10, 0)
    with pytest.raises(InputError, match="expected the motion window a whole number >= 0"):
        window_offsets(-1, 5, centred=True)


def test_normalised_windows_forget_position_and_size_but_keep_motion():
    rng = np.random.default_rng(0)
    w = rng.normal(size=(5, 5, 2))  # 5 frames of 5 points
    moved = 3.0 * w + np.array([40.0, -7.0])
    np.testing.assert_allclose(normalise_windows(moved, 2), normalise_windows(w, 2))
    grown = w.copy()
    grown[3:] *= 1.5  # the figure grows in the last two frames: the window keeps it
    assert not np.allclose(normalise_windows(grown, 2), normalise_windows(w, 2))
    ref = normalise_windows(w, 2)[2]
    assert np.sqrt(np.mean(np.sum(ref**2, axis=-1))) == pytest.approx(1.0)


def test_motion_weights_are_one_for_the_best_and_zero_for_missing():
    w = motion_weights(np.array([[1.0, 2.0, 3.0], [np.inf, np.inf, np.inf]]))
    assert w[0, 0] == pytest.approx(np.exp(-0.25)) and w[0, 1] == pytest.approx(np.exp(-1.0))
    np.testing.assert_array_equal(w[1], 0.0)


def _own_tracks(kb, clip: int, az: float, el: float) -> tuple[Tracks, np.ndarray]:
    """F5 tracks of a knowledge-base clip's own normalised poses seen by camera (az, el), and
    the clip's pose indices (F,)."""
    poses = kb.pose_rows(clip)
    pos = np.asarray(kb.positions[poses], dtype=np.float64)
    up = 200.0 * project(pos, np.array([[az, el]]))[:, 0] + [320.0, 240.0]  # (F, 19, 2) right, up
    px = np.stack([up[..., 0], 480.0 - up[..., 1]], axis=-1)  # pixels, y down
    cols = [CANONICAL_JOINTS.index(j) for j in F5]
    tracks = Tracks(points=px[:, cols], joint_names=F5, fps=kb.settings.fps, image_size=(640, 480))
    return tracks, poses


def test_a_clip_in_the_knowledge_base_finds_its_own_rows_first(solver_kb):
    # the tracks are of the clip's stored poses, every frame facing one way: the figure's
    # turns (the kept headings) are not in them
    kb = replace(solver_kb, headings=None)
    clip = int(np.argmax([c["n_frames"] for c in kb.clips]))  # the longest clip
    cam = kb.n_cameras // 3
    az, el = (float(v) for v in kb.cameras[cam])
    tracks, poses = _own_tracks(kb, clip, az, el)
    tracks = replace(tracks, points=tracks.points[20:60])
    poses = poses[20:60]
    nb = query_tracks({"F5": retriever_for(kb, "F5")}, tracks.image_up(), F5, 256)
    out = motion_rerank(kb, tracks.image_up(), F5, nb, 256, 10, 5)
    assert out.poses.shape == (40, 256)
    for t in range(40):  # the same rows, reordered
        assert set(out.rows[t]) == set(nb.rows[t])
    own = out.rows[:, 0] == poses * kb.n_cameras + cam
    assert own.mean() == 1.0, np.flatnonzero(~own)
    np.testing.assert_allclose(out.distances[:, 0], 0.0, atol=1e-6)
    assert (np.diff(out.distances, axis=1) >= 0).all()  # best first
    # played backwards, every frame still has its exact row (distance 0 for the single-frame
    # kNN), but that row's clip moves the other way: the motion window ranks it lower
    back = replace(tracks, points=tracks.points[::-1])
    nb = query_tracks({"F5": retriever_for(kb, "F5")}, back.image_up(), F5, 256)
    own_back = poses[::-1] * kb.n_cameras + cam
    assert (nb.rows[:, 0] == own_back).mean() == 1.0
    out = motion_rerank(kb, back.image_up(), F5, nb, 256, 10, 5)
    moving = np.r_[10:30]  # frames whose window is whole
    assert (out.rows[moving, 0] != own_back[moving]).mean() > 0.5
    assert (out.distances[moving, 0] > 0).all()


def test_a_turning_clip_finds_its_own_row_through_its_kept_headings(solver_kb):
    """The tracks of a clip as it turns: each frame's stored (heading-free) pose turned by its
    heading change. With the headings the clip's row scores 0 at the middle frame; without them
    its window faces one way while the figure turns, and the row scores far from 0."""
    kb = solver_kb
    h = np.asarray(kb.headings, dtype=np.float64)
    turn, clip, t0 = 0.0, 0, 0  # the clip frame turning most over frames -10 .. +10
    for c in range(len(kb.clips)):
        poses = kb.pose_rows(c)
        if len(poses) < 21:
            continue
        steps = np.abs(np.angle(np.exp(1j * (h[poses[20:]] - h[poses[:-20]]))))
        if steps.max() > turn:
            turn, clip, t0 = float(steps.max()), c, int(np.argmax(steps)) + 10
    assert turn > np.radians(30.0), np.degrees(turn)
    poses = kb.pose_rows(clip)[t0 - 10 : t0 + 11]
    a = h[poses] - h[poses[10]]
    rz = np.zeros((21, 3, 3))
    rz[:, 0, 0] = rz[:, 1, 1] = np.cos(a)
    rz[:, 0, 1], rz[:, 1, 0], rz[:, 2, 2] = -np.sin(a), np.sin(a), 1.0
    pos = np.einsum("fij,fnj->fni", rz, np.asarray(kb.positions[poses], dtype=np.float64))
    cam = kb.n_cameras // 3
    up = 200.0 * project(pos, kb.cameras[cam : cam + 1])[:, 0] + [320.0, 240.0]
    cols = [CANONICAL_JOINTS.index(j) for j in F5]
    px = np.stack([up[..., 0], 480.0 - up[..., 1]], axis=-1)[:, cols]
    tracks = Tracks(points=px, joint_names=F5, fps=kb.settings.fps, image_size=(640, 480))
    nb = query_tracks({"F5": retriever_for(kb, "F5")}, tracks.image_up(), F5, 256)
    own = poses[10] * kb.n_cameras + cam
    assert own in nb.rows[10]  # the single frame is its own exact row
    turning = motion_rerank(kb, tracks.image_up(), F5, nb, 256, 10, 5)
    assert turning.rows[10, 0] == own and turning.distances[10, 0] < 1e-3
    facing = motion_rerank(replace(kb, headings=None), tracks.image_up(), F5, nb, 256, 10, 5)
    assert facing.distances[10, list(facing.rows[10]).index(own)] > 0.3


def test_missing_points_leave_the_window_and_invalid_frames_stay_invalid(solver_kb, held_out):
    kb = solver_kb
    tracks = held_out.tracks(30.0, 20.0)
    points = np.array(tracks.points)
    points[12, 1] = np.nan  # a wrist lost on frame 12: frame 12 has no F5 (invalid)
    tracks = replace(tracks, points=points)
    nb = query_tracks({"F5": retriever_for(kb, "F5")}, tracks.image_up(), F5, 128)
    out = motion_rerank(kb, tracks.image_up(), F5, nb, 64, 10, 5)
    assert not out.valid[12] and (out.poses[12] == -1).all() and np.isinf(out.distances[12]).all()
    assert np.isfinite(out.distances[np.r_[0:12, 13:40]]).all()  # frames 7, 17 window without 12
    with pytest.raises(InputError, match="expected rows kept between 1 and 128, got 129"):
        motion_rerank(kb, tracks.image_up(), F5, nb, 129, 10, 5)
    with pytest.raises(InputError, match="within the tracks' 0..39, got them outside"):
        motion_rerank(kb, tracks.image_up(), F5, nb, 64, 10, 5, start=5)


def test_the_motion_solve_streams_like_one_window_and_reports_motion_weights(
    solver_kb, held_out, tmp_path, monkeypatch
):
    import tempfile

    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    tracks = held_out.tracks(35.0, 20.0, rng=np.random.default_rng(0), noise_px=1.0)
    for config in (MOTION, replace(MOTION, use_olng=False)):
        one = solve_motion(solver_kb, tracks, replace(config, stream_frames=256))
        windows = solve_motion(solver_kb, tracks, replace(config, stream_frames=16))
        np.testing.assert_array_equal(windows.positions, one.positions)
    nb = retrieve(solver_kb, tracks, replace(MOTION, use_olng=False))
    assert nb.weights.shape == (40, 256)
    assert (nb.weights[:, 0] >= np.exp(-1.0) - 1e-12).all() and (nb.weights <= 1.0).all()
    assert (np.diff(nb.weights, axis=1) <= 0).all()  # best first, weights falling


def test_the_motion_config_is_checked():
    from core.solve.config import VIDEO_SOLVER_SCHEMA

    assert VIDEO_SOLVER_SCHEMA.keys["motion_window"].accepts(20)
    assert not VIDEO_SOLVER_SCHEMA.keys["motion_window"].accepts(-1)
    assert not VIDEO_SOLVER_SCHEMA.keys["motion_step"].accepts(0)


def test_tracks_of_fourteen_joints_are_solved_without_the_windows():
    """pfv's windows are for tracks whose largest feature set has at most ``motion_joints``
    (5) joints: F14 tracks retrieve and solve as with ``motion_window = 0``, F5 tracks of the
    same clip keep the windows."""
    from core.evaluation.synthetic import SyntheticConfig, synthesize_tracks
    from core.ingest.mocap import load_clip
    from core.solve.neighbours import check_tracks, for_feature_sets
    from tests.core.conftest import HELD_OUT, walk_image_kb

    kb = walk_image_kb(("F5", "F14"))
    clip = load_clip(HELD_OUT, fps=15.0)
    pfv = load_solver_config("pfv")
    assert pfv.motion_window == 10 and pfv.motion_joints == 5

    def tracks_of(joints):
        synth = SyntheticConfig(azimuth_deg=40.0, elevation_deg=15.0, fps=15.0, joints=joints)
        return synthesize_tracks(clip.positions[1:31], CANONICAL_JOINTS, synth)

    f14, f5 = tracks_of(tuple(kb.feature_joints["F14"])), tracks_of(F5)
    assert for_feature_sets(pfv, check_tracks(kb, f14)).motion_window == 0
    assert for_feature_sets(pfv, check_tracks(kb, f5)) == pfv
    single = replace(pfv, motion_window=0)
    got, want = retrieve(kb, f14, pfv), retrieve(kb, f14, single)
    np.testing.assert_array_equal(got.poses, want.poses)
    np.testing.assert_array_equal(got.weights, want.weights)
    np.testing.assert_array_equal(
        solve_motion(kb, f14, pfv).positions, solve_motion(kb, f14, single).positions
    )
    # with F5 the windows rerank: other neighbours than the single frame's
    assert not np.array_equal(retrieve(kb, f5, pfv).poses, retrieve(kb, f5, single).poses)
