"""Evaluation protocols (core/evaluation/video.py) on a tiny knowledge base: three DeepMimic clips
on a 60 x 45 degree camera grid, and 20 frames of the held-out CMU walk 02_01."""

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from core.errors import InputError
from core.evaluation.video import (
    RetrievalProtocol,
    check_held_out,
    draw_heatmap,
    evaluate_retrieval,
    evaluate_video,
    parse_views,
)
from core.ingest.mocap import load_clip, load_library
from core.knowledge.knowledge_base import KBSettings, build_knowledge_base
from core.solve.config import load_solver_config

DATA = Path(__file__).resolve().parents[2].parent / "shared" / "data"
HELD_OUT = DATA / "cmu_bvh" / "daz" / "02_01.bvh"
KB_CLIPS = ("humanoid3d_walk.txt", "humanoid3d_run.txt", "humanoid3d_jog.txt")
CH4 = replace(load_solver_config("ch4").with_k(64), max_nfev=5)
CH4_F5 = ("head", "left_wrist", "right_wrist", "left_ankle", "right_ankle")


def first_frames(clip, n: int, start: int = 1):
    """The clip cut to n frames (from ``start``: Daz conversions begin with a T-pose)."""
    s = slice(start, start + n)
    return replace(clip, positions=clip.positions[s], global_rotations=clip.global_rotations[s])


@pytest.fixture(scope="module")
def tiny_kb():
    files = [DATA / "deepmimic" / f for f in KB_CLIPS]
    if not all(f.is_file() for f in files) or not HELD_OUT.is_file():
        pytest.skip(f"MoCap data not found under {DATA}")
    clips, skipped = load_library(files)
    assert len(clips) == 3, skipped
    return build_knowledge_base(clips, KBSettings(az_step=60, el_step=45))


@pytest.fixture(scope="module")
def walk(tiny_kb):
    return first_frames(load_clip(HELD_OUT, fps=tiny_kb.settings.fps), 20)


@pytest.fixture(scope="module")
def in_kb_clip(tiny_kb):
    return first_frames(load_clip(DATA / "deepmimic" / KB_CLIPS[0], fps=30.0), 10, start=0)


# --- parse_views ---------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("spec", "n_az", "n_el"),
    [
        ("seed", 37, 10),  # azimuth 0-5-180 x elevation 0-10-90
        ("az0:180:30,el0:90:30", 7, 4),
        ("az0:180:15,el0:90:15", 13, 7),
        ("az30,el15", 1, 1),
        ("az0:90:45,el20", 3, 1),
    ],
)
def test_parse_views_grid_sizes(spec, n_az, n_el):
    views = parse_views(spec)
    assert views.shape == (n_az * n_el, 2)
    assert len(np.unique(views[:, 0])) == n_az
    assert len(np.unique(views[:, 1])) == n_el


def test_parse_views_values_and_order():
    views = parse_views("az0:60:30,el10:20:10")
    # azimuth varies fastest, elevation rows follow each other
    np.testing.assert_array_equal(views, [[0, 10], [30, 10], [60, 10], [0, 20], [30, 20], [60, 20]])
    np.testing.assert_array_equal(parse_views("az30,el15"), [[30.0, 15.0]])


@pytest.mark.parametrize(
    "spec", ["", "az30", "el15,az30", "az0:180,el0:90:10", "azx,el1", "az1,el2,el3", "a30,e15"]
)
def test_parse_views_refuses_bad_specs(spec):
    with pytest.raises(InputError, match="expected views like 'seed'"):
        parse_views(spec)


# --- held-out check ------------------------------------------------------------------------------


def test_check_held_out_refuses_a_clip_in_the_kb(tiny_kb, walk, in_kb_clip):
    check_held_out(tiny_kb, [walk])  # 02_01 is not in the knowledge base: no error
    with pytest.raises(InputError, match=r"expected held-out clips .*humanoid3d_walk"):
        check_held_out(tiny_kb, [walk, in_kb_clip])


def test_evaluate_video_refuses_a_clip_in_the_kb(tiny_kb, in_kb_clip):
    with pytest.raises(InputError, match="expected held-out clips"):
        evaluate_video(tiny_kb, [in_kb_clip], parse_views("az30,el15"), CH4)


def test_evaluate_retrieval_refuses_a_clip_in_the_kb(tiny_kb, in_kb_clip):
    with pytest.raises(InputError, match="expected held-out clips"):
        protocol = RetrievalProtocol(k=16, k_hat=8)
        evaluate_retrieval(tiny_kb, [in_kb_clip], parse_views("az30,el15"), protocol)


# --- evaluate_video ------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def video_result(tiny_kb, walk):
    views = parse_views("az0:30:30,el15")  # 2 views
    return evaluate_video(tiny_kb, [walk], views, CH4, noises=(0.0, 5.0), seed=0)


def test_evaluate_video_rows_and_summary(video_result):
    r = video_result
    assert r["config"] == "ch4"
    assert r["noises"] == [0.0, 5.0]
    assert r["azimuths"] == [0.0, 30.0] and r["elevations"] == [15.0]
    assert len(r["rows"]) == 4  # 1 clip x 2 views x 2 noise levels
    assert set(r["rows"][0]) == {
        "clip",
        "label",
        "azimuth",
        "elevation",
        "noise_px",
        "error_cm",
        "heading_aligned_error_cm",
        "n_frames",
        "residual_px",
        "azimuth_error_deg",
        "elevation_error_deg",
        "fps",
        "baseline_error_cm",
        "baseline_k",
        "baseline_frames",
        "knn_baseline_error_cm",
        "knn_baseline_k",
    }
    row = r["rows"][0]
    assert (row["clip"], row["label"], row["n_frames"]) == ("02_01", "walk", 20)
    # a walk retrieved from three DeepMimic locomotion clips: a few cm, not tens
    assert all(1.0 < x["error_cm"] < 15.0 for x in r["rows"])
    # a walk stays upright: aligning the heading per frame changes little
    # (a least-squares turn can raise the mean distance a little; measured -1.2% to +0.6%)
    assert all(
        0.8 * x["error_cm"] < x["heading_aligned_error_cm"] < 1.05 * x["error_cm"]
        for x in r["rows"]
    )
    assert all(x["fps"] > 0 and np.isfinite(x["residual_px"]) for x in r["rows"])
    # noiseless side-ish views of a walk: the estimated view is within a grid step or so
    assert all(0.0 <= x["elevation_error_deg"] < 30.0 for x in r["rows"])
    assert all(0.0 <= x["azimuth_error_deg"] <= 180.0 for x in r["rows"])
    assert set(r["summary"]) == {"0.0", "5.0"}
    for noise, s in r["summary"].items():
        assert set(s) == {
            "mean_cm",
            "by_label_cm",
            "baseline_mean_cm",
            "baseline_by_label_cm",
            "knn_baseline_mean_cm",
            "knn_baseline_by_label_cm",
            "baseline_k",
            "fps",
        }
        errs = [x["error_cm"] for x in r["rows"] if x["noise_px"] == float(noise)]
        assert s["mean_cm"] == pytest.approx(np.mean(errs))
        assert s["by_label_cm"] == {"walk": pytest.approx(np.mean(errs))}
        base = [x["baseline_error_cm"] for x in r["rows"] if x["noise_px"] == float(noise)]
        assert s["baseline_mean_cm"] == pytest.approx(np.mean(base))
        assert s["baseline_by_label_cm"] == {"walk": pytest.approx(np.mean(base))}


def test_the_baseline_is_the_mean_of_the_neighbours_the_solve_fitted(tiny_kb, walk):
    """Recomputed here without the package's alignment code: each neighbour turned about Z by
    a rotation matrix to the circular mean of its frame's camera azimuths, then averaged."""
    from core.body.canonical import CANONICAL_JOINTS
    from core.evaluation.synthetic import SyntheticConfig, synthesize_tracks
    from core.evaluation.video import normalised_truth
    from core.solve.neighbours import neighbour_mean, retrieve

    row = evaluate_video(tiny_kb, [walk], parse_views("az30,el15"), CH4)["rows"][0]
    synth = SyntheticConfig(joints=CH4_F5, azimuth_deg=30.0, elevation_deg=15.0, fps=walk.fps)
    tracks = synthesize_tracks(walk.positions, CANONICAL_JOINTS, synth)
    nb = retrieve(tiny_kb, tracks, CH4)
    assert nb.valid.all() and row["baseline_frames"] == walk.n_frames
    assert row["baseline_k"] == nb.poses.shape[1] == CH4.k_hat
    truth = normalised_truth(tiny_kb, walk)
    errs = []
    for t in range(walk.n_frames):
        cam_az = np.radians(tiny_kb.cameras[nb.cameras[t], 0])
        centre = np.arctan2(np.sin(cam_az).mean(), np.cos(cam_az).mean())
        pose = np.zeros((len(CANONICAL_JOINTS), 3))
        for p, a in zip(nb.poses[t], cam_az, strict=True):
            c, s = np.cos(centre - a), np.sin(centre - a)
            turn = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
            pose += np.asarray(tiny_kb.positions[p], dtype=np.float64) @ turn.T
        pose /= nb.poses.shape[1]
        errs.append(np.linalg.norm(pose - truth[t], axis=-1).mean())
    assert np.isfinite(row["baseline_error_cm"])
    assert row["baseline_error_cm"] == pytest.approx(100.0 * np.mean(errs), rel=1e-9)
    # a walk among three locomotion clips: the mean of the neighbours is a few cm off, not tens
    assert 1.0 < row["baseline_error_cm"] < 15.0
    # the kNN baseline: the mean of the 256 nearest rows (fewer if the base is smaller), plain kNN
    plain = retrieve(tiny_kb, tracks, replace(CH4, k=256, k_hat=256, use_olng=False))
    assert row["knn_baseline_k"] == plain.poses.shape[1] == 256
    knn = neighbour_mean(tiny_kb, plain.poses, plain.cameras)
    expected = 100.0 * np.linalg.norm(knn - truth, axis=-1).mean()
    assert row["knn_baseline_error_cm"] == pytest.approx(expected, rel=1e-9)


def test_evaluate_video_grid_matches_rows(video_result):
    grid = np.asarray(video_result["grid_cm"])
    assert grid.shape == (2, 1, 2)  # noises x elevations x azimuths
    for row in video_result["rows"]:
        n = video_result["noises"].index(row["noise_px"])
        j = video_result["azimuths"].index(row["azimuth"])
        assert grid[n, 0, j] == pytest.approx(row["error_cm"])


def test_evaluate_video_is_deterministic_without_noise(tiny_kb, walk, video_result):
    again = evaluate_video(tiny_kb, [walk], parse_views("az0,el15"), CH4, seed=1)
    first = video_result["rows"][0]
    assert (first["azimuth"], first["noise_px"]) == (0.0, 0.0)
    assert again["rows"][0]["error_cm"] == pytest.approx(first["error_cm"], rel=1e-9)


# --- evaluate_retrieval --------------------------------------------------------------------------


def test_evaluate_retrieval_rows_and_summary(tiny_kb, walk):
    protocol = RetrievalProtocol(k=32, k_hat=8)
    r = evaluate_retrieval(tiny_kb, [walk], parse_views("az0:30:30,el15"), protocol)
    assert (r["k"], r["k_hat"], r["hit_cm"], r["noise_px"]) == (32, 8, 5.0, 0.0)
    assert len(r["rows"]) == 2
    keys = {"knn_hit", "olng_hit", "oracle_hit", "knn_err_cm", "olng_err_cm"}
    assert keys | {"ms_query_per_frame", "ms_olng_per_frame"} == set(r["summary"]["F5"])
    for row in r["rows"]:
        assert 0.0 <= row["knn_hit"] <= row["oracle_hit"] <= 1.0
        assert 0.0 <= row["olng_hit"] <= row["oracle_hit"]
        assert 0.0 < row["knn_err_cm"] < 50.0 and 0.0 < row["olng_err_cm"] < 50.0


# --- draw_heatmap --------------------------------------------------------------------------------


def test_draw_heatmap_writes_a_readable_png(tmp_path):
    import cv2

    azimuths, elevations = [0.0, 30.0, 60.0], [0.0, 45.0]
    grid = np.array([[1.0, 2.0, 3.0], [4.0, 5.0, np.nan]])
    path = tmp_path / "heat.png"
    draw_heatmap(grid, azimuths, elevations, path, title="test")
    img = cv2.imread(str(path))
    assert img is not None and img.ndim == 3 and img.shape[2] == 3
    cell = 24  # pixels per grid cell, plus margins for labels and the colour legend
    assert img.shape[0] > cell * len(elevations) and img.shape[1] > cell * len(azimuths)
    # the lowest error (elevation 0, azimuth 0: bottom-left cell) is blue, the highest red
    bottom_left = img[30 + cell + cell // 2, 60 + cell // 2]
    top_middle = img[30 + cell // 2, 60 + cell + cell // 2]
    assert bottom_left[0] > bottom_left[2]  # BGR: blue wins
    assert top_middle[2] > top_middle[0]  # red wins


def test_draw_heatmap_refuses_an_unwritable_path(tmp_path):
    with pytest.raises(InputError, match="expected a writable PNG path"):
        draw_heatmap(np.ones((1, 2)), [0.0, 30.0], [0.0], tmp_path / "missing" / "heat.png")


def test_evaluate_video_grid_is_the_mean_over_clips(tiny_kb):
    """Three clips at one view: the grid cell is their plain mean (not a running pairwise one)."""
    clip = load_clip(HELD_OUT, fps=tiny_kb.settings.fps)
    parts = [replace(first_frames(clip, 12, start=s), name=f"part{s}") for s in (1, 30, 60)]
    r = evaluate_video(tiny_kb, parts, parse_views("az30,el15"), CH4)
    errs = [row["error_cm"] for row in r["rows"]]
    assert len(set(errs)) == 3
    assert r["grid_cm"][0][0][0] == pytest.approx(np.mean(errs))
    assert r["summary"]["0.0"]["mean_cm"] == pytest.approx(np.mean(errs))


def test_draw_heatmap_paints_missing_views_grey(tmp_path):
    import cv2

    grid = np.array([[1.0, np.nan, 3.0]])
    path = tmp_path / "heat.png"
    draw_heatmap(grid, [0.0, 30.0, 60.0], [0.0], path)
    img = cv2.imread(str(path))
    cell = 24
    missing = img[30 + cell // 2, 60 + cell + cell // 2]
    lowest = img[30 + cell // 2, 60 + cell // 2]
    np.testing.assert_array_equal(missing, [160, 160, 160])
    assert lowest[0] > 100 and lowest[2] < 50  # the lowest error is blue


# --- the estimated view ------------------------------------------------------------------------


def turned(clip, degrees: float):
    """The clip turned about the vertical axis (positions and joint frames)."""
    from core.body import quaternion as quat

    q = quat.from_axis_angle(np.array([0.0, 0.0, 1.0]), np.radians(degrees))
    return replace(
        clip,
        positions=quat.rotate(q, clip.positions),
        global_rotations=quat.multiply(q, clip.global_rotations),
    )


def test_view_error_is_measured_relative_to_the_figure(tiny_kb, walk, video_result):
    """A figure turned by 60 degrees and filmed from 60 degrees further round gives the same
    image, so the same solve and the same view error; without the heading term in the error the
    turned clip would be off by 60 degrees."""
    r = evaluate_video(tiny_kb, [turned(walk, 60.0)], parse_views("az60,el15"), CH4)["rows"][0]
    first = video_result["rows"][0]  # the walk from azimuth 0, elevation 15, noise 0
    assert (first["azimuth"], first["noise_px"]) == (0.0, 0.0)
    assert r["azimuth_error_deg"] == pytest.approx(first["azimuth_error_deg"], abs=0.5)
    assert r["error_cm"] == pytest.approx(first["error_cm"], rel=0.02)
    assert first["azimuth_error_deg"] < 20.0 and first["elevation_error_deg"] < 20.0


# --- command line --------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def tiny_kb_folder(tmp_path_factory, tiny_kb):
    """The knowledge base of tiny_kb's clips, built and saved by ``python -m core kb build``."""
    from core.cli import main

    out = tmp_path_factory.mktemp("cli") / "kb"
    files = [str(DATA / "deepmimic" / f) for f in KB_CLIPS]
    argv = ["kb", "build", "--mocap", *files, "--out", str(out), "--az-step", "60"]
    assert main(argv + ["--el-step", "45"]) == 0
    return out


def test_cli_evaluate_video_refuses_a_clip_in_the_kb(tiny_kb_folder, tmp_path, capsys):
    from core.cli import main

    capsys.readouterr()
    report = tmp_path / "eval.json"
    argv = ["evaluate", "video", "--kb", str(tiny_kb_folder), "--clips"]
    argv += [str(DATA / "deepmimic" / KB_CLIPS[1]), "--views", "az30,el15", "--json", str(report)]
    assert main(argv + ["--config", "ch4", "--k", "16"]) == 2
    out, err = capsys.readouterr()
    assert out == ""
    assert err.count("\n") == 1
    assert err.startswith("error: expected held-out clips") and "humanoid3d_run" in err
    assert list(tmp_path.iterdir()) == []  # neither the report nor a partial one


def test_cli_evaluate_video_writes_the_report_and_heat_map(tiny_kb_folder, tmp_path, capsys):
    import cv2

    from core.cli import main

    capsys.readouterr()
    report, heat = tmp_path / "eval.json", tmp_path / "heat.png"
    clip = DATA / "deepmimic" / "humanoid3d_dance_a.txt"  # held out: not one of KB_CLIPS
    argv = ["evaluate", "video", "--kb", str(tiny_kb_folder), "--clips", str(clip), "--views"]
    argv += ["az0:90:90,el15", "--config", "ch4", "--k", "16", "--json", str(report)]
    assert main(argv + ["--heatmap", str(heat)]) == 0
    out, err = capsys.readouterr()
    assert err == ""
    summary = json.loads(out)
    saved = json.loads(report.read_text())
    assert saved["summary"] == summary and saved["config"] == "ch4"
    assert [(r["azimuth"], r["elevation"]) for r in saved["rows"]] == [(0.0, 15.0), (90.0, 15.0)]
    assert all(0.0 < r["error_cm"] < 40.0 for r in saved["rows"])
    assert sorted(p.name for p in tmp_path.iterdir()) == ["eval.json", "heat.png"]
    assert cv2.imread(str(heat)).shape[2] == 3


def test_evaluate_video_can_track_another_feature_set(tiny_kb, walk, video_result):
    views = parse_views("az0,el15")
    f14 = evaluate_video(tiny_kb, [walk], views, CH4, tracked="F14")
    assert video_result["tracked"] == "F5" and f14["tracked"] == "F14"
    # this knowledge base has F5 features only: retrieval uses F5, the 2D control all 14 points
    # (measured 13.41 cm as with F5; on out/kb_eval, with F14 features, F14 is 21-26% better)
    assert 0.0 < f14["rows"][0]["error_cm"] < 40.0
    assert np.isfinite(f14["rows"][0]["residual_px"])
    with pytest.raises(InputError, match="expected a feature set of .* to track, got 'F99'"):
        evaluate_video(tiny_kb, [walk], views, CH4, tracked="F99")
