"""pose_from_video.quadruped.armature: a real MANN dog walk's markers as a new marker armature.

The markers come from the MANN dog BVH through core.quadruped.readers (world, and normalised);
every check reads the armature back from Blender's *evaluated* pose.
"""

import os
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[2]
DATA = Path(os.environ.get("POSE_FROM_VIDEO_MOCAP") or REPO.parent / "shared" / "data")
MANN = DATA / "quadruped" / "mann_dog_bvh"
CLIP = MANN / "D1_009_KAN01_001.bvh"
N_FRAMES = 40


@pytest.fixture(scope="module")
def dog_clip():
    from core.quadruped.readers import read_quadruped

    if not CLIP.is_file():
        pytest.skip(f"MANN dog clip not found: {CLIP}")
    clip = read_quadruped(CLIP)
    return clip.positions[:N_FRAMES].copy()


@pytest.fixture(scope="module")
def dog():
    from core.quadruped.markers import load_marker_set

    return load_marker_set("dog")


def _build(positions, marker_set, name="Dog", frames=None, meta=None):
    import bpy

    from pose_from_video.quadruped.armature import create_marker_armature

    frames = 1.0 + np.arange(len(positions)) if frames is None else frames
    return create_marker_armature(bpy.context, name, marker_set, positions, frames, meta)


def _length_noise(positions, marker_set, obj):
    """Per frame and marker, how far a tail can miss its marker: |distance - rest length|."""
    bones = {b.name: b for b in marker_set.bones}
    index = {m: i for i, m in enumerate(marker_set.markers)}
    noise = np.zeros(positions.shape[:2])
    heads = {b.head for b in marker_set.bones} | {marker_set.root}
    for name, bone in bones.items():
        t = index[bone.tail]
        if bone.tail in heads:
            continue  # read from a bone head: exact
        d = np.linalg.norm(positions[:, t] - positions[:, index[bone.head]], axis=-1)
        noise[:, t] = np.abs(d - obj.data.bones[name].length)
    return noise


@pytest.mark.parametrize("space", ["world", "normalised"])
def test_the_armature_reproduces_the_markers_of_a_real_dog_clip(dog_clip, dog, space):
    from core.quadruped.normalisation import normalise_poses
    from pose_from_video.quadruped.armature import (
        QUADRUPED_KEY,
        is_quadruped_armature,
        marker_positions_from_armature,
        stored_marker_positions,
    )

    positions = dog_clip if space == "world" else normalise_poses(dog_clip, dog)[0]
    obj = _build(positions, dog, meta={"clip": CLIP.stem})
    assert is_quadruped_armature(obj) and obj[QUADRUPED_KEY] == "dog"
    assert set(obj.data.bones.keys()) == {"root", *(b.name for b in dog.bones)}
    frames = 1.0 + np.arange(len(positions))
    back = marker_positions_from_armature(obj, frames)
    error = np.linalg.norm(back - positions, axis=-1)  # (F, 17) metres
    noise = _length_noise(positions, dog, obj)
    assert np.all(error <= noise + 2e-4), (error - noise).max()
    heads = [dog.markers.index(m) for m in {b.head for b in dog.bones}]
    assert error[:, heads].max() < 2e-4  # bone heads sit on their markers (float32 keys)
    assert np.median(error) < 2e-3
    # the root bone is at the withers and turns with the heading
    lengths = [obj.data.bones[b.name].length for b in dog.bones]
    assert min(lengths) > 0.02 and max(lengths) < 0.6  # a dog's bones, metres
    stored, stored_frames = stored_marker_positions(obj)
    np.testing.assert_allclose(stored, positions)
    np.testing.assert_array_equal(stored_frames, frames)
    assert dict(obj["pose_from_video_quadruped_markers"]["meta"]) == {"clip": CLIP.stem}


def test_unsolved_frames_get_no_keys(dog_clip, dog):
    from pose_from_video.quadruped.armature import marker_positions_from_armature
    from tests.blender.helpers_result import fcurve_values

    positions = dog_clip.copy()
    positions[7] = np.nan  # an unsolved frame
    positions[12, dog.markers.index("left_hock")] = np.nan  # one marker missing
    frames = 10.0 + 2.0 * np.arange(len(positions))  # every other scene frame
    obj = _build(positions, dog, frames=frames)
    keys = fcurve_values(obj.animation_data.action)
    assert len(keys) == 17 * 7  # 17 bones x (quaternion 4 + location 3)
    keyed = set(frames) - {frames[7], frames[12]}
    for co in keys.values():
        assert set(co[:, 0].tolist()) == keyed
    back = marker_positions_from_armature(obj, frames[[6, 8]])
    noise = _length_noise(positions[[6, 8]], dog, obj)
    assert np.all(np.linalg.norm(back - positions[[6, 8]], axis=-1) <= noise + 2e-4)


def test_it_never_touches_existing_objects(dog_clip, dog):
    import bpy

    from tests.blender.helpers_result import fcurve_values

    first = _build(dog_clip, dog)
    action = first.animation_data.action
    keys = {k: v.copy() for k, v in fcurve_values(action).items()}
    user = bpy.data.objects.new("Mesh", None)
    bpy.context.collection.objects.link(user)
    bpy.context.view_layer.objects.active = user
    user.select_set(True)
    second = _build(dog_clip[::-1].copy(), dog)
    assert second != first and second.data != first.data
    assert second.name == "Dog.001" and second.animation_data.action != action
    assert first.animation_data.action == action
    after = fcurve_values(action)
    assert keys.keys() == after.keys()
    assert all(np.array_equal(keys[k], after[k]) for k in keys)
    assert bpy.context.view_layer.objects.active == user and user.select_get()
    assert second.name in bpy.context.collection.objects


def test_bad_input_is_refused_and_creates_nothing(dog_clip, dog):
    import bpy

    from core.errors import InputError
    from core.quadruped.markers import load_marker_set

    with pytest.raises(InputError, match=r"expected marker positions of shape \(n_frames, 17, 3"):
        _build(dog_clip[:, :5], dog)
    with pytest.raises(InputError, match=r"expected scene frames of shape \(40,\), got \(3,\)"):
        _build(dog_clip, dog, frames=np.arange(3.0))
    with pytest.raises(InputError, match=r"expected at least one frame with every marker"):
        _build(np.full_like(dog_clip, np.nan), dog)
    horse = load_marker_set("horse")
    bare = type(horse)(**{**horse.__dict__, "bones": ()})
    with pytest.raises(InputError, match=r"horse.toml: expected a \[bones\] table"):
        _build(np.zeros((3, 15, 3)), bare)
    assert len(bpy.data.objects) == 0 and len(bpy.data.actions) == 0
