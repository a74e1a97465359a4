"""The quadruped workflow end to end with real parts: a Workbench video of the quadruped
mannequin walking a held-out MANN clip, its head and paw markers placed from the truth on the
first frame, Blender's own tracker, Reconstruct Motion against a small dog knowledge base of
other MANN clips (a new marker armature), then the Rigify wolf metarig driven by it."""

import numpy as np
import pytest

from tests.blender.helpers_quadruped_clip import (
    HELD_OUT,
    KB_CLIPS,
    MANN,
    dog_kb,  # noqa: F401 (fixture)
    needs_mann,
)
from tests.blender.helpers_result import addon, kb_cache  # noqa: F401 (fixtures)

pytestmark = [pytest.mark.usefixtures("addon"), needs_mann]
N_FRAMES = 16


@pytest.fixture
def rigify():
    import addon_utils

    was = addon_utils.check("rigify")[1]
    yield
    if not was:
        addon_utils.disable("rigify", default_set=True)


@pytest.fixture(scope="module")
def video(tmp_path_factory):
    from pose_from_video import demo_quadruped

    settings = demo_quadruped.QuadrupedRenderSettings(
        n_frames=N_FRAMES, size=(480, 270), clip=MANN / f"{HELD_OUT}.bvh", first_frame=60
    )
    return demo_quadruped.render_quadruped_video(tmp_path_factory.mktemp("dog_video"), settings)


def test_a_rendered_dog_is_tracked_reconstructed_and_drives_the_wolf(
    video,
    rigify,
    dog_kb,  # noqa: F811 (fixture)
):
    from core.quadruped.evaluation import per_frame_error_cm
    from core.quadruped.normalisation import normalise_poses
    from core.quadruped.reconstruction import naive_baseline
    from pose_from_video import demo_quadruped
    from pose_from_video.quadruped.armature import stored_marker_positions

    assert HELD_OUT not in KB_CLIPS
    clip, tracks, obj = demo_quadruped.track_and_reconstruct(video, dog_kb)
    # Blender's tracker follows the five spheres (measured: median 0.08 px, max 0.74 px).
    errors = np.linalg.norm(tracks.points - video.points, axis=-1)
    assert np.isfinite(errors).all()  # no marker lost
    assert np.median(errors) < 0.5 and errors.max() < 3.0, errors
    # The reconstruction against the truth, all 17 markers (measured 1.7 cm), and better than
    # the naive baseline from the same tracks (measured 2.27 cm).
    ms = video.marker_set
    truth = normalise_poses(video.positions, ms)[0]
    solved, frames = stored_marker_positions(obj)
    assert len(frames) == N_FRAMES
    error = per_frame_error_cm(normalise_poses(solved, ms)[0], truth).mean()
    from core.quadruped.knowledge_base import load_quadruped_kb

    kb = load_quadruped_kb(dog_kb)
    base = naive_baseline(kb, tracks.image_up(), tracks.joint_names)
    baseline = per_frame_error_cm(base, truth).mean()
    assert error < 3.0 and error < baseline, (error, baseline)
    # The world motion: the dog walks (about 1.1 m/s here, 0.5 m over the 16 frames) and the
    # paws stand on the floor.
    withers = solved[:, ms.markers.index("withers")]
    assert np.linalg.norm(withers[-1, :2] - withers[0, :2]) > 0.25
    # The ground as for a person: the 5th percentile of the lowest paw per frame.
    lowest = solved[:, ms.index(ms.paws), 2].min(axis=1)
    assert np.percentile(lowest, 5) == pytest.approx(0.0, abs=1e-9)
    assert np.abs(lowest).max() < 0.05  # m (the lowest frame: 0.54 cm below z = 0)
    # Rigify's wolf metarig, found by its preset, walks: each paw travels as far as the
    # reconstructed paw does times the root scale the retarget fitted (the wolf is larger),
    # and foot locking takes out the slide of the planted paws.
    wolf, info, bone_map = demo_quadruped.retarget_onto_wolf(obj)  # the Retarget operator
    assert info["preset"] == bone_map.preset == "rigify_wolf"
    assert info["source"] == obj.name and wolf.animation_data.action is not None
    assert 1.2 < info["root_scale"] < 3.0, info  # the wolf is the larger (measured 2.01)
    paths = demo_quadruped.paw_travel(wolf, bone_map, frames)
    for (leg, path), paw in zip(paths.items(), ms.paws, strict=True):
        travel = np.linalg.norm(path[-1, :2] - path[0, :2])
        source = solved[-1, ms.markers.index(paw), :2] - solved[0, ms.markers.index(paw), :2]
        expected = np.linalg.norm(source) * info["root_scale"]
        # (measured 0.73-1.31 m, within 2.5 % of the markers' times the scale)
        assert travel > 0.3 and abs(travel - expected) < 0.1 * expected, (leg, travel, expected)
        before, after = info["skate_cm"][leg]
        assert after < 0.5 < before, (leg, before, after)  # cm (measured 3.9-11.2 -> 0.0)
