"""The clip workflow on quadruped markers (seed ch. 8): Add Joint Markers by species, key frames,
track files naming their marker set, the overlay's bones, Reconstruct Motion into a new marker
armature, and the bad inputs (a human clip against a dog knowledge base and the reverse, too
few markers, the human-only pose-prior tracker), each refused with one message and the scene
left as it was."""

import json

import numpy as np
import pytest

from tests.blender.helpers_quadruped_clip import (
    N_FRAMES,
    dog_clip,
    dog_kb,  # noqa: F401 (fixture)
    dog_tracks,
    held_out_truth,
    needs_mann,
)
from tests.blender.helpers_result import (
    LIBRARY,
    addon,  # noqa: F401 (fixture)
    kb_cache,  # noqa: F401 (fixture)
    movie_clip,
    reconstruct,
    snapshot,
    synthetic_tracks,
)

pytestmark = [pytest.mark.usefixtures("addon"), needs_mann]
F5 = ("head", "left_front_paw", "right_front_paw", "left_hind_paw", "right_hind_paw")


@pytest.fixture
def settings(empty_scene):
    return empty_scene.pose_from_video


def _new_objects(before: dict) -> list:
    import bpy

    return [
        bpy.data.objects[n] for n in sorted(set(bpy.data.objects.keys()) - set(before["objects"]))
    ]


def test_add_joint_markers_takes_the_species_from_the_knowledge_base(
    tmp_path,
    settings,
    dog_kb,  # noqa: F811 (fixture)
):
    import bpy

    from core.quadruped.markers import load_marker_set
    from pose_from_video.video import bridge, marker_sets

    dog = load_marker_set("dog")
    clip = dog_clip(tmp_path / "a")
    settings.kb_path = str(dog_kb)  # its meta says dog; the scene's species stays human
    settings.marker_set = "ALL"
    assert settings.species == "human"
    assert bpy.ops.pose_from_video.add_markers() == {"FINISHED"}
    tracks = clip.tracking.tracks
    assert [t.name for t in tracks] == list(dog.markers)
    assert marker_sets.clip_marker_set(clip) == "dog" and clip[marker_sets.CLIP_PROP] == "dog"
    for t in tracks:
        assert t.use_custom_color
        np.testing.assert_allclose(t.color, dog.colours[t.name], atol=1e-6)
    # The side-view layout: facing right, the paws below the withers, all inside the frame.
    at = bridge.tracks_from_clip(clip).points[0]
    x, y = at[:, 0], at[:, 1]
    i = {n: k for k, n in enumerate(dog.markers)}
    assert x[i["head"]] > x[i["withers"]] > x[i["sacrum"]] > x[i["tail"]]
    assert min(y[i[p]] for p in dog.paws) > y[i["withers"]] + 40  # pixels, y down
    assert (x > 0).all() and (x < 320).all() and (y > 0).all() and (y < 180).all()
    # The panel's species, without a knowledge-base folder: a horse's physical markers.
    settings.kb_path = ""
    settings.species = "horse"
    horse_clip = dog_clip(tmp_path / "b")
    assert bpy.ops.pose_from_video.add_markers() == {"FINISHED"}
    horse = load_marker_set("horse")
    assert [t.name for t in horse_clip.tracking.tracks] == list(horse.physical)
    assert "Forehead" not in horse_clip.tracking.tracks  # virtual: computed, not tracked
    # Dog markers on a clip that has human joint tracks: refused, nothing added.
    settings.species = "dog"
    human = movie_clip(tmp_path / "c", synthetic_tracks(n_frames=4))
    before = [t.name for t in human.tracking.tracks]
    with pytest.raises(RuntimeError, match="without joint tracks of another marker set"):
        bpy.ops.pose_from_video.add_markers()
    assert [t.name for t in human.tracking.tracks] == before


def test_dog_tracks_and_key_frames_round_trip_through_a_track_file(tmp_path, settings):
    import bpy

    from core.formats.tracks import read_tracks, write_tracks
    from pose_from_video.video import bridge, marker_sets

    settings.species = "dog"
    source = dog_tracks(names=F5)
    path = tmp_path / "dog.json"
    write_tracks(path, source)
    clip = dog_clip(tmp_path / "frames")
    assert bpy.ops.pose_from_video.import_tracks(filepath=str(path)) == {"FINISHED"}
    assert marker_sets.clip_marker_set(clip) == "dog"
    back = bridge.tracks_from_clip(clip)
    assert back.marker_set == "dog" and back.joint_names == F5
    assert np.abs(back.points - source.points).max() < 1e-3  # float32 marker coordinates
    bpy.context.scene.frame_set(5)
    assert bpy.ops.pose_from_video.mark_keyframe() == {"FINISHED"}
    out = tmp_path / "out.json"
    assert bpy.ops.pose_from_video.export_tracks(filepath=str(out)) == {"FINISHED"}
    written = json.loads(out.read_text())
    assert written["marker_set"] == "dog" and written["joints"] == list(F5)
    assert written["keyframes"] == [4]
    again = read_tracks(out)
    assert again.marker_set == "dog" and again.keyframes == (4,)
    # A human track file into the dog clip: refused, the dog tracks stay.
    human = tmp_path / "human.json"
    write_tracks(human, synthetic_tracks(n_frames=N_FRAMES))
    with pytest.raises(RuntimeError, match="without joint tracks of another marker set"):
        bpy.ops.pose_from_video.import_tracks(filepath=str(human))
    assert [t.name for t in clip.tracking.tracks] == list(F5)


def test_the_pose_prior_tracker_is_human_only(tmp_path, settings):
    import bpy

    dog_clip(tmp_path / "frames", dog_tracks(names=F5))
    with pytest.raises(RuntimeError, match="pose-prior tracker is for human joint markers only"):
        bpy.ops.pose_from_video.track(method="PRIOR")
    with pytest.raises(RuntimeError, match="expected human joint markers for the pose-prior"):
        bpy.ops.pose_from_video.track_prior()


def test_reconstruct_a_dog_clip_makes_a_new_marker_armature(
    tmp_path,
    settings,
    dog_kb,  # noqa: F811 (fixture)
):
    import bpy

    from core.quadruped.evaluation import per_frame_error_cm
    from core.quadruped.markers import load_marker_set
    from core.quadruped.normalisation import normalise_poses
    from pose_from_video import overlay
    from pose_from_video.quadruped.armature import (
        is_quadruped_armature,
        marker_positions_from_armature,
        stored_marker_positions,
    )
    from pose_from_video.video import result_link

    settings.kb_path = str(dog_kb)
    clip = dog_clip(tmp_path / "frames", dog_tracks(names=F5))
    before = snapshot()
    assert reconstruct() == {"FINISHED"}
    (obj,) = _new_objects(before)
    assert is_quadruped_armature(obj) and obj["pose_from_video_quadruped"] == "dog"
    assert obj.animation_data.action.name not in before["actions"]
    assert len(obj.data.bones) == 17  # the root bone and the dog's 16
    dog = load_marker_set("dog")
    solved, frames = stored_marker_positions(obj)
    np.testing.assert_array_equal(frames, np.arange(1, N_FRAMES + 1))
    truth = normalise_poses(held_out_truth(), dog)[0]
    error = per_frame_error_cm(normalise_poses(solved, dog)[0], truth).mean()
    assert error < 3.0, error  # cm, mean per marker over all 17 (measured 1.56)
    # Blender's evaluated bones put the markers where the solve did; the paws move.
    got = marker_positions_from_armature(obj, frames)
    assert np.abs(got - solved).max() < 0.01
    paw = got[:, dog.markers.index("left_front_paw")]
    assert np.ptp(paw, axis=0).max() > 0.15  # m (0.39: in place, normalised tracks)
    # The overlay: the clip's result, its markers joined by the dog's 16 bones, near the tracks.
    assert result_link.result_for_clip(bpy.context.scene, clip) == obj
    points, names = result_link.projection_at(obj, 10)
    assert names == dog.markers
    assert overlay.skeleton_segments(points, names).shape == (16, 2, 2)
    tracked = dog_tracks(names=F5).points[10]
    assert np.linalg.norm(points[dog.index(F5)] - tracked, axis=-1).mean() < 4.0  # px (2.5)
    residual = np.asarray(obj[result_link.RESIDUAL_PROP])
    assert residual.shape == (N_FRAMES,) and 0.0 < residual.mean() < 4.0  # px (2.3)
    # Next Large Residual reads the stored residuals (every frame's is above 0.01 px).
    bpy.context.scene.frame_set(3)
    assert bpy.ops.pose_from_video.next_residual_frame(threshold=0.01) == {"FINISHED"}
    assert bpy.context.scene.frame_current == 4
    # Running it again makes a second armature; the first keeps its action.
    action = obj.animation_data.action
    second = snapshot()
    assert reconstruct() == {"FINISHED"}
    assert len(_new_objects(second)) == 1 and obj.animation_data.action == action


def test_reconstruct_refuses_the_wrong_species_and_too_few_markers(
    tmp_path,
    settings,
    dog_kb,  # noqa: F811 (fixture)
    kb_cache,  # noqa: F811 (fixture)
):
    import bpy

    from pose_from_video.video import kb

    # A human clip against the dog knowledge base.
    settings.kb_path = str(dog_kb)
    movie_clip(tmp_path / "human", synthetic_tracks(n_frames=8))
    before = snapshot()
    with pytest.raises(RuntimeError, match=r"expected dog joint markers on clip .* got human"):
        reconstruct()
    # A dog clip against a human knowledge base (a saved folder), and against the species.
    dog_clip(tmp_path / "dog", dog_tracks(names=F5))
    human_kb = kb.kb_folder(kb_cache, [LIBRARY], kb.kb_settings())
    settings.kb_path = str(human_kb)
    with pytest.raises(RuntimeError, match=r"expected human joint markers on clip .* got dog"):
        reconstruct()
    settings.kb_path = ""
    settings.species = "human"
    with pytest.raises(RuntimeError, match=r"for species 'human', got dog tracks"):
        reconstruct()
    # Too few markers: the head and two paws of the five the dog knowledge base retrieves on.
    settings.kb_path = str(dog_kb)
    dog_clip(tmp_path / "few", dog_tracks(names=F5[:3]))
    with pytest.raises(RuntimeError, match=r"missing \['left_hind_paw', 'right_hind_paw'\]"):
        reconstruct()
    assert snapshot() == before
    assert not any(o.type == "ARMATURE" for o in bpy.data.objects)


def test_build_kb_builds_the_species_knowledge_base_from_the_libraries(
    tmp_path,
    settings,
    addon,  # noqa: F811 (fixture)
):
    """Species dog and no saved folder: Build Knowledge Base reads the library's quadruped/
    folder into a cache of its own, and Reconstruct Motion then solves against it."""
    import bpy

    from pose_from_video.video import kb
    from tests.blender.helpers_quadruped_clip import KB_CLIPS, MANN

    library = tmp_path / "library"
    (library / "quadruped").mkdir(parents=True)
    for name in KB_CLIPS[:3]:  # links to the shared files, not copies
        (library / "quadruped" / f"{name}.bvh").symlink_to(MANN / f"{name}.bvh")
    saved_dirs, saved_cache = addon.mocap_dirs, addon.kb_cache_dir
    addon.mocap_dirs, addon.kb_cache_dir = str(library), str(tmp_path / "cache")
    try:
        settings.species = "dog"
        assert kb.status(bpy.context) == "Not built yet"
        assert bpy.ops.pose_from_video.build_kb() == {"FINISHED"}
        _, folder, _ = kb.quadruped_kb_location(bpy.context, "dog")
        assert folder.name.startswith("quadruped_dog_") and (folder / "meta.json").is_file()
        poses, clips, skipped = kb.status(bpy.context).split(", ")
        assert int(poses.split()[0]) > 1000 and clips == "3 clips" and skipped == "0 skipped"
        dog_clip(tmp_path / "frames", dog_tracks(names=F5))
        before = snapshot()
        assert reconstruct() == {"FINISHED"}
        (obj,) = _new_objects(before)
        meta = obj["pose_from_video_quadruped_markers"]["meta"]
        assert meta["knowledge_base"] == str(folder)
        # Without any quadruped file in the library: one message, nothing built.
        empty = tmp_path / "empty"
        empty.mkdir()
        addon.mocap_dirs = str(empty)
        kb.forget()
        with pytest.raises(RuntimeError, match="expected at least one quadruped clip"):
            bpy.ops.pose_from_video.build_kb()
    finally:
        addon.mocap_dirs, addon.kb_cache_dir = saved_dirs, saved_cache
        kb.forget()


def test_every_tracked_marker_counts_in_the_solve(
    tmp_path,
    settings,
    dog_kb,  # noqa: F811 (fixture)
):
    """All 17 markers tracked (Add Joint Markers' All Joints): the solve fits every one of them
    (core's control term over the tracked markers), not just the head and paws."""
    from core.quadruped.evaluation import per_frame_error_cm
    from core.quadruped.markers import load_marker_set
    from core.quadruped.normalisation import normalise_poses
    from pose_from_video.quadruped.armature import stored_marker_positions
    from pose_from_video.video import result_link

    settings.kb_path = str(dog_kb)
    dog = load_marker_set("dog")
    truth = normalise_poses(held_out_truth(), dog)[0]
    tracks = dog_tracks()
    dog_clip(tmp_path / "frames", tracks)
    before = snapshot()
    assert reconstruct() == {"FINISHED"}
    (obj,) = _new_objects(before)
    solved, _ = stored_marker_positions(obj)
    # (measured 1.68 cm; 1.56 cm from the head and paws alone: on this six-clip knowledge base
    # more markers do not help)
    assert per_frame_error_cm(normalise_poses(solved, dog)[0], truth).mean() < 3.0
    # Every marker's projection is near its track, the elbows and hocks too (measured 1.9 px
    # on average, 2.1 px at most for the left elbow and right hock).
    near = []
    for t in range(0, len(solved), 5):
        points, _ = result_link.projection_at(obj, t)
        near.append(np.linalg.norm(points - tracks.points[t], axis=-1))
    near = np.array(near)
    assert near.mean() < 3.0 and near[:, dog.index(["left_elbow", "right_hock"])].max() < 5.0


def test_a_known_pose_and_a_key_frame_of_a_dog_clip_reach_the_solve(
    tmp_path,
    settings,
    dog_kb,  # noqa: F811 (fixture)
):
    from dataclasses import replace

    from core.quadruped.markers import load_marker_set
    from core.quadruped.normalisation import normalise_poses
    from pose_from_video.quadruped.armature import MARKERS_KEY, stored_marker_positions
    from pose_from_video.video import bridge

    dog = load_marker_set("dog")
    world = normalise_poses(held_out_truth(), dog)[0][8] + [1.0, 2.0, 0.5]  # any Z-up world
    tracks = replace(dog_tracks(names=F5), known_frames=(8,), known_positions=world[None])
    settings.kb_path = str(dog_kb)
    clip = dog_clip(tmp_path / "frames", replace(tracks, keyframes=(3,)))
    back = bridge.tracks_from_clip(clip)  # the clip keeps the known pose and the key frame
    assert back.known_frames == (8,) and back.keyframes == (3,)
    np.testing.assert_allclose(back.known_positions[0], world)
    before = snapshot()
    assert reconstruct() == {"FINISHED"}
    (obj,) = _new_objects(before)
    solved, _ = stored_marker_positions(obj)
    # The result is in the known pose's world: frame 8 is the known pose there.
    assert np.abs(solved[8] - world).max() < 1e-4
    assert obj[MARKERS_KEY]["meta"]["frames_known"] == 1
