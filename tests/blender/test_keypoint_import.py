"""Import Tracks with any detector's keypoints (COCO results, BlazePose CSV): the markers at the
keypoints, the confidences keyed as the tracks' weights and read back for the solve, the kind
told by content, a bad file reported with the clip left alone (real bpy)."""

import json

import numpy as np
import pytest

from tests.core.hostile_data import blazepose_csv, coco_results, needs_data

pytestmark = needs_data
SIZE = (1280, 720)  # the frame size of hostile_data's projected walk
N_FRAMES = 6


@pytest.fixture(scope="module")
def registered():
    import pose_from_video

    pose_from_video.register()
    yield
    pose_from_video.unregister()


@pytest.fixture
def clip(registered, tmp_path):
    import bpy
    import cv2

    for t in range(N_FRAMES):
        cv2.imwrite(
            str(tmp_path / f"frame_{t + 1:04d}.png"), np.full((SIZE[1], SIZE[0], 3), 90, np.uint8)
        )
    clip = bpy.data.movieclips.load(str(tmp_path / "frame_0001.png"))
    bpy.context.scene.active_clip = clip
    return clip


@pytest.mark.parametrize("kind", ["coco", "blazepose"])
def test_import_puts_markers_and_keys_the_confidences_as_weights(kind, clip, tmp_path):
    import bpy

    from core.formats.keypoint_files import read_keypoint_file
    from pose_from_video.video import bridge

    if kind == "coco":
        path = tmp_path / "results.json"
        path.write_text(json.dumps(coco_results(N_FRAMES)))
    else:
        path = tmp_path / "landmarks.csv"
        path.write_text(blazepose_csv(N_FRAMES))
    expected = read_keypoint_file(path, SIZE)
    assert bpy.ops.pose_from_video.import_tracks(filepath=str(path)) == {"FINISHED"}
    back = bridge.tracks_from_clip(clip)
    assert back.joint_names == expected.joint_names and back.n_frames == N_FRAMES
    np.testing.assert_allclose(back.points, expected.points, atol=1e-3)  # float32 markers
    np.testing.assert_allclose(back.weights, expected.weights, atol=1e-6)
    assert back.weights.std() > 0.05  # real per-point confidences, not one constant


def test_a_bad_keypoint_file_is_one_line_and_leaves_the_clip_alone(clip, tmp_path):
    import bpy

    results = coco_results(N_FRAMES)
    results[2]["keypoints"] = results[2]["keypoints"][:48]
    path = tmp_path / "results.json"
    path.write_text(json.dumps(results))
    before = [t.name for t in clip.tracking.tracks]
    with pytest.raises(
        RuntimeError,
        match=r"results.json: results item 2: expected 'keypoints' of 17 x 3 numbers, got 48",
    ) as e:
        bpy.ops.pose_from_video.import_tracks(filepath=str(path))
    assert str(e.value).rstrip("\n").count("\n") == 0
    assert [t.name for t in clip.tracking.tracks] == before and clip.animation_data is None
