"""Track and marker files of a quadruped marker set: ``"marker_set": "dog"`` round trips, and a
file naming points of the wrong set gets one line naming the file and the field."""

import json

import numpy as np
import pytest

from core.errors import InputError
from core.formats.marker_sets import marker_names, marker_set_names
from core.formats.markers import Markers, read_markers, write_markers
from core.formats.tracks import FORMAT, TRACK_JOINTS, Tracks, read_tracks, write_tracks
from core.quadruped.markers import load_marker_set

DOG = load_marker_set("dog").markers


def _dog_tracks(n_frames: int = 5, known: bool = False) -> Tracks:
    rng = np.random.default_rng(1)
    points = rng.uniform(10, 600, size=(n_frames, len(DOG), 2))
    points[2, 4] = np.nan
    weights = rng.uniform(0, 1, size=(n_frames, len(DOG)))
    weights[2, 4] = np.nan
    kwargs = {}
    if known:
        kwargs = dict(known_frames=(3,), known_positions=rng.normal(0, 0.3, (1, len(DOG), 3)))
    return Tracks(
        points, DOG, 30.0, (640, 480), (0,), {"clip": "x"}, weights=weights, marker_set="dog",
        **kwargs,
    )  # fmt: skip


def test_the_dog_set_is_read_from_its_preset():
    assert marker_names("dog") == DOG and len(DOG) == 17
    assert marker_names("horse") == load_marker_set("horse").markers
    assert marker_names() == TRACK_JOINTS
    assert {"human", "dog", "horse"} <= set(marker_set_names())


def test_dog_tracks_round_trip_with_weights_and_known_poses(tmp_path):
    original = _dog_tracks(known=True)
    path = tmp_path / "dog.tracks.json"
    write_tracks(path, original)
    raw = json.loads(path.read_text())
    assert raw["marker_set"] == "dog" and raw["joints"] == list(DOG)
    assert raw["known_3d"]["joints"] == list(DOG)
    back = read_tracks(path)
    assert back.marker_set == "dog" and back.joint_names == DOG
    np.testing.assert_array_equal(back.points, original.points)
    np.testing.assert_array_equal(back.weights, original.weights)
    np.testing.assert_array_equal(back.known_positions, original.known_positions)
    sub = back.select(("withers", "head"))
    assert sub.marker_set == "dog" and sub.points.shape == (5, 2, 2)


def test_human_files_stay_as_they_were(tmp_path):
    points = np.random.default_rng(0).uniform(0, 400, size=(2, 3, 2))
    t = Tracks(points, ("head", "left_wrist", "pelvis"), 25.0, (640, 480))
    write_tracks(tmp_path / "h.json", t)
    raw = json.loads((tmp_path / "h.json").read_text())
    assert "marker_set" not in raw
    assert read_tracks(tmp_path / "h.json").marker_set == "human"


def _write(path, marker_set, joints) -> None:
    d = {"format": FORMAT, "fps": 30, "image_size": [640, 480], "joints": joints}
    d["frames"] = [[[10.0 + 20 * i, 20.0] for i in range(len(joints))]]
    if marker_set is not None:
        d["marker_set"] = marker_set
    path.write_text(json.dumps(d))


@pytest.mark.parametrize(
    ("marker_set", "joints", "message"),
    [
        (
            None,
            ["withers", "head"],
            r"dog.json: expected joint names of \['pelvis', .*got unknown \['withers'\] "
            r"\(names of marker set 'dog': the file should say \"marker_set\": \"dog\"\)",
        ),
        (
            "dog",
            ["withers", "left_wrist", "pelvis"],
            r"dog.json: expected marker names of set 'dog', \['head', .*got unknown \['pelvis'\]"
            r" \(names of marker set 'human'",
        ),
        ("cat", ["head"], r"dog.json: expected marker_set one of \['human', 'dog', .*got 'cat'"),
        ("../dog", ["head"], r"dog.json: expected marker_set one of .*got '../dog'"),
        (3, ["head"], r"dog.json: expected marker_set one of .*got 3"),
        ("dog", [], r"dog.json: expected at least one joint of set 'dog', \['head'"),
        ("dog", ["head", "head"], r"dog.json: expected unique marker names, got duplicates"),
    ],
)
def test_points_of_the_wrong_set_name_file_and_field(tmp_path, marker_set, joints, message):
    path = tmp_path / "dog.json"
    _write(path, marker_set, joints)
    with pytest.raises(InputError, match=message) as info:
        read_tracks(path)
    assert "\n" not in str(info.value)


def test_known_poses_of_a_dog_file_need_every_dog_marker(tmp_path):
    path = tmp_path / "k.json"
    write_tracks(path, _dog_tracks(known=True))
    d = json.loads(path.read_text())
    d["known_3d"]["joints"] = d["known_3d"]["joints"][:-1]
    d["known_3d"]["points"][0] = d["known_3d"]["points"][0][:-1]
    path.write_text(json.dumps(d))
    with pytest.raises(InputError, match=r"k.json: expected 'known_3d' joints to be all 17 "
                       r"markers of the set, .*missing \['right_hind_paw'\]"):  # fmt: skip
        read_tracks(path)


def test_dog_marker_file_round_trips_and_checks_names(tmp_path):
    names = ("head", "withers", "sacrum", "left_front_paw")
    m = Markers(0, names, [[10, 10], [50, 40], [90, 45], [50, 90]], (640, 480), marker_set="dog")
    write_markers(tmp_path / "m.json", m)
    assert json.loads((tmp_path / "m.json").read_text())["marker_set"] == "dog"
    back = read_markers(tmp_path / "m.json")
    assert back.marker_set == "dog" and back.joint_names == names
    with pytest.raises(InputError, match=r"expected joint names of .*got unknown \['withers'"):
        Markers(0, names, [[10, 10], [50, 40], [90, 45], [50, 90]], (640, 480))
