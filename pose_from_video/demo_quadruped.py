"""A short rendered video of a quadruped mannequin walking a MoCap clip, with its true markers,
and the steps of the quadruped demo that follow it.

Used by the quadruped demo (``scripts/demo_quadruped.py``) and the Blender end-to-end test::

    video = render_quadruped_video(folder, QuadrupedRenderSettings(n_frames=20))
    clip, tracks, obj = track_and_reconstruct(video, kb_folder)   # the add-on's operators
    wolf, info, bone_map = retarget_onto_wolf(obj)                # Rigify's wolf metarig
    render_armature_png("rig.png", [(wolf, (0.75, 0.45, 0.15))], frame)

The mannequin is built from the marker set alone (seed ch. 8 works on markers): a dark grey
capsule between the two markers of every bone of the set (``MarkerSet.bones``: withers -> neck ->
head, withers -> sacrum -> tail, the legs), thicker for the trunk, and a flat-coloured sphere
at each tracked marker (the head and the four paws by default, in the colours the marker set's
preset gives them). The spheres are drawn in front of the body, like marker patches, so only
another sphere can hide one. A fixed orthographic camera looks from ``azimuth_deg`` off the
animal's right side (the seed's azimuth convention: 0 is the right side, 90 the front) and
``elevation_deg`` above the horizon; Workbench renders headless. The scene is a new one,
removed afterwards with everything made for it, so the caller's data is left as it was.

``QuadrupedVideo.points`` are the tracked markers' centres projected by the Blender camera
(``world_to_camera_view``), pixels x right, y down, origin top-left (``core.formats.tracks``);
``all_points`` every marker of the set projected the same way and ``positions`` the markers as
rendered (metres, Z up, the withers' path centred on the origin horizontally).
"""

import os
from dataclasses import dataclass
from pathlib import Path

import bpy
import numpy as np

from ..core.quadruped.markers import MarkerSet, load_source_preset
from ..core.quadruped.normalisation import headings
from ..core.quadruped.readers import read_quadruped
from . import demo_render
from .paths import shared_data_dir
from .video import bridge

DEFAULT_CLIP = shared_data_dir() / "quadruped" / "mann_dog_bvh" / "D1_007_KAN01_001.bvh"
BODY_COLOUR = (0.07, 0.07, 0.08)
MARKER_RADIUS = 0.03  # metres: about 10 px across at the default framing
HEAD_RADIUS = 0.045
# Capsule radii (metres) by the bone's tail marker: the trunk, neck, tail and the leg segments.
_RADII = {"sacrum": 0.085, "neck": 0.055, "head": 0.04, "tail": 0.018}
_LIMB_RADIUS = 0.022
_UPPER_LIMB_RADIUS = 0.035
_NAME = "pose_from_video_render"
# The colour channels a tracker of each sphere is best set to look at: its own colour, where the
# other spheres nearby are dark (the preset's colours of the head and paws).
TRACKING_CHANNELS = {
    "head": "RGB",
    "left_front_paw": "R",
    "right_front_paw": "G",
    "left_hind_paw": "B",
    "right_hind_paw": "R",
}


@dataclass(frozen=True)
class QuadrupedRenderSettings:
    """What ``render_quadruped_video`` renders.

    Attributes
    ----------
    n_frames : frames to render, of ``clip`` from frame ``first_frame`` (at ``fps``).
    size : (width, height) in pixels.
    clip : a quadruped MoCap file (``core.quadruped.readers.read_quadruped``).
    azimuth_deg, elevation_deg : the orthographic camera, degrees about the vertical from the
        animal's right side (its mean heading over the frames) and above the horizon.
    markers : the markers drawn as coloured spheres (None: the marker set's F5, head and paws).
    fps : the frame rate the clip is resampled to.
    """

    n_frames: int = 40
    size: tuple[int, int] = (640, 360)
    clip: str | os.PathLike = DEFAULT_CLIP
    first_frame: int = 60
    azimuth_deg: float = 20.0
    elevation_deg: float = 10.0
    markers: tuple[str, ...] | None = None
    fps: float = 30.0


@dataclass(frozen=True)
class QuadrupedVideo:
    """A rendered quadruped video and its ground truth.

    Attributes
    ----------
    frames_dir, first_frame : the PNG frames ``frame_0001.png`` ... and the first one's path.
    marker_set : the marker set of the clip.
    joint_names : the markers drawn as spheres, the columns of ``points``.
    points : (n_frames, n_tracked, 2) their true centres in pixels (x right, y down).
    all_points : (n_frames, n_markers, 2) every marker of the set projected alike.
    positions : (n_frames, n_markers, 3) the markers as rendered, metres, Z up.
    image_size, fps, mocap_frames : the video's size, rate and the clip's frames rendered.
    pixels_per_metre, marker_radius_px : the camera's scale and the paw spheres' radius in px.
    clip_id : the rendered clip's id (to hold it out of a knowledge base).
    colours : marker -> the RGB of its sphere.
    """

    frames_dir: Path
    first_frame: Path
    marker_set: MarkerSet
    joint_names: tuple[str, ...]
    points: np.ndarray
    all_points: np.ndarray
    positions: np.ndarray
    image_size: tuple[int, int]
    fps: float
    mocap_frames: np.ndarray
    pixels_per_metre: float
    marker_radius_px: float
    clip_id: str
    colours: dict

    @property
    def n_frames(self) -> int:
        return self.points.shape[0]

    def frame_path(self, frame: int) -> Path:
        """The PNG of 0-based ``frame``."""
        return self.frames_dir / f"frame_{frame + 1:04d}.png"


def render_quadruped_video(
    folder: str | os.PathLike, settings: QuadrupedRenderSettings | None = None
) -> QuadrupedVideo:
    """Render the mannequin walking the settings' frames into ``folder``; the video and truth."""
    settings = settings or QuadrupedRenderSettings()
    clip = read_quadruped(Path(settings.clip), fps=settings.fps)
    marker_set = load_source_preset(clip.meta["source"])[1]
    first, n = settings.first_frame, settings.n_frames
    positions = clip.positions[first : first + n]
    if first < 0 or len(positions) != n or not np.isfinite(positions).all():
        raise ValueError(
            f"expected {n} complete frames from frame {first} of {settings.clip}, got "
            f"{len(positions)} of {clip.n_frames}"
        )
    withers = positions[:, marker_set.markers.index(marker_set.root)]
    positions = positions - np.array([*withers.mean(axis=0)[:2], 0.0])
    tracked = tuple(settings.markers or marker_set.features["F5"])
    colours = marker_colours(marker_set, tracked)
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    scene = bpy.data.scenes.new(f"{_NAME}_quadruped")
    made: list = []
    try:
        made.append(demo_render._setup_scene(scene, settings.size))
        spheres = [
            demo_render._sphere(scene, m, colours[m], _marker_radius(m), made) for m in tracked
        ]
        bones = marker_bones(marker_set)
        sticks = [
            demo_render._stick(scene, f"{a}_{b}", _bone_radius(b), made, BODY_COLOUR)
            for a, b in bones
        ]
        camera = _camera(scene, positions, marker_set, settings, made)
        objects = dict(zip(tracked, spheres, strict=True)), list(zip(bones, sticks, strict=True))
        projected = _render(scene, folder, positions, marker_set, objects, camera)
        # An orthographic camera's scale spans the image's larger side (sensor fit AUTO).
        pixels_per_metre = max(settings.size) / camera.data.ortho_scale
    finally:
        for block in made:
            demo_render._collection_of(block).remove(block)
        bpy.data.scenes.remove(scene)
    cols = list(marker_set.index(tracked))
    return QuadrupedVideo(
        frames_dir=folder,
        first_frame=folder / "frame_0001.png",
        marker_set=marker_set,
        joint_names=tracked,
        points=projected[:, cols],
        all_points=projected,
        positions=positions,
        image_size=(int(settings.size[0]), int(settings.size[1])),
        fps=float(settings.fps),
        mocap_frames=np.arange(first, first + n),
        pixels_per_metre=float(pixels_per_metre),
        marker_radius_px=float(MARKER_RADIUS * pixels_per_metre),
        clip_id=str(clip.meta.get("clip_id", clip.name)),
        colours=colours,
    )


def marker_bones(marker_set: MarkerSet) -> list[tuple[str, str]]:
    """(head marker, tail marker) of every bone of the marker set (``MarkerSet.bones``)."""
    return [(b.head, b.tail) for b in marker_set.bones]


def marker_colours(marker_set: MarkerSet, names) -> dict:
    """marker -> RGB of its sphere: the preset's ``colours``, white for a marker without one."""
    return {m: tuple(marker_set.colours.get(m, (1.0, 1.0, 1.0))) for m in names}


def _marker_radius(marker: str) -> float:
    return HEAD_RADIUS if marker == "head" else MARKER_RADIUS


def _bone_radius(tail: str) -> float:
    if tail in _RADII:
        return _RADII[tail]
    if tail.endswith(("elbow", "knee")):
        return _UPPER_LIMB_RADIUS
    return _LIMB_RADIUS


def _view_azimuth(positions: np.ndarray, marker_set: MarkerSet, settings) -> float:
    """The camera's world azimuth (degrees): the settings' azimuth from the right side of the
    animal's mean heading (a normalised pose seen from a equals the world seen from a + h)."""
    h = headings(positions, marker_set)
    mean = np.degrees(np.arctan2(np.sin(h).mean(), np.cos(h).mean()))
    return float(mean + settings.azimuth_deg)


def _camera(scene, positions: np.ndarray, marker_set: MarkerSet, settings, made: list):
    """An orthographic camera at the settings' view, framing every marker with a margin."""
    az = _view_azimuth(positions, marker_set, settings)
    return _fixed_camera(scene, positions, az, settings.elevation_deg, settings, made)


def _fixed_camera(scene, positions: np.ndarray, az: float, el: float, settings, made: list):
    """An orthographic camera at world azimuth ``az`` and elevation ``el`` (degrees), framing
    every point of ``positions`` (..., 3) with a margin."""
    from mathutils import Matrix

    from ..core.body.projection import camera_axes, view_direction

    right, up = camera_axes(az, el)
    look = view_direction(az, el)
    flat = positions.reshape(-1, 3)
    u, v = flat @ right, flat @ up
    # The middle of the markers' extent in the image, at the depth of their middle.
    mid = 0.5 * (flat.min(axis=0) + flat.max(axis=0))
    centre = mid + (0.5 * (u.min() + u.max()) - mid @ right) * right
    centre += (0.5 * (v.min() + v.max()) - mid @ up) * up
    data = bpy.data.cameras.new(f"{_NAME}_quadruped_camera")
    data.type = "ORTHO"
    obj = bpy.data.objects.new(f"{_NAME}_quadruped_camera", data)
    scene.collection.objects.link(obj)
    made.extend([obj, data])
    # A camera looks down its -Z with +Y up: its axes' columns are right, up and -look.
    rot = np.column_stack([right, up, -look])
    matrix = Matrix([list(r) for r in rot]).to_4x4()
    matrix.translation = tuple(centre - 5.0 * look)
    obj.matrix_world = matrix
    scene.camera = obj
    aspect = settings.size[0] / settings.size[1]
    extent = max(np.ptp(u), np.ptp(v) * aspect)
    data.ortho_scale = 1.15 * extent + 4 * HEAD_RADIUS
    return obj


def _render(scene, folder: Path, positions, marker_set: MarkerSet, objects, camera) -> np.ndarray:
    """Pose the spheres and capsules on each frame and render it to ``folder``; every marker
    projected by the camera (F, n_markers, 2), pixels y down."""
    from bpy_extras.object_utils import world_to_camera_view
    from mathutils import Vector

    spheres, sticks = objects
    index = {m: i for i, m in enumerate(marker_set.markers)}
    width, height = scene.render.resolution_x, scene.render.resolution_y
    out = np.zeros((len(positions), marker_set.n_markers, 2))
    for t, pose in enumerate(positions):
        for name, obj in spheres.items():
            obj.location = pose[index[name]]
        for (a, b), obj in sticks:
            demo_render._place_stick(obj, pose[index[a]], pose[index[b]])
        scene.view_layers[0].update()
        for j, p in enumerate(pose):
            ndc = world_to_camera_view(scene, camera, Vector(p))
            out[t, j] = ndc.x * width, (1.0 - ndc.y) * height
        scene.render.filepath = str(folder / f"frame_{t + 1:04d}.png")
        bpy.ops.render.render(write_still=True, scene=scene.name)
    return out


def render_armature_png(
    path: str | os.PathLike,
    armatures,
    frame: float,
    size: tuple[int, int] = (640, 360),
    azimuth_deg: float = -30.0,
    elevation_deg: float = 10.0,
) -> Path:
    """Render armatures' evaluated poses at scene ``frame`` as capsules (one per bone that
    deforms, or every bone of an armature without deforming ones) with Workbench into
    ``path``: Workbench draws no bones, so each bone becomes a capsule from its head to its
    tail. ``armatures``: (object, RGB) pairs. A new scene, removed afterwards.

    The camera looks from ``azimuth_deg`` about the vertical (the convention of
    ``core.body.projection``) and ``elevation_deg`` above the horizon, framing every bone.
    """
    from .retarget.bridge import evaluated_heads_tails

    segments = []
    for obj, colour in armatures:
        heads, tails = evaluated_heads_tails(obj, [frame])
        world = np.asarray(obj.matrix_world, dtype=np.float64)
        heads, tails = (x[0] @ world[:3, :3].T + world[:3, 3] for x in (heads, tails))
        bones = obj.data.bones
        deform = np.array([b.use_deform for b in bones])
        keep = deform if deform.any() else np.ones(len(bones), dtype=bool)
        segments += [(h, t, colour) for h, t, k in zip(heads, tails, keep, strict=True) if k]
    scene = bpy.data.scenes.new(f"{_NAME}_rig")
    made: list = []
    try:
        made.append(demo_render._setup_scene(scene, size))
        scene.display.shading.light = "STUDIO"
        scene.world.color = (0.2, 0.22, 0.25)
        points = np.array([p for h, t, _ in segments for p in (h, t)])
        for i, (head, tail, colour) in enumerate(segments):
            length = float(np.linalg.norm(tail - head))
            radius = float(np.clip(0.12 * length, 0.005, 0.02))
            stick = demo_render._stick(scene, f"rig_{i}", radius, made, colour)
            demo_render._place_stick(stick, head, tail)
            ball = demo_render._sphere(scene, f"rig_joint_{i}", colour, 1.2 * radius, made)
            ball.show_in_front = False
            ball.location = tuple(head)
        settings = QuadrupedRenderSettings(
            size=size, azimuth_deg=azimuth_deg, elevation_deg=elevation_deg
        )
        _fixed_camera(scene, points, azimuth_deg, elevation_deg, settings, made)
        scene.render.filepath = str(path)
        bpy.ops.render.render(write_still=True, scene=scene.name)
    finally:
        for block in made:
            demo_render._collection_of(block).remove(block)
        bpy.data.scenes.remove(scene)
    return Path(path)


def track_and_reconstruct(video: QuadrupedVideo, kb_folder: str | os.PathLike):
    """The add-on's clip workflow on a rendered video, in the context scene: the video as a
    Movie Clip, its markers placed from the truth on the first frame (the marker set's, sized
    for the spheres), *Track Joint Markers* (Blender's tracker) and *Reconstruct Motion* with
    ``kb_folder`` as the scene's knowledge base. Returns (clip, tracks, result armature);
    RuntimeError if an operator fails."""
    scene = bpy.context.scene
    clip = demo_render.load_movie_clip(video)
    scene.pose_from_video.kb_path = str(kb_folder)
    # The pattern a little larger than a sphere, so it holds the sphere's outline; the search
    # area wide enough for a paw swinging forward (up to ~25 px a frame at 640 x 360).
    pattern = max(15, int(np.ceil(2.7 * video.marker_radius_px)) | 1)
    tracker = bridge.TrackerSettings(pattern, 4 * pattern, TRACKING_CHANNELS)
    name = video.marker_set.name
    bridge.add_joint_tracks(clip, video.joint_names, 0, video.points[0], tracker, name)
    if bpy.ops.pose_from_video.track() != {"FINISHED"}:
        raise RuntimeError("Track Joint Markers did not finish")
    if bpy.ops.pose_from_video.reconstruct() != {"FINISHED"}:
        raise RuntimeError("Reconstruct Motion did not finish")
    tracks = bridge.tracks_from_clip(clip, video.joint_names)
    return clip, tracks, bpy.context.view_layer.objects.active


def rigify_wolf(context: bpy.types.Context | None = None) -> bpy.types.Object:
    """Rigify's wolf metarig (``rigify/metarigs/Animals/wolf.py``), added headless to the
    context scene (Rigify enabled for it if it is not); the new, active armature object."""
    import addon_utils

    context = context or bpy.context
    if not addon_utils.check("rigify")[1]:
        addon_utils.enable("rigify", default_set=True)
    if context.view_layer.objects.active is not None and context.object.mode != "OBJECT":
        bpy.ops.object.mode_set(mode="OBJECT")
    before = set(bpy.data.objects.keys())
    bpy.ops.object.armature_wolf_metarig_add()
    (name,) = set(bpy.data.objects.keys()) - before
    return bpy.data.objects[name]


def retarget_onto_wolf(obj: bpy.types.Object, context: bpy.types.Context | None = None):
    """A new Rigify wolf metarig driven by the quadruped result ``obj`` through the add-on's
    *Retarget* operator (source ``obj``, target the wolf, its quadruped rig preset detected):
    the motion baked into a new action. Returns (the wolf object, the new action's retarget
    info: preset, root_scale, skate_cm per leg (before, after foot locking), ...);
    RuntimeError if the operator fails."""
    from .quadruped.retarget import quadruped_bone_map_for
    from .retarget import bake

    context = context or bpy.context
    wolf = rigify_wolf(context)
    settings = context.scene.pose_from_video_retarget
    settings.source, settings.target = obj, wolf
    if bpy.ops.pose_from_video.retarget() != {"FINISHED"}:
        raise RuntimeError("Retarget did not finish")
    info = wolf.animation_data.action[bake.RETARGET_PROP].to_dict()
    return wolf, info, quadruped_bone_map_for(wolf)


def paw_travel(wolf: bpy.types.Object, bone_map, frames) -> dict:
    """leg -> (F, 3) world path of the wolf's paw (the tail of its leg's last bone) on scene
    ``frames``, evaluated by Blender."""
    from .retarget.bridge import evaluated_heads_tails

    _, tails = evaluated_heads_tails(wolf, frames)
    world = np.asarray(wolf.matrix_world, dtype=np.float64)
    tails = tails @ world[:3, :3].T + world[:3, 3]
    names = list(wolf.data.bones.keys())
    return {leg: tails[:, names.index(bones[-1][-1])] for leg, bones in bone_map.legs.items()}
