"""The pose-prior tracker on the realistic render: re-acquisition after self-occlusion, the
Track Joint Markers method choice (keyed weights, re-tracking from a key frame) and the
``--tracker prior`` batch flag, end to end.

The video is ``demo_render``'s realistic style (no markers: a skin head and hands, blue clothes,
dark shoes, perspective, motion blur) of the held-out CMU walk seen from its side, where the
far leg passes behind the near one; the knowledge base is the session's DeepMimic one.
"""

import numpy as np
import pytest

from tests.blender.helpers_render import RenderSettings, load_movie_clip, render_figure_video
from tests.blender.helpers_result import LIBRARY, kb_cache  # noqa: F401 (fixture)

N_FRAMES = 36
SIDE = RenderSettings(
    n_frames=N_FRAMES, size=(400, 300), first_frame=0, azimuth_deg=90.0, style="realistic"
)
FAST = ["--preset", "ch4", "--k", "64"]


@pytest.fixture(scope="module")
def video(tmp_path_factory):
    return render_figure_video(tmp_path_factory.mktemp("realistic"), SIDE)


@pytest.fixture(scope="module")
def knowledge(kb_cache):  # noqa: F811 (fixture)
    from core.knowledge.knowledge_base import load_knowledge_base
    from pose_from_video.video import kb

    return load_knowledge_base(kb.kb_folder(kb_cache, [LIBRARY], kb.kb_settings()))


@pytest.fixture(scope="module")
def tracked(video, knowledge):
    from core.solve.config import load_solver_config
    from core.tracking.frames import read_frames
    from core.tracking.tracker import track_frames

    config = load_solver_config("ch4").with_k(256)
    return track_frames(
        read_frames(video.first_frame), video.points[0], video.joint_names, knowledge, config
    )


def _body_height_px(video) -> float:
    pts = video.skeleton_points
    return float(np.median(np.ptp(pts[..., 1], axis=1)))


def test_realistic_render_has_no_markers_and_a_perspective_truth(video):
    """The head and hands are skin-coloured, there is no marker colour anywhere, and the true
    head pixel sits on the head."""
    import cv2

    image = cv2.imread(str(video.frame_path(10)))[..., ::-1].astype(float) / 255
    saturated_green = (image[..., 1] > 0.8) & (image[..., 0] < 0.3)
    assert not saturated_green.any()
    x, y = np.round(video.points[10, 0]).astype(int)
    r, g, b = image[y - 4, x]  # just above the head joint: skin, red over blue
    assert r > b + 0.05
    assert video.style == "realistic"


def test_a_lost_ankle_is_reacquired_after_the_legs_uncross(video, tracked):
    """Side view: the far ankle is hidden when the legs cross; the tracker reports it lost (NaN,
    never the prior) and picks it up again within a few frames of the legs parting, within 5 %
    of the body height (written at its detection: the prior it kept while lost is stale)."""
    names = video.joint_names
    h = _body_height_px(video)
    err = np.linalg.norm(tracked.points - video.points, axis=-1)
    ankles = [names.index("left_ankle"), names.index("right_ankle")]
    gap = np.linalg.norm(video.points[:, ankles[0]] - video.points[:, ankles[1]], axis=-1)
    lost = tracked.lost[:, ankles]
    assert lost.any(), "no ankle was lost while the legs crossed"
    t, k = map(int, np.argwhere(lost)[0])
    assert gap[t] < 0.12 * h, "the first loss is not a crossing"
    apart = t + int(np.argmax(gap[t:] > 0.12 * h))  # the legs uncrossed
    back = np.flatnonzero(~lost[apart:, k])
    assert back.size and back[0] <= 4, f"lost at {t}, apart at {apart}, back {back[:1]}"
    again = apart + int(back[0])
    assert err[again, ankles[k]] < 0.05 * h
    # lost means NaN with a prior for display, never a written point
    assert np.isnan(tracked.confidence[t, ankles[k]])
    assert np.isfinite(tracked.prior[t, ankles[k]]).all()


def test_track_operator_with_the_prior_keys_weights_and_retracks_after_a_key_frame(
    video,
    kb_cache,  # noqa: F811 (fixture)
):
    import addon_utils
    import bpy

    from pose_from_video.video import bridge
    from tests.blender.helpers_result import ADDON

    addon_utils.enable(ADDON, default_set=True, handle_error=None)
    try:
        prefs = bpy.context.preferences.addons[ADDON].preferences
        prefs.mocap_dirs = str(LIBRARY)
        prefs.kb_cache_dir = str(kb_cache)
        scene = bpy.context.scene
        scene.pose_from_video.solver_preset = "ch4"
        scene.pose_from_video.k = 256
        clip = load_movie_clip(video)
        bridge.add_joint_tracks(clip, video.joint_names, 0, video.points[0])
        # the pose-prior tracker is the default method: Track Joint Markers runs it
        assert scene.pose_from_video.tracking_method == "PRIOR"
        scene.frame_set(1)
        assert bpy.ops.pose_from_video.track() == {"FINISHED"}
        tracks = bridge.tracks_from_clip(clip, video.joint_names, fps=video.fps)
        assert tracks.weights is not None
        seen = np.isfinite(tracks.points[..., 0])
        assert seen[1:].mean() > 0.7
        assert (tracks.weights[seen] > 0).all() and (tracks.weights[seen] <= 1).all()
        head = video.joint_names.index("head")
        assert (
            np.nanmax(np.linalg.norm(tracks.points[:, head] - video.points[:, head], axis=-1)) < 8
        )

        # re-track from frame 12 (its markers fixed by hand: set to the truth) onwards only
        key = 12
        for j, name in enumerate(video.joint_names):
            m = clip.tracking.tracks[name].markers.find_frame(key + 1, exact=True)
            m.co = (video.points[key, j, 0] / 400, 1 - video.points[key, j, 1] / 300)
            m.mute = False
        before = bridge.tracks_from_clip(clip, video.joint_names, fps=video.fps)
        scene.frame_set(key + 1)
        assert bpy.ops.pose_from_video.track(method="PRIOR") == {"FINISHED"}
        after = bridge.tracks_from_clip(clip, video.joint_names, fps=video.fps)
        np.testing.assert_array_equal(after.points[: key + 1], before.points[: key + 1])
        np.testing.assert_array_equal(after.weights[: key + 1], before.weights[: key + 1])
        assert not np.array_equal(after.points[key + 1 :], before.points[key + 1 :], equal_nan=True)
        # backwards is Blender's tracker's only (an operator's error report raises here)
        with pytest.raises(RuntimeError, match="tracks forwards only"):
            bpy.ops.pose_from_video.track(method="PRIOR", backwards=True)
    finally:
        addon_utils.disable(ADDON, default_set=True, handle_error=None)


def test_cli_reconstructs_with_the_prior_tracker(video, kb_cache, tmp_path, capsys):  # noqa: F811
    from core.formats.markers import Markers, write_markers
    from pose_from_video import cli
    from pose_from_video.video import bridge, kb

    saved = kb.kb_folder(kb_cache, [LIBRARY], kb.kb_settings())
    markers = tmp_path / "markers.json"
    write_markers(markers, Markers(0, video.joint_names, video.points[0], video.image_size))
    out = tmp_path / "result.blend"
    argv = ["reconstruct", "--clip", str(video.first_frame), "--markers", str(markers)]
    argv += ["--tracker", "prior", "--kb", str(saved), "--out", str(out), *FAST]
    assert cli.main(argv) == 0
    captured = capsys.readouterr()
    assert f"tracking 5 markers {N_FRAMES - 1} frames with the pose prior" in captured.err
    assert "pose-prior tracker lost: head" in captured.err

    import bpy

    bpy.ops.wm.open_mainfile(filepath=str(out))
    clip = bpy.data.movieclips[0]
    tracks = bridge.tracks_from_clip(clip, video.joint_names, fps=video.fps)
    assert tracks.weights is not None  # the solve read the tracker's confidences
    head = video.joint_names.index("head")
    assert np.nanmedian(np.linalg.norm(tracks.points[:, head] - video.points[:, head], axis=-1)) < 4

    # --tracker needs --markers
    argv = ["reconstruct", "--clip", str(video.first_frame), "--tracks", str(markers)]
    assert cli.main([*argv, "--tracker", "prior", "--kb", str(saved), "--out", str(out)]) == 2
    assert "expected --markers with --tracker prior" in capsys.readouterr().err
