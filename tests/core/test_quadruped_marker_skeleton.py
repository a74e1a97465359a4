"""core.quadruped.marker_skeleton: the marker armature's rest pose and pose on a real dog walk."""

import os
from pathlib import Path

import numpy as np
import pytest

from core.errors import InputError
from core.quadruped.marker_skeleton import (
    marker_pose,
    marker_skeleton,
    markers_from_bones,
    solved_frames,
)
from core.quadruped.markers import load_marker_set
from core.retarget.foot_lock import rotation_between

REPO = Path(__file__).resolve().parents[2]
DATA = Path(os.environ.get("POSE_FROM_VIDEO_MOCAP") or REPO.parent / "shared" / "data")
WALK = DATA / "quadruped" / "mann_dog_bvh" / "D1_009_KAN01_001.bvh"
DOG = load_marker_set("dog")


@pytest.fixture(scope="module")
def walk() -> np.ndarray:
    from core.quadruped.readers import read_quadruped

    if not WALK.is_file():
        pytest.skip(f"MANN dog clip not found: {WALK}")
    return read_quadruped(WALK).positions[:90]


def _rest_rotations(skeleton) -> np.ndarray:
    """Rest frames with Y along each bone (as Blender's, roll aside)."""
    y = np.array([0.0, 1.0, 0.0])
    return rotation_between(np.broadcast_to(y, skeleton.rest_heads.shape), skeleton.rest_directions)


def test_rest_lengths_are_the_median_marker_distances(walk):
    skeleton = marker_skeleton(DOG, walk)
    assert skeleton.names[0] == "root" and len(skeleton.names) == 17
    for b, bone in enumerate(DOG.bones, start=1):
        d = walk[:, DOG.markers.index(bone.tail)] - walk[:, DOG.markers.index(bone.head)]
        assert skeleton.lengths[b] == pytest.approx(np.median(np.linalg.norm(d, axis=1)))
    # a standing rest pose facing +x: paws below the withers, sacrum behind it
    heads, tails = skeleton.rest_heads, skeleton.rest_tails
    sacrum = tails[skeleton.names.index("spine")]
    assert sacrum[0] < -0.3 and abs(sacrum[1]) < 1e-9
    paws = [tails[skeleton.names.index(n)] for n in ("left_front_paw", "right_hind_paw")]
    assert all(p[2] < 0.1 for p in paws) and heads[0, 2] > 0.35


def test_the_pose_puts_heads_on_markers_and_tails_within_length_noise(walk):
    skeleton = marker_skeleton(DOG, walk)
    pose = marker_pose(skeleton, DOG, walk, _rest_rotations(skeleton))
    heads = pose[..., :3, 3]
    tails = heads + pose[..., :3, 1] * skeleton.lengths[:, None]
    back = markers_from_bones(skeleton, DOG, heads, tails)
    error = np.linalg.norm(back - walk, axis=-1)
    assert error[:, DOG.index(["withers", "sacrum", "left_wrist", "right_hock"])].max() < 1e-12
    head = DOG.markers.index("head")
    d = np.linalg.norm(walk[:, head] - walk[:, DOG.markers.index("neck")], axis=-1)
    np.testing.assert_allclose(error[:, head], np.abs(d - skeleton.lengths[2]), atol=1e-9)
    # the root bone turns with the heading: its Y axis stays horizontal
    assert np.abs(pose[:, 0, 2, :3] @ [0, 1, 0]).max() < 1e-9


def test_unsolved_frames_and_bad_sets_are_refused(walk):
    p = walk.copy()
    p[3, 4] = np.nan
    assert solved_frames(p, DOG).tolist() == [i != 3 for i in range(len(p))]
    skeleton = marker_skeleton(DOG, p)
    with pytest.raises(InputError, match=r"expected marker positions of solved frames only"):
        marker_pose(skeleton, DOG, p, _rest_rotations(skeleton))
    with pytest.raises(InputError, match=r"shape \(n_frames, 17, 3\) for marker set 'dog'"):
        marker_skeleton(DOG, walk[:, :3])
    bare = type(DOG)(**{**DOG.__dict__, "bones": ()})
    with pytest.raises(InputError, match=r"dog.toml: expected a \[bones\] table"):
        marker_skeleton(bare, walk)
