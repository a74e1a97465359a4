"""core.quadruped.retarget and rig_map: a MANN dog walk onto a quadruped rig built in numpy."""

import os
from pathlib import Path

import numpy as np
import pytest

from core.errors import InputError
from core.quadruped.markers import LEGS, load_marker_set
from core.quadruped.retarget import retarget_quadruped
from core.quadruped.rig_map import (
    QUADRUPED_RIG_DIR,
    auto_quadruped_map,
    fuzzy_quadruped_map,
    load_quadruped_rig_presets,
    map_from_preset,
)
from core.retarget.foot_lock import foot_skate_cm, rotation_between
from core.retarget.transfer import RetargetConfig, TargetRig

REPO = Path(__file__).resolve().parents[2]
DATA = Path(os.environ.get("POSE_FROM_VIDEO_MOCAP") or REPO.parent / "shared" / "data")
WALK = DATA / "quadruped" / "mann_dog_bvh" / "D1_009_KAN01_001.bvh"
DOG = load_marker_set("dog")


@pytest.fixture(scope="module")
def walk():
    from core.quadruped.readers import read_quadruped

    if not WALK.is_file():
        pytest.skip(f"MANN dog clip not found: {WALK}")
    clip = read_quadruped(WALK)
    return clip.positions[:90], clip.fps


def box_dog(legs_bent: bool = True) -> TargetRig:
    """A quadruped rig facing -y (as Rigify's): hips -> chest -> neck -> head, tail, and per leg
    a shoulder (hip) bone and upper, middle, lower bones; Y along each bone."""
    bones = [
        ("hips", None, (0, 0.3, 0.6), (0, 0.0, 0.6)),
        ("chest", "hips", (0, 0, 0.6), (0, -0.3, 0.62)),
    ]
    bones += [
        ("neck", "chest", (0, -0.3, 0.62), (0, -0.45, 0.8)),
        ("head", "neck", (0, -0.45, 0.8), (0, -0.65, 0.78)),
    ]
    bones += [("tail", "hips", (0, 0.3, 0.6), (0, 0.55, 0.5))]
    knee = 0.05 if legs_bent else 0.0
    parts = {
        "front": ("shoulder", "upper_arm", "forearm", "hand"),
        "hind": ("pelvis", "thigh", "shin", "foot"),
    }
    for side, x in (("L", 0.1), ("R", -0.1)):
        for end, y, parent, sign in (("front", -0.28, "chest", 1), ("hind", 0.28, "hips", -1)):
            root, upper, middle, lower = (f"{n}.{side}" for n in parts[end])
            bones += [
                (root, parent, (0, y, 0.6), (x, y, 0.55)),
                (upper, root, (x, y, 0.55), (x, y + sign * knee, 0.32)),
                (middle, upper, (x, y + sign * knee, 0.32), (x, y, 0.12)),
                (lower, middle, (x, y, 0.12), (x, y - 0.03, 0.0)),
            ]
    names = [b[0] for b in bones]
    heads = np.array([b[2] for b in bones], float)
    tails = np.array([b[3] for b in bones], float)
    d = tails - heads
    lengths = np.linalg.norm(d, axis=1)
    rest = np.tile(np.eye(4), (len(bones), 1, 1))
    rest[:, :3, :3] = rotation_between(np.tile([0.0, 1.0, 0.0], (len(bones), 1)), d)
    rest[:, :3, 3] = heads
    parents = [names.index(b[1]) if b[1] else -1 for b in bones]
    return TargetRig(tuple(names), np.array(parents), rest, lengths)


def _paws(rig, bone_map, result):
    idx = [rig.index(bone_map.legs[leg][2][-1]) for leg in LEGS]
    pose = result.matrices
    return pose[:, idx][..., :3, 3] + pose[:, idx][..., :3, 1] * rig.lengths[idx][:, None]


def test_the_box_dog_follows_the_walk_and_locks_its_paws(walk):
    positions, fps = walk
    rig = box_dog()
    bone_map = fuzzy_quadruped_map(rig.names, rig.parents)
    assert bone_map.legs["left_front"] == (("upper_arm.L",), ("forearm.L",), ("hand.L",))
    assert bone_map.legs["right_hind"] == (("thigh.R",), ("shin.R",), ("foot.R",))
    assert bone_map.hips == "hips" and bone_map.preset == "fuzzy"
    assert bone_map.body == {"neck": ("neck",), "head": ("head",), "tail": ("tail",)}
    free = retarget_quadruped(positions, fps, DOG, rig, bone_map, RetargetConfig(foot_lock=False))
    locked = retarget_quadruped(positions, fps, DOG, rig, bone_map)
    assert free.rotations.shape == (90, len(rig.names), 4)
    np.testing.assert_allclose(np.linalg.norm(free.rotations, axis=-1), 1.0, atol=1e-9)
    # the posed paws are the reported ones, and bone lengths hold under the pose
    np.testing.assert_allclose(_paws(rig, bone_map, locked), locked.joint_positions, atol=1e-9)
    # heights: the rig's paws rise as the source's do, scaled by the legs' ratio
    src = positions[:, DOG.index(DOG.paws)]
    z, src_z = free.joint_positions[..., 2], src[..., 2]
    # (the rig's ground is its rest paws' z = 0, the source's its paws' 2nd percentile)
    np.testing.assert_allclose(z, free.scale * (src_z - np.percentile(src_z, 2)), atol=1e-6)
    for k, leg in enumerate(LEGS):
        before = foot_skate_cm(free.joint_positions[:, k], locked.contacts[:, k])
        after = foot_skate_cm(locked.joint_positions[:, k], locked.contacts[:, k])
        assert after < 0.05 < 1.0 < before, (leg, before, after)
        assert locked.skate_cm[leg][1] == pytest.approx(after)
    assert locked.unmapped_joints == ()


def test_in_place_keeps_the_body_over_its_rest(walk):
    positions, fps = walk
    rig = box_dog()
    bone_map = fuzzy_quadruped_map(rig.names, rig.parents)
    result = retarget_quadruped(positions, fps, DOG, rig, bone_map, RetargetConfig(in_place=True))
    roots = [rig.index(bone_map.legs[leg][0][0]) for leg in LEGS]
    centre = result.matrices[:, roots][..., :3, 3].mean(axis=1)
    travelled = np.linalg.norm(positions[-1, 2, :2] - positions[0, 2, :2])
    assert travelled > 0.1  # the walk goes somewhere
    np.testing.assert_allclose(
        centre[:, :2], np.broadcast_to(rig.heads[roots, :2].mean(0), (90, 2)), atol=1e-9
    )


def test_the_shipped_presets_load_and_fit_their_bone_names():
    presets = load_quadruped_rig_presets()
    assert sorted(presets) == [
        "mann_dog",
        "rigify_cat",
        "rigify_horse",
        "rigify_wolf",
        "rigify_wolf_generated",
    ]
    wolf = presets["rigify_wolf"]
    names = ["mixamo:" + b for b in wolf.bones]  # a namespace does not matter
    fitted = map_from_preset(names, wolf)
    assert fitted.hips == "mixamo:spine.004" and fitted.preset == "rigify_wolf"
    found = auto_quadruped_map(list(presets["rigify_horse"].bones), [-1] * 33, presets)
    assert found.preset == "rigify_horse"


def test_bad_input_is_refused_with_one_clear_line(walk, tmp_path):
    positions, fps = walk
    rig = box_dog()
    bone_map = fuzzy_quadruped_map(rig.names, rig.parents)
    bad = positions.copy()
    bad[3, 4] = np.nan
    with pytest.raises(InputError, match=r"expected finite source marker positions, got NaN"):
        retarget_quadruped(bad, fps, DOG, rig, bone_map)
    with pytest.raises(InputError, match=r"shape \(n_frames, 17, 3\) for marker set 'dog'"):
        retarget_quadruped(positions[:, :4], fps, DOG, rig, bone_map)
    no_chains = type(DOG)(**{**DOG.__dict__, "chains": {}})
    with pytest.raises(InputError, match=r"dog.toml: expected \[chains\] for the legs"):
        retarget_quadruped(positions, fps, no_chains, rig, bone_map)
    with pytest.raises(
        InputError,
        match=r"expected the four legs of a quadruped .* in the rig, got none for \['left_front",
    ):
        fuzzy_quadruped_map(["spine", "neck", "head", "tail"], [-1, 0, 1, 0])
    with pytest.raises(
        InputError, match=r"expected a quadruped rig preset of \['auto', 'mann_dog'"
    ):
        auto_quadruped_map(rig.names, rig.parents, load_quadruped_rig_presets(), "rigify_shark")
    text = (QUADRUPED_RIG_DIR / "rigify_cat.toml").read_text()
    (tmp_path / "cat.toml").write_text(text.replace('upper = ["upper_arm.L"]', "upper = []"))
    with pytest.raises(
        InputError, match=r"cat.toml: expected \[legs.left_front\] upper a bone or more"
    ):
        load_quadruped_rig_presets([tmp_path])
    (tmp_path / "cat.toml").write_text(text.replace("[legs.right_hind]", "[legs.right_back]"))
    with pytest.raises(
        InputError, match=r"cat.toml: expected \[legs\] keys among .*got \['right_back'\]"
    ):
        load_quadruped_rig_presets([tmp_path])
