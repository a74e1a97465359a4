"""A short rendered video of a MoCap-driven figure, with its true 2D joint positions.

Used by the demo (``scripts/demo.py``) and the Blender tests (tracking, command line)::

    video = render_figure_video(folder)          # renders PNG frames, returns a RenderedVideo
    video = render_figure_video(folder, RenderSettings(n_frames=1, body=True))
    clip = load_movie_clip(video)                # the frames as an image-sequence Movie Clip

The figure's head, wrists and ankles are flat-coloured spheres (head white, left wrist red, right
wrist green, left ankle blue, right ankle yellow), the markers a tracker follows. With
``body=True`` a dark grey stick figure (a cylinder per canonical bone) joins them, so the video
looks like a person; the spheres are drawn in front of it, like marker patches, so only another
sphere can hide one. Blender's tracker works on luminance: the markers are far brighter than the
body, the body a little brighter than the near-black background.
A MoCap clip (a CMU walk from the shared library by default) moves the figure, seen by a fixed
orthographic camera. Rendering uses Workbench (flat lighting, material colours), which runs
headless through Mesa EGL; it happens in a scene of its own that is removed afterwards, so the
caller's scene and data are left as they were.

``RenderedVideo.points`` are the spheres' centres projected by the Blender camera
(``bpy_extras.object_utils.world_to_camera_view``), in pixels with x right, y down, origin at the
image's top-left corner: the convention of ``core.formats.tracks``. ``skeleton_points`` are every
canonical joint projected the same way (the clicks of a perfect user on a single image) and
``skeleton_positions`` the 3D joints as rendered.
"""

import os
from dataclasses import dataclass, field
from pathlib import Path

import bpy
import numpy as np

from ..core.body.canonical import CANONICAL_JOINTS, CANONICAL_PARENTS
from ..core.ingest.mocap import load_clip
from .paths import shared_data_dir

DATA_DIR = shared_data_dir()
DEFAULT_BVH = DATA_DIR / "cmu_bvh" / "daz" / "02_01.bvh"

MARKERS = {  # joint: RGB colour of its sphere
    "head": (1.0, 1.0, 1.0),
    "left_wrist": (1.0, 0.2, 0.2),
    "right_wrist": (0.05, 1.0, 0.05),
    "left_ankle": (0.25, 0.45, 1.0),
    "right_ankle": (1.0, 0.9, 0.05),
}
# The colour channels a tracker of each marker is best set to look at: its own colour, where the
# others nearby (the other ankle, the other wrist) are dark.
TRACKING_CHANNELS = {
    "head": "RGB",
    "left_wrist": "R",
    "right_wrist": "G",
    "left_ankle": "B",
    "right_ankle": "R",
}
# The tracker sees luminance: every marker is far brighter than the body, the body brighter than
# the background (linear RGB).
BACKGROUND = (0.03, 0.03, 0.03)
BODY_COLOUR = (0.07, 0.07, 0.08)
SPHERE_RADIUS = 0.045  # metres: about 8 px across at the default framing
HEAD_RADIUS = 0.05  # metres: the head sphere of a figure with a body
LIMB_RADIUS = 0.022  # metres
TORSO_RADIUS = 0.045  # metres: bones of the spine, hips and shoulders
_TORSO = {"spine", "chest", "neck", "left_hip", "right_hip", "left_shoulder", "right_shoulder"}
_NAME = "pose_from_video_render"
_MARKER_ROWS = [CANONICAL_JOINTS.index(n) for n in MARKERS]  # rows of the spheres' joints


@dataclass(frozen=True)
class RenderedVideo:
    """A rendered video and its ground truth.

    Attributes
    ----------
    frames_dir : folder of the PNG frames ``frame_0001.png`` ... (1-based, one per frame).
    first_frame : path of ``frame_0001.png`` (open it as an image sequence).
    joint_names : canonical names of the coloured markers, the columns of ``points``.
    points : (n_frames, n_joints, 2) true marker centres in pixels (x right, y down).
    image_size : (width, height) in pixels.
    fps : frames per second of the MoCap samples.
    mocap_frames : (n_frames,) the frames of the MoCap clip (at ``fps``) that were rendered.
    pixels_per_metre : image scale of the orthographic camera; of a perspective camera, at the
        distance of the figure's middle.
    marker_radius_px : the largest marker sphere's radius in pixels (the head's).
    skeleton_points : (n_frames, 19, 2) every canonical joint (``CANONICAL_JOINTS`` order)
        projected like ``points``, whether drawn or not.
    skeleton_positions : (n_frames, 19, 3) the canonical joints as rendered (metres, Z up, the
        pelvis path centred on the world origin horizontally).
    style : the ``RenderSettings.style`` rendered.
    """

    frames_dir: Path
    first_frame: Path
    joint_names: tuple[str, ...]
    points: np.ndarray
    image_size: tuple[int, int]
    fps: float
    mocap_frames: np.ndarray | None = None
    pixels_per_metre: float | None = None
    marker_radius_px: float | None = None
    skeleton_points: np.ndarray | None = None
    skeleton_positions: np.ndarray | None = None
    style: str = "markers"

    @property
    def n_frames(self) -> int:
        return self.points.shape[0]

    def frame_path(self, frame: int) -> Path:
        """The PNG of 0-based ``frame``."""
        return self.frames_dir / f"frame_{frame + 1:04d}.png"


@dataclass(frozen=True)
class RenderSettings:
    """What ``render_figure_video`` renders.

    Attributes
    ----------
    n_frames : frames to render, of ``bvh`` from MoCap frame ``first_frame`` (at 30 fps).
    size : (width, height) in pixels.
    azimuth_deg, elevation_deg : the orthographic camera, degrees around the vertical axis from
        the clip's walking direction and above the horizon.
    hidden_from : joint -> the 0-based frame from which its sphere is not rendered (an
        occlusion); ``RenderedVideo.points`` still holds where it would be.
    body : add the grey stick figure.
    style : "markers" (the coloured spheres above, an orthographic camera) or "realistic" (a
        capsule mannequin with a skin head and hands, blue clothes, a checkered floor, no
        markers, a perspective camera, motion blur: ``demo_mannequin``); ``body`` and
        ``hidden_from`` belong to "markers".
    camera_distance : metres from the camera to the middle of the figure ("realistic").
    motion_blur : Workbench motion blur ("realistic").
    self_occlusion : limbs may hide the head, hands and shoes ("realistic"; False draws those
        in front).
    positions : (n_frames, 19, 3) canonical joints (metres, Z up) to render instead of frames
        of ``bvh`` (``bvh`` and ``first_frame`` are then not read); None reads the clip.
    palette : colours (linear RGB) replacing the mannequin's defaults ("realistic"): any of
        "skin", "clothes", "shoes", "floor", "floor_dark", "backdrop" (``demo_mannequin.PALETTE``).
    floor : draw the checkered floor ("realistic").
    transparent : render RGBA PNGs, alpha 0 where no object is (the backdrop colour is not
        drawn; "realistic"), to composite the figure over another image.
    framing : the perspective lens holds the figure's extent from the image centre times this
        ("realistic"; 1.25: a margin of a quarter of it).
    """

    n_frames: int = 24
    size: tuple[int, int] = (320, 240)
    bvh: str | os.PathLike = DEFAULT_BVH
    first_frame: int = 30
    azimuth_deg: float = 60.0
    elevation_deg: float = 0.0
    hidden_from: dict[str, int] = field(default_factory=dict)
    body: bool = False
    style: str = "markers"
    camera_distance: float = 4.5
    motion_blur: bool = True
    self_occlusion: bool = True
    positions: np.ndarray | None = None
    palette: dict[str, tuple[float, float, float]] = field(default_factory=dict)
    floor: bool = True
    transparent: bool = False
    framing: float = 1.25


@dataclass(frozen=True)
class _Figure:
    """The rendered frames' joints: world positions (F, 19, 3), the pelvis path centred on the
    origin horizontally, and the bones drawn as sticks (child, parent)."""

    world: np.ndarray
    bones: list[tuple[int, int]]

    @property
    def pelvis(self) -> np.ndarray:
        return self.world[:, CANONICAL_JOINTS.index("pelvis")]

    @property
    def markers(self) -> np.ndarray:
        """(F, n_markers, 3) the spheres' centres, in ``MARKERS`` order."""
        return self.world[:, _MARKER_ROWS]


@dataclass(frozen=True)
class _FigureObjects:
    """The render scene's objects: spheres (``MARKERS`` order), sticks (``_Figure.bones``
    order) and the camera."""

    spheres: list
    sticks: list
    camera: object


def render_figure_video(
    folder: str | os.PathLike, settings: RenderSettings | None = None
) -> RenderedVideo:
    """Render the frames ``settings`` (default ``RenderSettings()``) asks for into ``folder``
    and return them with their true 2D marker positions.

    The camera frames the figure's extent over the rendered frames with margin.
    """
    settings = settings or RenderSettings()
    if settings.style not in ("markers", "realistic"):
        raise ValueError(f"expected style 'markers' or 'realistic', got {settings.style!r}")
    figure = _figure(settings)
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    scene = bpy.data.scenes.new(f"{_NAME}_scene")
    made: list = []
    try:
        made.append(_setup_scene(scene, settings.size))
        if settings.style == "realistic":
            skeleton, pixels_per_metre = _render_realistic(scene, folder, figure, settings, made)
        else:
            objects = _figure_objects(scene, figure, settings, made)
            skeleton = _render_frames(scene, folder, figure, objects, settings)
            # An orthographic camera's scale spans the image's larger side (sensor fit AUTO).
            pixels_per_metre = max(settings.size) / objects.camera.data.ortho_scale
    finally:
        for block in made:
            _collection_of(block).remove(block)
        bpy.data.scenes.remove(scene)
    head_radius = HEAD_RADIUS if settings.body else SPHERE_RADIUS
    first = settings.first_frame
    return RenderedVideo(
        frames_dir=folder,
        first_frame=folder / "frame_0001.png",
        joint_names=tuple(MARKERS),
        points=skeleton[:, _MARKER_ROWS],
        image_size=(int(settings.size[0]), int(settings.size[1])),
        fps=30.0,
        mocap_frames=np.arange(first, first + settings.n_frames),
        pixels_per_metre=pixels_per_metre,
        marker_radius_px=head_radius * pixels_per_metre,
        skeleton_points=skeleton,
        skeleton_positions=figure.world,
        style=settings.style,
    )


def _figure(settings: RenderSettings) -> _Figure:
    """The MoCap frames to render, checked, centred on the origin horizontally."""
    unknown = sorted(set(settings.hidden_from) - set(MARKERS))
    if unknown:
        raise ValueError(f"expected hidden joints of {list(MARKERS)}, got {unknown}")
    positions = _frames(settings)
    pelvis = positions[:, CANONICAL_JOINTS.index("pelvis")]
    world = positions - np.array([*pelvis.mean(axis=0)[:2], 0.0])  # (F, 19, 3)
    parents = CANONICAL_PARENTS
    drawn = settings.body or settings.style == "realistic"
    bones = [(j, int(p)) for j, p in enumerate(parents) if p >= 0] if drawn else []
    return _Figure(world, bones)


def _frames(settings: RenderSettings) -> np.ndarray:
    """(n_frames, 19, 3) the joints to render: ``settings.positions``, else the clip's frames."""
    n_frames, first = settings.n_frames, settings.first_frame
    if settings.positions is not None:
        positions = np.asarray(settings.positions, dtype=np.float64)
        expected = (n_frames, len(CANONICAL_JOINTS), 3)
        if positions.shape != expected or not np.isfinite(positions).all():
            raise ValueError(
                f"expected finite positions of shape {expected}, got {positions.shape}"
            )
        return positions
    clip = load_clip(Path(settings.bvh), fps=30.0)
    positions = clip.positions[first : first + n_frames]
    if first < 0 or positions.shape[0] != n_frames:
        raise ValueError(
            f"expected {n_frames} frames from frame {first} of {settings.bvh}, "
            f"got {positions.shape[0]} of {clip.n_frames}"
        )
    return positions


def _figure_objects(scene, figure: _Figure, settings: RenderSettings, made: list) -> _FigureObjects:
    """The figure's objects and the camera, new in ``scene`` (and listed in ``made``)."""
    head_radius = HEAD_RADIUS if settings.body else SPHERE_RADIUS
    spheres = [
        _sphere(scene, name, colour, head_radius if name == "head" else SPHERE_RADIUS, made)
        for name, colour in MARKERS.items()
    ]
    joints = CANONICAL_JOINTS
    sticks = [_stick(scene, joints[j], _radius(joints[j]), made) for j, _ in figure.bones]
    framed = figure.world if settings.body else figure.markers
    camera = _camera(scene, framed, figure.pelvis, settings, made)
    return _FigureObjects(spheres, sticks, camera)


def _render_frames(
    scene, folder: Path, figure: _Figure, objects: _FigureObjects, settings: RenderSettings
) -> np.ndarray:
    """Pose the objects on each frame and render it to ``folder/frame_0001.png`` ...; every
    canonical joint projected by the camera (F, 19, 2), pixels y down."""
    from bpy_extras.object_utils import world_to_camera_view
    from mathutils import Vector

    n_frames = settings.n_frames
    world, markers = figure.world, figure.markers
    skeleton = np.zeros((n_frames, len(CANONICAL_JOINTS), 2))
    width, height = settings.size
    for t in range(n_frames):
        for j, (name, obj) in enumerate(zip(MARKERS, objects.spheres, strict=True)):
            obj.location = markers[t, j]
            obj.hide_render = t >= settings.hidden_from.get(name, n_frames)
        for (j, p), obj in zip(figure.bones, objects.sticks, strict=True):
            _place_stick(obj, world[t, p], world[t, j])
        scene.view_layers[0].update()  # matrix_world of this scene's objects
        for j in range(len(CANONICAL_JOINTS)):
            ndc = world_to_camera_view(scene, objects.camera, Vector(world[t, j]))
            skeleton[t, j] = ndc.x * width, (1.0 - ndc.y) * height
        scene.render.filepath = str(folder / f"frame_{t + 1:04d}.png")
        bpy.ops.render.render(write_still=True, scene=scene.name)
    return skeleton


def _render_realistic(scene, folder: Path, figure: _Figure, settings: RenderSettings, made):
    """Build, key and render the ``realistic`` mannequin (``demo_mannequin``); every canonical
    joint projected (F, 19, 2) and the pixels per metre at the figure's middle."""
    # frame_set evaluates the animation of a window's scene only: show the render scene
    windows = bpy.context.window_manager.windows
    window = windows[0] if len(windows) else None
    shown = window.scene if window is not None else None
    if window is not None:
        window.scene = scene
    try:
        return _render_keyed(scene, folder, figure, settings, made)
    finally:
        if window is not None:
            window.scene = shown


def _render_keyed(scene, folder: Path, figure: _Figure, settings: RenderSettings, made):
    from bpy_extras.object_utils import world_to_camera_view
    from mathutils import Vector

    from . import demo_mannequin

    helpers = _Helpers()
    demo_mannequin.build(scene, figure.world, figure.bones, settings, made, helpers)
    keyed = [b for b in made if isinstance(b, bpy.types.Object) and b.animation_data]
    made.extend({o.animation_data.action for o in keyed if o.animation_data.action})
    camera = demo_mannequin.perspective_camera(scene, figure.world, figure.pelvis, settings, made)
    width, height = settings.size
    skeleton = np.zeros((settings.n_frames, len(CANONICAL_JOINTS), 2))
    for t in range(settings.n_frames):
        scene.frame_set(t + 1)
        scene.view_layers[0].update()  # the new camera's matrix_world
        for j in range(len(CANONICAL_JOINTS)):
            ndc = world_to_camera_view(scene, camera, Vector(figure.world[t, j]))
            skeleton[t, j] = ndc.x * width, (1.0 - ndc.y) * height
        scene.render.filepath = str(folder / f"frame_{t + 1:04d}.png")
        bpy.ops.render.render(write_still=True, scene=scene.name)
    focal_px = camera.data.lens / camera.data.sensor_width * width
    return skeleton, focal_px / settings.camera_distance


class _Helpers:
    """The object makers ``demo_mannequin`` builds with (this module's, with colours)."""

    @staticmethod
    def sphere(scene, name, colour, radius, made):
        return _sphere(scene, name, colour, radius, made)

    @staticmethod
    def stick(scene, name, radius, colour, made):
        return _stick(scene, name, radius, made, colour)

    @staticmethod
    def place_stick(obj, head, tail):
        _place_stick(obj, head, tail)


def load_movie_clip(video: RenderedVideo, scene: bpy.types.Scene | None = None):
    """The video's frames as an image-sequence Movie Clip, starting at the scene's frame 1.

    The scene's frame range and fps are set to cover the clip, and it becomes the scene's active
    clip. ``scene`` defaults to the context scene.
    """
    scene = scene or bpy.context.scene
    clip = bpy.data.movieclips.load(str(video.first_frame))
    clip.frame_start = 1
    scene.active_clip = clip
    scene.frame_start = 1
    scene.frame_end = clip.frame_duration
    scene.render.fps = int(round(video.fps))
    scene.render.fps_base = 1.0
    scene.frame_set(1)
    return clip


def _radius(joint: str) -> float:
    return TORSO_RADIUS if joint in _TORSO else LIMB_RADIUS


def _setup_scene(scene, size: tuple[int, int]):
    scene.render.engine = "BLENDER_WORKBENCH"
    scene.render.resolution_x, scene.render.resolution_y = size
    scene.render.resolution_percentage = 100
    scene.render.image_settings.file_format = "PNG"
    scene.render.image_settings.color_mode = "RGB"
    scene.render.film_transparent = False
    scene.render.use_compositing = False
    scene.render.use_sequencer = False
    scene.display.shading.light = "FLAT"
    scene.display.shading.color_type = "MATERIAL"
    scene.display.render_aa = "8"  # smooth edges give the tracker sub-pixel cues
    scene.view_settings.view_transform = "Standard"
    world = bpy.data.worlds.new(f"{_NAME}_world")
    world.color = BACKGROUND
    scene.world = world
    return world


def _material(name: str, colour, made: list):
    material = bpy.data.materials.new(f"{_NAME}_{name}")
    material.diffuse_color = (*colour, 1.0)
    made.append(material)
    return material


def _object(scene, name: str, mesh, made: list):
    obj = bpy.data.objects.new(f"{_NAME}_{name}", mesh)
    scene.collection.objects.link(obj)
    made.extend([obj, mesh])
    return obj


def _sphere(scene, name: str, colour, radius: float, made: list):
    import bmesh

    mesh = bpy.data.meshes.new(f"{_NAME}_{name}")
    bm = bmesh.new()
    bmesh.ops.create_uvsphere(bm, u_segments=24, v_segments=12, radius=radius)
    bm.to_mesh(mesh)
    bm.free()
    mesh.materials.append(_material(name, colour, made))
    obj = _object(scene, name, mesh, made)
    obj.show_in_front = True  # a marker patch: Workbench draws it over the body's sticks
    return obj


def _stick(scene, name: str, radius: float, made: list, colour=BODY_COLOUR):
    """A unit-length cylinder along +Z from the origin: scaled and turned onto a bone later."""
    import bmesh
    from mathutils import Matrix

    mesh = bpy.data.meshes.new(f"{_NAME}_bone_{name}")
    bm = bmesh.new()
    bmesh.ops.create_cone(
        bm,
        cap_ends=True,
        segments=12,
        radius1=radius,
        radius2=radius,
        depth=1.0,
        matrix=Matrix.Translation((0.0, 0.0, 0.5)),
    )
    bm.to_mesh(mesh)
    bm.free()
    mesh.materials.append(_material(f"bone_{name}", colour, made))
    obj = _object(scene, f"bone_{name}", mesh, made)
    obj.rotation_mode = "QUATERNION"
    return obj


def _place_stick(obj, head: np.ndarray, tail: np.ndarray) -> None:
    from mathutils import Vector

    vec = Vector(tail - head)
    obj.location = Vector(head)
    obj.rotation_quaternion = Vector((0.0, 0.0, 1.0)).rotation_difference(vec)
    obj.scale = (1.0, 1.0, max(vec.length, 1e-4))


def _camera(scene, points3d, pelvis, settings: RenderSettings, made):
    from mathutils import Euler, Vector

    walk = pelvis[-1, :2] - pelvis[0, :2]
    heading = np.arctan2(walk[1], walk[0]) if np.linalg.norm(walk) > 1e-6 else 0.0
    az = heading + np.radians(settings.azimuth_deg)
    el = np.radians(settings.elevation_deg)
    # The camera looks along `look`, tilted down by the elevation.
    look = np.array([np.cos(az) * np.cos(el), np.sin(az) * np.cos(el), -np.sin(el)])
    flat = points3d.reshape(-1, 3)
    centre = 0.5 * (flat.min(axis=0) + flat.max(axis=0))
    data = bpy.data.cameras.new(f"{_NAME}_camera")
    data.type = "ORTHO"
    obj = bpy.data.objects.new(f"{_NAME}_camera", data)
    scene.collection.objects.link(obj)
    made.extend([obj, data])
    obj.location = Vector(centre - 5.0 * look)
    # A camera looks down its -Z with +Y up: tilting 90 degrees about X makes it look along +Y
    # (up +Z), tilting less looks down by the elevation; turning by az - 90 degrees about Z then
    # points it along `look`.
    obj.rotation_euler = Euler((np.pi / 2 - el, 0.0, az - np.pi / 2), "XYZ")
    scene.camera = obj
    # Fit the orthographic scale to the points' extent seen by this camera (+ margin).
    right = np.cross(look, (0.0, 0.0, 1.0))
    right /= np.linalg.norm(right)
    up = np.cross(right, look)
    u, v = flat @ right, flat @ up
    aspect = settings.size[0] / settings.size[1]
    extent = max(np.ptp(u), np.ptp(v) * aspect)
    data.ortho_scale = 1.25 * extent + 4 * SPHERE_RADIUS
    return obj


def _collection_of(block):
    for kind, collection in (
        (bpy.types.Object, bpy.data.objects),
        (bpy.types.Mesh, bpy.data.meshes),
        (bpy.types.Material, bpy.data.materials),
        (bpy.types.Camera, bpy.data.cameras),
        (bpy.types.World, bpy.data.worlds),
        (bpy.types.Action, bpy.data.actions),
    ):
        if isinstance(block, kind):
            return collection
    raise TypeError(f"no collection for {block!r}")
