"""The batch command ``pose_from_video/cli.py reconstruct``: as a script (a subprocess with the
bpy module, exactly as documented) and in-process through ``cli.main``.

Inputs: flat PNG frames with synthetic tracks of a held-out CMU walk (``helpers_result``), or a
rendered video of the walk whose first-frame marker positions come from the truth
(``helpers_render``). The knowledge base is the session's DeepMimic one (``kb_cache``).
"""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from tests.blender.helpers_render import RenderSettings, render_figure_video
from tests.blender.helpers_result import (
    F5,
    LIBRARY,
    N_FRAMES,
    kb_cache,  # noqa: F401 (fixture)
    result_fcurves,
    synthetic_tracks,
    write_frames,
)

ROOT = Path(__file__).resolve().parents[2]
SCRIPT = ROOT / "pose_from_video" / "cli.py"
FAST = ["--preset", "ch4", "--k", "64"]
N_RENDERED = 20


@pytest.fixture(scope="module")
def saved_kb(kb_cache) -> Path:  # noqa: F811 (fixture)
    """The session knowledge base's folder: a saved KB for ``--kb``."""
    from pose_from_video.video import kb

    return kb.kb_folder(kb_cache, [LIBRARY], kb.kb_settings())


@pytest.fixture(scope="module")
def frames_and_tracks(tmp_path_factory) -> tuple[Path, Path]:
    """(first PNG of N_FRAMES grey frames, their synthetic tracks JSON)."""
    from core.formats.tracks import write_tracks

    folder = tmp_path_factory.mktemp("frames")
    first = write_frames(folder / "frames", N_FRAMES)
    write_tracks(folder / "tracks.json", synthetic_tracks())
    return first, folder / "tracks.json"


@pytest.fixture(scope="module")
def video(tmp_path_factory):
    return render_figure_video(
        tmp_path_factory.mktemp("video"), RenderSettings(n_frames=N_RENDERED)
    )


def _write_markers(path: Path, video, frame: int = 0) -> Path:
    from core.formats.markers import Markers, write_markers

    write_markers(path, Markers(frame, video.joint_names, video.points[frame], video.image_size))
    return path


def _result(blend: Path):
    """Open ``blend``; its one result armature and its one Movie Clip."""
    import bpy

    from pose_from_video import armature

    bpy.ops.wm.open_mainfile(filepath=str(blend))
    results = [o for o in bpy.data.objects if armature.is_result_armature(o)]
    assert len(results) == 1, [o.name for o in bpy.data.objects]
    assert len(bpy.data.movieclips) == 1
    return results[0], bpy.data.movieclips[0]


def _keyed_frames(obj) -> np.ndarray:
    fcurves = result_fcurves(obj)
    counts = {len(f.keyframe_points) for f in fcurves}
    assert len(counts) == 1, counts
    co = np.empty(2 * len(fcurves[0].keyframe_points), np.float32)
    fcurves[0].keyframe_points.foreach_get("co", co)
    return co[::2]


def test_script_reconstructs_from_tracks_into_a_blend_and_bvh(
    frames_and_tracks,
    kb_cache,  # noqa: F811 (fixture)
    tmp_path,
):
    """Run as documented (python pose_from_video/cli.py ...), the KB from --mocap's cache."""
    from core.ingest.bvh import read_bvh

    first, tracks = frames_and_tracks
    out, bvh = tmp_path / "result.blend", tmp_path / "result.bvh"
    command = [sys.executable, str(SCRIPT), "reconstruct", "--clip", str(first)]
    command += ["--tracks", str(tracks), "--mocap", str(LIBRARY), "--kb-cache", str(kb_cache)]
    command += ["--out", str(out), "--bvh", str(bvh), *FAST]
    done = subprocess.run(command, capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    summary = json.loads(done.stdout)  # stdout holds the summary only
    assert summary["n_frames"] == N_FRAMES and summary["joints"] == list(F5)
    assert summary["preset"] == "ch4" and summary["k"] == 64
    assert "pose_from_video: solving 30 frames" in done.stderr

    obj, clip = _result(out)
    assert len(obj.data.bones) == 19
    np.testing.assert_allclose(_keyed_frames(obj), np.arange(1, N_FRAMES + 1))
    assert obj.animation_data.action.name.startswith("PoseFromVideo")
    assert sorted(t.name for t in clip.tracking.tracks) == sorted(F5)
    assert bvh.is_file() and read_bvh(bvh).n_frames == N_FRAMES


def test_markers_are_tracked_by_blender_then_solved(video, saved_kb, tmp_path, capsys):
    """--markers on frame 0 of a rendered clip: Blender's tracker follows them over the clip."""
    from pose_from_video import armature, cli
    from pose_from_video.video import bridge

    markers = _write_markers(tmp_path / "markers.json", video)
    out = tmp_path / "result.blend"
    argv = ["reconstruct", "--clip", str(video.first_frame), "--markers", str(markers)]
    assert cli.main([*argv, "--kb", str(saved_kb), "--out", str(out), *FAST]) == 0
    err = capsys.readouterr().err
    assert f"tracking 5 markers {N_RENDERED - 1} frames forwards" in err

    obj, clip = _result(out)
    np.testing.assert_allclose(_keyed_frames(obj), np.arange(1, N_RENDERED + 1))
    tracks = bridge.tracks_from_clip(clip, video.joint_names, fps=video.fps)
    errors = np.linalg.norm(tracks.points - video.points, axis=-1)
    good = np.where(np.isfinite(errors), errors, np.inf) < 2.0
    assert good.mean() >= 0.8, f"{good.mean():.0%} of marker-frames within 2 px"
    assert np.isfinite(armature.result_from_armature(obj).residual_px).all()


def test_markers_on_a_middle_frame_are_tracked_both_ways(video, saved_kb, tmp_path, capsys):
    from pose_from_video import cli
    from pose_from_video.video import bridge

    middle = N_RENDERED // 2
    markers = _write_markers(tmp_path / "markers.json", video, frame=middle)
    out = tmp_path / "result.blend"
    argv = ["reconstruct", "--clip", str(video.first_frame), "--markers", str(markers)]
    assert cli.main([*argv, "--kb", str(saved_kb), "--out", str(out), *FAST]) == 0
    err = capsys.readouterr().err
    assert f"{N_RENDERED - 1 - middle} frames forwards" in err
    assert f"{middle} frames backwards" in err
    _, clip = _result(out)
    tracks = bridge.tracks_from_clip(clip, video.joint_names, fps=video.fps)
    head = video.joint_names.index("head")
    assert np.isfinite(tracks.points[[0, -1], head]).all()  # both ends reached
    assert np.linalg.norm(tracks.points[:, head] - video.points[:, head], axis=-1).max() < 2.0


def _fails(argv: list[str], capsys, match: str, code: int = 2) -> None:
    from pose_from_video import cli

    assert cli.main(argv) == code
    err = capsys.readouterr().err.strip().splitlines()
    assert err and err[-1].startswith("error: "), err
    assert len([line for line in err if line.startswith("error")]) == 1, err
    assert match in err[-1], err[-1]


@pytest.fixture
def base(frames_and_tracks, saved_kb, tmp_path) -> dict:
    first, tracks = frames_and_tracks
    return {
        "clip": str(first),
        "tracks": str(tracks),
        "kb": str(saved_kb),
        "out": str(tmp_path / "result.blend"),
    }


def _argv(**options) -> list[str]:
    argv = ["reconstruct"]
    for key, value in options.items():
        if value is not None:
            argv += [f"--{key}", value]
    return argv


def test_missing_files_fail_with_one_line(base, tmp_path, capsys):
    _fails(_argv(**{**base, "clip": "nowhere.mp4"}), capsys, "expected an existing video file")
    _fails(
        _argv(**{**base, "tracks": str(tmp_path / "no.json")}),
        capsys,
        "expected an existing tracks file",
    )
    _fails(
        _argv(**{**base, "kb": str(tmp_path)}),
        capsys,
        "expected a knowledge-base folder with meta.json",
    )
    _fails(
        _argv(**{**base, "out": str(tmp_path / "no" / "r.blend")}),
        capsys,
        "no/r.blend: expected an existing folder",
    )
    assert not (tmp_path / "result.blend").exists()


def test_unreadable_video_fails(base, tmp_path, capsys):
    junk = tmp_path / "clip.mp4"
    junk.write_bytes(b"not a video at all\n" * 10)
    _fails(_argv(**{**base, "clip": str(junk)}), capsys, "expected a video Blender can read")
    assert not (tmp_path / "result.blend").exists()


def test_bad_markers_json_fails(base, tmp_path, capsys):
    bad = tmp_path / "markers.json"
    bad.write_text('{"format": "pose_from_video.markers/1", "frame": 0,')
    _fails(
        _argv(**{**base, "tracks": None, "markers": str(bad)}),
        capsys,
        "expected JSON, got a syntax",
    )


def test_no_markers_fails(base, tmp_path, capsys):
    empty = tmp_path / "markers.json"
    empty.write_text(
        '{"format": "pose_from_video.markers/1", "frame": 0, "image_size": [320, 180], '
        '"points": {}}'
    )
    _fails(
        _argv(**{**base, "tracks": None, "markers": str(empty)}),
        capsys,
        "expected at least one marker of",
    )
    _fails(
        _argv(**{**base, "tracks": None}),
        capsys,
        "one of the arguments --tracks --markers is required",
    )


def test_markers_outside_the_clip_fail(base, tmp_path, capsys):
    late = tmp_path / "markers.json"
    late.write_text(
        '{"format": "pose_from_video.markers/1", "frame": 99, "image_size": [320, 180], '
        '"points": {"head": [10, 10]}}'
    )
    _fails(
        _argv(**{**base, "tracks": None, "markers": str(late)}),
        capsys,
        f"expected the markers' frame in 0..{N_FRAMES - 1} (the clip's frames), got 99",
    )


def test_tracks_of_another_length_fail(base, tmp_path, capsys):
    from core.formats.tracks import write_tracks

    short = tmp_path / "short.json"
    write_tracks(short, synthetic_tracks(n_frames=N_FRAMES - 5))
    _fails(
        _argv(**{**base, "tracks": str(short)}),
        capsys,
        f"expected tracks of {N_FRAMES} frames (the clip's), got {N_FRAMES - 5}",
    )


def test_script_exit_code_on_bad_input(tmp_path):
    """The script itself exits non-zero with the one-line reason on stderr."""
    command = [sys.executable, str(SCRIPT), "reconstruct", "--clip", "missing.mp4"]
    command += ["--tracks", "t.json", "--kb", "kb", "--out", "r.blend"]
    done = subprocess.run(command, capture_output=True, text=True, timeout=120, cwd=tmp_path)
    assert done.returncode == 2
    assert done.stderr.strip().splitlines()[-1] == (
        "error: expected an existing video file, got 'missing.mp4' (no such file)"
    )
    assert done.stdout == ""


def test_one_parser_has_every_subcommand():
    from pose_from_video import cli

    parser = cli.build_parser()
    commands = parser._subparsers._group_actions[0].choices
    assert sorted(commands) == ["reconstruct", "retarget"]


@pytest.mark.parametrize(
    "meta", ["[1, 2]", '{"format": 1e999}', '{"format": "pose_from_video.kb/1"}']
)
def test_a_hostile_knowledge_base_fails_with_one_line(base, saved_kb, tmp_path, capsys, meta):
    """--kb a copy of the saved knowledge base with its meta.json replaced: one line naming the
    folder, "expected", no .blend ("[1, 2]" was an AttributeError's traceback)."""
    import shutil

    from pose_from_video import cli

    hostile = tmp_path / "kb"
    shutil.copytree(saved_kb, hostile)
    (hostile / "meta.json").write_text(meta)
    assert cli.main(_argv(**{**base, "kb": str(hostile)})) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert [line for line in err if line.startswith("error")] == err[-1:], err[-3:]
    assert str(hostile) in err[-1] and "expected" in err[-1], err[-1]
    assert not Path(base["out"]).exists()


def test_dog_tracks_are_refused_by_the_batch_command(base, tmp_path, capsys):
    """The batch reconstruct solves people: a dog's track file gets one line naming where a
    dog is solved instead."""
    from core.formats.tracks import Tracks, write_tracks

    dog = tmp_path / "dog.json"
    points = np.full((N_FRAMES, 2, 2), 50.0) + np.arange(2)[:, None] * 20.0
    write_tracks(dog, Tracks(points, ("head", "withers"), 30.0, (320, 180), marker_set="dog"))
    _fails(
        _argv(**{**base, "tracks": str(dog)}),
        capsys,
        "expected human joints for --tracks (the batch command solves people), got marker_set "
        "'dog'",
    )
