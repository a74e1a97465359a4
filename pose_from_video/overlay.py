"""Clip Editor overlay: the reconstructed skeleton projected onto the frame, and the detector's
confidence beside each detected joint marker.

A ``POST_PIXEL`` draw handler of the Clip Editor's main region draws, for the clip's result
armature (``video/bridge.py``'s ``result_for_clip``), the projected joints stored with
``store_projection`` as lines between canonical parents and children, or for a quadruped's
markers between the head and tail markers of its marker set's bones (``video/marker_sets.py``'s
``segment_pairs``); and beside each marker that Detect Joints placed at the current frame its
confidence relative to the image's best joint ("63%"), or "moved" once the user dragged it
(``confidence_labels``).

Coordinates: the Clip Editor sets its main region's ``View2D`` so that view coordinates are the
frame's pixels, origin bottom-left, y up, with y scaled by ``1 / pixel_aspect`` (Blender's
``movieclip_main_area_set_view2d``); ``region.view2d.view_to_region`` then gives region pixels.
Stored projections are pixels with y down, so y flips first.
"""

import blf
import bpy
import gpu
import numpy as np
from gpu_extras.batch import batch_for_shader

from ..core.errors import InputError
from .image import bridge as image_bridge
from .video import bridge, result_link
from .video.marker_sets import segment_pairs

COLOUR = (1.0, 0.55, 0.1, 0.9)
LINE_WIDTH = 2.0

_handle = None


def skeleton_segments(points_px: np.ndarray, joint_names) -> np.ndarray:
    """Line segments between parents and children that are both present.

    Parameters
    ----------
    points_px : (n_joints, 2) pixels, NaN where a joint is missing.
    joint_names : (n_joints,) names of the rows: canonical joints (other names are ignored),
        or the markers of one quadruped marker set, joined by its bones.

    Returns
    -------
    (n_segments, 2, 2) array: per segment the parent's point, then the child's, in the order of
    the canonical joints (of the marker set's bones).
    """
    names = tuple(joint_names)
    p = np.asarray(points_px, dtype=np.float64)
    if p.shape != (len(names), 2):
        raise InputError(f"expected points_px of shape ({len(names)}, 2), got {p.shape}")
    row = {name: i for i, name in enumerate(names)}
    segments = []
    for parent, child in segment_pairs(names):
        a, b = row.get(parent), row.get(child)
        if a is None or b is None or np.isnan(p[[a, b]]).any():
            continue
        segments.append(p[[a, b]])
    return np.array(segments).reshape(-1, 2, 2)


def view_from_pixels(points_px: np.ndarray, image_height: int, pixel_aspect: float = 1.0):
    """Clip Editor view coordinates (..., 2) of pixel points (..., 2) with y down."""
    p = np.asarray(points_px, dtype=np.float64)
    return np.stack([p[..., 0], (image_height - p[..., 1]) / pixel_aspect], axis=-1)


def region_from_view(points: np.ndarray, view2d) -> np.ndarray:
    """Region pixels (..., 2) of view coordinates (..., 2) through ``view2d.view_to_region``.

    The mapping is a scale and an offset per axis; two far-apart points fix it, so the rest is
    numpy (and not rounded to whole pixels like ``view_to_region``'s answer).
    """
    far = 10000.0
    x0, y0 = view2d.view_to_region(0.0, 0.0, clip=False)
    x1, y1 = view2d.view_to_region(far, far, clip=False)
    scale = np.array([(x1 - x0) / far, (y1 - y0) / far])
    return np.asarray(points, dtype=np.float64) * scale + np.array([x0, y0])


def confidence_labels(clip: bpy.types.MovieClip, clip_frame: int) -> list[tuple[str, str, tuple]]:
    """(joint, label, (x, y) pixels y down at its marker) for each marker Detect Joints placed at
    a clip frame (1-based): "63%" (its confidence relative to the best joint) or "moved"."""
    w, h = clip.size
    out = []
    for name, (relative, moved) in image_bridge.detected_states(clip, clip_frame).items():
        co = clip.tracking.tracks[name].markers.find_frame(clip_frame, exact=True).co
        label = "moved" if moved else f"{100 * relative:.0f}%"
        out.append((name, label, (co[0] * w, (1.0 - co[1]) * h)))
    return out


def _draw_labels(context, clip) -> None:
    frame = bridge.clip_frame_index(clip, context.scene.frame_current) + 1
    labels = confidence_labels(clip, frame)
    if not labels:
        return
    px = np.array([p for _, _, p in labels])
    view = view_from_pixels(px, clip.size[1], clip.tracking.camera.pixel_aspect)
    coords = region_from_view(view, context.region.view2d)
    font = 0
    blf.size(font, 12)
    for (_, text, _), (x, y) in zip(labels, coords, strict=True):
        blf.position(font, float(x) + 8.0, float(y) + 8.0, 0.0)
        blf.color(font, *COLOUR)
        blf.draw(font, text)


def _draw() -> None:
    context = bpy.context
    space = context.space_data
    clip = getattr(space, "clip", None)
    if clip is None or context.region is None:
        return
    try:
        _draw_labels(context, clip)
    except InputError:  # a damaged record: nothing to draw (Pose from Image reports it)
        pass
    obj = result_link.result_for_clip(context.scene, clip, context.active_object)
    if obj is None:
        return
    found = result_link.projection_at(
        obj, bridge.clip_frame_index(clip, context.scene.frame_current)
    )
    if found is None:
        return
    segments = skeleton_segments(*found)
    if not len(segments):
        return
    view = view_from_pixels(segments, clip.size[1], clip.tracking.camera.pixel_aspect)
    coords = region_from_view(view, context.region.view2d).reshape(-1, 2)
    shader = gpu.shader.from_builtin("UNIFORM_COLOR")
    batch = batch_for_shader(shader, "LINES", {"pos": coords.astype(np.float32).tolist()})
    gpu.state.blend_set("ALPHA")
    gpu.state.line_width_set(LINE_WIDTH)
    shader.uniform_float("color", COLOUR)
    batch.draw(shader)
    gpu.state.line_width_set(1.0)
    gpu.state.blend_set("NONE")


def is_registered() -> bool:
    return _handle is not None


def register() -> None:
    """Add the draw handler (once)."""
    global _handle
    if _handle is None:
        _handle = bpy.types.SpaceClipEditor.draw_handler_add(_draw, (), "WINDOW", "POST_PIXEL")


def unregister() -> None:
    """Remove the draw handler if it is there."""
    global _handle
    if _handle is not None:
        bpy.types.SpaceClipEditor.draw_handler_remove(_handle, "WINDOW")
        _handle = None
