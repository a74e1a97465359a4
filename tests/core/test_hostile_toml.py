"""Hostile TOML presets (issue 16): the real solver, feature-set, skeleton and rig presets with
one value made hostile (non-finite, negative, giant, of the wrong type, an unknown key, nesting
thousands deep, bytes that are not UTF-8), read through the one loader (core/presets.py): one
line naming the file and the field, with the accepted range; nothing crashes or runs away.
"""

import json
import re

import pytest

from core.cli import main
from core.errors import InputError
from core.ingest.mocap import load_skeleton_presets
from core.knowledge.features import load_feature_sets
from core.presets import PRESETS_DIR
from core.retarget.rig_map import load_rig_presets
from core.solve.config import load_image_config, load_robust_image_config, load_solver_config

from .hostile_data import needs_data, tracks_dict

SOLVER = PRESETS_DIR / "solver"


def _edited(tmp_path, source, old: str, new: str, name: str | None = None):
    """A copy of the real preset ``source`` with ``old`` (a line's start) replaced by ``new``."""
    text = source.read_text(encoding="utf-8")
    lines = text.split("\n")
    hits = [i for i, line in enumerate(lines) if line.startswith(old)]
    assert hits, f"{old!r} not in {source.name}"
    lines[hits[0]] = new
    path = tmp_path / (name or source.name)
    path.write_text("\n".join(lines), encoding="utf-8")
    return path


VIDEO = {
    "NaN weight_power": (
        "weight_power",
        "weight_power = nan",
        r"weight_power a number in \[0.001, 100\], got nan",
    ),
    "k of 0": ("k =", "k = 0", r"k an integer in \[1, 100000\], got 0"),
    "k of 10**30": (
        "k =",
        "k = 1" + "0" * 30,
        r"k an integer in \[1, 100000\], got an integer of about 31 digits",
    ),
    "window of 10**12": (
        "window",
        "window = 1000000000000",
        r"window an integer in \[1, 1000\], got 1000000000000",
    ),
    "k as text": ("k =", 'k = "4096"', r"k an integer in \[1, 100000\], got '4096'"),
    "k as a float": ("k =", "k = 4096.0", r"k an integer in \[1, 100000\], got 4096.0"),
    "an infinite prior weight": (
        "prior",
        "prior = inf",
        r"\[weights\] prior a number in \[0, 1e\+06\], got inf",
    ),
    "1e999 is infinite too": (
        "prior",
        "prior = 1e999",
        r"\[weights\] prior a number in \[0, 1e\+06\], got inf",
    ),
    "a negative smoothness weight": (
        "smooth",
        "smooth = -1",
        r"\[weights\] smooth a number in \[0, 1e\+06\], got -1",
    ),
    "a giant keyframe weight": (
        "keyframe_weight",
        "keyframe_weight = 1e300",
        r"keyframe_weight a number in \[0, 1e\+06\], got 1e\+300",
    ),
    "max_nfev of a million": (
        "max_nfev",
        "max_nfev = 1000000",
        r"max_nfev an integer in \[1, 200\], got 1000000",
    ),
    "a boolean n_components": (
        "n_components",
        "n_components = true",
        r"n_components an integer in \[1, 1000\], got True",
    ),
    "a camera_sigma of 0 (a division by zero)": (
        "name",
        'name = "pfv"\ncamera_sigma = 0',
        r"camera_sigma a number in \[0.001, 10000\] frames, got 0",
    ),
    "a scale of 1e-6 px per metre (a pose of 1e8 m)": (
        "name",
        'name = "pfv"\nscale = 1e-6',
        r"scale a number in \[1, 1e\+06\] pixels per metre, got 1e-06",
    ),
    "an unknown key": (
        "name",
        'name = "pfv"\nspeed = 2',
        r"expected keys among \[.*\], got \['speed'\]",
    ),
    "weights as a number": (
        "[weights]",
        "weights = 3",
        r"expected keys among \[.*\], got \['prior', 'pose', 'control', 'smooth'\]",
    ),
    "nesting 100 deep": (
        "name",
        'name = "pfv"\nx = ' + "[" * 100 + "]" * 100,
        r"expected tables and arrays nested at most 64 deep, got more",
    ),
    "nesting 100,000 deep": (
        "name",
        'name = "pfv"\nx = ' + "[" * 100_000 + "]" * 100_000,
        r"expected TOML nested at most 64 deep, got deeper than the parser can go",
    ),
    "an integer of 5000 digits": (
        "k =",
        "k = " + "9" * 5000,
        r"expected TOML numbers Python can read",
    ),
    "a table nested in the weights": (
        "smooth",
        "smooth = 0.07\n[weights.deeper]\na = 1",
        r"expected \[weights\] keys among \['prior', 'pose', 'control', 'smooth'\], "
        r"got \['deeper'\]",
    ),
}


@pytest.mark.parametrize("name", list(VIDEO))
def test_a_hostile_video_solver_preset_gives_one_line_with_the_range(tmp_path, name):
    old, new, match = VIDEO[name]
    path = _edited(tmp_path, SOLVER / "pfv.toml", old, new, "mine.toml")
    with pytest.raises(InputError, match=match) as e:
        load_solver_config(str(path))
    message = str(e.value)
    assert "\n" not in message and "mine.toml" in message


def test_image_and_robust_presets_are_bounded_too(tmp_path):
    path = _edited(tmp_path, SOLVER / "image.toml", "k =", "k = -5", "img.toml")
    with pytest.raises(
        InputError, match=r"img.toml: expected k an integer in \[1, 100000\], got -5"
    ):
        load_image_config(str(path))
    path = _edited(
        tmp_path, SOLVER / "image_robust.toml", "outlier_floor", "outlier_floor = nan", "rob.toml"
    )
    with pytest.raises(
        InputError, match=r"rob.toml: expected outlier_floor a number in \[1e-09, 1\], got nan"
    ):
        load_robust_image_config(str(path))


def test_a_config_that_is_a_folder_a_link_or_not_utf8(tmp_path):
    folder = tmp_path / "dir.toml"
    folder.mkdir()
    with pytest.raises(InputError, match=r"expected a solver preset of \[.*\] or a TOML file, got"):
        load_solver_config(str(folder))
    with pytest.raises(
        InputError,
        match=r"dir.toml: expected a readable feature sets TOML file, got a folder",
    ):
        load_feature_sets(folder)
    link = tmp_path / "link.toml"
    link.symlink_to(tmp_path / "gone.toml")
    with pytest.raises(
        InputError,
        match=(
            r"link.toml: expected a readable feature sets TOML file, got a broken symbolic link"
        ),
    ):
        load_feature_sets(link)
    raw = tmp_path / "raw.toml"
    raw.write_bytes(b'name = "\xff"\n')
    with pytest.raises(
        InputError, match=r"raw.toml: expected UTF-8 TOML text, got invalid start byte"
    ):
        load_solver_config(str(raw))


@needs_data
def test_solve_video_with_a_hostile_config_exits_2_in_one_line(tmp_path, capsys):
    tracks = tmp_path / "t.json"
    tracks.write_text(json.dumps(tracks_dict(12, known=False)))
    config = _edited(tmp_path, SOLVER / "pfv.toml", "window", "window = 1" + "0" * 30, "c.toml")
    kb = tmp_path / "kb"  # never read: the config is checked first
    argv = ["solve", "video", "--kb", str(kb), "--tracks", str(tracks), "--config", str(config)]
    assert main([*argv, "--out", str(tmp_path / "r.npz")]) == 2
    _, err = capsys.readouterr()
    assert err.count("\n") == 1 and "c.toml: expected window an integer in [1, 1000]" in err
    assert not (tmp_path / "r.npz").exists()


def test_hostile_feature_sets_skeleton_and_rig_presets(tmp_path):
    features = _edited(tmp_path, PRESETS_DIR / "features.toml", "F5 =", "F5 = [1, 2]")
    with pytest.raises(
        InputError,
        match=(
            r"features.toml: expected \[feature_sets\] F5 "
            r"a list of distinct joint names, got \[1, 2\]"
        ),
    ):
        load_feature_sets(features)
    skeletons = tmp_path / "skeletons"
    skeletons.mkdir()
    _edited(
        skeletons, PRESETS_DIR / "skeletons" / "cgspeed_daz.toml", "unit_scale", "unit_scale = inf"
    )
    with pytest.raises(
        InputError,
        match=(
            r"cgspeed_daz.toml: expected unit_scale a num"
            r"ber in \[1e-06, 1e\+06\] or 'auto', got inf"
        ),
    ):
        load_skeleton_presets(skeletons)
    rigs = tmp_path / "rigs"
    rigs.mkdir()
    _edited(
        rigs, PRESETS_DIR / "rigs" / "mixamo.toml", "root =", 'root = ""\npriority = ' + "9" * 40
    )
    with pytest.raises(
        InputError,
        match=(
            r"mixamo.toml: expected priority an integer in \[-"
            r"1000, 1000\], got an integer of about \d+ digits"
        ),
    ):
        load_rig_presets([rigs])


def test_every_shipped_preset_is_within_its_bounds():
    for path in sorted(SOLVER.glob("*.toml")):
        text = path.read_text()
        if "robust_image_solver/1" in text:
            load_robust_image_config(str(path))
        elif "image_solver/1" in text:
            load_image_config(str(path))
        else:
            load_solver_config(str(path))
    assert load_feature_sets()["F5"][0] == "head"
    assert "cgspeed_daz" in load_skeleton_presets()
    assert "mixamo" in load_rig_presets()
    assert re.fullmatch(r"[a-z_0-9]+", load_solver_config("pfv").name)
