"""Bounds on everything that comes in from outside: one set of checks shared by every reader.

Numbers, sizes, nesting, paths and geometry are checked at the boundary of each format (tracks,
markers, OpenPose, COCO keypoints, BlazePose landmarks, BVH, ASF/AMC, DeepMimic, the command
line) with these functions, so a hostile or broken input stops there with one line instead of a
traceback, a runaway allocation or a nonsense result far downstream. Each check returns what it
accepts (a float, an int, an array, a ``Path``) or raises ``InputError`` whose message names
``what`` (the file and the field, e.g. ``"walk.json: 'fps'"``), states the range and shows what
arrived; a huge integer is shown by its number of digits, a long text cut short.

Integers are compared with their bounds as Python integers, before any conversion to float, so
an integer of hundreds of digits is refused here instead of overflowing later.
"""

import json
import math
import os
import stat
from pathlib import Path

import numpy as np

from .errors import InputError

MAX_FRAMES = 1_000_000
"""Frames of a clip or a track file (over 9 hours at 30 fps)."""
MAX_JOINTS = 10_000
"""Joints or bones of a skeleton file (iClone's rig, the largest here, has 141)."""
MAX_JSON_DEPTH = 64
"""Nesting of a JSON file (the project's formats need 5)."""
MAX_FILE_BYTES = 1 << 30
"""Bytes of one input file (1 GiB)."""
FPS_RANGE = (1.0, 1000.0)
"""Frames per second of a video, a MoCap clip or a resampling."""
MAX_IMAGE_SIDE = 65_536
"""Pixels of an image side."""
MAX_MOCAP_VALUE = 1e6
"""Magnitude of any number of a MoCap file (BVH, ASF/AMC, DeepMimic): lengths in its units (1 km
in millimetres), angles in degrees (the shared data stays under 1,500)."""
MAX_PIXELS = 1e6
"""Magnitude of any pixel coordinate."""
MAX_METRES = 10_000.0
"""Distance of any position in metres from the origin of its world."""
MAX_NEIGHBOURS = 100_000
"""Knowledge-base neighbours retrieved per frame or image, k (the seed uses 4096; each costs
about 50 bytes and 0.2 microseconds per frame, and a solve streams fewer frames at a time when
k is large)."""
MIN_EXTENT_PX = 1.0
"""Smallest extent (bounding-box diagonal) of the 2D points of one frame, pixels."""

_SHOWN_CHARS = 60


def show(value: object) -> str:
    """``repr(value)`` kept short: an integer of many digits by its size, long texts cut."""
    if isinstance(value, bool):
        return repr(value)
    if isinstance(value, int | np.integer) and abs(int(value)) >= 10**30:
        digits = int(abs(int(value)).bit_length() * math.log10(2)) + 1
        return f"an integer of about {digits} digits"
    if isinstance(value, np.ndarray):
        value = value.tolist()
    if isinstance(value, np.generic):
        value = value.item()
    try:
        if isinstance(value, list | tuple) and len(value) <= 8:  # items shown one by one
            text = ", ".join(show(v) for v in value)
            text = f"[{text}]" if isinstance(value, list) else f"({text}{',' * (len(value) == 1)})"
        else:
            text = repr(value)
    except (ValueError, RecursionError):  # ints over Python's digit limit, deep nesting
        return f"a {type(value).__name__}"
    return text if len(text) <= _SHOWN_CHARS else text[: _SHOWN_CHARS - 3] + "..."


def _range(lo: float, hi: float) -> str:
    if math.isinf(lo) and math.isinf(hi):
        return "finite"
    if math.isinf(hi):
        return f">= {lo:g}"
    if math.isinf(lo):
        return f"<= {hi:g}"
    return f"in [{lo:g}, {hi:g}]"


def is_number(value: object) -> bool:
    """True for an int or float (Python or numpy), False for bool, str and everything else."""
    return isinstance(value, int | float | np.integer | np.floating) and not isinstance(
        value, bool | np.bool_
    )


def finite_number(
    value: object, what: str, lo: float = -math.inf, hi: float = math.inf, unit: str = ""
) -> float:
    """``value`` as a float if it is a finite number (not a bool or text) within [lo, hi]."""
    ok = is_number(value)
    if ok and isinstance(value, int | np.integer):
        ok = lo <= int(value) <= hi  # exact: no float conversion of a huge integer
    elif ok:
        ok = math.isfinite(value) and lo <= value <= hi
    if not ok:
        unit = f" {unit}" if unit else ""
        raise InputError(
            f"expected {what} as a finite number {_range(lo, hi)}{unit}, got {show(value)}"
        )
    return float(value)


def bounded_int(value: object, what: str, lo: int, hi: int) -> int:
    """``value`` as an int if it is an integer (not a bool, float or text) within [lo, hi]."""
    ok = isinstance(value, int | np.integer) and not isinstance(value, bool | np.bool_)
    if not (ok and lo <= int(value) <= hi):
        raise InputError(f"expected {what} as an integer in [{lo}, {hi}], got {show(value)}")
    return int(value)


def digits_int(word: str, what: str, lo: int, hi: int) -> int:
    """The int an ASCII digit string spells (``str.isdigit`` also takes '²', which int refuses)."""
    if not (word.isascii() and word.isdigit()) or len(word) > len(str(hi)) + 8:
        raise InputError(f"expected {what} as a whole number in [{lo}, {hi}], got {show(word)}")
    return bounded_int(int(word), what, lo, hi)


def fps_number(value: object, what: str) -> float:
    """A frame rate within ``FPS_RANGE``."""
    return finite_number(value, what, *FPS_RANGE, unit="frames per second")


def finite_array(values: np.ndarray, what: str, bound: float, unit: str = "") -> np.ndarray:
    """``values`` if every entry is finite and within [-bound, bound]; the first culprit is named
    by its index otherwise."""
    a = np.asarray(values)
    bad = ~np.isfinite(a)
    if not bad.any():
        with np.errstate(invalid="ignore"):
            bad = np.abs(a) > bound
    if bad.any():
        index = tuple(int(i) for i in np.argwhere(bad)[0])
        unit = f" {unit}" if unit else ""
        raise InputError(
            f"expected {what} finite and within +-{bound:g}{unit}, got {show(a[index])} at "
            f"index {list(index)}"
        )
    return a


def first_non_number(values: list, bound: float) -> int | None:
    """Index of the first item of the flat list ``values`` that is no number (a bool, text, None,
    a list) or an integer beyond [-bound, bound]; None if every item is a number."""
    for i, x in enumerate(values):
        t = type(x)
        if t is float or (t is int and -bound <= x <= bound):
            continue
        if not is_number(x) or isinstance(x, int | np.integer):
            return i
    return None


def number_array(values: object, what: str, bound: float, finite: bool = True) -> np.ndarray:
    """A float64 array of (nested lists of) numbers, each a finite int or float (not a bool or
    text) within [-bound, bound]. Refuses what ``np.array`` would quietly convert (``"1"``,
    ``true``) and integers too large for a float. With ``finite`` False, NaN, infinities and
    floats beyond the bound are left for the caller to refuse in its own words."""
    flat = values if isinstance(values, list) else [values]
    while any(type(x) is list for x in flat):
        flat = [y for x in flat for y in (x if type(x) is list else (x,))]
    i = first_non_number(flat, bound)
    if i is not None:
        raise InputError(f"expected {what} as numbers within +-{bound:g}, got {show(flat[i])}")
    try:
        a = np.array(values, dtype=np.float64)
    except (TypeError, ValueError, OverflowError):
        raise InputError(
            f"expected {what} as a regular array of numbers, got a ragged list"
        ) from None
    return finite_array(a, what, bound) if finite else a


def json_depth(value: object, limit: int = MAX_JSON_DEPTH) -> int:
    """Nesting depth of a parsed JSON value (0 for a number or text); counting stops past
    ``limit``. Iterative: no recursion however deep the value is."""
    depth, level = 0, [value] if isinstance(value, list | dict) else []
    while level and depth <= limit:
        depth += 1
        below = []
        for c in level:
            items = c.values() if isinstance(c, dict) else c
            below += [v for v in items if isinstance(v, list | dict)]
        level = below
    return depth


def file_problem(path: Path, max_bytes: int = MAX_FILE_BYTES) -> str | None:
    """Why ``path`` is not a readable regular file of at most ``max_bytes``, else None:
    "none", "a folder", "a broken symbolic link to ...", "a device or pipe", "N bytes"."""
    try:
        st = os.stat(path)
    except FileNotFoundError:
        if os.path.islink(path):
            return f"a broken symbolic link to {os.readlink(path)}"
        return "none"
    except OSError as e:  # a parent that is a file, a loop of links, no permission
        return f"an unreadable path ({e.strerror or e})"
    if stat.S_ISDIR(st.st_mode):
        return "a folder"
    if not stat.S_ISREG(st.st_mode):
        return "a device or pipe, not a regular file"
    if st.st_size > max_bytes:
        return f"{st.st_size} bytes (more than {max_bytes})"
    if not os.access(path, os.R_OK):
        return "a file without read permission"
    return None


def existing_file(path: str | os.PathLike, what: str, max_bytes: int = MAX_FILE_BYTES) -> Path:
    """``path`` as a Path if it is a readable regular file of at most ``max_bytes``."""
    path = Path(path)
    problem = file_problem(path, max_bytes)
    if problem:
        raise InputError(f"{path}: expected an existing {what} file, got {problem}")
    return path


def existing_folder(path: str | os.PathLike, what: str) -> Path:
    """``path`` as a Path if it is a folder."""
    path = Path(path)
    if not path.is_dir():
        got = "a file" if path.exists() else _missing(path)
        raise InputError(f"{path}: expected an existing {what} folder, got {got}")
    return path


def _missing(path: Path) -> str:
    return f"a broken symbolic link to {os.readlink(path)}" if path.is_symlink() else "none"


def output_file(path: str | os.PathLike, what: str) -> Path:
    """``path`` as a Path if a file can be written there: not a folder, in an existing writable
    folder (its parent, not a file)."""
    path = Path(path)
    try:
        is_dir, exists, is_file = path.is_dir(), path.exists(), path.is_file()
    except OSError as e:  # a name too long for the file system
        raise InputError(
            f"{path}: expected a path for the {what} file, got {e.strerror or e}"
        ) from None
    if is_dir:
        raise InputError(f"{path}: expected a path for the {what} file, got a folder")
    if exists and not is_file:
        raise InputError(f"{path}: expected a path for the {what} file, got a device or pipe")
    _writable_folder(path, path.parent, what)
    return path


def output_folder(path: str | os.PathLike, what: str) -> Path:
    """``path`` as a Path if a folder can be made or replaced there: not a file, and its nearest
    existing ancestor a writable folder."""
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise InputError(f"{path}: expected a path for the {what} folder, got a file")
    ancestor = path.parent
    while not ancestor.exists() and ancestor != ancestor.parent:
        if ancestor.is_symlink():
            break
        ancestor = ancestor.parent
    _writable_folder(path, ancestor, what, exists=False)
    return path


def _writable_folder(path: Path, folder: Path, what: str, exists: bool = True) -> None:
    folder = folder if str(folder) else Path(".")
    if folder.is_dir():
        if not os.access(folder, os.W_OK | os.X_OK):
            raise InputError(
                f"{path}: expected a writable folder {folder} for the {what}, got one without "
                "write permission"
            )
        return
    if folder.exists() or folder.is_symlink():
        got = "a file" if folder.is_file() else _missing(folder)
        raise InputError(f"{path}: expected a folder {folder} for the {what}, got {got}")
    raise InputError(f"{path}: expected an existing folder {folder}, got none")


def extent(points: np.ndarray) -> float:
    """Diagonal of the bounding box of the finite rows of ``points`` (n, d); 0 for fewer than 2."""
    p = np.asarray(points, dtype=np.float64)
    p = p[np.isfinite(p).all(axis=-1)]
    if len(p) < 2:
        return 0.0
    return float(np.linalg.norm(p.max(axis=0) - p.min(axis=0)))


def not_coincident(points: np.ndarray, what: str, min_extent: float, unit: str) -> None:
    """InputError unless the finite rows of ``points`` (n, d), when there are 2 or more, span at
    least ``min_extent``: points on top of each other give no scale."""
    p = np.asarray(points, dtype=np.float64)
    if np.isfinite(p).all(axis=-1).sum() >= 2 and not extent(p) >= min_extent:
        raise InputError(
            f"expected {what} spanning at least {min_extent:g} {unit}, got them all within "
            f"{extent(p):.3g} {unit}"
        )


def not_collinear(points: np.ndarray, what: str, rel_tol: float = 1e-6) -> None:
    """InputError if the finite rows of ``points`` (n, 3), 3 or more, lie on one line (the
    second singular value of the centred points under ``rel_tol`` of the first)."""
    p = np.asarray(points, dtype=np.float64)
    p = p[np.isfinite(p).all(axis=-1)]
    if len(p) < 3:
        return
    s = np.linalg.svd(p - p.mean(axis=0), compute_uv=False)
    if not s[1] > rel_tol * s[0]:
        raise InputError(f"expected {what} not all on one line, got all {len(p)} on a line")


def read_json_file(
    path: str | os.PathLike, kind: str, syntax_error=None, max_bytes: int = MAX_FILE_BYTES
) -> object:
    """The parsed JSON of a file of ``kind`` ("tracks", "DeepMimic"), bounded in size and depth.

    InputError naming the file for a path that is no readable file (``file_problem``), bytes that
    are not UTF-8, a syntax error (``syntax_error(path, JSONDecodeError)`` gives its message, by
    default with line and column), nesting deeper than ``MAX_JSON_DEPTH`` and numbers over
    Python's limits (integers of more than 4300 digits).
    """
    path = existing_file(path, kind, max_bytes)
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError as e:
        raise InputError(f"{path}: expected UTF-8 JSON text, got undecodable bytes ({e})") from None
    except OSError as e:
        raise InputError(
            f"{path}: expected a readable {kind} file, got {e.strerror or e}"
        ) from None
    try:
        data = json.loads(text)
    except json.JSONDecodeError as e:
        if syntax_error is not None:
            raise InputError(syntax_error(path, e)) from None
        raise InputError(
            f"{path}: expected JSON, got a syntax error at line {e.lineno} column {e.colno}: "
            f"{e.msg}"
        ) from None
    except RecursionError:
        raise InputError(
            f"{path}: expected JSON nested at most {MAX_JSON_DEPTH} deep, got deeper than the "
            "parser can go"
        ) from None
    except ValueError as e:  # e.g. an integer of more than 4300 digits
        raise InputError(f"{path}: expected JSON numbers Python can read, got {e}") from None
    depth = json_depth(data)
    if depth > MAX_JSON_DEPTH:
        raise InputError(
            f"{path}: expected JSON nested at most {MAX_JSON_DEPTH} deep, got more than "
            f"{MAX_JSON_DEPTH}"
        )
    return data
