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
    from pose_from_video.video import bridge, result_link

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
    points, _ = result_link.projection_at(obj, FRAME)  # the overlay shows the re-solve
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


def last_cache():
    """The cache Reconstruct Motion kept for the result (core.solve.resolve_cache)."""
    from pose_from_video.video import reconstruct as module

    return module._CACHES[-1]


def test_the_re_solve_reads_the_solves_cache(solved, capfd):
    """Reconstruct keeps the solve's cache; the re-solve queries only the moved frame again and
    says so. The cache is of the numbers stored on the armature, so after an undo it knows the
    result again and re-solves it to the same numbers."""
    import bpy

    from pose_from_video import armature

    _, obj = solved
    name = obj.name
    cache = last_cache()
    assert cache.knows(armature.result_from_armature(obj))  # the stored arrays, bit for bit
    bpy.ops.ed.undo_push(message="before re-solve")
    assert resolve_around() == {"FINISHED"}
    assert cache.last["used"] and cache.last["requeried"].tolist() == [FRAME]
    out = capfd.readouterr()
    assert "re-solved in" in out.out + out.err and "(from the solve's cache)" in out.out + out.err
    first = armature.result_from_armature(bpy.data.objects[name])
    assert bpy.ops.ed.undo() == {"FINISHED"}
    obj = bpy.data.objects[name]
    assert cache.knows(armature.result_from_armature(obj))
    obj.select_set(True)
    bpy.context.view_layer.objects.active = obj
    assert resolve_around() == {"FINISHED"}
    assert cache.last["used"]
    again = armature.result_from_armature(bpy.data.objects[name])
    np.testing.assert_array_equal(again.positions, first.positions)


def test_a_result_the_cache_did_not_make_is_re_solved_without_it(solved, capfd):
    """A stored result changed by hand (here one number of its root path) is not the cache's:
    the window is solved again without it, and the outside frames stay as they were."""
    from pose_from_video import armature
    from pose_from_video.video import reconstruct

    _, obj = solved
    stored = armature.result_from_armature(obj)
    arrays = obj[armature.ARRAYS_KEY]
    path = np.array(arrays["root_trajectory"])
    path[0] += 1e-6
    arrays["root_trajectory"] = path
    changed = armature.result_from_armature(obj)
    assert not last_cache().knows(changed) and reconstruct.cache_for(changed) is None
    assert resolve_around() == {"FINISHED"}
    out = capfd.readouterr()
    assert "re-solved in" in out.out + out.err and "cache" not in out.out + out.err
    new = armature.result_from_armature(obj)
    outside = np.r_[0 : FRAME - WINDOW // 2, FRAME + WINDOW // 2 : N_FRAMES]
    np.testing.assert_array_equal(new.positions[outside], changed.positions[outside])
    assert not np.array_equal(new.positions, stored.positions)


def test_a_marker_moved_after_a_re_solve_is_queried_again(solved):
    """After one re-solve a marker moved on another frame: the next re-solve reads it (the
    cache compares the clip's tracks frame by frame), not the tracks of the first."""
    import bpy

    clip, _ = solved
    assert resolve_around() == {"FINISHED"}
    other = FRAME - 3  # scene frame FRAME - 2
    marker = clip.tracking.tracks["left_ankle"].markers.find_frame(other + 1)
    marker.co = (marker.co[0] - 0.05, marker.co[1] + 0.03)
    bpy.context.scene.frame_set(FRAME + 1)
    assert resolve_around() == {"FINISHED"}
    cache = last_cache()
    assert cache.last["used"] and cache.last["requeried"].tolist() == [other]
    assert cache.last["refit"][0] <= other
