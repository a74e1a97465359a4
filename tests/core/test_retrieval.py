"""kd-tree retrieval over a small synthetic knowledge base (core/knowledge/retrieval.py) and its
feature sets (core/knowledge/features.py)."""

from dataclasses import dataclass
from types import SimpleNamespace

import numpy as np
import pytest

from core.body.projection import camera_grid, normalize_2d, project
from core.errors import InputError
from core.knowledge.features import (
    choose_feature_set,
    chosen_feature_sets,
    feature_basis,
    load_feature_sets,
)
from core.knowledge.retrieval import Retriever, cached_retriever, clear_tree_cache, query_tracks
from core.knowledge.tree_input import reduced_features, tree_input

JOINTS = (
    "pelvis", "spine", "chest", "neck", "head",
    "left_shoulder", "left_elbow", "left_wrist", "right_shoulder", "right_elbow", "right_wrist",
    "left_hip", "left_knee", "left_ankle", "left_foot",
    "right_hip", "right_knee", "right_ankle", "right_foot",
)  # fmt: skip
N_ANGLES = 11


@dataclass(frozen=True, eq=False)
class SyntheticKB:
    """Just the knowledge-base attributes retrieval and olng use."""

    joint_names: tuple[str, ...]
    positions: np.ndarray
    clip_of_pose: np.ndarray
    frame_of_pose: np.ndarray
    cameras: np.ndarray
    feature_joints: dict
    features: dict
    normalisation: str
    clip_params: np.ndarray  # (n_clips, N_ANGLES, 4): centre, amplitude, rate, phase


def clip_angles(params: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Joint angles (n_frames, N_ANGLES) of one clip: sinusoids at incommensurate rates."""
    c, a, w, p = np.moveaxis(params, -1, 0)
    return c + a * np.sin(w * t[:, None] + p)


def pose_positions(angles: np.ndarray) -> np.ndarray:
    """Normalised 3D poses (n, 19, 3): root at the origin, facing -Y, left at +X, Z up."""
    lean, th_l, th_r, ab_l, ab_r, el_l, el_r, hip_l, hip_r, kn_l, kn_r = angles.T
    n = len(angles)
    p = np.zeros((n, 19, 3))
    up = np.stack([np.zeros(n), -np.sin(lean), np.cos(lean)], axis=1)
    for j, h in ((1, 0.12), (2, 0.3), (3, 0.5), (4, 0.62)):
        p[:, j] = h * up
    for side, (sh, el, wr), th, ab, bend in (
        (1.0, (5, 6, 7), th_l, ab_l, el_l),
        (-1.0, (8, 9, 10), th_r, ab_r, el_r),
    ):
        p[:, sh] = p[:, 2] + 0.15 * up + [side * 0.18, 0.0, 0.0]
        upper = np.stack([side * np.sin(ab), -np.sin(th) * np.cos(ab), -np.cos(th) * np.cos(ab)])
        lower = np.stack(
            [side * np.sin(ab), -np.sin(th + bend) * np.cos(ab), -np.cos(th + bend) * np.cos(ab)]
        )
        p[:, el] = p[:, sh] + 0.28 * upper.T
        p[:, wr] = p[:, el] + 0.25 * lower.T
    for side, (hp, kn, an, ft), sw, bend in (
        (1.0, (11, 12, 13, 14), hip_l, kn_l),
        (-1.0, (15, 16, 17, 18), hip_r, kn_r),
    ):
        p[:, hp] = [side * 0.1, 0.0, -0.05]
        thigh = np.stack([np.full(n, side * 0.05), -np.sin(sw), -np.cos(sw)]).T
        shin = np.stack([np.zeros(n), -np.sin(sw - bend), -np.cos(sw - bend)]).T
        p[:, kn] = p[:, hp] + 0.42 * thigh
        p[:, an] = p[:, kn] + 0.4 * shin
        p[:, ft] = p[:, an] + [0.0, -0.12, -0.03]
    return p


def random_clip_params(rng: np.random.Generator, n_clips: int) -> np.ndarray:
    """(n_clips, N_ANGLES, 4) sinusoid parameters; bends (elbows, knees) stay positive."""
    centre = rng.uniform(-0.4, 0.4, (n_clips, N_ANGLES))
    centre[:, [5, 6, 9, 10]] = rng.uniform(0.5, 1.0, (n_clips, 4))
    centre[:, 0] = rng.uniform(-0.15, 0.15, n_clips)
    amplitude = rng.uniform(0.2, 0.7, (n_clips, N_ANGLES))
    amplitude[:, 0] = rng.uniform(0.0, 0.15, n_clips)
    rate = rng.uniform(0.03, 0.12, (n_clips, N_ANGLES))
    phase = rng.uniform(0.0, 2 * np.pi, (n_clips, N_ANGLES))
    return np.stack([centre, amplitude, rate, phase], axis=-1)


def synthetic_kb(
    n_clips: int = 8,
    n_frames: int = 100,
    cameras: np.ndarray | None = None,
    feature_sets: tuple[str, ...] = ("F5", "F9", "F11", "all"),
    normalisation: str = "rms",
    seed: int = 0,
) -> SyntheticKB:
    """A small knowledge base of smooth synthetic clips, features as the real one stores them."""
    rng = np.random.default_rng(seed)
    params = random_clip_params(rng, n_clips)
    t = np.arange(n_frames, dtype=np.float64)
    positions = np.concatenate([pose_positions(clip_angles(pc, t)) for pc in params])
    cameras = camera_grid(30.0, 30.0, 60.0) if cameras is None else cameras
    presets = load_feature_sets()
    joints = {name: presets[name] for name in feature_sets}
    features = {}
    for name, names in joints.items():
        idx = [JOINTS.index(j) for j in names]
        pts = normalize_2d(project(positions[:, idx], cameras), normalisation)
        features[name] = pts.reshape(-1, 2 * len(idx)).astype(np.float32)
    return SyntheticKB(
        joint_names=JOINTS,
        positions=positions.astype(np.float32),
        clip_of_pose=np.repeat(np.arange(n_clips), n_frames).astype(np.int32),
        frame_of_pose=np.tile(np.arange(n_frames), n_clips).astype(np.int32),
        cameras=cameras,
        feature_joints=joints,
        features=features,
        normalisation=normalisation,
        clip_params=params,
    )


@pytest.fixture(scope="module")
def kb() -> SyntheticKB:
    return synthetic_kb()


def joint_columns(names) -> list[int]:
    return [JOINTS.index(j) for j in names]


def test_feature_presets_match_the_canonical_skeleton():
    sets = load_feature_sets()
    assert sets["F5"] == ("head", "left_wrist", "right_wrist", "left_ankle", "right_ankle")
    assert sets["all"] == JOINTS
    sizes = {"F5": 5, "F7": 7, "F9": 9, "F11": 11, "F14": 14, "upper": 8, "lower": 9}
    assert {k: len(sets[k]) for k in sizes} == sizes
    assert set(sets["F5"]) < set(sets["F7"]) and set(sets["F9"]) < set(sets["F11"])
    mirror = {j: j.replace("left_", "right_") for j in sets["left"]}
    assert tuple(mirror[j] for j in sets["left"]) == sets["right"]
    assert all(set(v) <= set(JOINTS) for v in sets.values())


def test_feature_preset_errors_name_the_file(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('format = "pose_from_video.features/1"\n[feature_sets]\nF2 = ["head", "head"]\n')
    wrong = r"bad.toml: expected \[feature_sets\] F2 a list of distinct joint names, got \['head'"
    with pytest.raises(InputError, match=wrong):
        load_feature_sets(bad)
    bad.write_text("[feature_sets]\n")
    with pytest.raises(InputError, match=r"bad.toml: expected format"):
        load_feature_sets(bad)
    with pytest.raises(
        InputError, match=r"missing.toml: expected a readable feature sets TOML file, got none"
    ):
        load_feature_sets(tmp_path / "missing.toml")


def test_projected_kb_pose_retrieves_itself_and_its_camera(kb):
    rng = np.random.default_rng(0)
    r = Retriever(kb, "F5")
    n_cameras = len(kb.cameras)
    poses = rng.integers(0, len(kb.positions), 60)
    cams = rng.integers(0, n_cameras, 60)
    cols = joint_columns(r.joints)
    pts = np.stack(
        [
            project(kb.positions[[h]][:, cols], kb.cameras[[c]])[0, 0]
            for h, c in zip(poses, cams, strict=True)
        ]
    )
    nb = r.query(pts, k=5)
    assert nb.rows.shape == (60, 5) and nb.rows.dtype == np.int64
    np.testing.assert_array_equal(nb.poses[:, 0], poses)
    np.testing.assert_array_equal(nb.cameras[:, 0], cams)
    np.testing.assert_array_equal(nb.rows, nb.poses * n_cameras + nb.cameras)
    assert nb.distances[:, 0].max() < 1e-5
    assert np.all(np.diff(nb.distances, axis=1) >= 0)
    assert nb.valid.all() and set(nb.feature_set) == {"F5"}


@pytest.mark.parametrize("normalisation", ["rms", "height"])
def test_retrieval_ignores_translation_and_scale_of_the_query(normalisation):
    rng = np.random.default_rng(0)
    kb = synthetic_kb(n_clips=3, n_frames=40, normalisation=normalisation)
    r = Retriever(kb, "F9")
    cols = joint_columns(r.joints)
    pts = project(kb.positions[rng.integers(0, 120, 20)][:, cols], kb.cameras[[4]])[:, 0]
    pts = pts + rng.normal(0.0, 0.01, pts.shape)  # off the database: distances are not 0
    moved = 350.0 * pts + rng.uniform(-500, 500, (20, 1, 2))  # pixels-like units and offsets
    a, b = r.query(pts, k=8), r.query(moved, k=8)
    np.testing.assert_array_equal(a.rows, b.rows)
    np.testing.assert_allclose(a.distances, b.distances, rtol=1e-9, atol=1e-12)
    assert a.distances[:, 0].min() > 1e-4


def test_query_rejects_nan_wrong_shape_and_too_large_k(kb):
    r = Retriever(kb, "F5")
    pts = np.zeros((3, 5, 2))
    pts[:, :, 0] = np.arange(5)
    pts[:, :, 1] = [0, 1, 0, 2, 1]
    with pytest.raises(InputError, match=r"expected k between 1 and 28800 .*'F5'.*got 28801"):
        r.query(pts, k=r.n_rows + 1)
    with pytest.raises(InputError, match=r"got 0"):
        r.query(pts, k=0)
    with pytest.raises(
        InputError, match=r"expected points of shape \(n_frames, 5, 2\).*\(3, 4, 2\)"
    ):
        r.query(pts[:, :4], k=1)
    pts[1, 2, 0] = np.nan
    with pytest.raises(InputError, match=r"NaN/inf in frames \[1\]; use query_tracks"):
        r.query(pts, k=1)
    with pytest.raises(InputError, match=r"expected a feature set of .*got 'F7'"):
        Retriever(kb, "F7")


def test_second_retriever_reuses_the_cached_tree(kb):
    a, b = Retriever(kb, "F5"), Retriever(kb, "F5", workers=-1)
    assert a.tree is b.tree
    assert Retriever(kb, "F9").tree is not a.tree
    other = synthetic_kb(n_clips=2, n_frames=30, seed=1)
    assert Retriever(other, "F5").tree is not a.tree


def test_saved_tree_loads_and_answers_alike(kb, tmp_path):
    rng = np.random.default_rng(0)
    r = Retriever(kb, "F5")
    r.save_tree(tmp_path / "f5.tree")
    loaded = Retriever.load_tree(kb, tmp_path / "f5.tree", "F5")
    pts = rng.normal(size=(10, 5, 2))
    a, b = r.query(pts, 16), loaded.query(pts, 16)
    np.testing.assert_array_equal(a.rows, b.rows)
    np.testing.assert_array_equal(a.distances, b.distances)
    with pytest.raises(InputError, match=r"f5.tree: expected a tree of feature set 'F9', got 'F5'"):
        Retriever.load_tree(kb, tmp_path / "f5.tree", "F9")
    other = synthetic_kb(n_clips=2, n_frames=30, seed=1)
    with pytest.raises(InputError, match=r"f5.tree: expected a tree built from features 'F5'"):
        Retriever.load_tree(other, tmp_path / "f5.tree", "F5")


def test_choose_feature_set_prefers_the_largest_complete_set():
    sets = load_feature_sets()
    assert choose_feature_set(sets["F5"], sets) == "F5"
    assert choose_feature_set(JOINTS, sets) == "all"
    assert choose_feature_set(set(sets["F9"]) | {"left_shoulder", "right_shoulder"}, sets) == "F11"
    lower_only = {k: sets[k] for k in ("F5", "lower")}
    assert choose_feature_set(sets["lower"] + ("head",), lower_only) == "lower"
    with pytest.raises(InputError, match=r"got none: F5 lacks head, left_wrist; lower lacks"):
        choose_feature_set(("right_wrist", "left_ankle", "right_ankle"), lower_only)


def test_chosen_feature_sets_treat_a_nan_coordinate_as_a_missing_joint():
    sets = load_feature_sets()
    points = np.zeros((4, len(JOINTS), 2))
    points[1, JOINTS.index("left_elbow"), 0] = np.nan  # half a point: the joint is missing
    points[2, JOINTS.index("head")] = np.nan
    points[3] = points[1]
    chosen = chosen_feature_sets(points, JOINTS, {k: sets[k] for k in ("F5", "F9")})
    assert chosen.tolist() == ["F9", "F5", "", "F5"]
    assert chosen_feature_sets(points[:, :5], JOINTS[:5], sets).tolist() == [""] * 4


def test_query_tracks_picks_a_complete_set_per_frame_and_flags_gaps(kb):
    rng = np.random.default_rng(0)
    retrievers = {name: Retriever(kb, name) for name in ("F5", "F9", "all")}
    poses = rng.integers(0, len(kb.positions), 6)
    pts = project(kb.positions[poses].astype(np.float64), kb.cameras[[7]])[:, 0]  # (6, 19, 2)
    f5, f9 = joint_columns(retrievers["F5"].joints), joint_columns(retrievers["F9"].joints)
    pts[0, [i for i in range(19) if i not in f5]] = np.nan  # only F5 joints
    pts[1, 0] = np.nan  # pelvis missing: F9 (no pelvis) is the largest complete set
    pts[2, JOINTS.index("head"), 1] = np.nan  # every set needs the head: a gap
    pts[4, [i for i in range(19) if i not in f9]] = np.nan  # only F9 joints
    nb = query_tracks(retrievers, pts, JOINTS, k=4)
    assert list(nb.feature_set) == ["F5", "F9", "", "all", "F9", "all"]
    np.testing.assert_array_equal(nb.valid, [True, True, False, True, True, True])
    np.testing.assert_array_equal(nb.poses[nb.valid, 0], poses[nb.valid])
    np.testing.assert_array_equal(nb.cameras[nb.valid, 0], 7)
    assert np.all(nb.rows[2] == -1) and np.all(nb.poses[2] == -1) and np.all(nb.cameras[2] == -1)
    assert np.all(np.isinf(nb.distances[2]))
    direct = retrievers["F9"].query(pts[[1, 4]][:, f9], k=4)
    np.testing.assert_array_equal(nb.rows[[1, 4]], direct.rows)
    np.testing.assert_allclose(nb.distances[[1, 4]], direct.distances)


def test_query_tracks_checks_its_inputs(kb):
    retrievers = {"F5": Retriever(kb, "F5")}
    with pytest.raises(InputError, match=r"expected points_by_joint of shape \(n_frames, 19, 2\)"):
        query_tracks(retrievers, np.zeros((4, 18, 2)), JOINTS, k=3)
    with pytest.raises(InputError, match=r"expected k between 1 and 28800"):
        query_tracks(retrievers, np.zeros((4, 19, 2)), JOINTS, k=10**6)
    with pytest.raises(InputError, match=r"expected at least one retriever"):
        query_tracks({}, np.zeros((4, 19, 2)), JOINTS, k=3)


@pytest.mark.parametrize(("normalisation", "width"), [("rms", 8), ("centre", 8), ("height", 9)])
def test_feature_basis_keeps_every_distance(normalisation, width):
    rng = np.random.default_rng(0)
    pts = normalize_2d(rng.normal(size=(40, 5, 2)), normalisation).reshape(40, 10)
    basis = feature_basis(5, normalisation)
    assert basis.shape == (10, width)
    np.testing.assert_allclose(basis.T @ basis, np.eye(width), atol=1e-12)
    full = np.linalg.norm(pts[:, None] - pts[None], axis=-1)
    red = pts @ basis
    np.testing.assert_allclose(np.linalg.norm(red[:, None] - red[None], axis=-1), full, atol=1e-12)


def test_tree_input_from_a_memory_mapped_file_or_a_slice_of_it(kb, tmp_path):
    feats = kb.features["F5"]
    np.save(tmp_path / "f.npy", feats)
    mapped = np.load(tmp_path / "f.npy", mmap_mode="r")
    basis = feature_basis(5, "rms")
    want = feats.astype(np.float64) @ basis
    np.testing.assert_allclose(reduced_features(mapped, basis, chunk=1000), want, atol=1e-12)
    np.testing.assert_allclose(reduced_features(mapped[7:], basis, chunk=999), want[7:], atol=1e-12)


def test_query_distances_are_full_width_distances_even_off_the_subspace(kb):
    rng = np.random.default_rng(0)
    r = Retriever(kb, "F5")
    q = rng.normal(size=(4, 10))  # not centred: part of it lies outside the tree's subspace
    nb = r.query_features(q, 3)
    full = np.asarray(kb.features["F5"], dtype=np.float64)[nb.rows]
    np.testing.assert_allclose(nb.distances, np.linalg.norm(full - q[:, None], axis=-1), rtol=1e-6)
    with pytest.raises(InputError, match=r"expected features of shape \(n_frames, 10\), got"):
        r.query_features(q[:, :8], 3)


def test_cached_retriever_writes_the_tree_once_then_loads_it(kb, tmp_path, monkeypatch):
    rng = np.random.default_rng(0)
    view = SimpleNamespace(
        cameras=kb.cameras,
        feature_joints=kb.feature_joints,
        features=kb.features,
        normalisation=kb.normalisation,
        meta={"inputs_digest": "0123456789abcdef0123"},
    )
    built = cached_retriever(view, tmp_path, "F5")
    assert [p.name for p in tmp_path.iterdir()] == ["tree_F5_leaf128_0123456789abcdef.pkl"]
    clear_tree_cache()

    def no_build(*args, **kwargs):
        raise AssertionError("the saved tree should have been loaded")

    monkeypatch.setattr("core.knowledge.retrieval.cKDTree", no_build)
    loaded = cached_retriever(view, tmp_path, "F5")
    pts = rng.normal(size=(6, 5, 2))
    np.testing.assert_array_equal(loaded.query(pts, 8).rows, built.query(pts, 8).rows)
    clear_tree_cache()


def test_tree_rows_are_camera_major_and_map_back_to_kb_rows(kb, tmp_path):
    feats = kb.features["F5"]
    n_cameras = len(kb.cameras)
    n_poses = len(feats) // n_cameras
    basis = feature_basis(5, "rms")
    np.save(tmp_path / "f.npy", feats)
    mapped = np.load(tmp_path / "f.npy", mmap_mode="r")
    want = (feats.astype(np.float64) @ basis).reshape(n_poses, n_cameras, -1)
    for workers in (1, 2):
        got = tree_input(mapped, basis, n_cameras, workers=workers)
        np.testing.assert_allclose(
            got.reshape(n_cameras, n_poses, -1), want.transpose(1, 0, 2), atol=1e-12
        )
    r = Retriever(kb, "F5")
    rows = np.arange(len(feats))
    np.testing.assert_array_equal(r.kb_rows(r.tree_rows(rows)), rows)
    np.testing.assert_allclose(r.tree.data[r.tree_rows(rows)], want.reshape(len(feats), -1))
    # nearest_rows (used by the image solver) answers in knowledge-base rows too
    pose, cam = 37, 5
    query = want[pose, cam][None]
    assert r.nearest_rows(query, 1)[0, 0] == pose * n_cameras + cam


def test_tree_input_rejects_rows_that_are_not_whole_poses(kb):
    with pytest.raises(InputError, match=r"expected a multiple of 7 rows, got"):
        tree_input(kb.features["F5"][:-1], feature_basis(5, "rms"), 7)
