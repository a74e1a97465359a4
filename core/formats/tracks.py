"""The 2D track file format ``pose_from_video.tracks/1``.

One JSON object per file; the solvers, the synthetic-input generator and the Blender import/export
all read and write it::

    {"format": "pose_from_video.tracks/1", "fps": 30.0, "image_size": [1280, 720],
     "joints": ["head", "left_wrist", "right_wrist", "left_ankle", "right_ankle"],
     "frames": [[[640.0, 120.5], [590.2, 330.0], null, [600.0, 690.0], [680.0, 688.0]], ...],
     "keyframes": [0, 45], "meta": {...}}

Points are pixels with the origin at the top-left corner and y pointing down; ``null`` marks a
joint that is not visible in that frame. ``keyframes`` (optional) lists the 0-based frames a
person verified; ``meta`` (optional) is a free JSON object (e.g. the true camera of a synthetic
clip). ``Tracks.image_up`` is the one place where pixel y-down becomes core's (right, up).

``marker_set`` (optional, default ``"human"``) says whose points these are: ``"human"`` allows
the 19 canonical joint names, ``"dog"`` or ``"horse"`` the ``markers`` of
``presets/quadruped/<name>.toml`` (``core.formats.marker_sets``)::

    {"format": "pose_from_video.tracks/1", "marker_set": "dog", "fps": 30.0, ...,
     "joints": ["head", "withers", "sacrum", "left_front_paw", ...], ...}

``weights`` (optional) gives each point a confidence in [0, 1] (a tracker's: 1 is sure), one
list per frame like ``frames`` (``null`` where the point is null); the video solver weighs each
point's projection term by it. Without it every point weighs 1.

``known_3d`` (optional) gives whole 3D poses the user knows at a few frames (a calibration pose,
a frame posed by hand, another capture), in metres in any Z-up world frame; the video solver
takes the camera and the pose of those frames from them and puts its result in that frame::

    "known_3d": {"joints": [all 19 canonical joint names (all markers of the set), any order],
                 "frames": [0, 60], "points": [[[x, y, z], ...19...], [...]]}

Every value is bounded where it comes in (``core.checks``): fps 1 to 1000, image sides 1 to
65,536 px, points within one image size of the frame, the visible points of each frame spanning
at least 1 px, at most 1,000,000 frames; known poses finite within 10 km, their joints spanning
at least 1 cm and not on one line.
"""

import json
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .. import checks
from ..body.canonical import CANONICAL_JOINTS
from ..errors import InputError
from .jsonfile import read_json, write_text_atomic
from .marker_sets import HUMAN, check_marker_set, check_point_names, marker_names

FORMAT = "pose_from_video.tracks/1"

# Canonical joint names a track may carry.
TRACK_JOINTS = CANONICAL_JOINTS

_KEYS = (
    "format",
    "fps",
    "image_size",
    "joints",
    "frames",
    "weights",
    "keyframes",
    "meta",
    "known_3d",
    "marker_set",
)


@dataclass(frozen=True, eq=False)
class Tracks:
    """2D joint tracks of one person in one video.

    Attributes
    ----------
    points : (n_frames, n_joints, 2) float64 pixels (x right, y down, origin top-left), NaN where
        a joint is not visible.
    joint_names : names of ``marker_set`` (for humans a subset of ``TRACK_JOINTS``), one per
        column of ``points``.
    fps : frames per second, positive.
    image_size : (width, height) in pixels.
    keyframes : sorted 0-based frames a person verified.
    meta : free JSON-serialisable information (e.g. the true camera of a synthetic clip).
    known_frames : sorted 0-based frames whose whole 3D pose is known.
    known_positions : (len(known_frames), n_set, 3) float64 metres, Z up, in the order of
        ``marker_names(marker_set)`` (``CANONICAL_JOINTS``, n_set = 19, for humans), in the
        user's world frame; None when no frame is known.
    weights : (n_frames, n_joints) float64 confidences in [0, 1] (NaN where the point is NaN),
        or None: every point weighs 1.
    marker_set : ``"human"`` or the name of a quadruped marker set (``"dog"``).
    """

    points: np.ndarray
    joint_names: tuple[str, ...]
    fps: float
    image_size: tuple[int, int]
    keyframes: tuple[int, ...] = ()
    meta: dict = field(default_factory=dict)
    known_frames: tuple[int, ...] = ()
    known_positions: np.ndarray | None = None
    weights: np.ndarray | None = None
    marker_set: str = HUMAN

    def __post_init__(self) -> None:
        names = tuple(self.joint_names)
        marker_set = check_marker_set(self.marker_set)
        check_point_names(names, marker_set)
        try:
            points = np.array(self.points, dtype=np.float64)
        except (TypeError, ValueError, OverflowError):  # OverflowError: an int of 400 digits
            raise InputError(
                f"expected points as numbers of shape (n_frames, {len(names)}, 2), "
                f"got {type(self.points).__name__} that is not numeric"
            ) from None
        n = len(names)
        if points.ndim != 3 or points.shape[1:] != (n, 2):
            raise InputError(
                f"expected points of shape (n_frames, {n}, 2), got {np.shape(self.points)}"
            )
        if points.shape[0] == 0:
            raise InputError("expected at least one frame, got 0")
        if points.shape[0] > checks.MAX_FRAMES:
            raise InputError(f"expected at most {checks.MAX_FRAMES} frames, got {points.shape[0]}")
        if np.any(np.isinf(points)):
            raise InputError("expected finite points (NaN for missing), got inf")
        points.flags.writeable = False
        fps = check_fps(self.fps)
        size = check_image_size(self.image_size)
        _check_inside(points, names, size)
        _check_extent(points)
        keys = _check_keyframes(self.keyframes, points.shape[0])
        if not isinstance(self.meta, dict):
            raise InputError(f"expected meta as a dict, got {type(self.meta).__name__}")
        object.__setattr__(self, "points", points)
        object.__setattr__(self, "joint_names", names)
        object.__setattr__(self, "fps", fps)
        object.__setattr__(self, "image_size", size)
        object.__setattr__(self, "keyframes", keys)
        frames, known = _check_known(
            self.known_frames, self.known_positions, points.shape[0], marker_names(marker_set)
        )
        object.__setattr__(self, "marker_set", marker_set)
        object.__setattr__(self, "known_frames", frames)
        object.__setattr__(self, "known_positions", known)
        object.__setattr__(self, "weights", _check_weights(self.weights, points))

    @property
    def n_frames(self) -> int:
        return self.points.shape[0]

    @property
    def n_joints(self) -> int:
        return self.points.shape[1]

    def image_up(self) -> np.ndarray:
        """Points in core's image coordinates, shape (n_frames, n_joints, 2): (right, up).

        x stays, y flips: up = height - y (pixels, origin bottom-left). NaN stays NaN.
        """
        out = np.array(self.points)
        out[..., 1] = self.image_size[1] - out[..., 1]
        return out

    def point_weights(self) -> np.ndarray:
        """(n_frames, n_joints) the points' weights: ``weights``, or ones; 0 where a point is
        missing."""
        w = np.ones(self.points.shape[:2]) if self.weights is None else np.array(self.weights)
        w[np.isnan(self.points[..., 0])] = 0.0
        return w

    def between(self, first: int, end: int) -> "Tracks":
        """Tracks of frames first..end-1 only, renumbered from 0 (key frames and known frames
        inside the span kept, the others dropped)."""
        if not 0 <= first < end <= self.n_frames:
            raise InputError(
                f"expected frames first..end-1 with 0 <= first < end <= {self.n_frames}, "
                f"got {first}..{end - 1}"
            )
        known = [i for i, t in enumerate(self.known_frames) if first <= t < end]
        return Tracks(
            self.points[first:end],
            self.joint_names,
            self.fps,
            self.image_size,
            tuple(t - first for t in self.keyframes if first <= t < end),
            dict(self.meta),
            tuple(self.known_frames[i] - first for i in known),
            self.known_positions[known] if known else None,
            None if self.weights is None else self.weights[first:end],
            self.marker_set,
        )

    def select(self, joint_names: tuple[str, ...] | list[str]) -> "Tracks":
        """Tracks of ``joint_names`` only, in that order (names must be present in these tracks)."""
        names = tuple(joint_names)
        missing = [x for x in names if x not in self.joint_names]
        if missing:
            raise InputError(
                f"expected joints of {list(self.joint_names)}, got {missing} (not tracked)"
            )
        idx = [self.joint_names.index(x) for x in names]
        return Tracks(
            self.points[:, idx],
            names,
            self.fps,
            self.image_size,
            self.keyframes,
            dict(self.meta),
            self.known_frames,
            self.known_positions,
            None if self.weights is None else self.weights[:, idx],
            self.marker_set,
        )


def read_tracks(path: str | os.PathLike) -> Tracks:
    """Read a ``pose_from_video.tracks/1`` JSON file; InputError naming the file if it is bad."""
    data = read_json(path, "tracks")
    return tracks_from_dict(data, source=str(path))


def tracks_from_dict(d: dict, source: str = "<tracks>") -> Tracks:
    """Tracks from the parsed JSON object ``d``; ``source`` names it in error messages."""
    try:
        return _tracks_from_dict(d)
    except InputError as e:
        raise InputError(f"{source}: {e}") from None


def dict_from_tracks(tracks: Tracks) -> dict:
    """The JSON object of ``tracks``: NaN points become ``None`` (``null``)."""
    frames = [
        [None if np.isnan(p).any() else [float(p[0]), float(p[1])] for p in frame]
        for frame in tracks.points
    ]
    d = {
        "format": FORMAT,
        **({} if tracks.marker_set == HUMAN else {"marker_set": tracks.marker_set}),
        "fps": float(tracks.fps),
        "image_size": [int(tracks.image_size[0]), int(tracks.image_size[1])],
        "joints": list(tracks.joint_names),
        "frames": frames,
    }
    if tracks.weights is not None:
        d["weights"] = [
            [None if np.isnan(w) else float(w) for w in frame] for frame in tracks.weights
        ]
    if tracks.keyframes:
        d["keyframes"] = [int(k) for k in tracks.keyframes]
    if tracks.meta:
        d["meta"] = tracks.meta
    if tracks.known_frames:
        d["known_3d"] = {
            "joints": list(marker_names(tracks.marker_set)),
            "frames": [int(t) for t in tracks.known_frames],
            "points": np.asarray(tracks.known_positions, dtype=float).tolist(),
        }
    return d


def write_tracks(path: str | os.PathLike, tracks: Tracks) -> None:
    """Write ``tracks`` to ``path`` atomically.

    The text goes to a temporary file in the same folder, which then replaces ``path`` in one
    ``os.replace``; if anything fails, ``path`` is left as it was (absent or the old file).
    """
    path = Path(path)
    write_text_atomic(path, _json_text(dict_from_tracks(tracks), path))


def _json_text(d: dict, path: Path) -> str:
    """JSON with one frame per line: readable, diffable, and still exact floats."""

    def dumps(value: object, what: str) -> str:
        try:
            return json.dumps(value, allow_nan=False, default=_json_default)
        except (TypeError, ValueError) as e:
            raise InputError(f"{path}: expected JSON-serialisable {what}, got {e}") from None

    lines = ["{"]
    keys = ("format", "marker_set", "fps", "image_size", "joints", "keyframes", "meta", "known_3d")
    for key in keys:
        if key in d:
            lines.append(f"  {json.dumps(key)}: {dumps(d[key], key)},")
    if "weights" in d:
        weights = ",\n".join(f"    {dumps(frame, 'weights')}" for frame in d["weights"])
        lines.append(f'  "weights": [\n{weights}\n  ],')
    frames = ",\n".join(f"    {dumps(frame, 'frames')}" for frame in d["frames"])
    lines.append(f'  "frames": [\n{frames}\n  ]')
    lines.append("}")
    return "\n".join(lines) + "\n"


def _json_default(value: object) -> object:
    # numpy scalars and arrays in meta (e.g. a camera) serialise as plain JSON numbers/lists
    if isinstance(value, np.ndarray | np.generic):
        return value.tolist()
    raise TypeError(f"{type(value).__name__} is not JSON-serialisable")


def _tracks_from_dict(d: object) -> Tracks:
    if not isinstance(d, dict):
        raise InputError(f"expected a JSON object, got {type(d).__name__}")
    fmt = d.get("format")
    if fmt != FORMAT:
        raise InputError(f"expected format {FORMAT!r}, got {fmt!r}")
    unknown = sorted(set(d) - set(_KEYS))
    if unknown:
        raise InputError(f"expected keys of {list(_KEYS)}, got unknown {unknown}")
    for key in ("fps", "image_size", "joints", "frames"):
        if key not in d:
            raise InputError(f"expected a {key!r} entry, got none")
    marker_set = check_marker_set(d.get("marker_set", HUMAN))
    names = d["joints"]
    if not isinstance(names, list) or not all(isinstance(x, str) for x in names):
        raise InputError(f"expected 'joints' as a list of names, got {checks.show(names)}")
    check_point_names(tuple(names), marker_set)
    points = _points_from_frames(d["frames"], len(names))
    keyframes = d.get("keyframes", [])
    if not isinstance(keyframes, list):
        raise InputError(f"expected 'keyframes' as a list of frame numbers, got {keyframes!r}")
    meta = d.get("meta", {})
    if not isinstance(meta, dict):
        raise InputError(f"expected 'meta' as a JSON object, got {type(meta).__name__}")
    frames, known = _known_from_dict(d.get("known_3d"), marker_names(marker_set))
    weights = None
    if "weights" in d:
        weights = _weights_from_frames(d["weights"], points)
    return Tracks(
        points,
        tuple(names),
        d["fps"],
        d["image_size"],
        tuple(keyframes),
        meta,
        frames,
        known,
        weights,
        marker_set,
    )


def _weights_from_frames(frames: object, points: np.ndarray) -> np.ndarray:
    """(n_frames, n_joints) weights of a JSON ``weights`` entry (null -> NaN)."""
    n, j = points.shape[:2]
    ok = (
        isinstance(frames, list)
        and len(frames) == n
        and all(isinstance(f, list) and len(f) == j for f in frames)
    )
    if not ok:
        raise InputError(f"expected 'weights' as {n} lists of {j} numbers or null, like 'frames'")
    try:
        return np.array([[np.nan if w is None else w for w in f] for f in frames], dtype=float)
    except (TypeError, ValueError):
        raise InputError("expected 'weights' as numbers in [0, 1] or null") from None


def _check_weights(weights: object, points: np.ndarray) -> np.ndarray | None:
    """Validated weights (n_frames, n_joints) in [0, 1], NaN exactly where points are NaN."""
    if weights is None:
        return None
    try:
        w = np.array(weights, dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError("expected weights as numbers in [0, 1]") from None
    if w.shape != points.shape[:2]:
        raise InputError(f"expected weights of shape {points.shape[:2]}, got {w.shape}")
    missing = np.isnan(points[..., 0])
    w[missing] = np.nan
    if np.isnan(w[~missing]).any() or ((w[~missing] < 0) | (w[~missing] > 1)).any():
        raise InputError(
            "expected a weight in [0, 1] for every visible point, got NaN or out of range"
        )
    w.flags.writeable = False
    return w


def _known_from_dict(
    k: object, all_names: tuple[str, ...] = CANONICAL_JOINTS
) -> tuple[tuple[int, ...], np.ndarray | None]:
    """(frames, positions in ``all_names`` order) of a JSON ``known_3d`` entry."""
    if k is None:
        return (), None
    if not isinstance(k, dict) or set(k) != {"joints", "frames", "points"}:
        got = sorted(k) if isinstance(k, dict) else type(k).__name__
        raise InputError(
            f"expected 'known_3d' as an object with 'joints', 'frames' and 'points', got {got}"
        )
    names, frames, points = k["joints"], k["frames"], k["points"]
    named = isinstance(names, list) and all(isinstance(n, str) for n in names)
    if not named or sorted(names) != sorted(all_names):
        given = [n for n in names if isinstance(n, str)] if isinstance(names, list) else []
        missing = sorted(set(all_names) - set(given))
        what = "canonical joints" if all_names == CANONICAL_JOINTS else "markers of the set"
        raise InputError(
            f"expected 'known_3d' joints to be all {len(all_names)} {what}, "
            f"got {checks.show(names)} (missing {missing})"
        )
    if not isinstance(frames, list) or not isinstance(points, list):
        raise InputError("expected 'known_3d' frames and points as lists")
    p = checks.number_array(points, "'known_3d' points (metres)", checks.MAX_METRES, finite=False)
    if p.ndim != 3 or p.shape[1:] != (len(names), 3):
        raise InputError(
            f"expected 'known_3d' points of shape ({len(frames)}, {len(names)}, 3), got {p.shape}"
        )
    if len(frames) != len(p):
        raise InputError(
            f"expected one 'known_3d' pose per frame, got {len(frames)} frames and {len(p)} poses"
        )
    order = [names.index(n) for n in all_names]
    return tuple(frames), p[:, order]


def _check_known(
    frames: object, positions: object, n_frames: int, all_names: tuple[str, ...] = CANONICAL_JOINTS
):
    """Validated (sorted frames, (n_known, len(all_names), 3) positions or None)."""
    frames = tuple(frames)
    if not frames:
        if positions is not None and np.size(positions):
            raise InputError("expected known_frames for the known 3D positions, got none")
        return (), None
    frames = _frame_numbers(frames, n_frames, "known frames")
    if len(set(frames)) != len(frames):
        raise InputError(f"expected distinct known frames, got {list(frames)}")
    p = np.array(positions, dtype=np.float64) if positions is not None else np.zeros((0,))
    n = len(all_names)
    if p.shape != (len(frames), n, 3):
        raise InputError(
            f"expected known positions of shape ({len(frames)}, {n}, 3), got {p.shape}"
        )
    if not np.isfinite(p).all():
        raise InputError("expected finite known 3D positions, got NaN/inf")
    checks.finite_array(p, "known 3D positions", checks.MAX_METRES, "m")
    for t, pose in zip(frames, p, strict=True):
        checks.not_coincident(pose, f"the joints of known frame {t}", 0.01, "m")
        checks.not_collinear(pose, f"the joints of known frame {t}")
    order = np.argsort(frames, kind="stable")
    p = p[order]
    p.flags.writeable = False
    return tuple(frames[i] for i in order), p


def _points_from_frames(frames: object, n_joints: int) -> np.ndarray:
    if not isinstance(frames, list):
        raise InputError(f"expected 'frames' as a list of frames, got {type(frames).__name__}")
    if not frames:
        raise InputError("expected at least one frame in 'frames', got 0")
    points = np.full((len(frames), n_joints, 2), np.nan)
    for t, frame in enumerate(frames):
        if not isinstance(frame, list):
            raise InputError(
                f"frame {t}: expected a list of {n_joints} points, got {type(frame).__name__}"
            )
        if len(frame) != n_joints:
            raise InputError(f"frame {t}: expected {n_joints} points, got {len(frame)}")
        for j, p in enumerate(frame):
            if p is None:
                continue
            if not isinstance(p, list) or len(p) != 2:
                raise InputError(f"frame {t}, point {j}: expected [x, y] or null, got {p!r}")
            for v in p:
                if not checks.is_number(v):
                    raise InputError(f"frame {t}, point {j}: expected numbers, got {p!r}")
                if not (-checks.MAX_PIXELS <= v <= checks.MAX_PIXELS):  # NaN too
                    raise InputError(
                        f"frame {t}, point {j}: expected finite numbers (null for missing) "
                        f"within +-{checks.MAX_PIXELS:g} px, got {checks.show(p)}"
                    )
            points[t, j] = p
    return points


def check_fps(fps: object) -> float:
    """``fps`` as a float: a number in ``checks.FPS_RANGE``, else InputError."""
    if not checks.is_number(fps):
        raise InputError(f"expected fps as a positive number, got {checks.show(fps)}")
    if not fps > 0:  # NaN too; compared as given, so a huge integer does not overflow
        raise InputError(f"expected a positive fps, got {checks.show(fps)}")
    return checks.fps_number(fps, "fps")


def check_image_size(size: object) -> tuple[int, int]:
    """``(width, height)`` of a JSON ``image_size``: two positive integers, else InputError."""
    ok = (
        isinstance(size, list | tuple | np.ndarray)
        and len(size) == 2
        and all(isinstance(v, int | np.integer) and not isinstance(v, bool) and v > 0 for v in size)
    )
    if not ok:
        raise InputError(
            f"expected image_size as [width, height] positive integers, got {checks.show(size)}"
        )
    if max(int(v) for v in size) > checks.MAX_IMAGE_SIDE:
        side = checks.MAX_IMAGE_SIDE
        raise InputError(
            f"expected image_size of at most {side} x {side} pixels, got {checks.show(size)}"
        )
    return int(size[0]), int(size[1])


def _frame_numbers(frames: object, n_frames: int, what: str) -> tuple[int, ...]:
    """``frames`` as ints, each in 0..n_frames - 1; InputError naming ``what`` otherwise."""
    frames = tuple(frames)
    bad = [f for f in frames if isinstance(f, bool) or not isinstance(f, int | np.integer)]
    if bad:
        raise InputError(f"expected integer {what}, got {checks.show(bad)}")
    out = [int(f) for f in frames if not 0 <= f < n_frames]
    if out:
        raise InputError(f"expected {what} in 0..{n_frames - 1}, got {checks.show(out)}")
    return tuple(int(f) for f in frames)


def _check_keyframes(keyframes: object, n_frames: int) -> tuple[int, ...]:
    return tuple(sorted(set(_frame_numbers(keyframes, n_frames, "keyframes"))))


def _check_inside(points: np.ndarray, names: tuple[str, ...], size: tuple[int, int]) -> None:
    """InputError naming the first point further than one image size outside the frame."""
    w, h = size
    lo, hi = np.array([-w, -h]), np.array([2 * w, 2 * h])
    with np.errstate(invalid="ignore"):
        out = ((points < lo) | (points > hi)).any(axis=-1)
    if out.any():
        t, j = (int(i) for i in np.argwhere(out)[0])
        raise InputError(
            f"frame {t}, joint {names[j]!r}: expected points within one image size of the "
            f"frame, x in [{-w}, {2 * w}] and y in [{-h}, {2 * h}] px, got "
            f"{checks.show([float(v) for v in points[t, j]])}"
        )


def _check_extent(points: np.ndarray) -> None:
    """InputError naming the first frame whose visible points (2 or more) all lie within
    ``checks.MIN_EXTENT_PX`` of each other: coincident points give the solvers no scale."""
    seen = np.isfinite(points).all(axis=-1)
    count = seen.sum(axis=1)
    big = np.where(seen[..., None], points, -np.inf).max(axis=1)
    small = np.where(seen[..., None], points, np.inf).min(axis=1)
    with np.errstate(invalid="ignore"):
        ext = np.hypot(*(big - small).T)
    bad = np.flatnonzero((count >= 2) & ~(ext >= checks.MIN_EXTENT_PX))
    if bad.size:
        t = int(bad[0])
        raise InputError(
            f"frame {t}: expected its {int(count[t])} visible points spanning at least "
            f"{checks.MIN_EXTENT_PX:g} px, got them all within {float(ext[t]):.3g} px "
            "(coincident points give no scale)"
        )
