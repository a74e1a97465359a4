"""Known poses: frames of a video whose whole 3D pose the user gives (``Tracks.known_frames``).

The seed's video solver needs no calibration. When a few frames are known in 3D (a calibration
pose, a frame posed by hand, another capture), they are used three ways:

- **Camera.** Each known frame's 3D joints and its 2D tracks fix a scaled orthographic camera
  (``camera.fit_orthographic_view``): the view in the user's world, the scale and the root's image
  position. The solver's camera azimuth is relative to the body (knowledge-base poses have their
  heading removed), so a known frame gives it as the world azimuth minus the body's heading. The
  voted camera is corrected to agree at the known frames; between and beyond them the correction
  is interpolated linearly and held at the ends. The camera is static: its elevation becomes the
  known frames' mean.
- **Pose.** A known frame's result is the known pose itself (its joint angles on the knowledge
  base's skeleton), and the next frames' smoothness terms start from it.
- **World frame.** The whole result is turned about the vertical and shifted so that the known
  frames' roots land where the user has them: the result is in the user's world. The shift is
  interpolated between known frames like the camera's correction; it also restores the root's
  motion along the view direction, which an orthographic camera does not see.
"""

from dataclasses import dataclass

import numpy as np

from ..body import quaternion as quat
from ..body.canonical import CANONICAL_JOINTS, CANONICAL_PARENTS, canonical_clip_from_positions
from ..body.projection import camera_axes
from ..errors import InputError
from ..formats.tracks import Tracks
from ..knowledge.knowledge_base import KnowledgeBase, normalise_rotations
from .camera import VideoCamera, fit_orthographic_view

_Z = np.array([0.0, 0.0, 1.0])


@dataclass(frozen=True, eq=False)
class KnownPoses:
    """Known frames, shapes (n,) unless stated.

    frames: video frames; rotations: (n, 19, 4) local rotations, heading removed (like
    knowledge-base poses); azimuth: the solver's camera azimuth (relative to the body), degrees;
    elevation, scale (pixels per metre), root_px (n, 2): the fitted camera; world_azimuth: the
    camera's azimuth in the user's world (one static camera: the circular mean), degrees;
    roots: (n, 3) the known root positions in the user's world, metres.
    """

    frames: np.ndarray
    rotations: np.ndarray
    azimuth: np.ndarray
    elevation: np.ndarray
    scale: np.ndarray
    root_px: np.ndarray
    world_azimuth: float
    roots: np.ndarray


def known_poses_from_tracks(kb: KnowledgeBase, tracks: Tracks) -> KnownPoses | None:
    """The known frames of ``tracks`` prepared for the solver; None when there are none.

    Raises InputError when a known frame has fewer than 3 tracked joints (not on one line) to
    fit its camera with.
    """
    if not tracks.known_frames:
        return None
    if tuple(kb.joint_names) != CANONICAL_JOINTS:
        raise InputError(
            f"expected a knowledge base on the canonical joints, got {list(kb.joint_names)}"
        )
    frames = np.asarray(tracks.known_frames)
    world = np.asarray(tracks.known_positions, dtype=np.float64)
    _check_bones(frames, world, np.asarray(kb.offsets))
    clip = canonical_clip_from_positions(world, tracks.fps)
    local = clip.local_rotations()
    heading = np.degrees(quat.yaw_about_z(local[:, 0]))
    pts = tracks.image_up()
    cols = kb.joint_indices(tracks.joint_names)
    n = len(frames)
    az_w, el, scale, root_px = np.zeros(n), np.zeros(n), np.zeros(n), np.zeros((n, 2))
    for i, t in enumerate(frames):
        seen = np.isfinite(pts[t]).all(axis=-1)
        try:
            az_w[i], el[i], scale[i], origin = fit_orthographic_view(
                world[i, cols[seen]], pts[t, seen]
            )
        except InputError as e:
            raise InputError(f"known frame {int(t)}: {e}") from None
        root_px[i] = origin + scale[i] * camera_axes(az_w[i], el[i]) @ world[i, 0]
    mean_w = np.degrees(
        np.arctan2(np.sin(np.radians(az_w)).mean(), np.cos(np.radians(az_w)).mean())
    )
    return KnownPoses(
        frames=frames,
        rotations=normalise_rotations(local),
        azimuth=(az_w - heading) % 360.0,
        elevation=el,
        scale=scale,
        root_px=root_px,
        world_azimuth=float(mean_w % 360.0),
        roots=world[:, 0].copy(),
    )


def _check_bones(frames: np.ndarray, world: np.ndarray, offsets: np.ndarray) -> None:
    """InputError naming the frame when a known pose is not a body in metres: 3x larger or
    smaller than the knowledge base's skeleton (centimetres, inches), or with a bone under 1 cm
    long (joints on top of each other give its joint frames no direction)."""
    child = np.arange(1, len(CANONICAL_JOINTS))
    lengths = np.linalg.norm(world[:, child] - world[:, CANONICAL_PARENTS[child]], axis=-1)
    ratio = lengths.sum(axis=1) / np.linalg.norm(offsets[child], axis=-1).sum()
    odd = np.flatnonzero((ratio > 3.0) | (ratio < 1.0 / 3.0))
    if odd.size:
        raise InputError(
            f"known frame {int(frames[odd[0]])}: expected positions in metres (a body about the "
            f"knowledge base's size), got one {ratio[odd[0]]:.2f}x its size"
        )
    bad = np.argwhere(lengths < 0.01)
    if bad.size:
        i, b = bad[0]
        j = child[b]
        raise InputError(
            f"known frame {int(frames[i])}: expected joints {CANONICAL_JOINTS[j]!r} and "
            f"{CANONICAL_JOINTS[CANONICAL_PARENTS[j]]!r} at least 1 cm apart, got "
            f"{100 * lengths[i, b]:.2f} cm"
        )


def _interpolated(frames: np.ndarray, values: np.ndarray, n_frames: int) -> np.ndarray:
    """Per-frame (n_frames, ...) linear interpolation of values (n, ...) given at frames (n,),
    held constant before the first and after the last."""
    t = np.arange(n_frames)
    flat = values.reshape(len(frames), -1)
    out = np.stack([np.interp(t, frames, flat[:, i]) for i in range(flat.shape[1])], axis=1)
    return out.reshape((n_frames,) + values.shape[1:])


def anchored_camera(cam: VideoCamera, known: KnownPoses) -> VideoCamera:
    """The voted camera corrected to agree with the known frames exactly.

    known: a ``KnownPoses`` or any object with its ``frames``, ``azimuth``, ``elevation``,
    ``scale`` and ``root_px`` (the quadruped's ``QuadrupedKnownPoses``)."""
    m = len(cam.azimuth)
    f = known.frames
    d_az = (known.azimuth - cam.azimuth[f] + 180.0) % 360.0 - 180.0
    d_az = np.degrees(np.unwrap(np.radians(d_az)))  # between known frames: the short way round
    azimuth = (cam.azimuth + _interpolated(f, d_az, m)) % 360.0
    log_ratio = np.log(known.scale / np.maximum(cam.scale[f], 1e-9))
    scale = cam.scale * np.exp(_interpolated(f, log_ratio, m))
    root_px = cam.root_px + _interpolated(f, known.root_px - cam.root_px[f], m)
    elevation = np.full(m, float(np.mean(known.elevation)))
    return VideoCamera(azimuth, elevation, scale, root_px)


def to_user_world(
    positions: np.ndarray, rotations: np.ndarray, root: np.ndarray, known: KnownPoses
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """World positions (M, J, 3), world rotations (M, J, 4) and root path (M, 3) of a result
    (camera at azimuth 0) turned and shifted into the known frames' world."""
    turn = quat.from_axis_angle(_Z, np.radians(known.world_azimuth))
    rot = np.array(rotations)
    rot[:, 0] = quat.canonical_hemisphere(quat.multiply(turn, rot[:, 0]), axis=0)
    pos, path = positions_in_user_world(positions, root, known)
    return pos, rot, path


def positions_in_user_world(
    positions: np.ndarray, root: np.ndarray, known
) -> tuple[np.ndarray, np.ndarray]:
    """Positions (M, J, 3) and root path (M, 3) of a result (camera at azimuth 0) turned about
    the vertical and shifted into the known frames' world.

    known: a ``KnownPoses`` or any object with its ``frames``, ``world_azimuth`` and ``roots``
    (the quadruped's ``core.quadruped.known_poses.QuadrupedKnownPoses``).
    """
    turn = quat.from_axis_angle(_Z, np.radians(known.world_azimuth))
    pos = quat.rotate(turn, positions)
    path = quat.rotate(turn, root)
    # Per known frame, the shift that puts its root where the user has it, interpolated in
    # between: under an orthographic camera the root's motion along the view is not seen at all.
    shift = _interpolated(known.frames, known.roots - path[known.frames], len(path))
    return pos + shift[:, None, :], path + shift
