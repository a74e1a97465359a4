"""``python -m core`` for quadrupeds: ``kb build --species dog`` (cached, its species in the
meta), ``synth --species dog``, ``solve video`` and ``evaluate video`` taking the species from the
knowledge base, and the one-line errors for a human track file against a dog knowledge base,
dog tracks against a human one, too few markers and a clip that is not held out. A small
knowledge base of three real MANN clips on a coarse camera grid keeps each test fast."""

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from core.body.canonical import CANONICAL_JOINTS
from core.cli import main
from core.formats.tracks import Tracks, read_tracks, write_tracks
from core.knowledge.knowledge_base import save_knowledge_base
from core.quadruped.evaluation import per_frame_error_cm
from core.quadruped.markers import load_marker_set
from core.quadruped.normalisation import normalise_poses, rotation_z
from core.quadruped.readers import read_quadruped

MANN = Path(__file__).resolve().parents[2].parent / "shared" / "data" / "quadruped" / "mann_dog_bvh"
pytestmark = pytest.mark.skipif(not MANN.is_dir(), reason=f"MANN dog data not found at {MANN}")
KB_CLIPS = ("D1_009_KAN01_002", "D1_010_KAN01_004", "D1_003_KAN01_001", "D1_010_KAN01_003")
HELD_OUT = "D1_010_KAN01_003"  # dog_run02: 102 frames of canter, excluded by clip id


def _run(capsys, *argv: str) -> tuple[int, str, str]:
    capsys.readouterr()
    code = main([str(a) for a in argv])
    out = capsys.readouterr()
    return code, out.out, out.err


@pytest.fixture(scope="module")
def dog_kb(tmp_path_factory) -> Path:
    """A dog knowledge base built by the command line from a folder of four clips, one of them
    held out by ``--exclude``."""
    root = tmp_path_factory.mktemp("dog")
    folder = root / "clips"
    folder.mkdir()
    for name in KB_CLIPS:
        (folder / f"{name}.bvh").symlink_to(MANN / f"{name}.bvh")
    out = root / "dog_kb"
    argv = ["kb", "build", "--species", "dog", "--mocap", folder, "--exclude", HELD_OUT]
    assert main([str(a) for a in argv + ["--az-step", "30", "--el-step", "30", "--out", out]]) == 0
    return out


@pytest.fixture(scope="module")
def dog_tracks(dog_kb, tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("tracks") / "dog_run.json"
    argv = ["synth", "--species", "dog", "--bvh", MANN / f"{HELD_OUT}.bvh", "--az", "15"]
    assert main([str(a) for a in argv + ["--el", "20", "--noise", "1", "--out", path]]) == 0
    return path


def test_kb_build_says_the_species_and_reuses_its_cache(dog_kb, capsys):
    meta = json.loads((dog_kb / "meta.json").read_text())
    assert meta["species"] == "dog"
    assert HELD_OUT not in {c["clip_id"] for c in meta["clips"]} and len(meta["clips"]) == 3
    code, out, _ = _run(
        capsys, "kb", "build", "--species", "dog", "--mocap", dog_kb.parent / "clips",
        "--exclude", HELD_OUT, "--az-step", "30", "--el-step", "30", "--out", dog_kb,
    )  # fmt: skip
    summary = json.loads(out)
    assert code == 0
    assert summary["built"] is False and summary["species"] == "dog"
    assert summary["n_cameras"] == 12 * 4 and summary["n_clips"] == 3
    code, out, _ = _run(capsys, "kb", "info", dog_kb)
    assert code == 0 and json.loads(out)["species"] == "dog"


def test_synth_writes_dog_tracks(dog_tracks):
    t = read_tracks(dog_tracks)
    assert t.marker_set == "dog" and t.joint_names == load_marker_set("dog").markers
    assert t.n_frames == 102 and t.meta["camera"]["azimuth_deg"] == 15.0


def test_solve_video_takes_the_species_from_the_kb(dog_kb, dog_tracks, tmp_path, capsys):
    out = tmp_path / "dog.npz"
    code, text, err = _run(capsys, "solve", "video", "--kb", dog_kb, "--tracks", dog_tracks,
                           "--out", out)  # fmt: skip
    assert code == 0, err
    summary = json.loads(text)
    assert summary["species"] == "dog" and summary["n_solved"] == 102
    with np.load(out) as z:
        positions = z["positions"]
        assert str(z["species"]) == "dog" and positions.shape == (102, 17, 3)
    clip = read_quadruped(MANN / f"{HELD_OUT}.bvh")
    truth = normalise_poses(clip.positions, load_marker_set("dog"))[0]
    error = per_frame_error_cm(positions, truth).mean()
    assert error < 8.0  # a canter seen from 15 degrees off the side, 1 px noise


def _with_known(dog_tracks: Path, path: Path, frame: int, scale: float = 1.0):
    """The dog track file with the truth's pose at ``frame`` known, in a world where the
    synthetic camera (azimuth 15) sits at azimuth 15 and the withers at (1, 2, 0.5) m."""
    t = read_tracks(dog_tracks)
    clip = read_quadruped(MANN / f"{HELD_OUT}.bvh")
    truth = normalise_poses(clip.positions, load_marker_set("dog"))[0]
    world = scale * (
        np.einsum("ij,mj->mi", rotation_z(np.radians(-15.0)), truth[frame]) + [1, 2, 0.5]
    )
    write_tracks(path, replace(t, known_frames=(frame,), known_positions=world[None]))
    return truth, world


def test_solve_video_writes_the_world_motion_and_keeps_a_known_pose(
    dog_kb, dog_tracks, tmp_path, capsys
):
    truth, world = _with_known(dog_tracks, tmp_path / "dog_known.json", 50)
    out = tmp_path / "dog.npz"
    tracks = tmp_path / "dog_known.json"
    code, text, err = _run(capsys, "solve", "video", "--kb", dog_kb, "--tracks", tracks,
                           "--out", out, "--focal-px", "2000")  # fmt: skip
    assert code == 0, err
    summary = json.loads(text)
    assert summary["n_known"] == 1 and summary["n_solved"] == 102
    with np.load(out) as z:
        assert z["world_positions"].shape == (102, 17, 3) and z["root_trajectory"].shape == (102, 3)
        assert z["known_frames"].tolist() == [50]
        np.testing.assert_allclose(z["positions"][50], truth[50], atol=1e-9)
        np.testing.assert_allclose(z["world_positions"][50], world, atol=1e-6)
        withers = load_marker_set("dog").markers.index("withers")
        np.testing.assert_allclose(z["world_positions"][:, withers], z["root_trajectory"])
        assert np.isfinite(z["residual_px"]).all()


def test_a_wrong_known_pose_in_a_dog_track_file_is_one_clear_error(
    dog_kb, dog_tracks, tmp_path, capsys
):
    human = json.loads(dog_tracks.read_text())
    human["known_3d"] = {"joints": list(CANONICAL_JOINTS), "frames": [3],
                         "points": [[[0.1 * i, 0.0, 1.0] for i in range(19)]]}  # fmt: skip
    (tmp_path / "human_known.json").write_text(json.dumps(human))
    _with_known(dog_tracks, tmp_path / "cm_known.json", 50, scale=100.0)
    for name, message in (
        ("human_known.json", "expected 'known_3d' joints to be all 17 markers of the set, got"),
        ("cm_known.json", "cm_known.json: known frame 50: expected known_3d points in metres"),
    ):
        code, _, err = _run(capsys, "solve", "video", "--kb", dog_kb, "--tracks",
                            tmp_path / name, "--out", tmp_path / "r.npz")  # fmt: skip
        assert code == 2 and err.count("\n") == 1 and name in err and message in err, err
        assert not (tmp_path / "r.npz").exists()


def _human_tracks(path: Path) -> Path:
    points = np.random.default_rng(0).uniform(100, 600, size=(4, 5, 2))
    names = ("head", "left_wrist", "right_wrist", "left_ankle", "right_ankle")
    write_tracks(path, Tracks(points, names, 30.0, (1280, 720)))
    return path


def test_a_human_track_file_against_a_dog_kb_is_one_clear_error(dog_kb, tmp_path, capsys):
    tracks = _human_tracks(tmp_path / "person.json")
    out = tmp_path / "r.npz"
    code, text, err = _run(capsys, "solve", "video", "--kb", dog_kb, "--tracks", tracks,
                           "--out", out)  # fmt: skip
    assert code == 2 and text == "" and not out.exists()
    assert err.count("\n") == 1
    assert "person.json: expected marker_set 'dog' (the species of the knowledge base" in err
    assert "got 'human' tracks" in err


def test_dog_tracks_against_a_human_kb_are_one_clear_error(solver_kb, dog_tracks, tmp_path, capsys):
    human = tmp_path / "human_kb"
    save_knowledge_base(solver_kb, human)
    code, _, err = _run(capsys, "solve", "video", "--kb", human, "--tracks", dog_tracks,
                        "--out", tmp_path / "r.npz")  # fmt: skip
    assert code == 2 and err.count("\n") == 1
    assert "dog_run.json: expected marker_set 'human'" in err and "got 'dog' tracks" in err


def test_too_few_markers_and_a_bvh_are_refused(dog_kb, dog_tracks, tmp_path, capsys):
    full = read_tracks(dog_tracks)
    few = tmp_path / "few.json"
    write_tracks(few, full.select(("head", "withers", "left_front_paw")))
    code, _, err = _run(capsys, "solve", "video", "--kb", dog_kb, "--tracks", few,
                        "--out", tmp_path / "r.npz")  # fmt: skip
    assert code == 2 and err.count("\n") == 1
    assert "few.json: expected tracks of the dog feature set F5" in err
    assert "missing ['right_front_paw', 'left_hind_paw', 'right_hind_paw']" in err
    code, _, err = _run(capsys, "solve", "video", "--kb", dog_kb, "--tracks", dog_tracks,
                        "--out", tmp_path / "r.npz", "--bvh", tmp_path / "r.bvh")  # fmt: skip
    assert code == 2 and "expected no --bvh with the quadruped knowledge base" in err
    assert not (tmp_path / "r.npz").exists()


def test_evaluate_video_prints_solve_and_baseline_per_gait(dog_kb, tmp_path, capsys):
    report, png = tmp_path / "eval.json", tmp_path / "heat.png"
    code, text, err = _run(
        capsys, "evaluate", "video", "--kb", dog_kb, "--clips", MANN / f"{HELD_OUT}.bvh",
        "--views", "az0:90:90,el0:30:30", "--frames", "60", "--json", report, "--heatmap", png,
    )  # fmt: skip
    assert code == 0, err
    summary = json.loads(text)
    assert summary["all"]["frames"] == 60 * 4
    assert summary["canter"]["frames"] > 0
    for g in ("all", "canter"):
        assert 0 < summary[g]["solve_cm"] < summary[g]["baseline_cm"]
        gain = 1 - summary[g]["solve_cm"] / summary[g]["baseline_cm"]
        assert summary[g]["gain"] == pytest.approx(gain)
    assert 0 < summary["all"]["root_cm"] < 50.0  # the withers path's error, next to the pose's
    rows = json.loads(report.read_text())["rows"]
    assert {(r["azimuth"], r["elevation"]) for r in rows} == {(0, 0), (90, 0), (0, 30), (90, 30)}
    assert all(r["camera_distance_m"] >= 10.0 and r["root_cm"] > 0 for r in rows)
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_evaluate_video_refuses_a_clip_of_the_kb(dog_kb, tmp_path, capsys):
    code, _, err = _run(
        capsys, "evaluate", "video", "--kb", dog_kb, "--clips", MANN / "D1_003_KAN01_001.bvh",
        "--views", "az0,el0", "--frames", "5", "--json", tmp_path / "e.json",
    )  # fmt: skip
    assert code == 2 and "expected held-out clips outside the knowledge base" in err
    assert "D1_003_KAN01_001" in err and not (tmp_path / "e.json").exists()
    code, _, err = _run(
        capsys, "evaluate", "video", "--kb", dog_kb, "--clips", MANN / f"{HELD_OUT}.bvh",
        "--views", "az0,el100", "--json", tmp_path / "e.json",
    )  # fmt: skip
    assert code == 2 and "expected elevations within +-90 degrees in --views" in err
