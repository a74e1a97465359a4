"""``python -m core tracks import`` (COCO, BlazePose, OpenPose -> a track file with per-point
weights), and the weights of a file reaching ``solve image --robust`` and ``solve video``."""

import json
from pathlib import Path

import numpy as np
import pytest

from core.body.canonical import CANONICAL_JOINTS
from core.body.projection import camera_axes
from core.cli import main
from core.evaluation.corruption import body_height
from core.evaluation.metrics import rec_err
from core.evaluation.synthetic import SyntheticConfig, synthesize_tracks
from core.evaluation.video import normalised_truth
from core.formats.tracks import Tracks, read_tracks, write_tracks
from core.ingest.mocap import load_clip, load_library
from core.knowledge.features import load_feature_sets
from core.knowledge.knowledge_base import KBSettings, build_knowledge_base, save_knowledge_base

from .conftest import FIRST, HELD_OUT
from .hostile_data import blazepose_csv, coco_results, needs_data, openpose_frames, write_openpose

pytestmark = needs_data
DATA = Path(__file__).resolve().parents[2].parent / "shared" / "data"
F14 = load_feature_sets()["F14"]
ROBUST_SETS = ("F5", "F14", "upper14", "lower14", "left14", "right14")
LEFT_ARM = ("left_shoulder", "left_elbow", "left_wrist")


def _run(capsys, argv):
    capsys.readouterr()
    code = main(argv)
    out, err = capsys.readouterr()
    return code, out, err


def test_import_writes_a_track_file_with_the_confidences(tmp_path, capsys):
    results = coco_results(5)
    source = tmp_path / "results.json"
    source.write_text(json.dumps(results))
    out = tmp_path / "walk.tracks.json"
    argv = ["tracks", "import", str(source), "--out", str(out), "--image-size", "1280", "720"]
    code, stdout, stderr = _run(capsys, argv + ["--fps", "25"])
    assert (code, stderr) == (0, "")
    summary = json.loads(stdout)
    assert (summary["source"], summary["model"], summary["n_frames"]) == ("coco", "COCO-17", 5)
    assert summary["joints"] == [n for n in CANONICAL_JOINTS if n in F14]
    tracks = read_tracks(out)
    assert tracks.fps == 25.0 and tracks.weights.shape == (5, 14)
    v = np.array([r["keypoints"] for r in results]).reshape(5, 17, 3)[..., 2]
    assert summary["mean_weight"] == pytest.approx(np.mean(tracks.weights), abs=1e-4)
    head = tracks.joint_names.index("head")
    np.testing.assert_array_equal(tracks.weights[:, head], v[:, 0])  # the nose's score


def test_import_of_openpose_and_a_csv_without_size(tmp_path, capsys):
    folder = write_openpose(tmp_path / "op", openpose_frames(3))
    out = tmp_path / "op.tracks.json"
    argv = ["tracks", "import", str(folder), "--out", str(out), "--image-size", "1280", "720"]
    code, stdout, _ = _run(capsys, argv)
    assert code == 0 and json.loads(stdout)["model"] == "BODY_25"
    assert read_tracks(out).weights[0, 0] == pytest.approx(0.9)
    csv = tmp_path / "pose.csv"
    csv.write_text(blazepose_csv(2))
    bad = tmp_path / "pose.tracks.json"
    code, stdout, stderr = _run(capsys, ["tracks", "import", str(csv), "--out", str(bad)])
    assert (code, stdout) == (2, "")
    assert stderr.count("\n") == 1 and "expected the image size for normalised BlazePose" in stderr
    assert not bad.exists()


@pytest.fixture(scope="module")
def robust(tmp_path_factory) -> tuple[Path, np.ndarray]:
    """DeepMimic walk and run with F14 and the 14-joint ch. 7 sets, saved; and the held-out
    walk's poses normalised like its poses."""
    clips, _ = load_library([DATA / "deepmimic" / f"humanoid3d_{m}.txt" for m in ("walk", "run")])
    kb = build_knowledge_base(clips, KBSettings(az_step=30, el_step=15, features=ROBUST_SETS))
    folder = tmp_path_factory.mktemp("kb") / "kb"
    save_knowledge_base(kb, folder)
    return folder, normalised_truth(kb, load_clip(HELD_OUT))[[10, 30, 50]]


def _photos(tmp_path, truth, weights_of_arm: float | None, missing_arm: bool = False) -> Path:
    """Three held-out poses (F14) seen from three azimuths, the left arm moved by 30 % of the
    body height; the arm's weights ``weights_of_arm`` (None: no weights in the file) or the arm
    missing."""
    idx = [CANONICAL_JOINTS.index(j) for j in F14]
    arm = [F14.index(j) for j in LEFT_ARM]
    points = np.empty((len(truth), 14, 2))
    for i, pose in enumerate(truth):
        up = 300.0 * pose[idx] @ camera_axes(40.0 + 60 * i, 15.0).T + [640.0, 360.0]
        up[arm] += 0.3 * 300.0 * body_height(pose) * np.array([0.8, -0.6])
        points[i] = up
    points[..., 1] = 720.0 - points[..., 1]  # pixels, y down
    if missing_arm:
        points[:, arm] = np.nan
    weights = None
    if weights_of_arm is not None:
        weights = np.ones((len(truth), 14))
        weights[:, arm] = weights_of_arm
    path = tmp_path / f"photos_{weights_of_arm}_{missing_arm}.json"
    write_tracks(path, Tracks(points, F14, 30.0, (1280, 720), weights=weights))
    return path


def _solve_image(capsys, kb, joints, out):
    argv = ["solve", "image", "--robust", "--kb", str(kb), "--joints", str(joints)]
    code, _, stderr = _run(capsys, argv + ["--out", str(out)])
    assert (code, stderr) == (0, ""), stderr
    with np.load(out) as z:
        return z["normalised"]


def test_solve_image_robust_takes_the_weights_of_the_file(robust, tmp_path, capsys):
    kb, truth = robust
    plain = _solve_image(capsys, kb, _photos(tmp_path, truth, None), tmp_path / "a.npz")
    low = _solve_image(capsys, kb, _photos(tmp_path, truth, 0.05), tmp_path / "b.npz")
    zero = _solve_image(capsys, kb, _photos(tmp_path, truth, 0.0), tmp_path / "c.npz")
    gone = _solve_image(capsys, kb, _photos(tmp_path, truth, None, True), tmp_path / "d.npz")
    # weight 0 is "not given": exactly the solve without those joints
    np.testing.assert_allclose(zero, gone, atol=1e-9)
    assert np.abs(low - plain).max() > 1e-3  # the weights reach the solve
    # on this two-clip knowledge base the robust solve (method "limbs") judges the arm wrong
    # and drops it (weights 1); at 0.05 the arm is below the preset's retrieval_min_confidence
    # and left out of the retrieval, and weighs ~nothing in the lift: measured rec_err 0.280
    # (weights 1), 0.291 (arm 0.05; 0.379 while it entered the retrieval), 0.280 (arm 0)
    errors = [rec_err(x, truth).mean() for x in (plain, low, zero)]
    assert max(errors) - min(errors) < 0.05, errors


def test_solve_video_takes_the_weights_of_the_file(solver_kb, tmp_path, capsys):
    folder = tmp_path / "kb"
    save_knowledge_base(solver_kb, folder)
    clip = load_clip(HELD_OUT)
    positions = clip.positions[FIRST : FIRST + 40]
    tracks = synthesize_tracks(
        positions, CANONICAL_JOINTS, SyntheticConfig(azimuth_deg=35.0, elevation_deg=20.0)
    )
    truth = normalised_truth(solver_kb, clip)[FIRST : FIRST + 40]
    points = np.array(tracks.points)
    wrist = tracks.joint_names.index("left_wrist")
    points[:, wrist] += [60.0, -40.0]  # a wrong wrist all along
    errors = {}
    for w in (1.0, 0.02):
        weights = np.ones(points.shape[:2])
        weights[:, wrist] = w
        path = tmp_path / f"walk_{w}.json"
        write_tracks(path, Tracks(points, tracks.joint_names, 30.0, (1280, 720), weights=weights))
        out = tmp_path / f"walk_{w}.npz"
        argv = ["solve", "video", "--kb", str(folder), "--tracks", str(path), "--out", str(out)]
        code, _, stderr = _run(capsys, argv + ["--k", "256"])
        assert (code, stderr) == (0, "")
        with np.load(out) as z:
            errors[w] = 100 * np.linalg.norm(z["normalised"] - truth, axis=-1).mean()
    # measured: 5.36 cm with the wrong wrist at full weight, 5.28 at 0.02 (2.71 without it)
    assert errors[0.02] < errors[1.0], errors
