"""Detect Joints on the image panel, Pose from Image's robust fit with the joints' confidences,
Add Joint Markers seeded by the detector, and their bad images (real bpy, the shipped detector,
a held-out LSP photo and a rendered mannequin frame)."""

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from tests.blender.helpers_render import RenderSettings, render_figure_video
from tests.blender.helpers_result import (
    addon,  # noqa: F401 (fixture)
    kb_cache,  # noqa: F401 (fixture)
    snapshot,
)

pytestmark = pytest.mark.usefixtures("addon")

LSP = Path(__file__).resolve().parents[2].parent / "shared" / "data" / "images2d" / "lsp_subset"
LSP_HELD_OUT = 305  # never trained on (the shipped model's split: 300..399)
needs_lsp = pytest.mark.skipif(not (LSP / "joints.mat").is_file(), reason=f"no LSP data at {LSP}")
RENDER = RenderSettings(
    n_frames=1, size=(320, 240), style="realistic", azimuth_deg=90.0, first_frame=40
)


def _load(path, scene):
    import bpy

    clip = bpy.data.movieclips.load(str(path))
    scene.active_clip = clip
    scene.frame_current = 1
    return clip


@pytest.fixture(scope="module")
def mannequin(tmp_path_factory):
    """One rendered frame of the held-out walk: a capsule mannequin, no markers."""
    return render_figure_video(tmp_path_factory.mktemp("mannequin"), RENDER)


def _markers(clip, frame=1) -> dict:
    """{joint: (x, y) pixels, y down} of the enabled markers at a clip frame."""
    w, h = clip.size
    out = {}
    for track in clip.tracking.tracks:
        m = track.markers.find_frame(frame, exact=True)
        if m is not None and not m.mute:
            out[track.name] = np.array([m.co[0] * w, (1.0 - m.co[1]) * h])
    return out


def _state(clip) -> dict:
    """What an operator must leave as it was: the datablocks and the clip's markers."""
    return {
        **snapshot(),
        "markers": {k: v.tolist() for k, v in _markers(clip).items()},
        "props": sorted(clip.keys()),
    }


@needs_lsp
def test_detect_joints_on_a_photo_then_undo(empty_scene):
    import bpy

    from core.detect.joints import detect_canonical
    from core.detect.lsp import read_lsp
    from pose_from_video.image import bridge

    path = read_lsp(LSP).images[LSP_HELD_OUT]
    clip = _load(path, empty_scene)
    expected = detect_canonical(path)
    bpy.ops.ed.undo_push(message="before detect")
    assert bpy.ops.pose_from_video.detect_joints("EXEC_DEFAULT", True) == {"FINISHED"}
    clip = bpy.data.movieclips[clip.name]
    got = _markers(clip)
    assert sorted(got) == sorted(expected.joint_names)
    for name, p in zip(expected.joint_names, expected.positions, strict=True):
        np.testing.assert_allclose(got[name], p, atol=1e-3)  # float32 marker coordinates
    # the confidences are remembered and shown: the colour runs red (low) to green (high)
    record = bridge.detected_at(clip, 1)
    np.testing.assert_allclose([record[n][2] for n in expected.joint_names], expected.confidence)
    best = expected.joint_names[int(np.argmax(expected.relative))]
    worst = expected.joint_names[int(np.argmin(expected.relative))]
    assert tuple(clip.tracking.tracks[best].color)[:2] == pytest.approx((0.0, 1.0))
    assert clip.tracking.tracks[worst].color[0] > clip.tracking.tracks[worst].color[1]
    conf = bridge.joint_confidences(clip, 1, expected.joint_names)
    np.testing.assert_allclose(conf, expected.relative, atol=1e-9)
    # one undo step takes every marker and the record back
    name = clip.name
    assert bpy.ops.ed.undo() == {"FINISHED"}
    clip = bpy.data.movieclips[name]  # undo reloads the data blocks
    assert len(clip.tracking.tracks) == 0 and bridge.DETECTED_PROP not in clip


def test_detect_drag_and_pose_from_image_runs_the_robust_fit(mannequin, empty_scene):
    import bpy

    from core.body.canonical import CANONICAL_JOINTS
    from core.evaluation.corruption import baseline_pose
    from core.evaluation.metrics import rec_err
    from core.solve.robust_image import solve_image_robust
    from pose_from_video import armature
    from pose_from_video.image import bridge
    from pose_from_video.image.operators import image_kb
    from pose_from_video.overlay import confidence_labels

    clip = _load(mannequin.first_frame, empty_scene)
    assert bpy.ops.pose_from_video.detect_joints() == {"FINISHED"}
    truth = mannequin.skeleton_points[0]
    detected = _markers(clip)
    torso = np.linalg.norm(
        truth[CANONICAL_JOINTS.index("left_shoulder")] - truth[CANONICAL_JOINTS.index("right_hip")]
    )
    # the user drags the wrong ones (further than 0.2 torso, PCK's margin) onto the body
    wrong = [
        n
        for n, p in detected.items()
        if np.linalg.norm(p - truth[CANONICAL_JOINTS.index(n)]) > 0.2 * torso
    ]
    assert 0 < len(wrong) < 14  # measured: 10 of 14 wrong on this frame (PCK@0.2 29 %)
    w, h = clip.size
    for name in wrong:
        x, y = truth[CANONICAL_JOINTS.index(name)]
        clip.tracking.tracks[name].markers.find_frame(1, exact=True).co = (x / w, 1.0 - y / h)
    points, names = bridge.image_points(clip, 1)
    conf = bridge.joint_confidences(clip, 1, names)
    record = bridge.detected_at(clip, 1)
    # the overlay's labels: "moved" for the dragged markers, the others' relative confidence
    labels = {name: (text, p) for name, text, p in confidence_labels(clip, 1)}
    assert sorted(labels) == sorted(detected)
    for name, (text, p) in labels.items():
        assert text == ("moved" if name in wrong else f"{100 * record[name][3]:.0f}%")
        want = truth[CANONICAL_JOINTS.index(name)] if name in wrong else detected[name]
        np.testing.assert_allclose(p, want, atol=1e-3)
    for name, c in zip(names, conf, strict=True):
        assert c == (1.0 if name in wrong else pytest.approx(record[name][3]))
    assert bpy.ops.pose_from_video.pose_from_image() == {"FINISHED"}
    obj = next(o for o in bpy.data.objects if armature.is_result_armature(o))
    got = armature.positions_from_armature(obj, [1])[0]
    # the keyed pose is the robust fit of these joints with these confidences
    expected = solve_image_robust(image_kb(bpy.context), points, names, conf)
    np.testing.assert_allclose(got - got[0], expected.positions - expected.positions[0], atol=2e-3)
    true3d = mannequin.skeleton_positions[0] - mannequin.skeleton_positions[0][0]
    error = rec_err((got - got[0])[None], true3d[None])[0]
    # for scale, on this one held-out frame: the same fit of all 14 joints at the truth, and the
    # naive baseline (the mean of the 64 nearest knowledge-base poses of the dragged joints)
    h = clip.size[1]
    clicked = np.column_stack([truth[:, 0], h - truth[:, 1]])[
        [CANONICAL_JOINTS.index(n) for n in names]
    ]
    knowledge = image_kb(bpy.context)
    all_clicked = solve_image_robust(knowledge, clicked, names).positions
    f14 = knowledge.feature_joints["F14"]
    base = baseline_pose(knowledge, points[[names.index(n) for n in f14]], f14)
    others = [rec_err((x - x[0])[None], true3d[None])[0] for x in (all_clicked, base)]
    print(
        f"rec_err: detected + {len(wrong)} dragged {error:.3f}, all 14 at the truth "
        f"{others[0]:.3f}, baseline (mean of 64 nearest) {others[1]:.3f}"
    )
    assert error < 0.5  # measured 0.419 (py3.13); the all-14 fit 0.262, the baseline 0.383


def test_pose_from_image_can_redetect_and_keeps_the_dragged_markers(mannequin, empty_scene):
    import bpy

    from core.body.canonical import CANONICAL_JOINTS
    from core.solve.config import load_robust_image_config
    from core.solve.redetection import solve_image_redetected
    from pose_from_video import armature
    from pose_from_video.image import bridge
    from pose_from_video.image.operators import image_kb

    clip = _load(mannequin.first_frame, empty_scene)
    assert bpy.ops.pose_from_video.detect_joints() == {"FINISHED"}
    assert all(len(e) == 5 for e in bridge.detected_at(clip, 1).values())  # the scale kept
    truth = mannequin.skeleton_points[0]
    w, h = clip.size
    dragged = ("left_wrist", "right_ankle")
    for name in dragged:  # the user drags two markers onto the body
        x, y = truth[CANONICAL_JOINTS.index(name)]
        clip.tracking.tracks[name].markers.find_frame(1, exact=True).co = (x / w, 1.0 - y / h)
    before = _markers(clip)
    points, names = bridge.image_points(clip, 1)
    found, px, conf, clicked = bridge.redetection_inputs(clip, 1, points, names)
    assert sorted(np.array(found.joint_names)[clicked]) == sorted(dragged)
    assert np.all(conf[clicked] == 1.0) and np.all(conf[~clicked] < 1.0 + 1e-12)
    assert bpy.ops.pose_from_video.pose_from_image(redetect=True) == {"FINISHED"}
    obj = next(o for o in bpy.data.objects if armature.is_result_armature(o))
    got = armature.positions_from_armature(obj, [1])[0]
    config = dataclasses.replace(load_robust_image_config(), redetections=1)
    r = solve_image_redetected(image_kb(bpy.context), found, px, conf, clicked, config)
    expected = r.pose.positions
    np.testing.assert_allclose(got - got[0], expected - expected[0], atol=2e-3)
    for name in dragged:  # re-detection held them; the markers are all as they were
        j = found.joint_names.index(name)
        np.testing.assert_allclose(r.detections[-1].positions[j], px[j])
    assert _markers(clip).keys() == before.keys()
    for name, p in before.items():
        np.testing.assert_allclose(_markers(clip)[name], p, atol=1e-6)


@pytest.mark.parametrize("kind", ["grey", "tiny", "unreadable", "no person"])
def test_bad_images_cancel_with_one_line_and_change_nothing(kind, tmp_path, empty_scene):
    import bpy
    import cv2

    path = tmp_path / "photo.png"
    if kind == "tiny":
        image = np.random.default_rng(0).integers(0, 255, (30, 40, 3), dtype=np.uint8)
    elif kind == "no person":  # structure, but nothing like a person: a smooth ramp
        image = np.repeat(np.linspace(0, 255, 200)[None, :, None], 160, axis=0)
        image = np.repeat(image, 3, axis=2).astype(np.uint8)
    else:
        image = np.full((240, 320, 3), 128, np.uint8)
    cv2.imwrite(str(path), image)
    clip = _load(path, empty_scene)
    if kind == "unreadable":
        path.write_bytes(b"not a PNG any more")
    before = _state(clip)
    match = {
        "grey": r"no person found in the image: the image is uniform",
        "tiny": r"expected an image of at least 64 x 64 pixels, got 40 x 30",
        "unreadable": r"expected an image OpenCV can read, got '.*photo.png'",
        "no person": r"no person found in the image: the best pose's mean joint confidence",
    }[kind]
    with pytest.raises(RuntimeError, match=rf"clip 'photo.png'.*{match}") as e:
        bpy.ops.pose_from_video.detect_joints()
    assert str(e.value).rstrip("\n").count("\n") == 0
    assert _state(clip) == before


def test_add_joint_markers_from_the_detector_on_a_videos_first_frame(mannequin, empty_scene):
    import bpy

    from core.detect.joints import detect_canonical
    from core.knowledge.features import load_feature_sets

    settings = empty_scene.pose_from_video
    found = detect_canonical(mannequin.frame_path(0))
    for marker_set in ("F5", "F14"):
        clip = _load(mannequin.first_frame, empty_scene)  # a clip of its own each
        settings.marker_set = marker_set
        assert bpy.ops.pose_from_video.add_markers(detect=True) == {"FINISHED"}
        got = _markers(clip)
        names = load_feature_sets()[marker_set]
        assert sorted(got) == sorted(names)
        for name in names:
            p = found.positions[found.joint_names.index(name)]
            np.testing.assert_allclose(got[name], p, atol=1e-3)
    settings.marker_set = "ALL"
    before = _state(clip)
    with pytest.raises(RuntimeError, match=r"expected a marker set the detector finds .*pelvis"):
        bpy.ops.pose_from_video.add_markers(detect=True)
    assert _state(clip) == before
    # without the option: the T-pose layout as before
    assert bpy.ops.pose_from_video.add_markers() == {"FINISHED"}
    assert len(clip.tracking.tracks) == 19


def test_add_joint_markers_from_the_detector_on_a_movie(mannequin, tmp_path, empty_scene):
    """The same on a movie file (MJPG AVI of the rendered frame, then two other frames): the
    markers land where the detector finds the person on the movie's first frame."""
    import bpy
    import cv2

    from core.detect.joints import detect_canonical
    from core.tracking.frames import read_frames

    image = cv2.imread(str(mannequin.frame_path(0)))
    path = tmp_path / "walk.avi"
    h, w = image.shape[:2]
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 25.0, (w, h))
    for frame in (image, np.zeros_like(image), np.zeros_like(image)):
        writer.write(frame)
    writer.release()
    clip = _load(path, empty_scene)
    assert clip.source == "MOVIE" and clip.frame_duration == 3
    empty_scene.pose_from_video.marker_set = "F14"
    assert bpy.ops.pose_from_video.add_markers(detect=True) == {"FINISHED"}
    found = detect_canonical(next(read_frames(path, 0, 1)))  # the decoded first frame
    got = _markers(clip)
    for name, p in zip(found.joint_names, found.positions, strict=True):
        np.testing.assert_allclose(got[name], p, atol=1e-3)
