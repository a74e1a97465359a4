"""Track files and a Movie Clip: tracks JSON export/import, OpenPose import, bad files."""

import json

import numpy as np
import pytest

SIZE = (320, 240)
N_FRAMES = 8
F5 = ("head", "left_wrist", "right_wrist", "left_ankle", "right_ankle")


@pytest.fixture(scope="module")
def registered():
    import pose_from_video

    pose_from_video.register()
    yield
    pose_from_video.unregister()


@pytest.fixture(scope="module")
def frames_dir(tmp_path_factory):
    import bpy

    folder = tmp_path_factory.mktemp("frames")
    image = bpy.data.images.new("grey", *SIZE)
    image.file_format = "PNG"
    for t in range(N_FRAMES):
        image.filepath_raw = str(folder / f"frame_{t + 1:04d}.png")
        image.save()
    bpy.data.images.remove(image)
    return folder


@pytest.fixture
def clip(registered, frames_dir):
    import bpy

    clip = bpy.data.movieclips.load(str(frames_dir / "frame_0001.png"))
    bpy.context.scene.active_clip = clip
    return clip


def _snapshot(clip) -> dict:
    """Every track's markers (frame, co, mute) and the key frames, to compare a clip against."""
    from pose_from_video.video import keyframes

    return {
        "tracks": {
            t.name: [(m.frame, tuple(m.co), m.mute) for m in t.markers]
            for t in clip.tracking.tracks
        },
        "keys": keyframes.keyframes_of_clip(clip),
    }


def _tracks():
    from core.formats.tracks import Tracks

    rng = np.random.default_rng(0)
    points = rng.uniform(5, 235, size=(N_FRAMES, 5, 2))
    points[1, 2] = np.nan
    points[4:, 0] = np.nan
    return Tracks(points, F5, 30.0, SIZE, (0, 6))


def test_tracks_json_round_trip_keeps_nan_and_key_frames(clip, tmp_path):
    import bpy

    from core.formats.tracks import read_tracks, write_tracks
    from pose_from_video.video import bridge, keyframes

    source = _tracks()
    write_tracks(tmp_path / "in.json", source)
    result = bpy.ops.pose_from_video.import_tracks(filepath=str(tmp_path / "in.json"))
    assert result == {"FINISHED"}
    assert [t.name for t in clip.tracking.tracks] == list(F5)
    assert keyframes.keyframes_of_clip(clip) == (0, 6)
    assert clip.tracking.tracks["right_wrist"].markers.find_frame(2, exact=True).mute

    out = tmp_path / "out.json"
    bpy.context.scene.render.fps = 30
    assert bpy.ops.pose_from_video.export_tracks(filepath=str(out)) == {"FINISHED"}
    back = read_tracks(out)
    assert back.joint_names == F5 and back.keyframes == (0, 6) and back.image_size == SIZE
    assert back.fps == 30.0
    np.testing.assert_allclose(back.points, source.points, atol=1e-4, equal_nan=True)
    assert np.isnan(back.points[4:, 0]).all() and np.isnan(back.points[1, 2]).all()

    # Importing again replaces the tracks: same names, new positions, no duplicates.
    moved = type(source)(source.points + 3.0, F5, 30.0, SIZE, ())
    write_tracks(tmp_path / "moved.json", moved)
    bpy.ops.pose_from_video.import_tracks(filepath=str(tmp_path / "moved.json"))
    assert len(clip.tracking.tracks) == 5
    again = bridge.tracks_from_clip(clip, fps=30.0)
    np.testing.assert_allclose(again.points, moved.points, atol=1e-4, equal_nan=True)
    assert again.keyframes == ()


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("{not json", r"bad.json: expected JSON, got a syntax error at line 1"),
        ('{"format": "other/1"}', r"bad.json: expected format 'pose_from_video.tracks/1'"),
        (
            json.dumps(
                {
                    "format": "pose_from_video.tracks/1",
                    "fps": 30,
                    "image_size": [320, 240],
                    "joints": ["head", "nose"],
                    "frames": [[None, None]],
                }
            ),
            r"bad.json: expected joint names of .* got unknown \['nose'\]",
        ),
    ],
)
def test_bad_tracks_file_is_reported_and_leaves_the_clip_alone(clip, tmp_path, text, match):
    import bpy

    from pose_from_video.video import bridge

    bridge.clip_from_tracks(clip, _tracks())
    before = _snapshot(clip)
    (tmp_path / "bad.json").write_text(text)
    with pytest.raises(RuntimeError, match=match):
        bpy.ops.pose_from_video.import_tracks(filepath=str(tmp_path / "bad.json"))
    assert _snapshot(clip) == before


def _write_openpose(folder, frames, n_keypoints) -> None:
    """OpenPose files: ``frames`` lists per frame the people, each a dict keypoint -> (x, y, c);
    the other keypoints are 0, 0, 0 (not found)."""
    folder.mkdir()
    for t, people in enumerate(frames):
        rows = []
        for person in people:
            values = np.zeros((n_keypoints, 3))
            for k, xyc in person.items():
                values[k] = xyc
            rows.append({"pose_keypoints_2d": values.ravel().tolist()})
        (folder / f"video_{t:012d}_keypoints.json").write_text(json.dumps({"people": rows}))


def test_openpose_body25_import_follows_one_person(clip, tmp_path):
    import bpy

    from pose_from_video.video import bridge, keyframes

    keyframes.set_keyframes(clip, (2,))
    near = {0: (100, 50, 0.9), 4: (80, 100, 0.9), 7: (120, 100, 0.9), 22: (90, 220, 0.9)}
    far = {0: (250, 50, 0.6), 4: (230, 100, 0.6), 7: (270, 100, 0.6), 22: (240, 220, 0.6)}

    def shifted(person, dx, conf=None):
        return {k: (x + dx, y, conf or c) for k, (x, y, c) in person.items()}

    frames = [[far, near]]  # the more confident is the second listed
    frames += [[shifted(far, -2, 0.99), shifted(near, 3 * t)] for t in range(1, 5)]
    frames += [[]]  # nobody
    frames += [[shifted(near, 20, 0.05)]]  # too unsure: missing
    frames += [[shifted(near, 25)]]
    _write_openpose(tmp_path / "op", frames, 25)
    result = bpy.ops.pose_from_video.import_openpose(directory=str(tmp_path / "op"))
    assert result == {"FINISHED"}
    assert len(clip.tracking.tracks) == 17
    tracks = bridge.tracks_from_clip(clip, ("head", "right_wrist", "left_wrist", "right_foot"))
    expected = np.array([[p[k][:2] for k in (0, 4, 7, 22)] for p in [near]], float)
    np.testing.assert_allclose(tracks.points[0], expected[0], atol=1e-4)
    for t in range(1, 5):
        np.testing.assert_allclose(tracks.points[t], expected[0] + [3 * t, 0], atol=1e-4)
    assert np.isnan(tracks.points[5:7]).all()
    np.testing.assert_allclose(tracks.points[7], expected[0] + [25, 0], atol=1e-4)
    neck = bridge.tracks_from_clip(clip, ("neck",))
    assert np.isnan(neck.points).all()  # never found: a track of disabled markers
    assert keyframes.keyframes_of_clip(clip) == (2,)  # OpenPose has no key frames: kept


def test_openpose_coco_import(clip, tmp_path):
    import bpy

    from pose_from_video.video import bridge

    person = {1: (160, 60, 0.8), 8: (150, 130, 0.8), 11: (170, 130, 0.8), 13: (172, 230, 0.8)}
    _write_openpose(tmp_path / "op", [[person]] * N_FRAMES, 18)
    assert bpy.ops.pose_from_video.import_openpose(directory=str(tmp_path / "op")) == {"FINISHED"}
    assert len(clip.tracking.tracks) == 14 and "pelvis" not in clip.tracking.tracks
    tracks = bridge.tracks_from_clip(clip, ("neck", "right_hip", "left_hip", "left_ankle"))
    np.testing.assert_allclose(
        tracks.points, np.tile([[160, 60], [150, 130], [170, 130], [172, 230]], (N_FRAMES, 1, 1))
    )


def test_malformed_openpose_is_reported_and_leaves_the_clip_alone(clip, tmp_path):
    import bpy

    from pose_from_video.video import bridge

    bridge.clip_from_tracks(clip, _tracks())
    before = _snapshot(clip)
    folder = tmp_path / "op"
    _write_openpose(folder, [[{0: (1, 2, 0.9)}]] * 3, 25)
    (folder / "video_000000000001_keypoints.json").write_text('{"people": [{"x": 1}]}')
    with pytest.raises(RuntimeError, match=r"video_000000000001_keypoints.json: person 0"):
        bpy.ops.pose_from_video.import_openpose(directory=str(folder))
    with pytest.raises(RuntimeError, match=r"expected OpenPose \*_keypoints.json files"):
        bpy.ops.pose_from_video.import_openpose(directory=str(tmp_path))
    assert _snapshot(clip) == before


def test_known_3d_poses_travel_with_the_clip(clip, tmp_path):
    import bpy

    from core.formats.tracks import Tracks, read_tracks, write_tracks
    from pose_from_video.video import bridge, keyframes

    base = _tracks()
    known = np.random.default_rng(1).normal(size=(2, 19, 3))
    source = Tracks(base.points, F5, 30.0, SIZE, (0, 6), {}, (5, 1), known)
    write_tracks(tmp_path / "in.json", source)
    assert bpy.ops.pose_from_video.import_tracks(filepath=str(tmp_path / "in.json")) == {"FINISHED"}
    assert keyframes.KNOWN_3D_PROP in clip
    bpy.context.scene.render.fps = 30
    out = tmp_path / "out.json"
    assert bpy.ops.pose_from_video.export_tracks(filepath=str(out)) == {"FINISHED"}
    back = read_tracks(out)
    assert back.known_frames == (1, 5)
    np.testing.assert_array_equal(back.known_positions, known[::-1])
    # tracks without known poses take them away; a broken property is reported, not ignored
    write_tracks(tmp_path / "plain.json", base)
    bpy.ops.pose_from_video.import_tracks(filepath=str(tmp_path / "plain.json"))
    assert keyframes.KNOWN_3D_PROP not in clip
    assert bridge.tracks_from_clip(clip, fps=30.0).known_frames == ()
    clip[keyframes.KNOWN_3D_PROP] = "{broken"
    with pytest.raises(ValueError, match="pose_from_video_known_3d' as JSON with 'frames'"):
        bridge.tracks_from_clip(clip, fps=30.0)
    del clip[keyframes.KNOWN_3D_PROP]
