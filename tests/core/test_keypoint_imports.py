"""Any detector's keypoints -> Tracks: COCO keypoint JSON (results, annotations, per-frame) and
BlazePose landmarks (JSON, long and wide CSV), from the real walk projected, so the mapping is
checked numerically; the kind told by content; one clear line for bad files."""

import json

import numpy as np
import pytest

from core.body.canonical import CANONICAL_JOINTS
from core.errors import InputError
from core.formats.blazepose import BLAZEPOSE_33, read_blazepose
from core.formats.coco import COCO_17, read_coco_keypoints
from core.formats.keypoint_files import keypoint_kind, read_keypoint_file
from core.formats.tracks import read_tracks, write_tracks

from .hostile_data import (
    blazepose_csv,
    blazepose_json,
    blazepose_landmarks,
    coco_results,
    needs_data,
    projected_walk,
)

pytestmark = needs_data
SIZE = (1280, 720)
F14 = (
    "neck", "head", "left_shoulder", "left_elbow", "left_wrist", "right_shoulder", "right_elbow",
    "right_wrist", "left_hip", "left_knee", "left_ankle", "right_hip", "right_knee", "right_ankle",
)  # fmt: skip


def _write(path, data) -> str:
    path.write_text(data if isinstance(data, str) else json.dumps(data), encoding="utf-8")
    return path


def _column(tracks, name):
    return tracks.joint_names.index(name)


def _check_mapping(tracks, truth_px, keypoints, layout, tol):
    """Every mapped joint at its keypoint and the projection; the neck between the shoulders
    with the smaller shoulder confidence."""
    assert tracks.joint_names == F14
    c = CANONICAL_JOINTS.index
    for k, joint in layout.items():
        j = _column(tracks, joint)
        np.testing.assert_allclose(tracks.points[:, j], truth_px[:, c(joint)], atol=tol)
        np.testing.assert_allclose(tracks.weights[:, j], keypoints[:, k, -1], atol=1e-12)
    ls, rs = _column(tracks, "left_shoulder"), _column(tracks, "right_shoulder")
    neck = _column(tracks, "neck")
    np.testing.assert_allclose(
        tracks.points[:, neck], (tracks.points[:, ls] + tracks.points[:, rs]) / 2, atol=1e-9
    )
    np.testing.assert_allclose(
        tracks.weights[:, neck], np.minimum(tracks.weights[:, ls], tracks.weights[:, rs])
    )
    # the midpoint of the real shoulders is near, not at, the canonical neck
    gap = np.linalg.norm(tracks.points[:, neck] - truth_px[:, c("neck")], axis=1)
    assert 0.0 < gap.max() < 0.2 * np.ptp(truth_px[..., 1], axis=1).min()


def test_coco_results_map_onto_f14_with_their_scores(tmp_path):
    results = coco_results(6)
    path = _write(tmp_path / "person_keypoints_results.json", results)
    tracks = read_coco_keypoints(path, SIZE, fps=25.0)
    keypoints = np.array([r["keypoints"] for r in results]).reshape(6, 17, 3)
    _check_mapping(tracks, projected_walk(6), keypoints, COCO_17, tol=0.006)
    assert tracks.meta["image_ids"] == [1, 2, 3, 4, 5, 6] and tracks.fps == 25.0
    assert tracks.meta["model"] == "COCO-17" and tracks.image_size == SIZE
    # the track file keeps the confidences as per-point weights
    write_tracks(tmp_path / "out.json", tracks)
    again = read_tracks(tmp_path / "out.json")
    np.testing.assert_array_equal(again.weights, tracks.weights)
    np.testing.assert_array_equal(again.points, tracks.points)


def test_coco_annotations_flags_and_image_size_from_the_file(tmp_path):
    results = coco_results(3)
    for r in results:
        kp = np.array(r["keypoints"]).reshape(17, 3)
        kp[:, 2] = 2
        kp[9, 2] = 1  # left wrist labelled but hidden
        kp[16] = 0  # right ankle not labelled
        r["keypoints"] = kp.ravel().tolist()
        r["num_keypoints"] = 16
    images = [
        {"id": i + 1, "width": 1280, "height": 720, "file_name": f"{i}.jpg"} for i in range(3)
    ]
    path = _write(tmp_path / "gt.json", {"images": images, "annotations": results})
    tracks = read_coco_keypoints(path)
    assert tracks.image_size == SIZE
    w = dict(zip(tracks.joint_names, tracks.weights[0], strict=True))
    assert (w["left_wrist"], w["head"], w["neck"]) == (0.5, 1.0, 1.0)
    assert np.isnan(tracks.points[:, _column(tracks, "right_ankle")]).all()
    assert np.isnan(w["right_ankle"])


def test_coco_frames_follow_one_person_and_keep_gaps(tmp_path):
    results = coco_results(4)
    walker = [r["keypoints"] for r in results]
    bystander = (np.array(walker[0]).reshape(17, 3) + [400, 0, 0]).ravel()
    bystander[2::3] = 0.99  # more confident than the walker
    frames = [[walker[0]], [{"keypoints": bystander.tolist()}, {"keypoints": walker[1]}], []]
    frames.append([walker[3], bystander.tolist()])
    tracks = read_coco_keypoints(
        _write(tmp_path / "f.json", {"frames": frames, "image_size": SIZE})
    )
    assert tracks.meta["person"] == [0, 1, -1, 0]
    head = _column(tracks, "head")
    np.testing.assert_allclose(
        tracks.points[[0, 1, 3], head], projected_walk(4)[[0, 1, 3], 4], atol=0.006
    )
    assert np.isnan(tracks.points[2]).all()
    # image ids of a video keep their gaps as frames; far-apart photo ids keep their order
    for r, i in zip(results, (10, 11, 13, 13), strict=True):
        r["image_id"] = i
    tracks = read_coco_keypoints(_write(tmp_path / "r.json", results), SIZE)
    assert tracks.meta["image_ids"] == [10, 11, 12, 13] and tracks.meta["people"] == [1, 1, 0, 2]
    for r, i in zip(results, (397133, 37777, 252219, 87038), strict=True):
        r["image_id"] = i
    tracks = read_coco_keypoints(_write(tmp_path / "p.json", results), SIZE)
    assert tracks.meta["image_ids"] == [37777, 87038, 252219, 397133]


def test_blazepose_json_and_both_csv_layouts_agree(tmp_path):
    marks = blazepose_landmarks(5)
    truth = projected_walk(5)
    json_tracks = read_blazepose(_write(tmp_path / "pose.json", blazepose_json(5)))
    assert json_tracks.meta["normalised"] and json_tracks.image_size == SIZE
    # x, y rounded to 1e-6 of the frame: within 1280e-6 px
    _check_mapping(json_tracks, truth, marks, BLAZEPOSE_33, tol=2e-3)
    for name, text in (("long.csv", blazepose_csv(5)), ("wide.csv", blazepose_csv(5, wide=True))):
        tracks = read_blazepose(_write(tmp_path / name, text), SIZE)
        np.testing.assert_allclose(tracks.points, json_tracks.points, atol=1e-9)
        np.testing.assert_allclose(tracks.weights, json_tracks.weights, atol=1e-12)


def test_blazepose_pixels_several_poses_and_low_visibility(tmp_path):
    marks = blazepose_landmarks(3)
    marks[..., :2] *= SIZE  # pixel coordinates: no image size needed from the file
    marks[1, 15, 3] = 0.05  # left wrist barely visible
    other = marks[0].copy()
    other[:, 0] += 300.0
    frames = [[other.tolist(), marks[0].tolist()], marks[1].tolist(), {"landmarks": None}]
    tracks = read_blazepose(_write(tmp_path / "px.json", frames), SIZE)
    assert not tracks.meta["normalised"]
    assert tracks.meta["people"] == [2, 1, 0]
    wrist = _column(tracks, "left_wrist")
    assert np.isnan(tracks.points[1, wrist]).all()
    stricter = read_blazepose(tmp_path / "px.json", SIZE, min_confidence=0.9)
    assert np.isfinite(stricter.points[0]).all(axis=1).sum() < 14


def test_the_kind_is_told_by_content(tmp_path):
    files = {
        "a.json": coco_results(2),
        "b.json": blazepose_json(2),
        "c.csv": blazepose_csv(2),
        "d.json": {"people": []},
    }
    kinds = [keypoint_kind(_write(tmp_path / n, d)) for n, d in files.items()]
    assert kinds == ["coco", "blazepose", "blazepose", "openpose"]
    write_tracks(tmp_path / "t.json", read_keypoint_file(tmp_path / "a.json", SIZE))
    assert keypoint_kind(tmp_path / "t.json") == "tracks"
    with pytest.raises(InputError, match=r"x.json: expected a keypoint file .* got JSON that is"):
        keypoint_kind(_write(tmp_path / "x.json", [[1, 2]]))
    assert keypoint_kind(_write(tmp_path / "y.json", {"format": "other/1"})) == "tracks"


def _bad_coco(tmp_path, edit):
    results = coco_results(2)
    edit(results)
    return _write(tmp_path / "bad.json", results)


@pytest.mark.parametrize(
    ("edit", "match"),
    [
        (lambda r: r[1].update(keypoints=r[1]["keypoints"][:50]),
         r"bad.json: results item 1: expected 'keypoints' of 17 x 3 numbers, got 50"),
        (lambda r: r[0]["keypoints"].__setitem__(5, 3.0),
         r"bad.json: results item 0: expected each keypoint's v as a score in \[0, 1\] or a COCO "
         r"visibility flag 0, 1 or 2, got 3.0"),
        (lambda r: r[0]["keypoints"].__setitem__(5, 1.5),
         r"bad.json: frame 0: person 0: keypoint 1: expected a confidence in \[0, 1\], got 1.5"),
        (lambda r: r[0]["keypoints"].__setitem__(3, "12"),
         r"bad.json: results item 0: expected numbers in 'keypoints', got '12' at index 3"),
        (lambda r: r[0].update(image_id=[1]),
         r"bad.json: results item 0: expected an 'image_id' .* got \[1\]"),
        (lambda r: r[0]["keypoints"].__setitem__(0, 1e9),
         r"bad.json: frame 0: person 0: keypoint 0: expected x and y within \+-1e\+06 px"),
    ],
)  # fmt: skip
def test_bad_coco_files_are_one_clear_line(tmp_path, edit, match):
    path = _bad_coco(tmp_path, edit)
    with pytest.raises(InputError, match=match) as e:
        read_coco_keypoints(path, SIZE)
    assert "\n" not in str(e.value)


def test_a_missing_image_size_is_said(tmp_path):
    path = _write(tmp_path / "r.json", coco_results(2))
    with pytest.raises(InputError, match=r"r.json: expected the image size .*--image-size W H"):
        read_coco_keypoints(path)
    csv = _write(tmp_path / "pose.csv", blazepose_csv(2))
    with pytest.raises(InputError, match=r"pose.csv: expected the image size for normalised "):
        read_blazepose(csv)
    with pytest.raises(InputError, match=r"expected the image size .* for OpenPose keypoints"):
        read_keypoint_file(_write(tmp_path / "op_keypoints.json", {"people": []}))


@pytest.mark.parametrize(
    ("name", "text", "match"),
    [
        ("a.csv", "frame,landmark,x,y\n0,40,0.5,0.5\n",
         r"a.csv: row 2, column 'landmark': expected a landmark 0-32, got 40.0"),
        ("b.csv", "frame,landmark,x,y\n0,1,0.5,abc\n",
         r"b.csv: row 2, column 'y': expected a finite number, got 'abc'"),
        ("c.csv", "frame,x0,y0\n0,0.5,0.5\n",
         r"c.csv: expected a long CSV .* got no columns \['x1', 'y1', 'x2', 'y2'\]"),
        ("d.csv", "frame,landmark,x,y\n0.5,1,0.5,0.5\n",
         r"d.csv: row 2, column 'frame': expected a whole frame number, got 0.5"),
        ("e.json", json.dumps([[{"x": 0.5, "y": 0.5}] * 32]),
         r"e.json: frame 0, pose 0: expected 33 landmarks, got 32"),
        ("f.json", json.dumps([[{"x": 0.5, "y": "top"}] * 33]),
         r"e?f.json: frame 0, pose 0, landmark 0 \(nose\): 'y' as a finite number"),
        ("g.json", json.dumps({"frames": []}), r"g.json: expected 'frames' as a list of frames"),
    ],
)  # fmt: skip
def test_bad_blazepose_files_are_one_clear_line(tmp_path, name, text, match):
    with pytest.raises(InputError, match=match):
        read_blazepose(_write(tmp_path / name, text), SIZE)
