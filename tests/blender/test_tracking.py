"""Blender's tracker on the joint markers of a rendered video, against the true positions.

The video (tests/blender/helpers_render.py) is five coloured spheres moved by a CMU walk; the
right ankle's sphere disappears from frame 16 on, as if occluded, so its track must be lost there
and stay lost rather than follow something else.
"""

import numpy as np
import pytest

from tests.blender.helpers_render import RenderSettings, load_movie_clip, render_figure_video

N_FRAMES = 24
HIDDEN = {"right_ankle": 16}  # 0-based frame from which the sphere is gone


@pytest.fixture(scope="module")
def registered():
    import pose_from_video

    pose_from_video.register()
    yield
    pose_from_video.unregister()


@pytest.fixture(scope="module")
def video(tmp_path_factory):
    return render_figure_video(
        tmp_path_factory.mktemp("video"), RenderSettings(n_frames=N_FRAMES, hidden_from=HIDDEN)
    )


def _clip_editor():
    """The STYLE.md recipe: the startup window's largest area as a Clip Editor."""
    import bpy

    window = bpy.context.window_manager.windows[0]
    area = max(window.screen.areas, key=lambda a: a.width * a.height)
    area.type = "CLIP_EDITOR"
    region = next(r for r in area.regions if r.type == "WINDOW")
    return window, area, region, area.spaces.active


def _errors(tracks, video) -> np.ndarray:
    """(n_frames, n_joints) distances in pixels to the truth, NaN where the track is missing."""
    cols = [video.joint_names.index(n) for n in tracks.joint_names]
    return np.linalg.norm(tracks.points - video.points[:, cols], axis=-1)


def test_rendered_truth_is_where_the_spheres_are(video):
    """The helper's projection matches the pixels: each sphere's colour peaks at its point."""
    import bpy

    from tests.blender.helpers_render import MARKERS

    image = bpy.data.images.load(str(video.frames_dir / "frame_0010.png"))
    w, h = video.image_size
    rgb = np.empty(w * h * 4, np.float32)
    image.pixels.foreach_get(rgb)
    rgb = rgb.reshape(h, w, 4)[::-1, :, :3]  # rows from the top
    bpy.data.images.remove(image)
    for j, (name, colour) in enumerate(MARKERS.items()):
        match = np.all(np.abs(rgb - np.array(colour) ** (1 / 2.2)) < 0.12, axis=-1)
        ys, xs = np.nonzero(match)
        assert xs.size > 20, name
        centre = np.array([xs.mean() + 0.5, ys.mean() + 0.5])
        assert np.linalg.norm(centre - video.points[9, j]) < 0.75, name


def test_tracking_forwards_follows_the_spheres_and_loses_the_hidden_one(registered, video):
    import bpy

    from pose_from_video.video import bridge

    scene = bpy.context.scene
    clip = load_movie_clip(video)
    created = bridge.add_joint_tracks(clip, video.joint_names, 0, video.points[0])
    assert [t.name for t in created] == list(video.joint_names)
    window, area, region, space = _clip_editor()
    space.clip = clip
    scene.frame_set(1)
    with bpy.context.temp_override(window=window, area=area, region=region, space_data=space):
        assert bpy.ops.pose_from_video.track(backwards=False, method="BLENDER") == {"FINISHED"}
    assert scene.frame_current > 1

    tracks = bridge.tracks_from_clip(clip, video.joint_names, fps=video.fps)
    errors = _errors(tracks, video)
    ankle = video.joint_names.index("right_ankle")
    visible = np.ones_like(errors, dtype=bool)
    visible[HIDDEN["right_ankle"] :, ankle] = False
    good = errors[visible] < 2.0
    assert good.mean() >= 0.8, f"{good.mean():.0%} of marker-frames within 2 px"
    assert np.nanmedian(errors[visible]) < 1.0
    # The hidden sphere's track is lost where it vanished (within a frame).
    lost = np.flatnonzero(np.isnan(tracks.points[:, ankle, 0]))
    assert lost.size and HIDDEN["right_ankle"] <= lost[0] <= HIDDEN["right_ankle"] + 1
    assert clip.tracking.tracks["right_ankle"].markers.find_frame(lost[0] + 1, exact=True).mute
    # Any lost track (spheres passing close by can lose one too) stays lost: nothing invented.
    missing = np.isnan(tracks.points[..., 0])  # (F, J)
    assert (missing == np.maximum.accumulate(missing, axis=0)).all()
    assert not missing[0].any()


def test_tracking_backwards_without_an_open_clip_editor(registered, video):
    """From the last frame back to the first, in background mode with no Clip Editor open and
    the direction from the scene setting; only joint tracks are tracked."""
    import bpy

    from pose_from_video.video import bridge

    scene = bpy.context.scene
    clip = load_movie_clip(video)
    visible = [n for n in video.joint_names if n not in HIDDEN]
    cols = [video.joint_names.index(n) for n in visible]
    bridge.add_joint_tracks(clip, visible, N_FRAMES - 1, video.points[-1, cols])
    other = clip.tracking.tracks.new(name="not_a_joint", frame=N_FRAMES)
    other.markers[0].co = (0.5, 0.5)
    areas = [a.type for a in bpy.context.window_manager.windows[0].screen.areas]
    scene.pose_from_video.track_backwards = True
    scene.frame_set(N_FRAMES)
    # the default method, the pose-prior tracker, runs forwards only: Blender's tracker takes over
    assert scene.pose_from_video.tracking_method == "PRIOR"
    assert bpy.ops.pose_from_video.track("INVOKE_DEFAULT") == {"FINISHED"}  # runs in place
    assert [a.type for a in bpy.context.window_manager.windows[0].screen.areas] == areas
    assert scene.frame_current == 1
    assert len(other.markers) == 1  # untouched
    tracks = bridge.tracks_from_clip(clip, tuple(visible), fps=video.fps)
    good = _errors(tracks, video) < 2.0
    assert good.mean() >= 0.8, f"{good.mean():.0%} of marker-frames within 2 px"


def test_the_default_tracker_hands_a_start_frame_without_every_marker_to_blenders(
    registered, video
):
    """The pose-prior tracker (the default method) needs every joint marker on the start frame;
    with one muted there, Track Joint Markers tracks with Blender's tracker instead of failing."""
    import bpy

    from pose_from_video.video import bridge

    scene = bpy.context.scene
    clip = load_movie_clip(video)
    bridge.add_joint_tracks(clip, video.joint_names, 0, video.points[0])
    clip.tracking.tracks["right_ankle"].markers.find_frame(1, exact=True).mute = True
    scene.pose_from_video.track_backwards = False
    scene.frame_set(1)
    assert scene.pose_from_video.tracking_method == "PRIOR"
    assert bpy.ops.pose_from_video.track("INVOKE_DEFAULT") == {"FINISHED"}
    assert scene.frame_current == N_FRAMES
    tracks = bridge.tracks_from_clip(clip, video.joint_names, fps=video.fps)
    head = video.joint_names.index("head")
    assert np.isfinite(tracks.points[:, head, 0]).all()  # tracked to the end, by pattern
    assert np.nanmedian(_errors(tracks, video)[:, head]) < 1.0
    # and asked for by name, the pose-prior tracker refuses the frame: nothing is tracked
    scene.frame_set(1)
    before = len(clip.tracking.tracks["head"].markers)
    with pytest.raises(RuntimeError, match=r"expected every joint marker placed on frame 1 "):
        bpy.ops.pose_from_video.track(method="PRIOR")
    assert len(clip.tracking.tracks["head"].markers) == before
