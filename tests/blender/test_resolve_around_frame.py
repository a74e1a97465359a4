"""pose_from_video.resolve_around_frame: after a marker is moved, only the frames around the
current one are solved again and re-keyed on the clip's result armature."""

import numpy as np
import pytest

from tests.blender.helpers_result import (
    N_FRAMES,
    addon,  # noqa: F401 (fixture)
    fast_settings,
    fcurve_values,
    kb_cache,  # noqa: F401 (fixture)
    movie_clip,
    reconstruct,
    synthetic_tracks,
)

pytestmark = pytest.mark.usefixtures("addon")

FRAME = 15  # the clip's 0-based frame re-solved around (scene frame 16)
WINDOW = 10  # frames 10-19 (scene 11-20)
MOVE = (0.08, 0.05)  # the right wrist's marker on FRAME, in the clip's normalised coordinates


@pytest.fixture
def solved(tmp_path, empty_scene):
    """A clip, its reconstruction (the active result) and the right wrist moved on FRAME."""
    import bpy

    fast_settings(empty_scene)
    clip = movie_clip(tmp_path / "frames", synthetic_tracks())
    assert reconstruct() == {"FINISHED"}
    obj = bpy.context.view_layer.objects.active
    marker = clip.tracking.tracks["right_wrist"].markers.find_frame(FRAME + 1)
    marker.co = (marker.co[0] + MOVE[0], marker.co[1] + MOVE[1])
    empty_scene.frame_set(FRAME + 1)
    return clip, obj


def resolve_around(**kwargs) -> set:
    import bpy

    return bpy.ops.pose_from_video.resolve_around_frame(
        "EXEC_DEFAULT", True, window=WINDOW, **kwargs
    )


def window_rows(keys: np.ndarray) -> np.ndarray:
    """Which of a curve's keys (n, 2) lie on the window's scene frames 11-20."""
    first = FRAME - WINDOW // 2 + 1
    return (keys[:, 0] >= first) & (keys[:, 0] < first + WINDOW)


def test_only_the_window_is_rekeyed_and_the_marker_is_followed(solved):
    from pose_from_video import armature
    from pose_from_video.video import bridge

    clip, obj = solved
    before = fcurve_values(obj.animation_data.action)
    old = armature.result_from_armature(obj)
    assert resolve_around() == {"FINISHED"}
    after = fcurve_values(obj.animation_data.action)
    assert after.keys() == before.keys()
    changed = 0
    for key, co in before.items():
        inside = window_rows(co)
        assert inside.sum() == WINDOW
        np.testing.assert_array_equal(after[key][~inside], co[~inside])  # outside: as they were
        np.testing.assert_array_equal(after[key][:, 0], co[:, 0])  # the same frames
        changed += int(np.any(after[key][inside, 1] != co[inside, 1]))
    assert changed > 40  # of the 79 curves; measured 73
    new = armature.result_from_armature(obj)
    outside = np.r_[0 : FRAME - WINDOW // 2, FRAME + WINDOW // 2 : N_FRAMES]
    np.testing.assert_array_equal(new.positions[outside], old.positions[outside])
    # Blender's evaluated pose is the stored re-solve on every frame
    got = armature.positions_from_armature(obj, np.arange(1, N_FRAMES + 1))
    assert np.abs(got - new.positions).max() < 1e-3
    # the moved marker is followed on its frame: its reprojection error drops
    tracks = bridge.tracks_from_clip(clip)
    j = tracks.joint_names.index("right_wrist")
    wrist = list(new.joint_names).index("right_wrist")

    def error(result) -> float:
        px = result.projected_px(tracks.image_size)[FRAME, wrist]
        return float(np.linalg.norm(px - tracks.points[FRAME, j]))

    assert error(old) > 20.0  # measured 26.7 px (the move is 27.1 px)
    assert error(new) < 0.5 * error(old)  # measured 11.3 px (ch4, k = 64: the fast settings)
    points, _ = bridge.projection_at(obj, FRAME)  # the overlay shows the re-solve
    np.testing.assert_allclose(points, new.projected_px(tracks.image_size)[FRAME])


def test_undo_restores_the_keys(solved):
    import bpy

    from pose_from_video import armature

    _, obj = solved
    name = obj.name
    bpy.ops.ed.undo_push(message="before re-solve")
    before = fcurve_values(obj.animation_data.action)
    stored = armature.result_from_armature(obj).positions
    assert resolve_around() == {"FINISHED"}
    assert bpy.ops.ed.undo() == {"FINISHED"}
    obj = bpy.data.objects[name]  # undo reloads the data: the old reference is gone
    after = fcurve_values(obj.animation_data.action)
    for key, co in before.items():
        np.testing.assert_array_equal(after[key], co)
    np.testing.assert_array_equal(armature.result_from_armature(obj).positions, stored)


def test_the_report_names_the_frames(solved, capfd):
    _, obj = solved
    assert resolve_around() == {"FINISHED"}
    out = capfd.readouterr()
    line = [x for x in (out.out + out.err).splitlines() if "re-solved" in x]
    assert line and f"'{obj.name}': frames 11-20 re-solved in" in line[0], line


def test_a_clip_without_its_result_cannot_run(tmp_path, empty_scene):
    import bpy

    fast_settings(empty_scene)
    movie_clip(tmp_path / "frames", synthetic_tracks())
    assert not bpy.ops.pose_from_video.resolve_around_frame.poll()
    with pytest.raises(RuntimeError, match="Reconstruct Motion first"):
        resolve_around()
