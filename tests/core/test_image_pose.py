"""Single image -> 3D pose (seed ch. 6): camera, feature-set choice, sketches, left/right
ambiguity, batches and bad input, on a small knowledge base without the held-out walk."""

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from core.body import quaternion as quat
from core.body.canonical import CANONICAL_JOINTS
from core.body.projection import camera_axes, camera_grid
from core.errors import InputError
from core.evaluation.metrics import rec_err
from core.evaluation.video import normalised_truth
from core.formats.tracks import Tracks
from core.ingest.mocap import load_clip, load_library
from core.knowledge.features import load_feature_sets
from core.knowledge.knowledge_base import KBSettings, KnowledgeBase, build_knowledge_base
from core.solve.config import load_image_config
from core.solve.image import (
    average_rotations,
    mirrored_pose_positions,
    solve_image,
    solve_images,
    swapped_names,
)
from core.solve.image_camera import ImageCamera, refine_camera, vote_view

DATA = Path(__file__).resolve().parents[2].parent / "shared" / "data"
HELD_OUT = DATA / "cmu_bvh" / "daz" / "02_01.bvh"
FEATURES = ("F5", "F7", "F9", "F11", "F14")
F14 = load_feature_sets()["F14"]  # the 14 joints of seed table 6.1


@pytest.fixture(scope="module")
def image_kb() -> KnowledgeBase:
    """DeepMimic + CMU Daz clips without 02_01, every image feature set, 30 x 15 degree grid."""
    if not (DATA / "deepmimic").is_dir() or not HELD_OUT.is_file():
        pytest.skip(f"MoCap data not found under {DATA}")
    clips, _ = load_library([DATA / "deepmimic", DATA / "cmu_bvh" / "daz"], exclude=["cmu_02_01"])
    return build_knowledge_base(clips, KBSettings(az_step=30, el_step=15, features=FEATURES))


@pytest.fixture(scope="module")
def walk(image_kb: KnowledgeBase) -> np.ndarray:
    """Held-out walking poses (CMU 02_01 at 30 fps without its T-pose frame 0), normalised like
    the knowledge base."""
    return normalised_truth(image_kb, load_clip(HELD_OUT))[1:]


def _image(pose: np.ndarray, az: float, el: float, scale: float = 300.0, joints=F14):
    """(n, 2) image (right, up) pixels of a pose (19, 3) seen by a weak-perspective camera."""
    idx = [CANONICAL_JOINTS.index(j) for j in joints]
    return scale * pose[idx] @ camera_axes(az, el).T + np.array([640.0, 360.0])


def _angle_diff(a: float, b: float) -> float:
    return abs((a - b + 180.0) % 360.0 - 180.0)


# --- camera (eq. 6.3, 6.4) ------------------------------------------------------------------


def test_vote_view_follows_the_biggest_cluster_not_the_mean():
    cams = camera_grid(15.0, 15.0)
    index = {(a, e): i for i, (a, e) in enumerate(cams)}
    # 60 votes around az 60 / el 30, 40 around the mirror view az 240: a mean would land between.
    votes = [index[(60.0, 30.0)]] * 30 + [index[(45.0, 30.0)]] * 15 + [index[(75.0, 30.0)]] * 15
    votes += [index[(240.0, 30.0)]] * 40
    az, el = vote_view(cams, np.array(votes))
    assert _angle_diff(az, 60.0) < 3.0
    assert abs(el - 30.0) < 3.0


def test_refine_camera_recovers_azimuth_elevation_scale_and_offset():
    rng = np.random.default_rng(0)
    pose = rng.normal(scale=0.4, size=(14, 3))
    neighbours = pose + rng.normal(scale=0.02, size=(64, 14, 3))
    for az, el in [(40.0, 25.0), (200.0, 60.0), (355.0, 5.0)]:
        x = 2.0 * pose @ camera_axes(az, el).T + np.array([0.1, -0.2])
        cam, energy = refine_camera(x, neighbours, az + 10.0, el - 8.0)
        assert _angle_diff(cam.azimuth, az) < 2.0
        assert abs(cam.elevation - el) < 2.0
        assert cam.scale == pytest.approx(2.0, rel=0.03)
        np.testing.assert_allclose(cam.offset, [0.1, -0.2], atol=0.02)
        assert 0.0 < energy < 1.0


def test_refine_camera_rejects_mismatched_shapes():
    with pytest.raises(InputError, match=r"expected points \(n, 2\) and neighbour points"):
        refine_camera(np.zeros((5, 2)), np.zeros((8, 4, 3)), 0.0, 0.0)


def test_vote_view_rejects_camera_indices_outside_the_grid():
    with pytest.raises(InputError, match=r"camera indices in 0\.\.167"):
        vote_view(camera_grid(15.0, 15.0), np.array([3, 168]))


def test_solve_image_recovers_a_synthetic_view(image_kb, walk):
    errs = []
    for f, (az, el) in zip((10, 40, 70), [(45.0, 20.0), (120.0, 40.0), (300.0, 10.0)], strict=True):
        r = solve_image(image_kb, _image(walk[f], az, el, 280.0), F14)
        assert _angle_diff(r.camera.azimuth, az) < 15.0
        assert abs(r.camera.elevation - el) < 12.0
        assert r.camera.scale == pytest.approx(280.0, rel=0.12)
        assert r.feature_set == "F14"
        assert r.residual_px < 15.0
        errs.append(rec_err(r.normalised, walk[f])[0])
        # the world pose seen by a camera at azimuth 0 (and the image's elevation) looks like
        # the image
        front = ImageCamera(0.0, r.camera.elevation, r.camera.scale, r.root_px)
        proj = front.project(r.positions[[CANONICAL_JOINTS.index(j) for j in F14]])
        seen = _image(walk[f], az, el, 280.0)
        assert np.mean(np.linalg.norm(proj - seen, axis=1)) < 15.0
    assert max(errs) < 0.3


def test_average_rotations_is_the_weighted_mean_per_joint():
    axis = np.array([0.0, 0.0, 1.0])
    a = quat.from_axis_angle(axis, np.array(0.2))
    b = quat.from_axis_angle(axis, np.array(0.8))
    near = np.stack([a, a])
    # each joint's mean of the two: a rotation about the shared axis by the mean angle; a
    # quaternion given as its negative (the same rotation) counts the same
    both = np.stack([np.stack([a, a]), np.stack([b, -b])])
    mean = average_rotations(both, np.array([1.0, 1.0]), near)
    np.testing.assert_allclose(mean, np.stack([quat.from_axis_angle(axis, np.array(0.5))] * 2))
    np.testing.assert_allclose(average_rotations(both, np.array([1.0, 0.0]), near), near)
    np.testing.assert_allclose(
        np.linalg.norm(average_rotations(both, np.array([3.0, 1.0]), near), axis=1), 1.0
    )


def test_the_consensus_lift_still_fits_the_view(image_kb, walk):
    """lift_consensus > 0: the lifts blended by their costs and lifted once more; the pose
    still reproduces the image as closely as the cheapest lift's."""
    blend = dataclasses.replace(load_image_config(), lift_consensus=8.0)
    for f, (az, el) in zip((10, 40), [(45.0, 20.0), (120.0, 40.0)], strict=True):
        x = _image(walk[f], az, el, 280.0)
        r = solve_image(image_kb, x, F14, blend)
        cheapest = solve_image(image_kb, x, F14, dataclasses.replace(blend, lift_consensus=0.0))
        assert r.residual_px < 1.5 * cheapest.residual_px + 1.0, (
            r.residual_px,
            cheapest.residual_px,
        )
        assert rec_err(r.normalised, walk[f])[0] < 0.3
        assert np.abs(r.normalised - cheapest.normalised).max() > 1e-6  # the blend is used


# --- feature sets --------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("drop", "expected"),
    [
        ((), "F14"),
        (("neck",), "F11"),  # F14 needs the neck and hips; F11 has elbows, knees and shoulders
        (("neck", "left_shoulder"), "F9"),
        (("neck", "left_knee"), "F7"),
        (("neck", "left_knee", "right_shoulder"), "F5"),
    ],
)
def test_the_largest_complete_feature_set_is_used(image_kb, walk, drop, expected):
    pts = _image(walk[30], 60.0, 15.0)
    pts[[F14.index(j) for j in drop]] = np.nan
    r = solve_image(image_kb, pts, F14)
    assert r.feature_set == expected
    assert np.isfinite(r.positions).all()
    assert rec_err(r.normalised, walk[30])[0] < 0.4


def test_joints_may_come_in_any_order_with_extra_joints(image_kb, walk):
    ordered = solve_image(image_kb, _image(walk[20], 60.0, 15.0), F14)
    backwards = tuple(reversed(F14))
    reversed_ = solve_image(image_kb, _image(walk[20], 60.0, 15.0, joints=backwards), backwards)
    np.testing.assert_allclose(reversed_.normalised, ordered.normalised, atol=1e-9)
    names = ("right_foot",) + backwards + ("pelvis",)
    extra = solve_image(image_kb, _image(walk[20], 60.0, 15.0, joints=names), names)
    # retrieval is on F14 still; the lift places the extra joints too (measured: 0.8 cm apart)
    assert extra.feature_set == "F14"
    assert np.abs(extra.normalised - ordered.normalised).max() < 0.03


# --- sketches ------------------------------------------------------------------------------


def _sketch(points: np.ndarray, arm: float, leg: float, head: float) -> np.ndarray:
    """A drawing with wrong proportions: 2D limb segments scaled (children move along)."""
    col = {n: i for i, n in enumerate(F14)}
    p = points.copy()

    def stretch(chain, factor):
        for a, b in zip(chain, chain[1:], strict=False):
            d = (factor - 1.0) * (p[col[b]] - p[col[a]])
            for c in chain[chain.index(b) :]:
                p[col[c]] += d

    for side in ("left", "right"):
        stretch([f"{side}_shoulder", f"{side}_elbow", f"{side}_wrist"], arm)
        stretch([f"{side}_hip", f"{side}_knee", f"{side}_ankle"], leg)
    stretch(["neck", "head"], head)
    return p


def test_a_sketch_with_wrong_proportions_gives_a_plausible_pose(image_kb, walk):
    kb_lengths = np.linalg.norm(np.asarray(image_kb.offsets)[1:], axis=1)
    errs = []
    for f in (15, 45, 75):
        drawn = _sketch(_image(walk[f], 30.0, 10.0), arm=1.4, leg=0.75, head=2.0)
        r = solve_image(image_kb, drawn, F14)
        # plausible: the knowledge base's own skeleton (bone lengths under FK) ...
        parents = np.asarray(image_kb.parents)
        lengths = np.linalg.norm(r.positions[1:] - r.positions[parents[1:]], axis=1)
        np.testing.assert_allclose(lengths, kb_lengths, rtol=1e-6)
        # ... and close to the pose the drawing was made from
        errs.append(rec_err(r.normalised, walk[f])[0])
        # the drawing is not reproduced exactly: human proportions do not fit it
        assert r.residual_px > 5.0
    assert np.mean(errs) < 0.3
    assert max(errs) < 0.4


# --- left / right ambiguity ----------------------------------------------------------------


def test_swapped_names_exchange_left_and_right():
    assert swapped_names(("head", "left_wrist", "right_knee")) == (
        "head",
        "right_wrist",
        "left_knee",
    )


def test_mirrored_pose_positions_reflect_and_swap(walk):
    m = mirrored_pose_positions(walk[0])
    li, ri = CANONICAL_JOINTS.index("left_wrist"), CANONICAL_JOINTS.index("right_wrist")
    np.testing.assert_allclose(m[li], walk[0, ri] * [-1.0, 1.0, 1.0])
    np.testing.assert_allclose(mirrored_pose_positions(m), walk[0])


def test_front_view_mirror_ambiguity_is_reported_with_the_alternative(image_kb, walk):
    # Straight from the front (az 0, el 0) a walk and its mirror seen from behind give the same
    # image: the solver must say so and offer both readings.
    results = [solve_image(image_kb, _image(walk[f], 0.0, 0.0), F14) for f in (10, 40, 70)]
    tied = [r for r in results if r.ambiguous]
    assert len(tied) >= 2
    for r in tied:
        assert r.alternative_positions is not None
        assert np.isfinite(r.alternative_energy)
        # the alternative is a different pose (left/right exchanged), not a copy
        assert np.max(np.linalg.norm(r.alternative_positions - r.positions, axis=1)) > 0.1


def test_no_mirror_check_means_no_alternative(image_kb, walk):
    config = dataclasses.replace(load_image_config(), check_mirror=False)
    r = solve_image(image_kb, _image(walk[10], 0.0, 0.0), F14, config)
    assert (r.ambiguous, r.swapped, r.alternative_positions) == (False, False, None)


def test_a_side_view_is_not_ambiguous(image_kb, walk):
    # Seen from above and the side, left and right limbs are at different depths *and* a
    # different height of the image: the given labelling is kept.
    r = solve_image(image_kb, _image(walk[30], 80.0, 60.0), F14)
    assert not r.swapped
    assert rec_err(r.normalised, walk[30])[0] < 0.3


def test_swapped_labels_are_read_as_the_given_ones_would_be(image_kb, walk):
    # The same side view from above with left and right labels exchanged: the swapped reading
    # wins, and (its camera LM completed once chosen, though cut short while it only competed)
    # gives exactly the pose of the correctly labelled image.
    points = _image(walk[30], 80.0, 60.0)
    config = load_image_config()
    assert config.mirror_camera_nfev < config.camera_max_nfev
    right = solve_image(image_kb, points, F14, config)
    r = solve_image(image_kb, points, swapped_names(F14), config)
    assert r.swapped and not right.swapped
    np.testing.assert_allclose(r.positions, right.positions, atol=1e-9)
    assert r.camera.azimuth == pytest.approx(right.camera.azimuth, abs=1e-9)


# --- batches -------------------------------------------------------------------------------


def _tracks(points_up: np.ndarray, names) -> Tracks:
    """Tracks (pixels, y down, 720 high) of image (right, up) points (n_images, n, 2)."""
    px = points_up.copy()
    px[..., 1] = 720.0 - px[..., 1]
    return Tracks(px, tuple(names), 30.0, (1280, 720))


def test_solve_images_solves_every_frame_independently(image_kb, walk):
    pts = np.stack([_image(walk[f], az, 15.0) for f, az in [(5, 30.0), (60, 200.0)]])
    batch = solve_images(image_kb, _tracks(pts, F14))
    one = solve_image(image_kb, pts[1], F14)
    a = batch.arrays()
    assert a["positions"].shape == (2, 19, 3)
    assert a["rotations"].shape == (2, 19, 4)
    assert a["camera"].shape == (2, 3)
    assert list(a["joint_names"]) == list(CANONICAL_JOINTS)
    assert a["seconds"].shape == (2,)
    np.testing.assert_allclose(a["positions"][1], one.positions, atol=1e-9)
    np.testing.assert_allclose(np.linalg.norm(a["rotations"], axis=-1), 1.0, atol=1e-9)


def test_solve_images_reports_an_empty_frame(image_kb, walk):
    pts = np.stack([_image(walk[5], 30.0, 15.0), np.full((14, 2), np.nan)])
    with pytest.raises(InputError, match="expected 2D joints in every image, got none in frame 1"):
        solve_images(image_kb, _tracks(pts, F14))


# --- bad input -----------------------------------------------------------------------------


def test_points_of_the_wrong_shape(image_kb):
    with pytest.raises(InputError, match=r"expected points of shape \(14, 2\), got \(14, 3\)"):
        solve_image(image_kb, np.zeros((14, 3)), F14)


def test_unknown_joint_names(image_kb, walk):
    names = ("nose",) + F14[1:]
    with pytest.raises(InputError, match=r"expected canonical joint names .*, got \['nose'\]"):
        solve_image(image_kb, _image(walk[0], 0.0, 0.0), names)


def test_too_few_joints_for_any_feature_set(image_kb, walk):
    pts = _image(walk[0], 0.0, 0.0)
    pts[F14.index("head")] = np.nan
    with pytest.raises(InputError, match="expected the joints of at least one feature set"):
        solve_image(image_kb, pts, F14)


def test_all_points_at_one_place(image_kb):
    with pytest.raises(InputError, match="expected 2D joints with some extent"):
        solve_image(image_kb, np.full((14, 2), 100.0), F14)


def test_a_knowledge_base_without_image_feature_sets(walk):
    clips, _ = load_library([DATA / "deepmimic" / "humanoid3d_walk.txt"])
    kb = build_knowledge_base(clips, KBSettings(az_step=90, el_step=90, features=("upper",)))
    with pytest.raises(InputError, match=r"expected a knowledge base with feature sets \['F5'"):
        solve_image(kb, _image(walk[0], 0.0, 0.0), F14)


def test_image_preset_errors(tmp_path):
    with pytest.raises(InputError, match="expected an image-solver preset name or TOML file"):
        load_image_config("no_such_preset")
    bad = tmp_path / "bad.toml"
    bad.write_text('format = "pose_from_video.image_solver/1"\nk = 64\n')
    weights = (
        r"bad.toml: expected \[weights\] keys \['angles', 'positions', 'projection'\], missing"
    )
    with pytest.raises(InputError, match=weights):
        load_image_config(str(bad))
    bad.write_text(
        'format = "pose_from_video.image_solver/1"\nkk = 1\n'
        "[weights]\nangles = 1\npositions = 1\nprojection = 1\n"
    )
    with pytest.raises(InputError, match=r"bad.toml: expected keys among \[.*\], got \['kk'\]$"):
        load_image_config(str(bad))
    bad.write_text("format = 'x'\n")
    with pytest.raises(InputError, match="expected format 'pose_from_video.image_solver/1'"):
        load_image_config(str(bad))


def test_the_image_preset_loads_the_seed_weights_and_dof_weights():
    config = load_image_config()
    assert config.weights == (0.8, 1.4, 1.8)
    assert config.feature_sets == FEATURES
    w = config.joint_weights(CANONICAL_JOINTS)
    assert w.mean() == pytest.approx(1.0)
    # ball joints weigh three times the hinges
    assert w[CANONICAL_JOINTS.index("left_hip")] == pytest.approx(
        3.0 * w[CANONICAL_JOINTS.index("left_knee")]
    )
