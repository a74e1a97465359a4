"""Joint markers on a Movie Clip: adding them, key frames, reading tracks back, the overlay."""

import numpy as np
import pytest

SIZE = (320, 240)
N_FRAMES = 12
F5 = ("head", "left_wrist", "right_wrist", "left_ankle", "right_ankle")


@pytest.fixture(scope="module")
def registered():
    import pose_from_video

    pose_from_video.register()
    yield
    pose_from_video.unregister()


@pytest.fixture(scope="module")
def frames_dir(tmp_path_factory):
    """A 12-frame grey image sequence (the markers' pixels do not matter here)."""
    import bpy

    folder = tmp_path_factory.mktemp("frames")
    image = bpy.data.images.new("grey", *SIZE)
    image.pixels.foreach_set(np.full(SIZE[0] * SIZE[1] * 4, 0.5, np.float32))
    image.file_format = "PNG"
    for t in range(N_FRAMES):
        image.filepath_raw = str(folder / f"frame_{t + 1:04d}.png")
        image.save()
    bpy.data.images.remove(image)
    return folder


@pytest.fixture
def clip(registered, frames_dir):
    import bpy

    scene = bpy.context.scene
    clip = bpy.data.movieclips.load(str(frames_dir / "frame_0001.png"))
    scene.active_clip = clip
    scene.frame_start, scene.frame_end = 1, N_FRAMES
    return clip


def _marker_px(track, clip_frame: int) -> tuple[float, float]:
    marker = track.markers.find_frame(clip_frame, exact=True)
    return marker.co[0] * SIZE[0], (1.0 - marker.co[1]) * SIZE[1]


def test_add_markers_creates_the_sets_tracks_with_their_sizes(clip):
    import bpy

    scene = bpy.context.scene
    scene.frame_set(4)
    assert bpy.ops.pose_from_video.add_markers() == {"FINISHED"}
    assert [t.name for t in clip.tracking.tracks] == list(F5)
    for track in clip.tracking.tracks:
        marker = track.markers.find_frame(4, exact=True)
        assert marker is not None and not marker.mute
        corners = np.array([tuple(c) for c in marker.pattern_corners]) * SIZE
        # 3% of 240 px is 7 px: the floor of 15 px holds, and the search area is 3 x 15 px
        np.testing.assert_allclose(np.ptp(corners, axis=0), [15, 15], atol=1e-3)
        search = (np.array(marker.search_max) - np.array(marker.search_min)) * SIZE
        np.testing.assert_allclose(search, [45, 45], atol=1e-3)
    # T-pose layout: head above the wrists, wrists apart, ankles below, inside the frame
    px = {t.name: _marker_px(t, 4) for t in clip.tracking.tracks}
    assert px["head"][1] < px["left_wrist"][1] < px["left_ankle"][1]
    assert px["right_wrist"][0] < px["head"][0] < px["left_wrist"][0]  # the figure faces us
    assert all(0 < x < SIZE[0] and 0 < y < SIZE[1] for x, y in px.values())

    scene.pose_from_video.marker_set = "F14"
    scene.pose_from_video.pattern_size = 21
    assert bpy.ops.pose_from_video.add_markers() == {"FINISHED"}
    names = [t.name for t in clip.tracking.tracks]
    assert len(names) == len(set(names)) == 5 + 14 - 5  # head/wrists/ankles were not duplicated
    neck = clip.tracking.tracks["neck"].markers.find_frame(4, exact=True)
    corners = np.array([tuple(c) for c in neck.pattern_corners]) * SIZE
    np.testing.assert_allclose(np.ptp(corners, axis=0), [21, 21], atol=1e-3)
    assert bpy.ops.pose_from_video.add_markers() == {"FINISHED"}
    assert len(clip.tracking.tracks) == len(names)


def test_add_markers_needs_a_clip(registered):
    import bpy

    assert not bpy.ops.pose_from_video.add_markers.poll()
    with pytest.raises(RuntimeError, match="Open a Movie Clip"):
        bpy.ops.pose_from_video.add_markers()


def test_mark_keyframe_toggles_and_tracks_report_key_frames(clip):
    import bpy

    from pose_from_video.video import bridge, keyframes

    scene = bpy.context.scene
    scene.frame_set(1)
    bpy.ops.pose_from_video.add_markers()
    for frame in (3, 8, 3, 10):
        scene.frame_set(frame)
        assert bpy.ops.pose_from_video.mark_keyframe() == {"FINISHED"}
    assert keyframes.keyframes_of_clip(clip) == (7, 9)  # 0-based: scene frames 8 and 10
    tracks = bridge.tracks_from_clip(clip, fps=24.0)
    assert tracks.keyframes == (7, 9)
    assert tracks.joint_names == F5
    assert tracks.points.shape == (N_FRAMES, 5, 2)
    assert tracks.fps == 24.0  # an image sequence has no fps of its own
    assert tracks.image_size == SIZE
    # Only frame 1 has markers: every other frame is missing.
    assert np.isfinite(tracks.points[0]).all() and np.isnan(tracks.points[1:]).all()
    scene.frame_set(N_FRAMES + 5)
    with pytest.raises(RuntimeError, match="Frame 17 is outside the clip"):
        bpy.ops.pose_from_video.mark_keyframe()
    assert keyframes.keyframes_of_clip(clip) == (7, 9)


def test_tracks_from_clip_reads_markers_with_the_clip_offset(clip):
    from core.formats.tracks import Tracks
    from pose_from_video.video import bridge

    rng = np.random.default_rng(0)
    points = rng.uniform(10, 230, size=(N_FRAMES, 3, 2))
    points[2, 1] = np.nan
    points[5:, 2] = np.nan
    names = ("neck", "left_knee", "right_foot")
    clip.frame_start = 20  # scene frame 20 shows clip frame 1 = core frame 0
    bridge.clip_from_tracks(clip, Tracks(points, names, 30.0, SIZE, (0, 4)))
    knee = clip.tracking.tracks["left_knee"]
    assert knee.markers.find_frame(3, exact=True).mute  # frame 2 of the tracks
    assert [m.frame for m in knee.markers] == list(range(1, N_FRAMES + 1))
    back = bridge.tracks_from_clip(clip, names, fps=30.0)
    np.testing.assert_allclose(back.points, points, atol=1e-4, equal_nan=True)
    assert back.keyframes == (0, 4)
    assert bridge.clip_frame_index(clip, 20) == 0 and bridge.scene_frame_of(clip, 3) == 23
    with pytest.raises(ValueError, match=r"expected tracks named .* got none for \['head'\]"):
        bridge.tracks_from_clip(clip, ("head", "neck"))


def test_tracks_from_an_untracked_clip_is_an_error(clip):
    from core.errors import InputError
    from pose_from_video.video import bridge

    with pytest.raises(InputError, match="add joint markers first"):
        bridge.tracks_from_clip(clip)
    with pytest.raises(InputError, match=r"expected a frame in 0..11, got 12"):
        bridge.add_joint_tracks(clip, F5, 12)
    with pytest.raises(InputError, match=r"expected canonical joint names .* got \['nose'\]"):
        bridge.add_joint_tracks(clip, ("nose",), 0)
    assert len(clip.tracking.tracks) == 0


def test_next_residual_frame_jumps_and_needs_a_result(clip):
    import bpy

    from pose_from_video.video import result_link

    scene = bpy.context.scene
    scene.frame_set(1)
    with pytest.raises(
        RuntimeError, match="Reconstruct first: expected a result armature of clip 'frame_0001.png'"
    ):
        bpy.ops.pose_from_video.next_residual_frame()
    obj = bpy.data.objects.new("result", None)
    scene.collection.objects.link(obj)
    result_link.link_result(obj, clip)
    residual = np.full(N_FRAMES, 1.0)
    residual[[4, 9]] = 30.0
    obj[result_link.RESIDUAL_PROP] = residual.tolist()
    assert bpy.ops.pose_from_video.next_residual_frame(threshold=10.0) == {"FINISHED"}
    assert scene.frame_current == 5
    bpy.ops.pose_from_video.next_residual_frame(threshold=10.0)
    assert scene.frame_current == 10
    bpy.ops.pose_from_video.next_residual_frame(threshold=10.0)  # wraps round
    assert scene.frame_current == 5
    assert bpy.ops.pose_from_video.next_residual_frame(threshold=50.0) == {"CANCELLED"}
    assert scene.frame_current == 5
    bpy.ops.pose_from_video.next_residual_frame()  # 0: twice the mean (5.8 px)
    assert scene.frame_current == 10


def test_overlay_segments_and_registration(clip):
    import bpy

    from core.body.canonical import CANONICAL_JOINTS
    from pose_from_video import overlay
    from pose_from_video.video import result_link

    assert overlay.is_registered()  # the package registered it
    overlay.unregister()
    overlay.unregister()
    assert not overlay.is_registered()
    overlay.register()
    overlay.register()
    assert overlay.is_registered()

    rng = np.random.default_rng(0)
    projected = rng.uniform(0, 200, size=(N_FRAMES, 19, 2))
    projected[3, CANONICAL_JOINTS.index("left_elbow")] = np.nan
    obj = bpy.data.objects.new("result", None)
    bpy.context.scene.collection.objects.link(obj)
    result_link.link_result(obj, clip)
    result_link.store_projection(obj, projected)
    assert result_link.result_for_clip(bpy.context.scene, clip) == obj
    points, names = result_link.projection_at(obj, 3)
    np.testing.assert_array_equal(points, projected[3])
    assert result_link.projection_at(obj, N_FRAMES) is None
    segments = overlay.skeleton_segments(points, names)
    assert segments.shape == (18 - 2, 2, 2)  # 18 bones, minus the two at the left elbow
    pelvis, spine = CANONICAL_JOINTS.index("pelvis"), CANONICAL_JOINTS.index("spine")
    np.testing.assert_array_equal(segments[0], projected[3, [pelvis, spine]])
    # A subset of joints: only bones between present joints are drawn.
    sub = overlay.skeleton_segments(np.array([[1.0, 2.0], [3.0, 4.0]]), ("right_knee", "right_hip"))
    np.testing.assert_array_equal(sub, [[[3.0, 4.0], [1.0, 2.0]]])
    view = overlay.view_from_pixels(np.array([[10.0, 40.0]]), image_height=240, pixel_aspect=2.0)
    np.testing.assert_allclose(view, [[10.0, 100.0]])


def test_store_projection_checks_its_shape():
    import bpy

    from core.errors import InputError
    from pose_from_video.video import result_link

    obj = bpy.data.objects.new("result", None)
    with pytest.raises(InputError, match=r"expected projected_px of shape \(n_frames, 19, 2\)"):
        result_link.store_projection(obj, np.zeros((4, 5, 2)))
    result_link.store_projection(obj, np.zeros((4, 2, 2)), ("head", "neck"))
    assert result_link.projection_at(obj, 3)[1] == ("head", "neck")


def test_clip_panel_is_registered_and_its_buttons_exist(registered):
    """Panels never draw in background mode; at least every button's operator must exist."""
    import re
    from pathlib import Path

    import bpy

    from pose_from_video.video import panels as clip_panel

    panel = bpy.types.Panel.bl_rna_get_subclass_py("POSE_FROM_VIDEO_PT_clip")
    assert panel is not None and panel.bl_space_type == "CLIP_EDITOR"
    assert (panel.bl_region_type, panel.bl_category) == ("UI", "Pose from Video")
    source = Path(clip_panel.__file__).read_text(encoding="utf-8")
    names = set(re.findall(r'"pose_from_video\.(\w+)"', source))
    assert {"add_markers", "track", "mark_keyframe", "reconstruct", "build_kb"} <= names
    missing = [n for n in sorted(names) if not hasattr(bpy.types, f"POSE_FROM_VIDEO_OT_{n}")]
    assert not missing


def test_a_known_pose_is_taken_from_the_active_armature_and_toggled_off(clip):
    import bpy

    from pose_from_video.video import bridge, keyframes
    from tests.blender.helpers_retarget import mixamo_rig, result_armature, walk_result

    scene = bpy.context.scene
    scene.frame_set(1)
    assert bpy.ops.pose_from_video.add_markers() == {"FINISHED"}
    walk = walk_result(N_FRAMES)
    obj = result_armature(walk)
    bpy.context.view_layer.objects.active = obj
    scene.frame_set(4)
    assert bpy.ops.pose_from_video.mark_known_pose() == {"FINISHED"}
    assert keyframes.known_pose_frames(clip) == (3,)
    tracks = bridge.tracks_from_clip(clip, fps=30.0)
    assert tracks.known_frames == (3,)
    # within a millimetre: the armature holds float32 and the clip's mean bone lengths
    np.testing.assert_allclose(tracks.known_positions[0], walk.positions[3], atol=1e-3)
    # a second frame from another rig (Mixamo names, other proportions)
    rig = mixamo_rig(legs=1.1)
    bpy.context.view_layer.objects.active = rig
    scene.frame_set(7)
    assert bpy.ops.pose_from_video.mark_known_pose() == {"FINISHED"}
    frames, points = keyframes.known_3d_of_clip(clip, N_FRAMES)
    assert frames == (3, 6) and np.isfinite(points).all()
    assert points[1, 0, 2] > 0.5  # the rig's pelvis stands above the ground
    # the same frame again forgets it, and undo brings it back
    name, rig_name, obj_name = clip.name, rig.name, obj.name
    bpy.ops.ed.undo_push(message="before")
    assert bpy.ops.pose_from_video.mark_known_pose("EXEC_DEFAULT", True) == {"FINISHED"}
    assert keyframes.known_pose_frames(clip) == (3,)
    assert bpy.ops.ed.undo() == {"FINISHED"}
    clip = bpy.data.movieclips[name]  # undo reloads the data blocks
    assert keyframes.known_pose_frames(clip) == (3, 6)
    bpy.context.view_layer.objects.active = bpy.data.objects[rig_name]
    bpy.context.scene.frame_set(7)
    bpy.ops.pose_from_video.mark_known_pose()
    bpy.context.scene.frame_set(4)
    bpy.ops.pose_from_video.mark_known_pose()
    assert keyframes.known_pose_frames(clip) == ()
    assert keyframes.KNOWN_3D_PROP not in clip
    for o in (obj_name, rig_name):
        bpy.data.objects.remove(bpy.data.objects[o])


def test_a_known_pose_needs_an_armature_that_maps_to_the_joints(clip):
    import bpy

    from pose_from_video.video import keyframes

    bpy.context.view_layer.objects.active = None
    assert not bpy.ops.pose_from_video.mark_known_pose.poll()
    data = bpy.data.armatures.new("Stick")
    obj = bpy.data.objects.new("Stick", data)
    bpy.context.collection.objects.link(obj)
    bpy.context.view_layer.objects.active = obj
    bpy.ops.object.mode_set(mode="EDIT")
    for i, name in enumerate(("a", "b")):
        bone = data.edit_bones.new(name)
        bone.head, bone.tail = (0, 0, i), (0, 0, i + 1)
    bpy.ops.object.mode_set(mode="OBJECT")
    bpy.context.scene.frame_set(2)
    with pytest.raises(RuntimeError, match="expected"):
        bpy.ops.pose_from_video.mark_known_pose()
    assert keyframes.known_pose_frames(clip) == ()
    bpy.data.objects.remove(obj)
