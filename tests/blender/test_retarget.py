"""pose_from_video.retarget and its bone map operators on rigs built here (real bpy).

Source: the CMU 02_01 walk loaded through core.ingest.mocap onto the canonical skeleton, as a result
armature. Every check reads the target's *evaluated* pose (depsgraph), so it covers the bake
(rotation modes, locations, action slots) and not only core's arithmetic.
"""

import numpy as np
import pytest

from tests.blender.helpers_result import fcurve_values
from tests.blender.helpers_retarget import (
    add_user_animation,
    build_armature,
    mixamo_layout,
    mixamo_rig,
    result_armature,
    walk_result,
)

ADDON = "pose_from_video"


def _raise(ex: Exception) -> None:
    raise ex


@pytest.fixture(scope="module", autouse=True)
def addon():
    """The add-on enabled from the checkout (no knowledge base needed)."""
    import addon_utils

    addon_utils.enable(ADDON, default_set=True, handle_error=_raise)
    yield
    addon_utils.disable(ADDON, default_set=True, handle_error=_raise)


@pytest.fixture(scope="module")
def walk():
    return walk_result()


def _settings():
    import bpy

    return bpy.context.scene.pose_from_video_retarget


def retarget(source, target, **options) -> set:
    """Run the operator with an undo push, as from the UI."""
    import bpy

    settings = _settings()
    settings.source, settings.target = source, target
    for key, value in options.items():
        setattr(settings, key, value)
    return bpy.ops.pose_from_video.retarget("EXEC_DEFAULT", True)


def evaluated_joints(obj, walk, preset: str = "auto"):
    """The target's canonical joints (F, 19, 3) in world space as evaluated on the source's
    frames, and which joints are measured on mapped bones."""
    from core.retarget.transfer import joint_positions_of_rig
    from pose_from_video.retarget import bridge as retarget_bridge

    rig = retarget_bridge.target_rig_from_armature(obj, world=True)
    bone_map = retarget_bridge.bone_map_for(obj, preset)
    frames = 1 + np.arange(len(walk.positions))
    heads, tails = retarget_bridge.evaluated_heads_tails(obj, frames)
    world = np.array(obj.matrix_world)
    heads, tails = (p @ world[:3, :3].T + world[:3, 3] for p in (heads, tails))
    return joint_positions_of_rig(rig, bone_map, heads, tails)


def worst_direction_errors(walk, joints, measured) -> dict:
    from core.retarget.transfer import direction_errors_deg

    errors = direction_errors_deg(walk.positions, joints, measured)
    return {joint: float(e.max()) for joint, e in errors.items()}


def assert_no_flips(walk, joints, threshold: float = 0.9) -> None:
    """Knees and elbows bend to the source's side (bend-plane normals agree)."""
    from core.retarget.transfer import bend_agreement

    for joint, agree in bend_agreement(walk.positions, joints).items():
        assert np.nanmin(agree) > threshold, joint


RIGS = {
    "mixamo_t_pose": dict(),
    "a_pose_rolled_long_legs": dict(a_pose=True, legs=1.15, arms=0.85, rolled=True),
    "namespaced_euler_axis_angle": dict(prefix="mixamorig:", rolled=True, modes=True, legs=0.9),
}


@pytest.mark.parametrize("kind", sorted(RIGS))
def test_directions_follow_the_source(walk, kind):
    source = result_armature(walk)
    target = mixamo_rig(**RIGS[kind])
    assert retarget(source, target, foot_lock=False) == {"FINISHED"}
    assert _settings().mapping_preset == "mixamo"
    joints, measured = evaluated_joints(target, walk)
    worst = worst_direction_errors(walk, joints, measured)
    assert len(worst) == 14  # every canonical bone measured on mapped bones
    assert max(worst.values()) <= 2.0, worst
    assert_no_flips(walk, joints)


def test_turned_and_scaled_fbx_style_rig(walk):
    """A Mixamo FBX import: bones Y up in centimetres, the object turned 90 degrees about X and
    scaled 0.01, placed off the origin; the source result armature is turned about Z. The motion
    lands in the world as the source's, feet on the ground, directions kept, no skate."""
    import math

    from core.retarget.foot_lock import detect_contacts, foot_skate_cm
    from core.retarget.transfer import J

    source = result_armature(walk)
    source.location = (0.0, 0.0, 0.0)  # the ground stays at z = 0 (only turn it about Z)
    source.rotation_euler = (0.0, 0.0, math.radians(30.0))
    layout = [
        (
            n,
            p,
            tuple(100 * np.array([h[0], h[2], -h[1]])),
            tuple(100 * np.array([t[0], t[2], -t[1]])),
            c,
        )
        for n, p, h, t, c in mixamo_layout(a_pose=True, legs=1.1)
    ]
    target = build_armature("FBXCharacter", layout, "mixamorig:", location=(1.0, 2.0, 0.0))
    target.rotation_euler = (math.radians(90.0), 0.0, 0.0)
    target.scale = (0.01, 0.01, 0.01)
    assert retarget(source, target, foot_lock=True) == {"FINISHED"}
    joints, measured = evaluated_joints(target, walk)
    turned = walk.positions @ np.array(source.matrix_world)[:3, :3].T
    moved = type(walk)(**{**walk.__dict__, "positions": turned})
    worst = worst_direction_errors(moved, joints, measured)
    upper = {j: e for j, e in worst.items() if "hip" not in j and "knee" not in j}
    assert len(worst) == 14 and max(upper.values()) <= 2.0, worst
    assert_no_flips(moved, joints, threshold=0.8)
    for side in ("left", "right"):
        ankle = J[f"{side}_ankle"]
        contacts = detect_contacts(turned[:, ankle], walk.fps)
        assert foot_skate_cm(joints[:, ankle], contacts) <= 1.0, side
    lowest = joints[:, [J["left_foot"], J["right_foot"]], 2].min()
    assert abs(lowest - turned[:, [J["left_foot"], J["right_foot"]], 2].min()) < 0.05


def test_foot_locking_removes_the_skate(walk):
    """With locking the planted ankles stay put (<= 1 cm of travel per contact), without it the
    proportions make them slide; the upper body keeps the source's directions either way."""
    import bpy

    from core.retarget.foot_lock import detect_contacts, foot_skate_cm
    from core.retarget.transfer import J
    from pose_from_video.retarget.bake import RETARGET_PROP

    source = result_armature(walk)
    target = mixamo_rig(a_pose=True, legs=1.15, arms=0.85, rolled=True)
    skate = {}
    for lock in (False, True):
        assert retarget(source, target, foot_lock=lock) == {"FINISHED"}
        joints, measured = evaluated_joints(target, walk)
        for side in ("left", "right"):
            ankle = J[f"{side}_ankle"]
            contacts = detect_contacts(walk.positions[:, ankle], walk.fps)
            assert contacts.sum() > 10, side  # a walk plants both feet
            skate[lock, side] = foot_skate_cm(joints[:, ankle], contacts)
        worst = worst_direction_errors(walk, joints, measured)
        upper = {j: e for j, e in worst.items() if "hip" not in j and "knee" not in j}
        assert max(upper.values()) <= 2.0, upper
        assert_no_flips(walk, joints, threshold=0.8)
        reported = target.animation_data.action[RETARGET_PROP]["skate_cm"]
        for side in ("left", "right"):
            assert reported[side][1 if lock else 0] == pytest.approx(skate[lock, side], abs=0.05)
    for side in ("left", "right"):
        assert skate[False, side] > 2.0, skate
        assert skate[True, side] <= 1.0, skate
    assert "foot skate L" in _settings().last_report
    assert len([a for a in bpy.data.actions if a.name.startswith("Character_Result")]) == 2


def _constraints(obj) -> list:
    return [
        (pb.name, c.name, c.type, round(c.influence, 6))
        for pb in obj.pose.bones
        for c in pb.constraints
    ] + [(c.name, c.type) for c in obj.constraints]


def test_users_action_and_constraints_untouched_in_pose_mode(walk):
    import bpy

    from pose_from_video.retarget.bake import PREVIOUS_ACTION_PROP

    source = result_armature(walk)
    layout = mixamo_layout(legs=1.1)
    layout.append(("Twist", "LeftArm", layout[7][2], layout[7][3], False))  # no joint of its own
    target = build_armature("Character", layout)
    user_action = add_user_animation(target)
    target.pose.bones["Twist"].rotation_quaternion = (0.9, 0.3, 0.1, 0.0)
    bpy.context.view_layer.objects.active = target
    bpy.ops.object.mode_set(mode="POSE")
    before_keys = fcurve_values(user_action)
    before_constraints = _constraints(target)
    before_data = {
        kind: sorted(getattr(bpy.data, kind).keys())
        for kind in ("objects", "armatures", "collections", "meshes")
    }

    assert retarget(source, target) == {"FINISHED"}

    action = target.animation_data.action
    assert action is not user_action and action.name == "Character_Result"
    assert action.slots[0].identifier == target.animation_data.action_slot.identifier
    assert bpy.data.actions.get("UserAction") is user_action
    assert action[PREVIOUS_ACTION_PROP] is user_action  # kept alive, not edited
    after_keys = fcurve_values(user_action)
    assert after_keys.keys() == before_keys.keys()
    for key, co in before_keys.items():
        np.testing.assert_array_equal(after_keys[key], co)
    assert _constraints(target) == before_constraints
    for kind, names in before_data.items():
        assert sorted(getattr(bpy.data, kind).keys()) == names, kind  # no helpers left
    assert target.mode == "POSE" and bpy.context.view_layer.objects.active is target
    # the scale the user's action keyed is keyed at rest in the new action, and so is an
    # unmapped bone the user posed by hand
    bpy.context.scene.frame_set(5)
    assert tuple(target.pose.bones["LeftArm"].scale) == pytest.approx((1.0, 1.0, 1.0))
    assert tuple(target.pose.bones["Twist"].rotation_quaternion) == pytest.approx((1, 0, 0, 0))

    # a second retarget makes another action and keeps the first
    assert retarget(source, target) == {"FINISHED"}
    assert target.animation_data.action.name == "Character_Result.001"
    assert bpy.data.actions.get("Character_Result") is not None


def test_linked_rig_is_refused_and_override_accepted(walk, tmp_path):
    import bpy

    library = tmp_path / "rig_library.blend"
    rig = mixamo_rig()
    bpy.data.libraries.write(str(library), {rig}, fake_user=True)
    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
    source = result_armature(walk)
    with bpy.data.libraries.load(str(library), link=True) as (_, data_to):
        data_to.objects = ["Character"]
    linked = data_to.objects[0]
    bpy.context.scene.collection.objects.link(linked)
    action_count = len(bpy.data.actions)
    with pytest.raises(RuntimeError, match="make a library override of it first"):
        retarget(source, linked)
    assert linked.animation_data is None and len(bpy.data.actions) == action_count

    override = linked.override_create(remap_local_usages=True)
    assert retarget(source, override, foot_lock=False) == {"FINISHED"}
    joints, measured = evaluated_joints(override, walk)
    assert max(worst_direction_errors(walk, joints, measured).values()) <= 2.0


def test_bad_input_is_reported_and_changes_nothing(walk):
    import bpy

    source = result_armature(walk)
    target = build_armature("Props", [("Root", None, (0, 0, 0), (0, 0, 1), False)])
    with pytest.raises(RuntimeError, match="expected a hips or pelvis bone"):
        retarget(source, target)
    assert target.animation_data is None
    character = mixamo_rig()
    bpy.context.view_layer.objects.active = character
    bpy.ops.object.mode_set(mode="EDIT")
    with pytest.raises(RuntimeError, match="expected 'Character' in Object or Pose Mode"):
        retarget(source, character)
    bpy.ops.object.mode_set(mode="OBJECT")
    settings = _settings()
    assert bpy.ops.pose_from_video.retarget_detect() == {"FINISHED"}
    settings.hips_bone = "LeftHand"
    for row in settings.mapping:
        if row.bone == "LeftHand":
            row.joint = "NONE"
    with pytest.raises(RuntimeError, match="expected the hips bone 'LeftHand' among the mapped"):
        retarget(source, character)
    assert character.animation_data is None


def test_fuzzy_map_of_unknown_names(walk):
    """A rig no preset knows is mapped from name patterns (L_/R_ sides, keywords)."""
    rename = {
        "Hips": "Pelvis",
        "Spine": "Pelvis_upper",
        "Spine1": "Spine_A",
        "Spine2": "Chest",
        "Neck": "Neck",
        "Head": "Head",
    }
    for side, s in (("Left", "L"), ("Right", "R")):
        for mixamo, name in (
            ("Shoulder", "clavicle"),
            ("Arm", "upperarm"),
            ("ForeArm", "forearm"),
            ("Hand", "hand"),
            ("UpLeg", "thigh"),
            ("Leg", "calf"),
            ("Foot", "foot"),
            ("ToeBase", "toe"),
        ):
            rename[side + mixamo] = f"{s}_{name}"
    layout = [
        (rename[n], rename[p] if p else None, h, t, c)
        for n, p, h, t, c in mixamo_layout(a_pose=True)
    ]
    source = result_armature(walk)
    target = build_armature("Custom", layout)
    assert retarget(source, target, foot_lock=False) == {"FINISHED"}
    settings = _settings()
    assert settings.mapping_preset == "fuzzy"
    rows = {row.bone: row.joint for row in settings.mapping}
    assert rows["L_forearm"] == "left_elbow" and rows["R_calf"] == "right_knee"
    assert rows["Pelvis_upper"] == "NONE"  # no rule for it: it keeps its rest pose
    joints, measured = evaluated_joints(target, walk)
    worst = worst_direction_errors(walk, joints, measured)
    assert len(worst) == 14 and max(worst.values()) <= 2.0, worst


def test_user_preset_round_trip(walk):
    import bpy

    from pose_from_video.retarget import bridge as retarget_bridge

    target = mixamo_rig(prefix="mixamorig:")
    settings = _settings()
    settings.target = target
    assert bpy.ops.pose_from_video.retarget_detect() == {"FINISHED"}
    rows = {row.bone: row for row in settings.mapping}
    rows["mixamorig:Head"].joint = "NONE"  # the user's fixes
    rows["mixamorig:LeftShoulder"].joint = "left_shoulder"
    assert settings.mapping_edited
    edited = {row.bone: row.joint for row in settings.mapping}
    folder = retarget_bridge.user_rig_preset_dir()
    try:
        with pytest.raises(RuntimeError, match="other than the built-in presets"):
            bpy.ops.pose_from_video.retarget_save_preset(name="mixamo")
        with pytest.raises(RuntimeError, match="expected a preset name of 1 to 64 letters"):
            bpy.ops.pose_from_video.retarget_save_preset(name="my rig!")
        assert bpy.ops.pose_from_video.retarget_save_preset(name="my_rig") == {"FINISHED"}
        assert (folder / "my_rig.toml").is_file()
        assert folder.is_relative_to(bpy.utils.resource_path("USER"))

        bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
        source = result_armature(walk)
        again = mixamo_rig("Hero", prefix="mixamorig:")
        settings = _settings()
        settings.target = again
        settings.preset = "my_rig"
        assert bpy.ops.pose_from_video.retarget_detect() == {"FINISHED"}
        assert settings.mapping_preset == "my_rig" and not settings.mapping_edited
        assert {row.bone: row.joint for row in settings.mapping} == edited
        assert retarget(source, again, foot_lock=False) == {"FINISHED"}
        info = again.animation_data.action["pose_from_video_retarget"]
        assert list(info["unmapped_joints"]) == ["head"] and info["preset"] == "my_rig"
        # the unmapped head keeps its rest pose relative to the (moving) neck
        bpy.context.scene.frame_set(30)
        head, neck = (again.pose.bones[f"mixamorig:{n}"] for n in ("Head", "Neck"))
        rest = np.linalg.inv(np.array(neck.bone.matrix_local)) @ np.array(head.bone.matrix_local)
        np.testing.assert_allclose(np.array(head.matrix), np.array(neck.matrix) @ rest, atol=1e-5)
        assert np.abs(np.array(neck.matrix) - np.array(neck.bone.matrix_local)).max() > 0.01
    finally:
        (folder / "my_rig.toml").unlink(missing_ok=True)


@pytest.fixture(scope="module")
def rigify():
    import addon_utils

    try:
        addon_utils.enable("rigify", default_set=True, handle_error=_raise)
    except Exception as e:  # not every bpy build ships it
        pytest.skip(f"Rigify is not available in this bpy: {e}")
    yield
    addon_utils.disable("rigify", default_set=True)


def test_blender_human_metarig(walk, rigify):
    """Blender's human metarig (Rigify's): A-ish rest, rolled bones, spine.001.. names."""
    import bpy

    source = result_armature(walk)
    bpy.ops.object.armature_human_metarig_add()
    target = bpy.context.active_object
    assert retarget(source, target, foot_lock=False) == {"FINISHED"}
    assert _settings().mapping_preset == "blender_metarig"
    joints, measured = evaluated_joints(target, walk)
    worst = worst_direction_errors(walk, joints, measured)
    assert len(worst) == 14 and max(worst.values()) <= 2.0, worst
    assert_no_flips(walk, joints)


@pytest.mark.slow
def test_generated_rigify_rig(walk, rigify):
    """A Rigify rig generated from the human metarig: the motion goes onto its FK controls
    (IK/FK switches keyed to FK in the new action), solved under its MCH/constraint set-up, and
    the deform bones follow."""
    import bpy

    from core.retarget.foot_lock import detect_contacts, foot_skate_cm
    from core.retarget.transfer import J
    from pose_from_video.retarget.bake import RETARGET_PROP

    bpy.ops.object.armature_human_metarig_add()
    metarig = bpy.context.active_object
    assert bpy.ops.pose.rigify_generate() == {"FINISHED"}
    rig = bpy.data.objects["rig"]
    bpy.context.view_layer.objects.active = rig
    objects = sorted(bpy.data.objects.keys())
    switch = rig.pose.bones["upper_arm_parent.L"]["IK_FK"]
    source = result_armature(walk)
    objects = sorted([*objects, source.name])

    assert retarget(source, rig) == {"FINISHED"}
    assert _settings().mapping_preset == "rigify"
    action = rig.animation_data.action
    info = action[RETARGET_PROP]
    assert info["constraint_error"]["rotation_deg"] < 0.01, info["constraint_error"].to_dict()
    fcurve = (
        action.layers[0]
        .strips[0]
        .channelbag(action.slots[0])
        .fcurves.find('pose.bones["upper_arm_parent.L"]["IK_FK"]')
    )
    assert switch == 0.0 and fcurve.keyframe_points[0].co[1] == 1.0
    assert sorted(bpy.data.objects.keys()) == objects and metarig.name in objects

    joints, measured = evaluated_joints(rig, walk, "rigify")  # the FK controls
    worst = worst_direction_errors(walk, joints, measured)
    upper = {j: e for j, e in worst.items() if "hip" not in j and "knee" not in j}
    assert len(worst) == 14 and max(upper.values()) <= 2.0, worst
    assert_no_flips(walk, joints, threshold=0.8)
    deform, deform_measured = evaluated_joints(rig, walk, "rigify_def")  # what the mesh follows
    worst = worst_direction_errors(walk, deform, deform_measured)
    limbs = {j: e for j, e in worst.items() if "_" in j and "hip" not in j and "knee" not in j}
    assert len(limbs) == 6 and max(limbs.values()) <= 2.0, worst
    assert max(worst["chest"], worst["neck"]) <= 2.0, worst
    for side in ("left", "right"):
        ankle = J[f"{side}_ankle"]
        contacts = detect_contacts(walk.positions[:, ankle], walk.fps)
        assert foot_skate_cm(deform[:, ankle], contacts) <= 1.0, side


def test_undo_restores_the_users_action(walk):
    import bpy

    source = result_armature(walk)
    target = mixamo_rig()
    add_user_animation(target)
    bpy.ops.ed.undo_push(message="the user's scene")
    assert retarget(source, target) == {"FINISHED"}
    assert bpy.ops.ed.undo() == {"FINISHED"}
    target = bpy.data.objects["Character"]
    assert target.animation_data.action.name == "UserAction"  # undo rebuilt the data
    assert "Character_Result" not in bpy.data.actions


UNREAL = {
    "Hips": "pelvis",
    "Spine": "spine_01",
    "Spine1": "spine_02",
    "Spine2": "spine_03",
    "Neck": "neck_01",
    "Head": "head",
}
for _side, _s in (("Left", "l"), ("Right", "r")):
    for _mixamo, _ue in (
        ("Shoulder", "clavicle"),
        ("Arm", "upperarm"),
        ("ForeArm", "lowerarm"),
        ("Hand", "hand"),
        ("UpLeg", "thigh"),
        ("Leg", "calf"),
        ("Foot", "foot"),
        ("ToeBase", "ball"),
    ):
        UNREAL[_side + _mixamo] = f"{_ue}_{_s}"


def test_unreal_mannequin_root_motion_on_the_root_bone(walk):
    """The Unreal preset puts the ground path on "root" (on the ground) and the rest of the
    pelvis motion on "pelvis"."""
    from core.retarget.transfer import J

    layout = [("root", None, (0, 0, 0), (0, 0.3, 0), False)] + [
        (UNREAL[n], UNREAL[p] if p else "root", h, t, c) for n, p, h, t, c in mixamo_layout()
    ]
    source = result_armature(walk)
    target = build_armature("Manny", layout)
    assert retarget(source, target, foot_lock=False) == {"FINISHED"}
    assert _settings().mapping_preset == "unreal_mannequin"
    assert _settings().root_bone == "root"
    from pose_from_video.retarget import bridge as retarget_bridge

    frames = 1 + np.arange(len(walk.positions))
    heads, _ = retarget_bridge.evaluated_heads_tails(target, frames)
    root = heads[:, target.data.bones.find("root")]
    joints, measured = evaluated_joints(target, walk)
    np.testing.assert_allclose(root[:, 2], 0.0, atol=1e-6)  # on the ground
    np.testing.assert_allclose(root[:, :2], joints[:, J["pelvis"], :2], atol=1e-5)
    assert np.ptp(root[:, 1]) > 0.5  # it walks
    worst = worst_direction_errors(walk, joints, measured)
    assert len(worst) == 14 and max(worst.values()) <= 2.0, worst


def test_source_and_target_default_to_the_scene(walk):
    """Without pickers set: the scene's last result onto the active armature."""
    import bpy

    source = result_armature(walk)
    target = mixamo_rig()
    bpy.context.scene.pose_from_video.result_name = source.name
    bpy.context.view_layer.objects.active = target
    settings = _settings()
    assert settings.source is None and settings.target is None
    assert bpy.ops.pose_from_video.retarget.poll()
    assert bpy.ops.pose_from_video.retarget("EXEC_DEFAULT", True) == {"FINISHED"}
    assert settings.source is source and settings.target is target
    assert target.animation_data.action.name == "Character_Result"
    bpy.context.view_layer.objects.active = source  # a result is no target of itself
    settings.source = settings.target = None
    assert not bpy.ops.pose_from_video.retarget.poll()


def test_constraints_that_hold_mapped_bones_are_reported(walk):
    """A constraint on a mapped bone itself (here a rotation limit freezing the elbow) cannot
    be solved around: the retarget finishes, stores the residual and warns."""
    from pose_from_video.retarget.bake import RETARGET_PROP

    source = result_armature(walk)
    target = mixamo_rig()
    limit = target.pose.bones["LeftForeArm"].constraints.new("LIMIT_ROTATION")
    limit.use_limit_x = limit.use_limit_y = limit.use_limit_z = True
    assert retarget(source, target, foot_lock=False) == {"FINISHED"}
    error = target.animation_data.action[RETARGET_PROP]["constraint_error"]
    assert error["rotation_deg"] > 10.0
    assert len(target.pose.bones["LeftForeArm"].constraints) == 1
    joints, measured = evaluated_joints(target, walk)
    worst = worst_direction_errors(walk, joints, measured)
    assert max(e for j, e in worst.items() if j != "left_elbow") <= 2.0, worst
