"""Video solver end to end (core/solve/video.py) on a held-out synthetic walk.

Numbers in the comments were measured with the session knowledge base (tests/core/conftest.py:
DeepMimic + CMU Daz without 02_01, 20 x 15 degree camera grid) on 40 frames of 02_01;
tolerances sit about 30% above them.
"""

import re
from dataclasses import replace

import numpy as np
import pytest

from core.body.canonical import CANONICAL_JOINTS
from core.errors import InputError
from core.evaluation.metrics import mean_joint_error_cm
from core.evaluation.plausibility import heading_steps_deg
from core.formats.tracks import Tracks
from core.solve.config import load_solver_config
from core.solve.neighbours import WeightedNeighbours, retrieve
from core.solve.video import _heading_gated, _tilt_deg, _tilt_gated, solve_motion

CH5 = load_solver_config("ch5").with_k(512)
FEET = [CANONICAL_JOINTS.index(n) for n in ("left_ankle", "right_ankle", "left_foot", "right_foot")]


def with_points(tracks: Tracks, points: np.ndarray, keyframes=()) -> Tracks:
    return Tracks(points, tracks.joint_names, tracks.fps, tracks.image_size, tuple(keyframes))


def second_difference(x: np.ndarray) -> float:
    """Mean joint acceleration magnitude (metres per frame^2) of poses (F, J, 3)."""
    return float(np.linalg.norm(np.diff(x, 2, axis=0), axis=-1).mean())


def frame_steps(x: np.ndarray) -> np.ndarray:
    """(F - 1,) mean joint displacement between consecutive frames, metres."""
    return np.linalg.norm(np.diff(x, axis=0), axis=-1).mean(axis=-1)


@pytest.fixture(scope="module")
def ch5_front(solver_kb, held_out):
    """ch5 (K = 512) on noiseless orthographic tracks at azimuth 35, elevation 20."""
    tracks = held_out.tracks(35.0, 20.0)
    return tracks, solve_motion(solver_kb, tracks, CH5)


def test_ch5_error_on_a_held_out_clip(ch5_front, held_out):
    _, result = ch5_front
    assert mean_joint_error_cm(result.normalised, held_out.truth) < 3.8  # measured 2.87


def test_ch4_error_on_a_held_out_clip(solver_kb, held_out):
    result = solve_motion(solver_kb, held_out.tracks(35.0, 20.0), load_solver_config("ch4"))
    assert mean_joint_error_cm(result.normalised, held_out.truth) < 4.3  # measured 3.25


def test_pfv_error_on_a_held_out_clip(solver_kb, held_out):
    pfv = load_solver_config("pfv")
    assert (pfv.window, pfv.two_way, pfv.weight_power, pfv.warm_start) == (12, True, 2.0, "best")
    assert pfv.kernel_neighbours == 256 == pfv.k_hat  # the kernels' centre: all K_hat neighbours
    result = solve_motion(solver_kb, held_out.tracks(35.0, 20.0), pfv.with_k(512))
    # measured 2.61 (2.64 with the kernels over the 64 best-weighted neighbours; one-way OLNG:
    # 2.71 with window 12, 2.92 with window 24; 2.65 with ch5's window 8 and eq. 5.5 weights on
    # this one view of 40 frames; on the 9-view protocol the preset is 10% better on walks than
    # one-way window 24, VIDEO_RESULTS.md)
    assert mean_joint_error_cm(result.normalised, held_out.truth) < 3.4


def test_result_is_smoother_than_per_frame_nearest_neighbours(solver_kb, ch5_front, held_out):
    tracks, result = ch5_front
    nb = retrieve(solver_kb, tracks, replace(CH5, use_olng=False, k_hat=1))
    assert nb.valid.all()
    knn = np.asarray(solver_kb.positions[nb.poses[:, 0]], dtype=np.float64)
    # measured: result 0.009, top-1 kNN 0.048, truth 0.006 m/frame^2
    assert second_difference(result.normalised) < 0.4 * second_difference(knn)
    assert mean_joint_error_cm(result.normalised, held_out.truth) < mean_joint_error_cm(
        knn, held_out.truth
    )  # measured 2.87 vs 3.35


def test_weight_power_sharpens_the_olng_weights(solver_kb, held_out):
    tracks = held_out.tracks(35.0, 20.0)
    nb1 = retrieve(solver_kb, tracks, CH5)
    nb2 = retrieve(solver_kb, tracks, replace(CH5, weight_power=2.0))
    w1, w2 = nb1.weights, nb2.weights
    assert nb1.valid.all()
    np.testing.assert_array_equal(nb2.poses, nb1.poses)  # the same neighbours, best first
    np.testing.assert_array_equal(nb2.cameras, nb1.cameras)
    np.testing.assert_allclose(w2, w1**2)
    assert (w2[:, 0] == 1.0).all() and (w2[:, -1] == 0.0).all()  # eq. 5.5's ends stay put
    assert w2.sum() < 0.8 * w1.sum()  # the weight moves towards the best paths


def test_keyframes_pull_the_fit_to_their_points(solver_kb, held_out):
    """Same noisy points solved twice; only the second run marks every 4th frame as a key frame.
    A solver that ignored key frames would give the same residuals in both runs."""
    noisy = held_out.tracks(35.0, 20.0, noise_px=15.0, rng=np.random.default_rng(0))
    keys = np.arange(2, noisy.n_frames, 4)
    rest = np.setdiff1d(np.arange(noisy.n_frames), keys)
    plain = solve_motion(solver_kb, noisy, CH5)  # no key frames: keyframe_weight is unused
    keyed = solve_motion(solver_kb, with_points(noisy, noisy.points, keys), CH5)
    np.testing.assert_allclose(keyed.camera[: keys[0]], plain.camera[: keys[0]])
    # preset weight 10: key-frame residual 13.6 px vs 14.7 px unmarked (non-key 14.1 both)
    assert keyed.residual_px[keys].mean() < 0.97 * plain.residual_px[keys].mean()
    strong = replace(CH5, keyframe_weight=1000.0)
    keyed = solve_motion(solver_kb, with_points(noisy, noisy.points, keys), strong)
    # weight 1000: 3.9 px at key frames, 14.2 px elsewhere
    assert keyed.residual_px[keys].mean() < 0.4 * plain.residual_px[keys].mean()
    assert keyed.residual_px[keys].mean() < 0.4 * keyed.residual_px[rest].mean()


def test_gaps_in_the_tracks_are_bridged(solver_kb, held_out):
    tracks = held_out.tracks(35.0, 20.0)
    points = np.array(tracks.points)
    points[15:25] = np.nan  # ten frames without any track
    points[:2] = np.nan  # and the first two
    result = solve_motion(solver_kb, with_points(tracks, points), CH5)
    assert np.isfinite(result.positions).all() and np.isfinite(result.rotations).all()
    assert np.isnan(result.residual_px[15:25]).all() and np.isnan(result.residual_px[:2]).all()
    assert np.isfinite(result.residual_px[2:15]).all()
    steps = frame_steps(result.normalised)
    typical = np.median(np.r_[steps[2:14], steps[25:]])  # measured 0.020 m
    inside = steps[14:24]  # from the last tracked frame through the gap
    assert inside.max() < 2.0 * typical  # measured 0.76x
    assert inside.min() > 0.2 * typical  # the bridge moves (measured 0.38x), it is not frozen
    assert steps[24] < 3.5 * typical  # re-acquiring the tracks: measured 2.4x
    assert mean_joint_error_cm(result.normalised, held_out.truth) < 3.8  # measured 2.76


def test_walking_root_trajectory_and_ground(solver_kb, held_out):
    """Weak perspective: the scale change carries the depth of the walk towards the camera."""
    tracks = held_out.tracks(35.0, 20.0, model="weak_perspective")
    result = solve_motion(solver_kb, tracks, CH5)
    root = result.root_trajectory
    walked = np.linalg.norm(root[-1, :2] - root[0, :2])
    truth = held_out.positions
    true_walked = np.linalg.norm(truth[-1, 0, :2] - truth[0, 0, :2])  # 1.48 m
    assert walked > 0.5 and abs(walked / true_walked - 1.0) < 0.3  # measured 1.32 m
    lowest = result.positions[:, FEET, 2].min(axis=1)
    assert abs(np.percentile(lowest, 5)) < 0.1
    assert np.percentile(lowest, 95) < 0.15  # feet stay down: measured 0.08 m
    true_height = np.median(truth[:, 0, 2] - truth[:, FEET, 2].min(axis=1))  # 0.79 m
    assert abs(np.median(root[:, 2]) - true_height) < 0.12  # measured 0.84 m


def test_result_shapes_names_and_skeleton(ch5_front):
    tracks, r = ch5_front
    f, j = tracks.n_frames, len(CANONICAL_JOINTS)
    assert r.joint_names == CANONICAL_JOINTS and len(r.joint_names) == 19
    for name in ("positions", "root_relative", "normalised"):
        assert getattr(r, name).shape == (f, j, 3), name
    assert r.rotations.shape == (f, j, 4) and r.root_trajectory.shape == (f, 3)
    assert r.residual_px.shape == (f,) and r.camera.shape == (f, 5) and r.fps == tracks.fps
    np.testing.assert_allclose(np.linalg.norm(r.rotations, axis=-1), 1.0, atol=1e-9)
    np.testing.assert_allclose(r.positions - r.root_trajectory[:, None], r.root_relative, atol=1e-9)
    np.testing.assert_allclose(r.normalised[:, 0], 0.0, atol=1e-9)
    bones = np.linalg.norm(r.positions[:, 1:] - r.positions[:, r.parents[1:]], axis=-1)
    lengths = np.broadcast_to(np.linalg.norm(r.offsets[1:], axis=-1), bones.shape)
    np.testing.assert_allclose(bones, lengths, atol=1e-9)
    assert set(r.seconds) >= {"retrieval", "camera", "solve", "total"}


def test_save_npz_round_trip(ch5_front, tmp_path):
    _, r = ch5_front
    path = tmp_path / "walk.npz"
    r.save_npz(path)
    assert [p.name for p in tmp_path.iterdir()] == ["walk.npz"]  # no temp file left behind
    with np.load(path) as d:
        for name in ("positions", "rotations", "root_relative", "normalised", "root_trajectory"):
            np.testing.assert_array_equal(d[name], getattr(r, name))
        np.testing.assert_array_equal(d["residual_px"], r.residual_px)
        np.testing.assert_array_equal(d["camera"], r.camera)
        assert tuple(d["joint_names"]) == r.joint_names and float(d["fps"]) == r.fps


@pytest.fixture(scope="module")
def good_tracks(held_out) -> Tracks:
    return held_out.tracks(35.0, 20.0)


def test_empty_tracks_are_refused():
    with pytest.raises(InputError, match="at least one frame, got 0"):
        Tracks(np.zeros((0, 5, 2)), CANONICAL_JOINTS[:5], 30.0, (64, 64))


def test_one_frame_is_refused(solver_kb, good_tracks):
    one = with_points(good_tracks, good_tracks.points[:1])
    with pytest.raises(InputError, match="at least 2 frames"):
        solve_motion(solver_kb, one, CH5)


def test_joints_outside_every_feature_set_are_refused(solver_kb, good_tracks):
    neck = Tracks(good_tracks.points[:, :1], ("neck",), 30.0, good_tracks.image_size)
    with pytest.raises(InputError, match=r"feature set \{'F5': \['head'.*got \['neck'\]"):
        solve_motion(solver_kb, neck, CH5)


def test_all_null_tracks_are_refused(solver_kb, good_tracks):
    null = with_points(good_tracks, np.full_like(good_tracks.points, np.nan))
    with pytest.raises(InputError, match="at least one visible point, got all null"):
        solve_motion(solver_kb, null, CH5)


def test_a_joint_never_visible_is_refused(solver_kb, good_tracks):
    points = np.array(good_tracks.points)
    points[:, good_tracks.joint_names.index("head")] = np.nan
    with pytest.raises(InputError, match="every joint of a feature set .* is visible, got none"):
        solve_motion(solver_kb, with_points(good_tracks, points), CH5)


def test_a_point_with_one_nan_coordinate_counts_as_missing(solver_kb, good_tracks):
    """NaN in x or y alone (a half-written track) drops the whole point, like null."""
    config = replace(load_solver_config("ch4").with_k(64), max_nfev=5)
    half, null = np.array(good_tracks.points), np.array(good_tracks.points)
    wrist = good_tracks.joint_names.index("left_wrist")
    half[10:14, wrist, 0] = np.nan
    null[10:14, wrist] = np.nan
    a = solve_motion(solver_kb, with_points(good_tracks, half), config)
    b = solve_motion(solver_kb, with_points(good_tracks, null), config)
    assert np.isfinite(a.positions).all()
    np.testing.assert_array_equal(a.positions, b.positions)
    np.testing.assert_array_equal(a.residual_px, b.residual_px)


def test_solver_presets(tmp_path):
    ch4, ch5 = load_solver_config("ch4"), load_solver_config("ch5")
    assert (ch4.variant, ch4.use_olng, ch4.k) == ("ch4", False, 256)
    assert (ch5.variant, ch5.use_olng, ch5.k, ch5.k_hat) == ("ch5", True, 4096, 256)
    assert ch5.with_k(100).k_hat == 100 and ch5.with_k(None) is ch5
    presets = r"preset of \['ch4', 'ch5', 'pfv'\] or a TOML file, got 'nope'"
    with pytest.raises(InputError, match=presets):
        load_solver_config("nope")
    bad = tmp_path / "bad.toml"
    bad.write_text('variant = "ch5"\nspeed = 2\n')
    with pytest.raises(InputError, match=r"bad.toml: expected keys among \[.*\], got \['speed'\]$"):
        load_solver_config(str(bad))
    bad.write_text('variant = "ch6"\n')
    with pytest.raises(InputError, match="expected variant ch4 or ch5, got 'ch6'"):
        load_solver_config(str(bad))
    bad.write_text('warm_start = "last"\n')
    with pytest.raises(InputError, match="expected warm_start previous or best, got 'last'"):
        load_solver_config(str(bad))
    bad.write_text('x_scale = "auto"\n')
    with pytest.raises(
        InputError, match=r"expected x_scale 'jac' or a number in \[1e-12, 1e\+12\], got 'auto'"
    ):
        load_solver_config(str(bad))
    bad.write_text("weight_power = 0\n")
    with pytest.raises(
        InputError, match=r"expected weight_power a number in \[0.001, 100\], got 0"
    ):
        load_solver_config(str(bad))
    bad.write_text("tilt_gate_deg = -5\n")
    with pytest.raises(
        InputError, match=r"expected tilt_gate_deg a number in \[0.001, 360\] degrees, got -5"
    ):
        load_solver_config(str(bad))
    bad.write_text('two_way = "yes"\n')
    with pytest.raises(InputError, match="expected two_way true or false, got 'yes'"):
        load_solver_config(str(bad))
    weights = "[weights]\nprior = 0.3\npose = 0.2\ncontrol = 0.1\nsmooth = 0.07\n"
    bad.write_text('x_scale = "jac"\nwarm_start = "best"\ntwo_way = true\n' + weights)
    good = load_solver_config(str(bad))
    assert (good.x_scale, good.warm_start, good.two_way) == ("jac", "best", True)
    assert not ch5.two_way and not ch4.two_way  # the seed's solvers stay online


def test_tilt_of_root_rotations():
    upright = np.array([1.0, 0.0, 0.0, 0.0])
    pitched = np.array([np.cos(np.radians(30)), np.sin(np.radians(30)), 0.0, 0.0])  # 60 deg
    yawed = np.array([np.cos(np.radians(40)), 0.0, 0.0, np.sin(np.radians(40))])
    upside_down = np.array([0.0, 0.0, 1.0, 0.0])
    np.testing.assert_allclose(
        _tilt_deg(np.stack([upright, pitched, yawed, upside_down])), [0, 60, 0, 180], atol=1e-6
    )
    w = np.array([1.0, 0.5, 1.0])
    gated = _tilt_gated(w, np.array([10.0, 55.0, 170.0]), 10.0, 45.0)
    np.testing.assert_allclose(gated, [1.0, 0.5 * np.exp(-1.0), np.exp(-((160 / 45) ** 2))])
    # a gate that would remove every neighbour keeps the weights instead
    np.testing.assert_array_equal(_tilt_gated(w, np.full(3, 180.0), 0.0, 20.0), w)


def test_tilt_gate_keeps_the_body_upright_against_upside_down_neighbours(solver_kb, held_out):
    """From straight above, an upright and an upside-down figure project alike. Here the best
    half of every frame's neighbours from frame 20 on are upside-down poses of the knowledge base
    (backflips, cartwheels, rolls): without the gate the solve turns the walker over, with it
    the body stays upright."""
    pfv = load_solver_config("pfv").with_k(512)
    assert pfv.tilt_gate_deg == 45.0 and CH5.tilt_gate_deg is None
    tracks = held_out.tracks(0.0, 90.0)
    nb = retrieve(solver_kb, tracks, pfv)
    poses, weights = nb.poses, nb.weights
    inverted = np.flatnonzero(_tilt_deg(np.asarray(solver_kb.rotations[:, 0], float)) > 150)
    assert len(inverted) >= 10
    poses[20:, :128] = np.random.default_rng(0).choice(inverted, (len(poses) - 20, 128))
    weights[20:, :128] = 1.0
    tilt, err = {}, {}
    for gate in (None, 45.0):
        cfg = replace(pfv, tilt_gate_deg=gate)
        result = solve_motion(solver_kb, tracks, cfg, neighbours=nb)
        tilt[gate] = _tilt_deg(result.rotations[20:, 0]).mean()
        err[gate] = mean_joint_error_cm(result.normalised, held_out.truth)
    # measured: no gate 173 deg, 37.2 cm; gate 12.5 deg, 5.7 cm (2.2 cm with the true neighbours)
    assert tilt[None] > 120 and err[None] > 20
    assert tilt[45.0] < 30 and err[45.0] < 8


def test_heading_gate_weighs_neighbours_by_their_turn_from_the_last_result():
    def yawed(deg):
        return np.array([np.cos(np.radians(deg / 2)), 0.0, 0.0, np.sin(np.radians(deg / 2))])

    w = np.array([1.0, 0.5, 1.0])
    q = np.stack([yawed(170.0), yawed(-175.0), yawed(100.0)])  # 15 and 25 deg across +-180
    gated = _heading_gated(w, q, yawed(-175.0 + 360.0 - 0.0), 15.0)
    np.testing.assert_allclose(gated, [np.exp(-1.0), 0.5, np.exp(-((85 / 15) ** 2))], rtol=1e-9)
    # a gate that would remove every neighbour keeps the weights instead
    np.testing.assert_array_equal(_heading_gated(w, q, yawed(0.0), 1.0), w)


def test_heading_gate_holds_the_heading_against_neighbours_turned_every_other_frame(
    solver_kb, held_out
):
    """The five F5 points of a figure turned by tens of degrees project much alike. Here the
    best half of the neighbours of every other frame from frame 10 on are seen from a camera
    60 degrees round: without the gate the heading swings with them, with it it holds."""
    pfv = load_solver_config("pfv").with_k(512)
    assert pfv.heading_gate_deg == 15.0 and CH5.heading_gate_deg is None
    tracks = held_out.tracks(30.0, 20.0)
    nb = retrieve(solver_kb, tracks, pfv)
    cams = np.asarray(solver_kb.cameras)
    turned = np.array(
        [np.flatnonzero((cams[:, 1] == el) & (cams[:, 0] == (az + 60.0) % 360.0))[0]
         for az, el in cams]
    )  # fmt: skip
    sel = np.zeros(nb.cameras.shape, bool)
    sel[10::2, :128] = True
    nb.cameras[sel] = turned[nb.cameras[sel]]
    nb.weights[sel] = nb.weights.max()
    steps, err = {}, {}
    for gate in (None, 15.0):
        result = solve_motion(solver_kb, tracks, replace(pfv, heading_gate_deg=gate), neighbours=nb)
        steps[gate] = heading_steps_deg(result.positions, result.joint_names)[10:]
        err[gate] = mean_joint_error_cm(result.normalised, held_out.truth)
    # measured: largest step without the gate 53 deg (2.85 cm), with it 8.7 deg (2.62 cm)
    assert steps[None].max() > 30 and steps[15.0].max() < 15
    assert err[15.0] < err[None]


def test_progress_covers_retrieval_then_frames_and_cancels_in_retrieval(solver_kb, held_out):
    tracks = held_out.tracks(35.0, 20.0)
    pfv = load_solver_config("pfv").with_k(512)
    calls = []
    solve_motion(solver_kb, tracks, pfv, progress=lambda f, msg: calls.append((f, msg)))
    fractions = [f for f, _ in calls]
    assert fractions == sorted(fractions) and fractions[-1] == 1.0
    retrieval = [f for f, msg in calls if msg == "retrieval"]
    # the kNN batch (40 frames: one) and the two OLNG passes' end, in the first fifth
    assert len(retrieval) >= 2 and max(retrieval) == pytest.approx(0.2)
    assert all(f > 0.2 for f, msg in calls if msg != "retrieval")

    class StopError(Exception):
        pass

    seen = []

    def stop_in_retrieval(fraction: float, message: str) -> None:
        seen.append(message)
        raise StopError

    with pytest.raises(StopError):
        solve_motion(solver_kb, tracks, pfv, progress=stop_in_retrieval)
    assert seen == ["retrieval"]  # stopped before any frame was solved


def test_solving_from_given_neighbours_is_the_same_as_retrieving_them(solver_kb, held_out):
    tracks = held_out.tracks(35.0, 20.0)
    pfv = load_solver_config("pfv").with_k(512)
    given = retrieve(solver_kb, tracks, pfv)
    a = solve_motion(solver_kb, tracks, pfv)
    b = solve_motion(solver_kb, tracks, pfv, neighbours=given)
    np.testing.assert_allclose(b.positions, a.positions, atol=1e-6)
    np.testing.assert_allclose(b.residual_px, a.residual_px, atol=1e-6)


def test_given_neighbours_are_checked(solver_kb, good_tracks):
    pfv = load_solver_config("pfv").with_k(512)
    m = good_tracks.n_frames
    poses = np.zeros((m, 8), dtype=np.int64)
    cams, w, ok = np.zeros_like(poses), np.ones((m, 8)), np.ones(m, dtype=bool)
    n_poses = len(solver_kb.positions)
    nb = WeightedNeighbours
    bad = {
        "a list of two": ([poses, cams], "expected neighbours as"),
        "a tuple": ((poses, cams, w, ok), "expected neighbours as WeightedNeighbours"),
        "frames short": (nb(poses[:-1], cams[:-1], w[:-1], ok[:-1]), f"shape ({m}, K)"),
        "cameras mis-shaped": (nb(poses, cams[:, :4], w, ok), "expected cameras and weights"),
        "pose out of range": (nb(poses + n_poses, cams, w, ok), f"[0, {n_poses})"),
        "float indices": (nb(poses.astype(float), cams, w, ok), "integer pose indices"),
        "NaN weight": (nb(poses, cams, np.where(np.eye(m, 8) > 0, np.nan, w), ok), "NaN"),
        "no valid frame": (nb(poses, cams, w, ~ok), "at least one frame"),
    }
    for given, message in bad.values():
        with pytest.raises(InputError, match=re.escape(message)):
            solve_motion(solver_kb, good_tracks, pfv, neighbours=given)
