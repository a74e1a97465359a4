"""The ``realistic`` style of ``demo_render``: a capsule mannequin filmed like a person.

No coloured markers: a skin-coloured head and hands, uniform blue clothes (a capsule per bone,
a sphere per joint), dark shoes, a checkered floor and a grey backdrop, seen by a perspective
camera ``RenderSettings.camera_distance`` metres from the figure, in Workbench with studio light
and motion blur (the objects are keyed per frame, so the blur follows the real motion). With
``self_occlusion=False`` the head, hands and shoes are drawn in front of the body (nothing hides
them); by default limbs hide each other as they would on a person.

Only ``demo_render`` calls this module: it owns the scene, the truth and the clean-up.
"""

import numpy as np

from ..core.body.canonical import CANONICAL_JOINTS

SKIN = (0.62, 0.36, 0.24)
CLOTHES = (0.03, 0.08, 0.42)
SHOES = (0.025, 0.02, 0.015)
FLOOR = ((0.30, 0.28, 0.25), (0.16, 0.15, 0.13))
BACKDROP = (0.22, 0.24, 0.27)
PALETTE = {
    "skin": SKIN,
    "clothes": CLOTHES,
    "shoes": SHOES,
    "floor": FLOOR[0],
    "floor_dark": FLOOR[1],
    "backdrop": BACKDROP,
}
"""The default colours (linear RGB) by name; ``RenderSettings.palette`` replaces any of them."""
HEAD_RADIUS = 0.105  # metres
HAND_RADIUS = 0.05
SHOE_RADIUS = 0.05
TILE = 0.5  # metres: the floor's checker
_LIMB = 0.045  # capsule radii, metres
_TORSO = 0.11
_TORSO_BONES = {"spine", "chest", "left_hip", "right_hip"}
_SHOULDERS = {"neck", "left_shoulder", "right_shoulder"}
_J = {n: i for i, n in enumerate(CANONICAL_JOINTS)}

# A joint's visible part: (name, colour, radius, joint a, joint b, t): a sphere of ``radius`` at
# a + t (b - a). The head sits a little above its joint (the skull's base), a hand (a mitten)
# just beyond its wrist; a shoe runs from the ankle to the toe.
PARTS = (
    ("head", SKIN, HEAD_RADIUS, "neck", "head", 1.3),
    ("left_hand", SKIN, HAND_RADIUS, "left_elbow", "left_wrist", 1.12),
    ("right_hand", SKIN, HAND_RADIUS, "right_elbow", "right_wrist", 1.12),
)
SHOE_BONES = ("left_foot", "right_foot")  # a dark capsule ankle -> foot


def part_centres(world: np.ndarray) -> dict[str, np.ndarray]:
    """{part name: (F, 3) centre} of the head and hand spheres of joint positions (F, 19, 3)."""
    return {
        name: world[:, _J[a]] + t * (world[:, _J[b]] - world[:, _J[a]])
        for name, _, _, a, b, t in PARTS
    }


def bone_radius(joint: str) -> float:
    """Capsule radius of the bone ending at ``joint``."""
    if joint in _TORSO_BONES:
        return _TORSO
    if joint in _SHOULDERS:
        return 0.07
    if joint in SHOE_BONES:
        return SHOE_RADIUS
    if joint in ("left_wrist", "right_wrist"):
        return 0.035  # the forearm narrows to the wrist
    return _LIMB


def palette(settings) -> dict[str, tuple]:
    """``PALETTE`` with ``settings.palette``'s colours in place of the defaults."""
    unknown = sorted(set(settings.palette) - set(PALETTE))
    if unknown:
        raise ValueError(f"expected palette colours of {list(PALETTE)}, got {unknown}")
    return PALETTE | {k: tuple(float(c) for c in v) for k, v in settings.palette.items()}


def build(scene, world: np.ndarray, bones, settings, made: list, helpers) -> dict:
    """The mannequin, floor (unless ``settings.floor`` is False) and lights in ``scene``, keyed
    over the F frames of ``world`` (F, 19, 3), in ``palette(settings)``'s colours; returns its
    objects {"sticks", "joints", "parts"}."""
    colours = palette(settings)
    _setup(scene, settings, colours["backdrop"])
    sticks = []
    for j, _ in bones:
        name = CANONICAL_JOINTS[j]
        colour = colours["shoes"] if name in SHOE_BONES else colours["clothes"]
        sticks.append(helpers.stick(scene, name, bone_radius(name), colour, made))
    joint_radius = np.zeros(len(CANONICAL_JOINTS))
    for j, p in bones:
        r = bone_radius(CANONICAL_JOINTS[j])
        joint_radius[j] = max(joint_radius[j], r if CANONICAL_JOINTS[j] not in SHOE_BONES else 0)
        joint_radius[p] = max(joint_radius[p], min(r, _LIMB + 0.02))
    joint_radius[_J["left_ankle"]] = joint_radius[_J["right_ankle"]] = SHOE_RADIUS
    clothes = colours["clothes"]
    joints = {
        j: helpers.sphere(scene, f"joint_{CANONICAL_JOINTS[j]}", clothes, float(r), made)
        for j, r in enumerate(joint_radius)
        if r > 0 and CANONICAL_JOINTS[j] not in ("head", "left_wrist", "right_wrist")
    }
    for j in (_J["left_ankle"], _J["right_ankle"]):
        joints[j].active_material.diffuse_color = (*colours["shoes"], 1.0)
    parts = {
        name: helpers.sphere(scene, name, colours["skin"], radius, made)
        for name, _, radius, *_ in PARTS
    }
    for obj in [*parts.values(), *joints.values(), *sticks]:
        obj.show_in_front = False
        polygons = obj.data.polygons
        polygons.foreach_set("use_smooth", np.ones(len(polygons), dtype=bool))
    if not settings.self_occlusion:
        shoes = [
            s for (j, _), s in zip(bones, sticks, strict=True) if CANONICAL_JOINTS[j] in SHOE_BONES
        ]
        for obj in [*parts.values(), *shoes]:
            obj.show_in_front = True
    if settings.floor:
        floor = (colours["floor"], colours["floor_dark"])
        _floor(scene, float(world[..., 2].min()) - 0.5 * SHOE_RADIUS, floor, made)
    _key(scene, world, bones, sticks, joints, parts, helpers)
    return {"sticks": sticks, "joints": joints, "parts": parts}


def _setup(scene, settings, backdrop) -> None:
    scene.display.shading.light = "STUDIO"
    scene.display.shading.color_type = "MATERIAL"
    scene.display.shading.show_shadows = True
    scene.display.shading.show_cavity = False
    scene.display.render_aa = "8"
    scene.render.use_motion_blur = bool(settings.motion_blur)
    scene.render.motion_blur_shutter = 0.5
    scene.world.color = backdrop
    if settings.transparent:  # the backdrop is left out: alpha 0 where no object is
        scene.render.film_transparent = True
        scene.render.image_settings.color_mode = "RGBA"
    scene.frame_start = 1
    scene.frame_end = settings.n_frames


def _floor(scene, height: float, colours, made: list) -> None:
    """A 12 x 12 m checkered floor (the two ``colours`` on alternate tiles) at ``height``."""
    import bmesh
    import bpy

    mesh = bpy.data.meshes.new("pose_from_video_render_floor")
    bm = bmesh.new()
    n = 24
    bmesh.ops.create_grid(bm, x_segments=n, y_segments=n, size=0.5 * n * TILE)
    for face in bm.faces:
        c = face.calc_center_median()
        face.material_index = int(np.floor(c.x / TILE) + np.floor(c.y / TILE)) % 2
    bm.to_mesh(mesh)
    bm.free()
    for i, colour in enumerate(colours):
        material = bpy.data.materials.new(f"pose_from_video_render_floor_{i}")
        material.diffuse_color = (*colour, 1.0)
        made.append(material)
        mesh.materials.append(material)
    obj = bpy.data.objects.new("pose_from_video_render_floor", mesh)
    scene.collection.objects.link(obj)
    made.extend([obj, mesh])
    obj.location = (0.0, 0.0, height)


def _key(scene, world, bones, sticks, joints, parts, helpers) -> None:
    """Key every object on every frame (1-based), linear in between: motion blur needs the
    motion as animation."""
    centres = part_centres(world)
    for t in range(len(world)):
        frame = t + 1
        for (j, p), obj in zip(bones, sticks, strict=True):
            helpers.place_stick(obj, world[t, p], world[t, j])
            for path in ("location", "rotation_quaternion", "scale"):
                obj.keyframe_insert(path, frame=frame)
        for j, obj in joints.items():
            obj.location = world[t, j]
            obj.keyframe_insert("location", frame=frame)
        for name, obj in parts.items():
            obj.location = centres[name][t]
            obj.keyframe_insert("location", frame=frame)
    for obj in [*sticks, *joints.values(), *parts.values()]:
        _linear(obj)
    scene.frame_set(1)


def _linear(obj) -> None:
    anim = obj.animation_data
    for layer in anim.action.layers:
        for strip in layer.strips:
            for fc in strip.channelbag(anim.action_slot, ensure=True).fcurves:
                for k in fc.keyframe_points:
                    k.interpolation = "LINEAR"


def perspective_camera(scene, points3d: np.ndarray, pelvis: np.ndarray, settings, made):
    """A camera ``settings.camera_distance`` m from the middle of the figure's extent, at the
    settings' azimuth (from the walking direction) and elevation, its lens wide enough to hold
    every point of ``points3d`` (F, n, 3) with a margin (``settings.framing``)."""
    import bpy
    from mathutils import Euler, Matrix, Vector

    walk = pelvis[-1, :2] - pelvis[0, :2]
    heading = np.arctan2(walk[1], walk[0]) if np.linalg.norm(walk) > 0.3 else 0.0
    az = heading + np.radians(settings.azimuth_deg)
    el = np.radians(settings.elevation_deg)
    look = np.array([np.cos(az) * np.cos(el), np.sin(az) * np.cos(el), -np.sin(el)])
    flat = points3d.reshape(-1, 3)
    centre = 0.5 * (flat.min(axis=0) + flat.max(axis=0))
    eye = centre - settings.camera_distance * look
    data = bpy.data.cameras.new("pose_from_video_render_camera")
    data.type = "PERSP"
    data.sensor_fit = "HORIZONTAL"
    obj = bpy.data.objects.new("pose_from_video_render_camera", data)
    scene.collection.objects.link(obj)
    made.extend([obj, data])
    obj.location = Vector(eye)
    obj.rotation_euler = Euler((np.pi / 2 - el, 0.0, az - np.pi / 2), "XYZ")
    # set directly too: a view-layer update after the scene's frame_set leaves a new object's
    # matrix at the origin, and the truth projection reads it
    obj.matrix_world = Matrix.LocRotScale(obj.location, obj.rotation_euler.to_quaternion(), None)
    scene.camera = obj
    right = np.cross(look, (0.0, 0.0, 1.0))
    right /= np.linalg.norm(right)
    up = np.cross(right, look)
    rel = flat - eye
    depth = rel @ look
    aspect = settings.size[0] / settings.size[1]
    half = max(np.abs(rel @ right / depth).max(), np.abs(rel @ up / depth).max() * aspect)
    half = settings.framing * half + 0.02
    data.lens = 0.5 * data.sensor_width / half
    return obj
