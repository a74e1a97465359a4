"""Issue 16: inputs as a hostile user writes them, each a real file from the shared data written
to tmp_path and corrupted. Every one is refused with one line naming the file and the field and
saying expected vs got (``InputError``), or, for ``kb build``, skipped with its path and reason;
nothing crashes, runs away or comes out as nonsense, and a command writes all its outputs or
none."""

import copy
import json
import os
import re
import time
from pathlib import Path

import numpy as np
import pytest

from core import checks
from core.cli import main
from core.commands.common import json_text
from core.errors import InputError
from core.formats.markers import read_markers
from core.formats.openpose import read_openpose
from core.formats.tracks import read_tracks
from core.ingest import mocap
from core.ingest.asf_amc import read_amc
from core.ingest.bvh import parse_bvh, read_bvh
from core.ingest.deepmimic import read_deepmimic
from core.ingest.mocap import load_clip, load_library, resample_positions
from core.knowledge.knowledge_base import KBSettings, inputs_digest
from core.outputs import outputs

from .hostile_data import (
    BANDAI,
    WALK,
    amc_text,
    bvh_text,
    deepmimic_dict,
    markers_dict,
    needs_data,
    openpose_frames,
    tracks_dict,
    write_asf_amc,
    write_openpose,
)

pytestmark = needs_data
HUGE = 10**400  # a JSON integer of 401 digits: passes isinstance(int), overflows float()


def _json(path: Path, value: object) -> Path:
    path.write_text(json.dumps(value), encoding="utf-8")
    return path


def _refused(read, path: Path, match: str) -> str:
    """The one-line message ``read(path)`` refuses ``path`` with; it names the file."""
    with pytest.raises(InputError, match=match) as e:
        read(path)
    message = str(e.value)
    assert "\n" not in message and path.name in message
    return message


# --- crashes: huge integers, deep nesting, odd names, folders and broken links ----------------


def _tracks_with(**changes) -> dict:
    d = tracks_dict()
    for key, change in changes.items():
        change(d) if callable(change) else d.__setitem__(key, change)
    return d


@pytest.mark.parametrize(
    ("change", "match"),
    [
        ({"fps": HUGE}, r"'?fps'? as a finite number in \[1, 1000\].*integer of about 401 digits"),
        ({"image_size": [HUGE, 720]}, r"image_size of at most 65536 x 65536 pixels"),
        (
            {"frames": lambda d: d["frames"][3].__setitem__(1, [HUGE, 5.0])},
            r"frame 3, point 1: expected finite numbers .* within \+-1e\+06 px, got \[an integer",
        ),
        (
            {"known_3d": lambda d: d["known_3d"]["points"][0][4].__setitem__(2, HUGE)},
            r"'known_3d' points \(metres\) as numbers within \+-10000, got an integer of about 401",
        ),
        (
            {"known_3d": lambda d: d["known_3d"]["joints"].__setitem__(0, ["pelvis"])},
            r"expected 'known_3d' joints to be all 19 canonical joints, got \[\['pelvis'\], ",
        ),
        ({"keyframes": [HUGE]}, r"expected keyframes in 0..11, got \[an integer of about 401"),
        (
            {"joints": lambda d: d["joints"].__setitem__(2, ["right_wrist"])},
            r"walk.tracks.json: expected 'joints' as a list of names, got \['head', 'left_wrist', "
            r"\['right_wrist'\]",
        ),
    ],
    ids=[
        "fps",
        "image_size",
        "points",
        "known_3d points",
        "known_3d joint name",
        "keyframes",
        "a joint name that is a list",
    ],
)
def test_huge_integers_and_odd_names_in_a_track_file_are_refused(tmp_path, change, match):
    path = _json(tmp_path / "walk.tracks.json", _tracks_with(**change))
    _refused(read_tracks, path, match)


def test_deeply_nested_json_is_refused_in_one_line(tmp_path):
    text = json.dumps(tracks_dict())[:-1] + ', "meta": {"x": ' + "[" * 100_000 + "]" * 100_000
    path = tmp_path / "walk.tracks.json"
    path.write_text(text + "}}", encoding="utf-8")
    _refused(read_tracks, path, r"expected JSON nested at most 64 deep, got deeper than the parser")
    d = tracks_dict()
    d["meta"] = {"x": json.loads("[" * 70 + "]" * 70)}  # parses, but deeper than any format
    _refused(read_tracks, _json(path, d), r"expected JSON nested at most 64 deep, got more than 64")


def test_huge_integers_in_markers_openpose_and_deepmimic_are_refused(tmp_path):
    m = markers_dict()
    m["pattern_size"] = HUGE
    path = _json(tmp_path / "m.json", m)
    _refused(read_markers, path, r"expected pattern_size as an integer in \[0, 65536\], got an int")

    frames = openpose_frames()
    frames[2]["people"][0]["pose_keypoints_2d"][4] = HUGE
    folder = write_openpose(tmp_path / "op", frames)
    with pytest.raises(InputError, match=r"_000000000002_keypoints.json: person 0: expected numb"):
        read_openpose(folder, (1280, 720))

    d = deepmimic_dict()
    d["Frames"][5][7] = HUGE
    path = _json(tmp_path / "walk.txt", d)
    _refused(read_deepmimic, path, r"walk.txt, frame 5: expected numbers only, got an integer of")


def test_a_known_pose_on_one_line_is_refused_before_any_determinant(tmp_path):
    d = tracks_dict()
    d["known_3d"]["points"] = [[[0.0, 0.0, 0.1 * j] for j in range(19)]]
    path = _json(tmp_path / "walk.tracks.json", d)
    _refused(
        read_tracks, path, r"expected the joints of known frame 0 not all on one line, got all"
    )


@pytest.mark.parametrize(
    ("line", "text", "match"),
    [
        ("Frames:", "Frames: \u00b2", r"line \d+: expected a whole number of frames, got '\u00b2'"),
        (
            "Frames:",
            "Frames: \u0661\u0662",
            r"expected a whole number of frames, got '\u0661\u0662'",
        ),
        ("CHANNELS", "CHANNELS \u00b3 Xposition Yposition Zposition", r"expected a channel count"),
    ],
    ids=["superscript frames", "arabic-indic frames", "superscript channels"],
)
def test_unicode_digits_in_a_bvh_header_are_refused(tmp_path, line, text, match):
    lines = bvh_text().splitlines()
    k = next(i for i, s in enumerate(lines) if s.strip().startswith(line))
    lines[k] = text
    path = tmp_path / "walk.bvh"
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    _refused(read_bvh, path, match)


def test_folders_and_broken_links_where_a_file_was_expected(tmp_path):
    folder = tmp_path / "walk.tracks.json"
    folder.mkdir()
    _refused(read_tracks, folder, r"expected an existing tracks file, got a folder$")
    link = tmp_path / "gone.bvh"
    link.symlink_to(tmp_path / "deleted.bvh")
    _refused(read_bvh, link, r"expected a readable BVH file, got .*: a broken symbolic link to ")
    (tmp_path / "m.json").mkdir()
    _refused(read_markers, tmp_path / "m.json", r"expected an existing markers file, got a folder")
    (tmp_path / "w.txt").symlink_to(tmp_path / "nothing.txt")
    _refused(read_deepmimic, tmp_path / "w.txt", r"readable DeepMimic file, got .*broken symbolic")
    amc = write_asf_amc(tmp_path / "hdm", amc_text())
    amc.unlink()
    amc.mkdir()
    _refused(read_amc, amc, r"expected a readable AMC file, got .*: a folder$")
    folder = write_openpose(tmp_path / "op", openpose_frames())
    (folder / "clip_000000000009_keypoints.json").mkdir()
    with pytest.raises(
        InputError, match=r"_000000000009_keypoints.json: expected an existing Open"
    ):
        read_openpose(folder, (1280, 720))


def test_an_output_that_is_a_folder_or_under_a_file_is_refused_before_any_work(tmp_path, capsys):
    folder = tmp_path / "out.json"
    folder.mkdir()
    a_file = tmp_path / "notes.txt"
    a_file.write_text("mine")
    for out, message in [
        (folder, r"out.json: expected a path for the tracks file, got a folder"),
        (
            a_file / "out.json",
            r"out.json: expected a folder .*notes.txt for the tracks, got a file",
        ),
    ]:
        code = main(["synth", "--bvh", str(WALK), "--az", "0", "--el", "0", "--out", str(out)])
        _, err = capsys.readouterr()
        assert code == 2 and err.count("\n") == 1
        assert err.startswith("error: ") and re.search(message, err)
    assert a_file.read_text() == "mine" and list(folder.iterdir()) == []


# --- kb build survives any one file -----------------------------------------------------------


def test_kb_build_skips_a_file_that_crashes_and_a_broken_link(tmp_path, monkeypatch, capsys):
    lib = tmp_path / "lib"
    lib.mkdir()
    for name in ("a.bvh", "b.bvh"):
        (lib / name).write_text(bvh_text(40), encoding="utf-8")
    (lib / "gone.bvh").symlink_to(lib / "deleted.bvh")
    (lib / "folder.bvh").mkdir()
    real = mocap._read_raw

    def reader_with_a_bug(path):
        if path.name == "b.bvh":
            raise ZeroDivisionError("division by zero")  # any bug in one file's loading
        return real(path)

    monkeypatch.setattr(mocap, "_read_raw", reader_with_a_bug)
    out = tmp_path / "kb"
    argv = ["kb", "build", "--mocap", str(lib), "--out", str(out), "--workers", "1"]
    code = main(argv + ["--az-step", "90", "--el-step", "90"])
    stdout, stderr = capsys.readouterr()
    assert code == 0
    # one line per skipped file (and one for the empty folder named like a file), none a traceback
    lines = stderr.splitlines()
    assert lines and all(line.startswith("kb build: ") for line in lines), stderr
    assert "b.bvh: failed to load (ZeroDivisionError: division by zero)" in stderr
    built = json.loads(stdout)
    assert (built["n_files"], built["n_clips_loaded"], built["n_skipped"]) == (4, 1, 3)
    reasons = {Path(s["path"]).name: s["reason"] for s in built["skipped"]}
    assert reasons["b.bvh"] == "b.bvh: failed to load (ZeroDivisionError: division by zero)"
    assert "a broken symbolic link to " in reasons["gone.bvh"]
    assert reasons["folder.bvh"].endswith(": a folder")
    assert built["n_poses"] == 40  # 40 frames at 30 Hz
    # the cache digest stats every file found: a broken link counts as unreadable, not a crash
    files = mocap.discover_mocap([lib])
    assert len(inputs_digest(files, KBSettings())) == 40


def test_kb_build_refuses_to_replace_a_folder_of_other_files(tmp_path, capsys):
    home = tmp_path / "Documents"
    home.mkdir()
    (home / "thesis.tex").write_text("years of work")
    code = main(["kb", "build", "--mocap", str(WALK), "--out", str(home)])
    _, err = capsys.readouterr()
    assert code == 2 and "expected a new path, an empty folder or a knowledge-base folder" in err
    assert (home / "thesis.tex").read_text() == "years of work"


# --- runaway work -----------------------------------------------------------------------------


@pytest.mark.parametrize("frame_time", ["1e6", "1e300", "100"])
def test_a_frame_time_outside_1_to_1000_fps_is_refused_at_once(tmp_path, frame_time):
    text = bvh_text().replace("Frame Time:\t0.0333333", f"Frame Time: {frame_time}")
    path = tmp_path / "walk.bvh"
    path.write_text(text, encoding="utf-8")
    t0 = time.perf_counter()
    _refused(load_clip, path, rf"expected a Frame Time in \[0.001, 1\] s .* got '{frame_time}'")
    assert time.perf_counter() - t0 < 1.0


def test_one_deepmimic_dt_of_a_million_seconds_is_refused(tmp_path):
    d = deepmimic_dict()
    d["Frames"][3][0] = 1e6
    path = _json(tmp_path / "walk.txt", d)
    _refused(load_clip, path, r"walk.txt, frame 3: expected a dt in \[0.001, 1\] s .* got 1e\+06")
    for t in (1, 3, 5):  # in range, but at the median dt the 8 frames would become 95
        d["Frames"][t][0] = 1.0
    message = _refused(load_clip, _json(path, d), r"walk.txt: expected dts near their median ")
    assert message.endswith(
        "got 8 frames spanning 3.13333 s, over 10x as many frames at the median dt"
    )


def test_resampling_refuses_rates_outside_the_stated_range():
    p = np.zeros((40, 19, 3))
    with pytest.raises(InputError, match=r"source frame rate as a finite number in \[1, 1000\]"):
        resample_positions(p, 0.01, 30.0)  # "Frame Time: 100": 40 frames -> 117,000
    with pytest.raises(InputError, match=r"frame rate to resample to as .* got 1000000.0$"):
        resample_positions(p, 30.0, 1e6)
    assert resample_positions(p, 120.0, 30.0).shape == (10, 19, 3)


def _parse_seconds(n_joints: int) -> float:
    lines = [
        "HIERARCHY",
        "ROOT j0",
        "{",
        "OFFSET 0 0 0",
        "CHANNELS 3 Xposition Yposition Zposition",
    ]
    for i in range(1, n_joints):
        lines += [f"JOINT j{i}", "{", "OFFSET 0 1 0", "CHANNELS 1 Zrotation"]
    lines += ["}"] * n_joints + ["MOTION", "Frames: 1", "Frame Time: 0.0333333"]
    text = "\n".join(lines + [" ".join(["0"] * (n_joints + 2))])
    best = np.inf
    for _ in range(3):
        t0 = time.perf_counter()
        assert parse_bvh(text).skeleton.n_joints == n_joints
        best = min(best, time.perf_counter() - t0)
    return best


def test_bvh_parsing_is_linear_in_the_joints_and_bounded():
    # 9x the joints: about 9x the time (it was 33x with the duplicate check on a list)
    assert _parse_seconds(9000) / _parse_seconds(1000) < 18
    lines = ["HIERARCHY", "ROOT r", "{"] + ["End Site", "{", "OFFSET 0 0 0", "}"] * 10_000
    # the root and 9,999 End Sites are 10,000 joints; the next End Site, on line 40000, is one more
    with pytest.raises(InputError, match=r"line 40000: expected at most 10000 joints, got more"):
        parse_bvh("\n".join(lines + ["}", "MOTION", "Frames: 1", "Frame Time: 0.03", ""]))
    assert parse_bvh(bvh_text()).n_frames == 8


# --- nonsense accepted with exit 0 ------------------------------------------------------------


@pytest.mark.parametrize(
    ("change", "match"),
    [
        (
            "identical",
            r"frame 0: expected its 5 visible points spanning at least 1 px, got them all",
        ),
        ("tiny", r"frame 0: expected its 5 visible points spanning at least 1 px, got them all"),
        (
            "1e308",
            r"frame 2, point 0: expected finite numbers .* within \+-1e\+06 px, got \[1e\+308",
        ),
        ("outside", r"frame 2, joint 'head': expected points within one image size of the frame"),
        ("image 2^63", r"expected image_size of at most 65536 x 65536 pixels, got \[9223372036854"),
        ("known 2D", r"frame 0: expected its 5 visible points spanning at least 1 px"),
    ],
)
def test_degenerate_or_absurd_tracks_are_refused(tmp_path, change, match):
    d = tracks_dict()
    points = np.array(d["frames"], dtype=float)
    if change == "identical":
        d["frames"] = np.broadcast_to(points[:, :1], points.shape).tolist()
    elif change == "tiny":
        d["frames"] = (points * 1e-300).tolist()
    elif change == "1e308":
        d["frames"][2][0] = [1e308, 10.0]
    elif change == "outside":
        d["frames"][2][0] = [50_000.0, 10.0]
    elif change == "image 2^63":
        d["image_size"] = [2**63, 720]
    else:  # the known frame 0's 2D points on one pixel
        d["frames"][0] = [d["frames"][0][0]] * 5
    _refused(read_tracks, _json(tmp_path / "walk.tracks.json", d), match)


def test_an_end_site_far_away_is_refused_not_loaded_as_a_huge_pose(tmp_path):
    lines = bvh_text(40).splitlines()
    k = next(i for i, s in enumerate(lines) if s.strip() == "End Site")  # the Head's end
    for offset, match in [
        ("1e20", rf"walk.bvh, line {k + 3}: expected a number within \+-1e\+06, got '1e20'"),
        ("1e5", r"walk.bvh: expected a body, its joints within 5 m of the pelvis, got head 500"),
    ]:
        lines[k + 2] = f"OFFSET 0 {offset} 0"
        path = tmp_path / "walk.bvh"
        path.write_text("\n".join(lines) + "\n", encoding="utf-8")
        _refused(load_clip, path, match)


@pytest.mark.parametrize("value", ["1", True, None])
def test_deepmimic_text_and_booleans_are_not_numbers(tmp_path, value):
    d = deepmimic_dict()
    d["Frames"][2][10] = value
    path = _json(tmp_path / "walk.txt", d)
    _refused(read_deepmimic, path, r"walk.txt, frame 2: expected numbers only, got .* column 10")


def test_image_coordinates_of_1e155_are_refused(tmp_path):
    d = tracks_dict(1, known=False)
    d["frames"][0][3] = [1e155, 1e155]
    message = _refused(read_tracks, _json(tmp_path / "photo.json", d), r"point 3: expected finite")
    assert "1e+155" in message


def test_markers_on_one_pixel_or_far_outside_the_frame_are_refused(tmp_path):
    d = markers_dict()
    one = next(iter(d["points"].values()))
    d["points"] = {name: list(one) for name in d["points"]}
    path = _json(tmp_path / "m.json", d)
    _refused(
        read_markers, path, r"expected the markers spanning at least 1 px, got them all within 0"
    )
    d = markers_dict()
    d["points"]["left_ankle"] = [1e6, 300.0]
    _refused(
        read_markers, _json(path, d), r"point 'left_ankle': expected a marker inside the 1280 x"
    )


def test_the_printed_summary_is_json_without_infinity():
    text = json_text({"mean_residual_px": float("inf"), "x": [float("nan"), 1.5]})
    assert json.loads(text) == {"mean_residual_px": None, "x": [None, 1.5]}


# --- all outputs or none ----------------------------------------------------------------------


def test_solve_video_into_a_missing_folder_writes_nothing(tmp_path, capsys):
    tracks = _json(tmp_path / "walk.tracks.json", tracks_dict(known=False))
    out, bvh = tmp_path / "walk.npz", tmp_path / "missing" / "walk.bvh"
    argv = ["solve", "video", "--kb", str(tmp_path / "no_kb"), "--tracks", str(tracks)]
    code = main(argv + ["--out", str(out), "--bvh", str(bvh)])
    _, err = capsys.readouterr()
    assert code == 2 and err.count("\n") == 1 and "expected an existing folder" in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["walk.tracks.json"]


def test_outputs_are_renamed_together_or_not_at_all(tmp_path):
    a, b = tmp_path / "a.npz", tmp_path / "b.bvh"
    a.write_text("old a")
    with pytest.raises(RuntimeError, match="second writer failed"):
        with outputs([a, b]) as (ta, tb):
            ta.write_text("new a")
            raise RuntimeError("second writer failed")
    assert a.read_text() == "old a" and sorted(os.listdir(tmp_path)) == ["a.npz"]
    with outputs([a, None, b]) as (ta, none, tb):
        assert none is None and ta.suffix == ".npz" and tb.suffix == ".bvh"
        ta.write_text("new a")
        tb.write_text("new b")
        assert a.read_text() == "old a"  # nothing is in place before the block ends
    assert (a.read_text(), b.read_text()) == ("new a", "new b")
    assert sorted(os.listdir(tmp_path)) == ["a.npz", "b.bvh"]


def test_a_failed_rename_puts_the_old_outputs_back(tmp_path, monkeypatch):
    a, b = tmp_path / "a.json", tmp_path / "b.json"
    a.write_text("old a")
    b.write_text("old b")
    real = os.replace
    calls = []

    def replace(src, dst):
        calls.append(Path(dst).name)
        if Path(dst) == b and ".tmp" in Path(src).name:
            raise OSError(28, "No space left on device")
        return real(src, dst)

    monkeypatch.setattr(os, "replace", replace)
    with pytest.raises(OSError, match="No space left"):
        with outputs([a, b]) as (ta, tb):
            ta.write_text("new a")
            tb.write_text("new b")
    assert (a.read_text(), b.read_text()) == ("old a", "old b")
    assert sorted(os.listdir(tmp_path)) == ["a.json", "b.json"]


def test_output_checks_name_the_path_and_the_problem(tmp_path):
    (tmp_path / "f").write_text("x")
    with pytest.raises(InputError, match=r"x.npz: expected an existing folder .*nope, got none"):
        checks.output_file(tmp_path / "nope" / "x.npz", "result")
    with pytest.raises(InputError, match=r"expected distinct output paths"):
        with outputs([tmp_path / "x.npz", tmp_path / "x.npz"]):
            pass
    with pytest.raises(InputError, match=r"kb: expected a folder .*/f for the knowledge base, got"):
        checks.output_folder(tmp_path / "f" / "deeper" / "kb", "knowledge base")
    assert checks.output_folder(tmp_path / "new" / "kb", "kb") == tmp_path / "new" / "kb"


def test_a_real_bandai_file_still_loads_unchanged():
    clip = load_clip(BANDAI)
    assert clip.positions.shape == (195, 19, 3) and clip.fps == 30.0
    assert np.abs(clip.positions).max() < 10.0
    ordinary = load_library([BANDAI, WALK], workers=1)
    assert [c.name for c in ordinary[0]] == ["dataset-1_walk_normal_001", "humanoid3d_walk"]
    assert ordinary[1] == []


def test_check_primitives_take_numbers_only_and_compare_before_converting():
    assert checks.finite_number(30, "fps", 1, 1000) == 30.0
    for bad in (True, "30", None, float("nan"), HUGE, -HUGE, 1e9):
        with pytest.raises(InputError, match=r"^expected fps as a finite number in \[1, 1000\]"):
            checks.finite_number(bad, "fps", 1, 1000)
    assert checks.bounded_int(np.int64(7), "frame", 0, 9) == 7
    for bad in (7.0, False, HUGE, 10):
        with pytest.raises(InputError, match=r"^expected frame as an integer in \[0, 9\], got "):
            checks.bounded_int(bad, "frame", 0, 9)
    with pytest.raises(InputError, match=r"expected Frames as a whole number .* got '\u00b2'"):
        checks.digits_int("\u00b2", "Frames", 1, 100)
    nested = copy.deepcopy([[[1.0, 2]], [[3, 4.5]]])
    np.testing.assert_array_equal(checks.number_array(nested, "p", 10), [[[1, 2]], [[3, 4.5]]])
    assert checks.json_depth({"a": [[1], {"b": []}]}) == 4 and checks.json_depth(3) == 0
