"""pose_from_video.reconstruct / resolve: a Movie Clip's tracks -> a new, animated armature."""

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
    result_fcurves,
    snapshot,
    synthetic_tracks,
    user_rig,
)

pytestmark = pytest.mark.usefixtures("addon")


@pytest.fixture
def clip(tmp_path, empty_scene):
    fast_settings(empty_scene)
    return movie_clip(tmp_path / "frames", synthetic_tracks())


def _result(before: dict):
    import bpy

    new = sorted(set(bpy.data.objects.keys()) - set(before["objects"]))
    assert len(new) == 1, new
    return bpy.data.objects[new[0]]


def test_reconstruct_makes_a_new_armature_keyed_on_every_frame(clip):
    import bpy

    from core.body.canonical import CANONICAL_JOINTS, CANONICAL_PARENTS
    from pose_from_video import armature

    before = snapshot()
    assert reconstruct() == {"FINISHED"}
    obj = _result(before)
    assert obj.type == "ARMATURE" and obj.data.name not in before["armatures"]
    bones = obj.data.bones
    assert [b.name for b in bones] == list(CANONICAL_JOINTS)
    parents = [CANONICAL_JOINTS.index(b.parent.name) if b.parent else -1 for b in bones]
    assert parents == CANONICAL_PARENTS.tolist()
    assert not any(b.use_connect for b in bones)
    assert {pb.rotation_mode for pb in obj.pose.bones} == {"QUATERNION"}
    action = obj.animation_data.action
    assert action.name not in before["actions"]
    fcurves = result_fcurves(obj)
    paths = {(f.data_path, f.array_index) for f in fcurves}
    assert len(fcurves) == 19 * 4 + 3
    assert ('pose.bones["pelvis"].location', 2) in paths
    assert ('pose.bones["right_foot"].rotation_quaternion', 3) in paths
    for fcurve in fcurves:
        co = np.empty(2 * len(fcurve.keyframe_points), np.float32)
        fcurve.keyframe_points.foreach_get("co", co)
        np.testing.assert_array_equal(co[0::2], np.arange(1, N_FRAMES + 1))
    # The pose bones' heads, evaluated by Blender, are the solve's joint positions.
    result = armature.result_from_armature(obj)
    assert result.positions.shape == (N_FRAMES, 19, 3)
    got = armature.positions_from_armature(obj, np.arange(1, N_FRAMES + 1))
    assert np.abs(got - result.positions).max() < 1e-3
    # ... and the joints move: a constant pose would match a constant result too.
    assert np.ptp(got[:, CANONICAL_JOINTS.index("left_ankle")], axis=0).max() > 0.1
    summary = armature.result_summary(obj)
    assert summary["frames"] == N_FRAMES
    assert summary["fps"] == bpy.context.scene.render.fps  # an image sequence plays at it
    assert summary["preset"] == "ch4" and summary["k"] == 64
    assert summary["clip"] == clip.name
    assert 0.0 < summary["mean_residual_px"] < 50.0
    assert bpy.context.scene.pose_from_video.result_name == obj.name
    assert bpy.context.view_layer.objects.active == obj


def test_the_users_rig_and_action_are_untouched(clip):
    import bpy

    rig = user_rig()
    keys = fcurve_values(rig.animation_data.action)
    bones = {b.name: np.array(b.matrix_local) for b in rig.data.bones}
    assert reconstruct() == {"FINISHED"}
    assert reconstruct() == {"FINISHED"}
    assert rig.animation_data.action.name == "UserAction"
    after = fcurve_values(bpy.data.actions["UserAction"])
    assert after.keys() == keys.keys()
    for key, co in keys.items():
        np.testing.assert_array_equal(after[key], co)
    assert {b.name: np.array(b.matrix_local) for b in rig.data.bones}.keys() == bones.keys()
    for bone in rig.data.bones:
        np.testing.assert_array_equal(np.array(bone.matrix_local), bones[bone.name])
    assert rig.mode == "OBJECT" and len(rig.data.bones) == 1


def test_running_twice_makes_two_results(clip):
    import bpy

    assert reconstruct() == {"FINISHED"}
    assert reconstruct() == {"FINISHED"}
    results = [o for o in bpy.data.objects if "pose_from_video" in o]
    assert sorted(o.name for o in results) == ["PoseFromVideo", "PoseFromVideo.001"]
    actions = {o.animation_data.action.name for o in results}
    assert len(actions) == 2
    assert len({o.data.name for o in results}) == 2


def test_undo_removes_the_result(clip):
    import bpy

    bpy.ops.ed.undo_push(message="before reconstruct")
    before = snapshot()
    assert reconstruct() == {"FINISHED"}
    assert snapshot() != before
    assert bpy.ops.ed.undo() == {"FINISHED"}
    assert snapshot() == before


def test_clip_and_scene_frame_rates_differ(tmp_path, empty_scene, capfd):
    from pose_from_video import armature

    fast_settings(empty_scene)
    empty_scene.render.fps, empty_scene.render.fps_base = 30, 1.0
    clip = movie_clip(tmp_path / "movie", synthetic_tracks(fps=25.0), kind="avi")
    assert clip.fps == 25.0
    before = snapshot()
    capfd.readouterr()
    assert reconstruct() == {"FINISHED"}
    out = capfd.readouterr().out
    assert "Clip at 25 fps, scene at 30 fps" in out
    obj = _result(before)
    frames = 1.0 + np.arange(N_FRAMES) * 30.0 / 25.0
    for fcurve in result_fcurves(obj):
        co = np.empty(2 * len(fcurve.keyframe_points), np.float32)
        fcurve.keyframe_points.foreach_get("co", co)
        np.testing.assert_allclose(co[0::2], frames, atol=1e-5)
    summary = armature.result_summary(obj)
    assert summary["clip_fps"] == 25.0 and summary["scene_fps"] == 30.0
    got = armature.positions_from_armature(obj, frames)
    assert np.abs(got - armature.result_from_armature(obj).positions).max() < 1e-3


def test_a_cancelled_solve_creates_nothing(clip, empty_scene):
    import bpy

    from pose_from_video import jobs
    from pose_from_video.video import reconstruct

    before = snapshot()
    request = reconstruct.solve_request(bpy.context, clip)
    calls = []

    def progress(fraction: float, message: str) -> None:
        calls.append(fraction)
        if len(calls) == 2:  # mid-way through the frames
            raise jobs.Cancelled(message)

    with pytest.raises(jobs.Cancelled):
        request.run(progress)
    assert 0.2 < calls[-1] < 1.0
    # The thread the UI runs it in: cancelled before its first progress call.
    job = jobs.Job(request.run)
    job.cancel()
    job.start().join(timeout=60)
    assert job.done and job.cancelled and job.value is None and job.error is None
    assert snapshot() == before


def test_a_job_runs_to_its_value_and_keeps_its_error():
    from pose_from_video import jobs

    seen = []
    job = jobs.Job(lambda progress: (progress(0.5, "half"), seen.append(1), 42)[-1]).start()
    job.join(timeout=10)
    assert job.done and job.value == 42 and not job.cancelled and job.fraction == 0.5
    failing = jobs.Job(lambda progress: 1 / 0).start()
    failing.join(timeout=10)
    assert isinstance(failing.error, ZeroDivisionError) and failing.value is None


def test_a_clip_without_canonical_tracks_cannot_run(tmp_path, empty_scene):
    import bpy

    movie_clip(tmp_path / "frames", synthetic_tracks(), names=("Track", "Track.001", "a", "b", "c"))
    before = snapshot()
    assert not bpy.ops.pose_from_video.reconstruct.poll()
    with pytest.raises(RuntimeError, match="canonical joint names"):
        bpy.ops.pose_from_video.reconstruct()
    assert snapshot() == before


def test_tracks_without_a_feature_set_report_an_error(tmp_path, empty_scene):
    import bpy

    fast_settings(empty_scene)
    tracks = synthetic_tracks(joints=("pelvis", "head"))
    movie_clip(tmp_path / "frames", tracks)
    before = snapshot()
    assert bpy.ops.pose_from_video.reconstruct.poll()
    with pytest.raises(RuntimeError, match="expected tracks with the joints of a knowledge-base"):
        bpy.ops.pose_from_video.reconstruct()
    assert snapshot() == before
    assert empty_scene.pose_from_video.result_name == ""


def test_resolve_makes_another_armature_with_the_other_preset(clip, empty_scene):
    import bpy

    from pose_from_video import armature

    assert reconstruct() == {"FINISHED"}
    first = bpy.context.view_layer.objects.active
    first_keys = fcurve_values(first.animation_data.action)
    before = snapshot()
    assert bpy.ops.pose_from_video.resolve(preset="ch5") == {"FINISHED"}
    second = _result(before)
    assert armature.result_summary(second)["preset"] == "ch5"
    assert armature.result_summary(first)["preset"] == "ch4"
    for key, co in fcurve_values(first.animation_data.action).items():
        np.testing.assert_array_equal(co, first_keys[key])
    got = armature.positions_from_armature(second, np.arange(1, N_FRAMES + 1))
    assert np.abs(got - armature.result_from_armature(second).positions).max() < 1e-3


def test_the_result_is_linked_to_its_clip_with_its_projection(clip, empty_scene):
    import bpy

    from pose_from_video import armature
    from pose_from_video.video import bridge, result_link

    assert reconstruct() == {"FINISHED"}
    obj = bpy.context.view_layer.objects.active
    assert obj[result_link.CLIP_PROP] == clip
    assert result_link.result_for_clip(empty_scene, clip) == obj
    tracks = bridge.tracks_from_clip(clip)
    residual = armature.result_from_armature(obj).residual_px
    for t in (0, N_FRAMES // 2, N_FRAMES - 1):
        points, names = result_link.projection_at(obj, t)
        idx = [names.index(n) for n in tracks.joint_names]
        error = np.linalg.norm(points[idx] - tracks.points[t], axis=-1).mean()
        assert error == pytest.approx(residual[t], abs=0.5)


def test_next_large_residual_frame_finds_the_result(clip, empty_scene):
    import bpy

    from pose_from_video import armature

    assert reconstruct() == {"FINISHED"}
    obj = bpy.context.view_layer.objects.active
    frames, residual = armature.residual_frames(obj)
    threshold = float(np.nanmedian(residual))
    expected = frames[(residual > threshold) & (frames > 1.5)][0]
    empty_scene.frame_set(1)
    assert bpy.ops.pose_from_video.next_residual_frame(threshold=threshold) == {"FINISHED"}
    assert empty_scene.frame_current == expected


def test_the_users_edit_mode_is_restored(clip):
    import bpy

    mesh = bpy.data.objects.new("UserMesh", bpy.data.meshes.new("UserMesh"))
    bpy.context.scene.collection.objects.link(mesh)
    bpy.context.view_layer.objects.active = mesh
    mesh.select_set(True)
    bpy.ops.object.mode_set(mode="EDIT")
    before = snapshot()
    # Invoked as from a button: in background mode it runs at once, without a modal job.
    assert bpy.ops.pose_from_video.reconstruct("INVOKE_DEFAULT") == {"FINISHED"}
    assert len(snapshot()["objects"]) == len(before["objects"]) + 1
    assert bpy.context.view_layer.objects.active == mesh
    assert mesh.mode == "EDIT" and mesh.select_get()


def test_known_poses_on_the_clip_put_the_result_in_their_world(clip, empty_scene):
    from core.body.canonical import CANONICAL_JOINTS, CANONICAL_PARENTS
    from core.ingest.mocap import load_clip
    from pose_from_video import armature
    from pose_from_video.video import keyframes
    from tests.blender.helpers_result import HELD_OUT

    truth = load_clip(HELD_OUT, fps=30.0).positions[:N_FRAMES]
    known = [0, N_FRAMES - 1]
    for t in known:
        keyframes.set_known_pose(clip, t, truth[t])
    before = snapshot()
    assert reconstruct() == {"FINISHED"}
    obj = _result(before)
    got = armature.positions_from_armature(obj, np.array(known) + 1)
    # the known poses, in the synthetic world (camera at azimuth 30): the roots where they are,
    # every bone pointing the same way (the knowledge base's bone lengths are its own)
    np.testing.assert_allclose(got[:, 0], truth[known, 0], atol=1e-3)
    bones = [(CANONICAL_PARENTS[j], j) for j in range(1, 19)]
    for pose, ref in zip(got, truth[known], strict=True):
        for p, j in bones:
            a, b = pose[j] - pose[p], ref[j] - ref[p]
            cos = a @ b / (np.linalg.norm(a) * np.linalg.norm(b))
            # measured: 2e-5 degrees, but 3.8 for the chest -> shoulder offsets, which the
            # knowledge base's skeleton places at its own height on the chest
            limit = 5.0 if CANONICAL_JOINTS[j].endswith("shoulder") else 1e-3
            assert np.degrees(np.arccos(min(cos, 1.0))) < limit
    keyframes.remove_known_pose(clip, 0)
    keyframes.remove_known_pose(clip, N_FRAMES - 1)


def test_fourteen_markers_are_solved_with_an_f14_knowledge_base(tmp_path, empty_scene):
    import bpy

    from core.knowledge.features import load_feature_sets
    from pose_from_video import armature
    from pose_from_video.video import kb

    fast_settings(empty_scene)
    f14 = load_feature_sets()["F14"]
    clip = movie_clip(tmp_path / "frames", synthetic_tracks(joints=f14))
    before = snapshot()
    assert reconstruct() == {"FINISHED"}
    obj = _result(before)
    assert sorted(armature.result_summary(obj)["joints"]) == sorted(f14)
    _, folder, settings = kb.kb_location(bpy.context, f14)
    assert settings.features == ("F5", "F14") and folder in kb._LOADED
    assert set(kb._LOADED[folder].features) == {"F5", "F14"}
    assert clip.name == armature.result_summary(obj)["clip"]
