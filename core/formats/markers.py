"""The first-frame marker file format ``pose_from_video.markers/1``.

Where the joints are on one frame of a video, for a tracker to start from (the batch command
``reconstruct --markers``, the demo)::

    {"format": "pose_from_video.markers/1", "frame": 0, "image_size": [1280, 720],
     "points": {"head": [640.0, 120.5], "left_wrist": [590.2, 330.0],
                "right_wrist": [700.0, 332.0], "left_ankle": [600.0, 690.0],
                "right_ankle": [680.0, 688.0]},
     "pattern_size": 15, "search_size": 45, "channels": {"left_ankle": "B"}}

``frame`` is the 0-based frame of the video the points are on; ``points`` maps joint names
(canonical joints, or with ``"marker_set": "dog"`` the dog's markers, as in
``pose_from_video.tracks/1``) to pixels with the origin at the top-left corner and y pointing
down; ``image_size`` is [width, height] of the frame the pixels refer to.
``pattern_size`` and ``search_size`` (optional, pixels) size the tracker's pattern and search
area; absent or 0, they follow the video's resolution. ``channels`` (optional) names, per joint,
the colour channels its tracker looks at, a subset of "RGB" (default all three): a blue marker
tracked in the blue channel alone does not see a yellow one passing close by.

Bounds (``core.checks``): every point inside the frame (a tracker cannot start outside it), the
points not all on one pixel, ``frame`` at most 1,000,000, the sizes at most 65,536 px.
"""

import json
import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .. import checks
from ..errors import InputError
from .jsonfile import read_json, write_text_atomic
from .marker_sets import HUMAN, check_marker_set, check_point_names
from .tracks import check_image_size

FORMAT = "pose_from_video.markers/1"

_KEYS = (
    "format",
    "marker_set",
    "frame",
    "image_size",
    "points",
    "pattern_size",
    "search_size",
    "channels",
)


@dataclass(frozen=True, eq=False)
class Markers:
    """Joint positions on one frame of a video.

    Attributes
    ----------
    frame : 0-based frame the points are on.
    joint_names : names of ``marker_set``, one per row of ``points`` (order of the file).
    points : (n_joints, 2) float64 pixels (x right, y down, origin top-left), finite.
    image_size : (width, height) in pixels.
    pattern_size, search_size : tracker sizes in pixels, 0 for "from the resolution".
    channels : joint name -> colour channels its tracker uses ("R", "GB", ...); joints not in it
        use all three.
    marker_set : ``"human"`` (canonical joints) or a quadruped marker set (``"dog"``).
    """

    frame: int
    joint_names: tuple[str, ...]
    points: np.ndarray
    image_size: tuple[int, int]
    pattern_size: int = 0
    search_size: int = 0
    channels: dict = field(default_factory=dict)
    marker_set: str = HUMAN

    def __post_init__(self) -> None:
        names = tuple(self.joint_names)
        object.__setattr__(self, "marker_set", check_marker_set(self.marker_set))
        check_point_names(names, self.marker_set, noun="marker")
        points = np.array(self.points, dtype=np.float64)
        if points.shape != (len(names), 2) or not np.isfinite(points).all():
            raise InputError(
                f"expected finite points of shape ({len(names)}, 2), got {np.shape(self.points)}"
                + ("" if points.shape != (len(names), 2) else " with NaN or inf")
            )
        points.flags.writeable = False
        size = check_image_size(self.image_size)
        _check_inside(points, names, size)
        checks.not_coincident(points, "the markers", checks.MIN_EXTENT_PX, "px")
        side = checks.MAX_IMAGE_SIDE
        object.__setattr__(self, "joint_names", names)
        object.__setattr__(self, "points", points)
        object.__setattr__(self, "frame", _check_count(self.frame, "frame", checks.MAX_FRAMES))
        object.__setattr__(self, "image_size", size)
        object.__setattr__(
            self, "pattern_size", _check_count(self.pattern_size, "pattern_size", side)
        )
        object.__setattr__(self, "search_size", _check_count(self.search_size, "search_size", side))
        object.__setattr__(self, "channels", _check_channels(self.channels, names))

    def points_for(self, image_size: tuple[int, int]) -> np.ndarray:
        """(n_joints, 2) points scaled to a frame of ``image_size`` (same aspect ratio).

        InputError if the aspect ratios differ by more than 1%: the points would not land on
        the same places.
        """
        w, h = (int(v) for v in image_size)
        mw, mh = self.image_size
        if abs((w / h) / (mw / mh) - 1.0) > 0.01:
            raise InputError(
                f"expected a video with the markers' aspect ratio {mw} x {mh}, got {w} x {h}"
            )
        return self.points * np.array([w / mw, h / mh])


def read_markers(path: str | os.PathLike) -> Markers:
    """Read a ``pose_from_video.markers/1`` JSON file; InputError naming the file if it is bad."""
    path = Path(path)
    data = read_json(path, "markers")
    try:
        return markers_from_dict(data)
    except InputError as e:
        raise InputError(f"{path}: {e}") from None


def markers_from_dict(d: object) -> Markers:
    """Markers from the parsed JSON object ``d``."""
    if not isinstance(d, dict):
        raise InputError(f"expected a JSON object, got {type(d).__name__}")
    if d.get("format") != FORMAT:
        raise InputError(f"expected format {FORMAT!r}, got {d.get('format')!r}")
    unknown = sorted(set(d) - set(_KEYS))
    if unknown:
        raise InputError(f"expected keys of {list(_KEYS)}, got unknown {unknown}")
    for key in ("frame", "image_size", "points"):
        if key not in d:
            raise InputError(f"expected a {key!r} entry, got none")
    points = d["points"]
    if not isinstance(points, dict):
        raise InputError(
            f"expected 'points' as an object of joint name -> [x, y], got {type(points).__name__}"
        )
    for name, p in points.items():
        ok = isinstance(p, list) and len(p) == 2 and checks.first_non_number(p, 1e300) is None
        if not ok or not all(math.isfinite(v) for v in p):
            raise InputError(
                f"point {name!r}: expected [x, y] finite numbers, got {checks.show(p)}"
            )
        if not all(abs(v) <= checks.MAX_PIXELS for v in p):
            raise InputError(
                f"point {name!r}: expected [x, y] within +-{checks.MAX_PIXELS:g} px, "
                f"got {checks.show(p)}"
            )
    return Markers(
        frame=d["frame"],
        joint_names=tuple(points),
        points=np.array(list(points.values()), dtype=np.float64).reshape(-1, 2),
        image_size=d["image_size"],
        pattern_size=d.get("pattern_size", 0),
        search_size=d.get("search_size", 0),
        channels=d.get("channels", {}),
        marker_set=check_marker_set(d.get("marker_set", HUMAN)),
    )


def dict_from_markers(markers: Markers) -> dict:
    """The JSON object of ``markers``."""
    d = {
        "format": FORMAT,
        **({} if markers.marker_set == HUMAN else {"marker_set": markers.marker_set}),
        "frame": int(markers.frame),
        "image_size": [int(v) for v in markers.image_size],
        "points": {
            name: [float(x), float(y)]
            for name, (x, y) in zip(markers.joint_names, markers.points, strict=True)
        },
    }
    if markers.pattern_size:
        d["pattern_size"] = int(markers.pattern_size)
    if markers.search_size:
        d["search_size"] = int(markers.search_size)
    if markers.channels:
        d["channels"] = dict(markers.channels)
    return d


def write_markers(path: str | os.PathLike, markers: Markers) -> None:
    """Write ``markers`` to ``path`` atomically (a temporary file renamed into place)."""
    text = json.dumps(dict_from_markers(markers), indent=1) + "\n"
    write_text_atomic(path, text)


def _check_count(value: object, what: str, most: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 0:
        raise InputError(f"expected {what} as an integer >= 0, got {checks.show(value)}")
    return checks.bounded_int(value, what, 0, most)


def _check_inside(points: np.ndarray, names: tuple[str, ...], size: tuple[int, int]) -> None:
    """InputError naming the first marker outside the frame: a tracker cannot start there."""
    w, h = size
    out = (points < 0).any(axis=1) | (points[:, 0] > w) | (points[:, 1] > h)
    if out.any():
        j = int(np.flatnonzero(out)[0])
        raise InputError(
            f"point {names[j]!r}: expected a marker inside the {w} x {h} frame, got "
            f"{checks.show([float(v) for v in points[j]])}"
        )


def _check_channels(channels: object, names: tuple[str, ...]) -> dict[str, str]:
    if not isinstance(channels, dict):
        raise InputError(f"expected channels as an object of joint name -> 'RGB', got {channels!r}")
    unknown = [n for n in channels if n not in names]
    if unknown:
        raise InputError(f"expected channels of the markers' joints {list(names)}, got {unknown}")
    for name, value in channels.items():
        ok = isinstance(value, str) and value and set(value) <= set("RGB")
        if not ok or len(set(value)) != len(value):
            raise InputError(
                f"channels of {name!r}: expected a subset of 'RGB' such as 'B', got {value!r}"
            )
    return dict(channels)
