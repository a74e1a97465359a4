"""Re-detection with binaries from retrieved poses (seed ch. 7.4.3): the binaries, the
re-detection on a real held-out LSP image, clicked joints, the iteration and its CLI."""

import dataclasses
import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from core.cli import main
from core.detect.joints import CANONICAL_OF_LSP, detect_canonical
from core.detect.lsp import LSP_JOINTS, PARENTS, read_lsp
from core.detect.model import load_model
from core.detect.redetect import LSP_BONE_SCALE, redetect_canonical, tree_from_poses
from core.errors import InputError
from core.ingest.mocap import load_library
from core.knowledge.knowledge_base import KBSettings, build_knowledge_base, save_knowledge_base
from core.solve.config import load_robust_image_config
from core.solve.redetection import solve_image_redetected

DATA = Path(__file__).resolve().parents[2].parent / "shared" / "data"
LSP = DATA / "images2d" / "lsp_subset"
IMAGE = 305  # held out (300..399); the detector puts the left ankle 158 px off, the left wrist 80
SETS = ("F14", "upper14", "lower14", "left14", "right14")


def test_binaries_from_poses_by_hand():
    # a chain 0 <- 1 <- 2 (grid cells, (row, col)); three poses, the third of double weight
    cells = np.array(
        [
            [[0.0, 0.0], [2.0, 0.0], [2.0, 4.0]],
            [[1.0, 1.0], [5.0, 1.0], [5.0, 3.0]],
            [[0.0, 0.0], [3.0, 3.0], [3.0, 6.0]],
        ]
    )
    tree = tree_from_poses(cells, np.array([1.0, 1.0, 2.0]), np.array([-1, 0, 1]), 0.5)
    # joint 1 from 0: offsets (2, 0), (4, 0), (3, 3) weighted 1/4, 1/4, 1/2 -> mean (3, 1.5);
    # variances ((1 + 1 + 0) / 4, (2.25 + 2.25 + 2 x 2.25) / 4) = (0.5, 2.25), + 0.5
    np.testing.assert_allclose(tree.means[1, 0], [3.0, 1.5])
    np.testing.assert_allclose(tree.precisions[1, 0], [1 / 1.0, 1 / 2.75])
    # joint 2 from 1: (0, 4), (0, 2), (0, 3) -> mean (0, 3), variances (0, 0.5) + 0.5
    np.testing.assert_allclose(tree.means[2, 0], [0.0, 3.0])
    np.testing.assert_allclose(tree.precisions[2, 0], [2.0, 1.0])
    assert tree.log_weights.shape == (3, 1) and np.all(tree.log_weights == 0.0)
    # a bone scale stretches a joint's offsets (mean and spread) from its parent
    scaled = tree_from_poses(cells, np.array([1.0, 1.0, 2.0]), np.array([-1, 0, 1]), 0.5,
                             np.array([1.0, 2.0, 1.0]))  # fmt: skip
    np.testing.assert_allclose(scaled.means[1, 0], [6.0, 3.0])
    np.testing.assert_allclose(scaled.precisions[1, 0], [1 / 2.5, 1 / 9.5])
    np.testing.assert_allclose(scaled.means[2, 0], tree.means[2, 0])
    with pytest.raises(InputError, match=r"expected 3 weights >= 0, not all 0"):
        tree_from_poses(cells, np.zeros(3), np.array([-1, 0, 1]), 0.5)
    with pytest.raises(InputError, match=r"expected finite pose cells of shape \(K, 3, 2\)"):
        tree_from_poses(cells[:, :2], np.ones(3), np.array([-1, 0, 1]), 0.5)


@pytest.fixture(scope="module")
def photo():
    """A held-out LSP image, its detection and its annotation (LSP order)."""
    if not LSP.is_dir():
        pytest.skip(f"LSP images not found under {LSP}")
    lsp = read_lsp(LSP)
    assert IMAGE in range(*load_model().metadata["held_out_indices"])
    assert lsp.visible[IMAGE].all()
    image = cv2.imread(str(lsp.images[IMAGE]), cv2.IMREAD_COLOR)
    return image, detect_canonical(image), lsp.joints[IMAGE]


def _truth_poses(found, truth: np.ndarray, rng, k: int = 16) -> np.ndarray:
    """k canonical-skeleton 2D poses around the annotation (LSP's bones divided by
    LSP_BONE_SCALE, the inverse of what re-detection applies), canonical order."""
    canon = np.zeros_like(truth)
    for j in load_model().tree.order:
        p = PARENTS[j]
        canon[j] = truth[j] if p < 0 else canon[p] + (truth[j] - truth[p]) / LSP_BONE_SCALE[j]
    order = [found.joint_names.index(CANONICAL_OF_LSP[n]) for n in LSP_JOINTS]
    poses = np.zeros((k, 14, 2))
    poses[:, order] = canon + rng.normal(scale=2.0, size=(k, 14, 2))
    return poses


def test_redetection_with_binaries_on_the_truth_moves_wrong_joints_to_it(photo):
    _, found, truth = photo
    order = [found.joint_names.index(CANONICAL_OF_LSP[n]) for n in LSP_JOINTS]
    poses = _truth_poses(found, truth, np.random.default_rng(0))
    again = redetect_canonical(found, poses, np.ones(len(poses)))
    before = np.linalg.norm(found.positions[order] - truth, axis=1)
    after = np.linalg.norm(again.positions[order] - truth, axis=1)
    ankle = LSP_JOINTS.index("left_ankle")
    # measured: the left ankle 158 -> 4 px, every joint within 6 px
    assert before[ankle] > 100.0 and after[ankle] < 15.0, (before, after)
    assert after.max() < 20.0 and after.mean() < 0.3 * before.mean(), (before, after)
    assert np.all((again.relative >= 0) & (again.relative <= 1))
    assert again.detection is found.detection


def test_clicked_joints_stay_where_they_are(photo):
    _, found, truth = photo
    order = [found.joint_names.index(CANONICAL_OF_LSP[n]) for n in LSP_JOINTS]
    poses = _truth_poses(found, truth, np.random.default_rng(1))
    wrist = found.joint_names.index("left_wrist")
    points = found.positions.copy()
    # the user's click: near the truth (the detector's is 80 px off), between grid cells
    points[wrist] = truth[order.index(wrist)] + [1.3, -0.7]
    clicked = np.zeros(14, bool)
    clicked[wrist] = True
    again = redetect_canonical(found, poses, np.ones(len(poses)), clicked, points)
    np.testing.assert_array_equal(again.positions[wrist], points[wrist])
    assert again.confidence[wrist] == 1.0 and again.relative[wrist] == 1.0
    # the rest still comes to the truth (a click far from it would drag the tree with it)
    after = np.linalg.norm(again.positions[order] - truth, axis=1)
    assert after.max() < 20.0, after
    with pytest.raises(InputError, match=r"expected poses of shape \(K, 14, 2\)"):
        redetect_canonical(found, poses[:, :5], np.ones(len(poses)))


@pytest.fixture(scope="module")
def small_kb(tmp_path_factory):
    """DeepMimic walk and run with F14 and the 14-joint ch. 7 sets, also saved."""
    clips, _ = load_library([DATA / "deepmimic" / f"humanoid3d_{m}.txt" for m in ("walk", "run")])
    kb = build_knowledge_base(clips, KBSettings(az_step=30, el_step=15, features=SETS))
    folder = tmp_path_factory.mktemp("kb") / "kb"
    save_knowledge_base(kb, folder)
    return kb, folder


def test_the_iteration_redetects_and_keeps_clicks(photo, small_kb):
    _, found, _ = photo
    kb, _ = small_kb
    points = found.positions.copy()
    head = found.joint_names.index("head")
    points[head] += [5.0, 5.0]
    clicked = np.zeros(14, bool)
    clicked[head] = True
    config = dataclasses.replace(load_robust_image_config(), redetections=1)
    r = solve_image_redetected(kb, found, points_px=points, clicked=clicked, config=config)
    assert len(r.poses) == len(r.detections) == 2  # one re-detection: two iterations
    assert r.pose is r.poses[-1] and r.pose.kept_projected.shape == (64, 14, 2)
    for d in r.detections:
        np.testing.assert_array_equal(d.positions[head], points[head])
        assert d.relative[head] == 1.0
    moved = np.linalg.norm(r.detections[1].positions - r.detections[0].positions, axis=1)
    assert moved.max() > 4.0  # at least one joint re-detected one grid cell away or more
    assert set(r.stage_seconds) == {"solve", "redetect"} and r.stage_seconds["redetect"] > 0
    with pytest.raises(InputError, match=r"expected a position for every clicked joint"):
        solve_image_redetected(kb, found, points_px=np.full((14, 2), np.nan), clicked=clicked)


def test_cli_solve_image_detect(photo, small_kb, tmp_path, capsys):
    image, _, _ = photo
    _, folder = small_kb
    path = tmp_path / "photo.png"
    cv2.imwrite(str(path), image)
    out = tmp_path / "pose.npz"
    argv = ["solve", "image", "--kb", str(folder), "--detect", str(path), "--out", str(out)]
    assert main(argv + ["--redetect", "1"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["n_images"] == 1 and summary["redetections"] == 1
    with np.load(out) as z:
        assert z["positions"].shape == (1, 19, 3)
        assert z["detected_px"].shape == (1, 2, 14, 2)  # the detection and the re-detection
        assert np.isfinite(z["detected_px"]).all()
    assert main(argv) == 0  # the preset: no re-detection
    assert json.loads(capsys.readouterr().out)["redetections"] == 0
    with np.load(out) as z:
        assert z["detected_px"].shape == (1, 1, 14, 2)
    missing = tmp_path / "none.png"
    assert main(["solve", "image", "--kb", str(folder), "--detect", str(missing),
                 "--out", str(tmp_path / "x.npz")]) == 2  # fmt: skip
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "none.png" in err and not (tmp_path / "x.npz").exists()
