"""Quadruped marker sets and source presets: the shipped ones load, bad files are refused."""

import tomllib
from pathlib import Path

import numpy as np
import pytest

from core.errors import InputError
from core.quadruped.markers import (
    PRESET_DIR,
    SOURCE_DIR,
    load_marker_set,
    load_source_preset,
    mapped_positions,
    marker_set_from_dict,
    source_from_dict,
    with_virtual,
)


def _toml(path: Path) -> dict:
    with open(path, "rb") as f:
        return tomllib.load(f)


def test_dog_and_horse_marker_sets_load():
    dog = load_marker_set("dog")
    assert dog.n_markers == 17
    assert (dog.root, dog.heading) == ("withers", "sacrum")
    assert dog.features["F5"] == (
        "head",
        "left_front_paw",
        "right_front_paw",
        "left_hind_paw",
        "right_hind_paw",
    )
    mirror = dog.mirror_index()
    assert dog.markers[mirror[dog.markers.index("left_knee")]] == "right_knee"
    assert mirror[dog.markers.index("withers")] == dog.markers.index("withers")
    horse = load_marker_set("horse")
    assert horse.n_markers == 15  # Tab. 8.1: 14 markers + the virtual forehead
    assert horse.markers[8:10] == ("Withers", "Sacrum")  # marker numbers 9 and 10
    assert horse.physical == horse.markers[:14]
    assert horse.features["F5"][0] == "Forehead"


def test_every_source_preset_maps_its_marker_set():
    names = sorted(p.stem for p in SOURCE_DIR.glob("*.toml"))
    assert names == ["deepmimic_dog3d", "horse_markers_csv", "mann_bvh", "motion_imitation_csv"]
    for name in names:
        preset, marker_set = load_source_preset(name)
        assert set(preset.markers) == set(marker_set.physical), name
    mi, _ = load_source_preset("motion_imitation_csv")
    assert len(mi.points) == 27
    assert mi.clips["dog_trot"] == {"clip_id": "D1_009_KAN01_001", "first_frame": 416}


def test_virtual_forehead_is_the_mean_of_the_facial_crest_markers():
    horse = load_marker_set("horse")
    rng = np.random.default_rng(0)
    physical = rng.normal(size=(4, 14, 3))
    full = with_virtual(physical, horse)
    assert full.shape == (4, 15, 3)
    np.testing.assert_allclose(full[:, 14], physical[:, :2].mean(axis=1))
    np.testing.assert_array_equal(full[:, :14], physical)


def test_mapped_positions_between_and_mean():
    p = np.array([[[0.0, 0, 0], [2.0, 0, 0], [0.0, 4, 0]]])
    specs = {"a": "j0", "b": {"between": ["j0", "j1"], "t": 0.25}, "c": {"mean": ["j1", "j2"]}}
    out = mapped_positions(p, ("j0", "j1", "j2"), specs, ("a", "b", "c"), "test")
    np.testing.assert_allclose(out[0], [[0, 0, 0], [0.5, 0, 0], [1.0, 2.0, 0]])
    with pytest.raises(InputError, match=r"test: expected source joints \['j9'\]"):
        mapped_positions(p, ("j0", "j1", "j2"), {"a": "j9"}, ("a",), "test")


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"colour": "brown"}, r"dog.toml: expected keys among \['name', .*\], got \['colour'\]"),
        ({"format": "x/1"}, r"dog.toml: expected format 'pose_from_video.quadruped_markers/1'"),
        ({"root": "hump"}, r"dog.toml: expected root among the markers, got unknown \['hump'\]"),
        ({"paws": ["head", "tail"]}, r"dog.toml: expected paws a list of 4 distinct names"),
        ({"markers": "head"}, r"dog.toml: expected markers a list of strings, got 'head'"),
        ({"mirror": [["left_knee"]]}, r"dog.toml: expected mirror a list of 2 distinct names"),
        ({"features": {"F5": ["nose"]}}, r"expected features.F5 among the markers.*'nose'"),
    ],
)
def test_a_bad_marker_set_is_refused_naming_the_file(change, message):
    d = _toml(PRESET_DIR / "dog.toml") | change
    with pytest.raises(InputError, match=message):
        marker_set_from_dict(d, "dog.toml")


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"reader": "c3d"}, r"mann.toml: expected reader bvh, .* or marker_csv, got 'c3d'"),
        ({"unit_scale": "cm"}, r"mann.toml: expected unit_scale a number > 0, got 'cm'"),
        ({"unit_scale": -1.0}, r"mann.toml: expected unit_scale a number > 0, got -1.0"),
        ({"up_axis": "x"}, r"mann.toml: expected up_axis y or z, got 'x'"),
        ({"marker_set": "horse"}, r"mann.toml: expected marker_set 'dog', got 'horse'"),
        ({"clips": {"a": {"clip_id": 3}}}, r"expected \[clips.a\] keys .* \['first_frame'\]"),
    ],
)
def test_a_bad_source_preset_is_refused_naming_the_file(change, message):
    d = _toml(SOURCE_DIR / "mann_bvh.toml") | change
    with pytest.raises(InputError, match=message):
        source_from_dict(d, load_marker_set("dog"), "mann.toml")


def test_a_source_must_map_exactly_the_markers_and_with_valid_specs():
    dog = load_marker_set("dog")
    d = _toml(SOURCE_DIR / "mann_bvh.toml")
    markers = dict(d["markers"])
    del markers["tail"]
    with pytest.raises(InputError, match=r"mann.toml: .*got missing \['tail'\], unknown \[\]"):
        source_from_dict(d | {"markers": markers}, dog, "mann.toml")
    bad = dict(d["markers"]) | {"head": {"between": ["Head"], "t": 0.5}}
    with pytest.raises(InputError, match=r"mann.toml: expected markers.head.between a list of 2"):
        source_from_dict(d | {"markers": bad}, dog, "mann.toml")
    bad = dict(d["markers"]) | {"head": {"between": ["Head", "Neck"], "t": 2}}
    with pytest.raises(InputError, match=r"mann.toml: expected markers.head.t a number in \[0, 1"):
        source_from_dict(d | {"markers": bad}, dog, "mann.toml")


def test_a_file_that_is_not_toml_names_itself(tmp_path: Path):
    path = tmp_path / "broken.toml"
    path.write_text('format = "pose_from_video.quadruped_markers/1"\nmarkers = [\n')
    with pytest.raises(InputError, match=r"broken.toml: expected valid TOML"):
        load_marker_set(path)
    with pytest.raises(InputError, match=r"expected a preset of \['deepmimic_dog3d'"):
        load_source_preset("c3d_cat")


def test_the_bones_join_every_marker_into_chains_from_the_withers():
    dog = load_marker_set("dog")
    names = [b.name for b in dog.bones]
    assert len(names) == 16 and len(set(names)) == 16
    by_name = {b.name: b for b in dog.bones}
    # every marker but the withers is the tail of exactly one bone
    tails = sorted(b.tail for b in dog.bones)
    assert tails == sorted(m for m in dog.markers if m != "withers")
    # parents listed first, and a child starts where its parent ends (or at the withers / sacrum)
    for k, b in enumerate(dog.bones):
        if b.parent:
            assert b.parent in names[:k]
            assert b.head in (by_name[b.parent].tail, by_name[b.parent].head)
        else:
            assert b.head == dog.root
    chain, b = [], by_name["left_hind_paw"]
    while b.parent:
        chain.append(b.tail)
        b = by_name[b.parent]
    assert chain == ["left_hind_paw", "left_hock", "left_knee", "sacrum"][: len(chain)]
    assert by_name["left_thigh"].parent == "spine"
    horse = load_marker_set("horse")
    assert {b.tail for b in horse.bones} | {horse.root} == set(horse.physical)


@pytest.mark.parametrize(
    ("bones", "message"),
    [
        ({"neck": {"head": "withers", "tail": "nose"}}, r"expected bones.neck.tail one of the"),
        ({"neck": {"head": "withers"}}, r"expected \[bones.neck\] keys \['head', 'tail'\]"),
        ({"neck": {"head": "neck", "tail": "neck"}}, r"expected bones.neck between two markers"),
        (
            {"head": {"head": "neck", "tail": "head", "parent": "neck"}},
            r"expected bones.head.parent a bone listed before it .*got 'neck'",
        ),
        (
            {"neck": {"head": "withers", "tail": "neck"}},
            r"expected \[bones\] to reach every physical marker, missing \[.head",
        ),
        ({"neck": "withers"}, r'expected \[bones\] neck a table \{head = "marker"'),
    ],
)
def test_a_bad_bones_table_is_refused_naming_the_field(bones, message):
    d = _toml(PRESET_DIR / "dog.toml") | {"bones": bones}
    with pytest.raises(InputError, match=r"dog.toml: " + message):
        marker_set_from_dict(d, "dog.toml")


def test_the_chains_run_from_the_legs_roots_to_their_paws():
    dog, horse = load_marker_set("dog"), load_marker_set("horse")
    assert dog.chains["left_hind"] == ("sacrum", "left_knee", "left_hock", "left_hind_paw")
    assert horse.chains["neck"] == ("Withers", "Forehead") and "tail" not in horse.chains
    d = _toml(PRESET_DIR / "dog.toml")
    chains = dict(d["chains"]) | {"left_front": ["withers", "left_elbow"]}
    with pytest.raises(InputError, match=r"dog.toml: expected chains.left_front to end at its paw"):
        marker_set_from_dict(d | {"chains": chains}, "dog.toml")
    del chains["left_front"]
    with pytest.raises(InputError, match=r"dog.toml: expected \[chains\] keys .*missing \['left_f"):
        marker_set_from_dict(d | {"chains": chains}, "dog.toml")
