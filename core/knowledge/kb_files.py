"""A saved knowledge base's files, read with every field checked (for ``load_knowledge_base``).

A knowledge-base folder comes from outside like any input (``--kb``, a cache folder): its
``meta.json`` is read by ``checks.read_json_file`` (size, nesting, syntax, UTF-8) and then field
by field, by type and range; each ``.npy`` is judged by its header before it is mapped: a numeric
dtype, the shape that meta.json and the other arrays imply, and a file long enough for that shape
(a file cut short would otherwise map short or fail deep in numpy). The small arrays' values are
checked too (offsets, cameras, the clip and frame of every pose); the large ones (positions,
rotations) are read once in chunks with plain file reads (no page of the map is touched) and must
be finite, positions within 10 m of the root and rotations unit quaternions; the features are
mapped, not read (the kd-tree build reads them).

Every message is one line naming the file and the field, expected vs got.
"""

import math
import os
import re
from pathlib import Path

import numpy as np

from .. import checks
from ..body.projection import NORMALISATIONS
from ..errors import InputError

MAX_FEATURE_SETS = 100
MAX_CLIPS = 1_000_000
MAX_POSES = 1 << 31
MAX_CAMERAS = 100_000
MAX_POSE_M = 10.0
"""Distance of a normalised pose's joints from its root (a body is under 3 m tall)."""
_CHECK_ROWS = 1 << 16  # poses read at a time when checking their values
_NAME = re.compile(r"[A-Za-z0-9_+-]{1,64}")  # a feature set's name becomes a file name
_CLIP_TEXT = ("name", "clip_id", "subject", "label", "family", "path")
_SETTINGS = {"fps", "az_step", "el_step", "el_max", "features", "mirror", "exclude"}
_NPY_BYTES = 1 << 42  # features of 300 k poses x 252 cameras x F14 are 8.5 GB


def read_meta(folder: Path, fmt: str, required: set[str]) -> dict:
    """meta.json of ``folder`` as a dict whose fields have been checked; ``fmt`` is the format
    it must declare, ``required`` its keys."""
    checks.existing_folder(folder, "knowledge-base")
    path = folder / "meta.json"
    if checks.file_problem(path) == "none":
        raise InputError(f"expected a knowledge-base folder with meta.json, got {folder}")
    meta = checks.read_json_file(path, "knowledge-base meta.json")
    if not isinstance(meta, dict):
        raise InputError(f"{path}: expected a JSON object, got {type(meta).__name__}")
    if meta.get("format") != fmt:
        raise InputError(f"{path}: expected format {fmt!r}, got {checks.show(meta.get('format'))}")
    missing = sorted(k for k in required if k not in meta)
    if missing:
        raise InputError(f"{path}: expected keys {sorted(required)}, missing {missing}")
    joints = _names(meta["joint_names"], f"{path}: 'joint_names'", checks.MAX_JOINTS)
    _parents(meta["parents"], len(joints), f"{path}: 'parents'")
    _clips(meta["clips"], f"{path}: 'clips'")
    _feature_joints(meta["feature_joints"], joints, f"{path}: 'feature_joints'")
    _choice(meta["normalisation"], NORMALISATIONS, f"{path}: 'normalisation'")
    _settings(meta["settings"], f"{path}: 'settings'")
    digest = meta.get("inputs_digest", "")
    if not isinstance(digest, str):
        raise InputError(f"{path}: expected 'inputs_digest' as a string, got {checks.show(digest)}")
    return meta


def _names(value: object, what: str, most: int) -> list[str]:
    if not isinstance(value, list) or not 1 <= len(value) <= most:
        got = f"{len(value)} items" if isinstance(value, list) else checks.show(value)
        raise InputError(f"{what}: expected a list of 1 to {most} names, got {got}")
    bad = [v for v in value if not isinstance(v, str) or not 1 <= len(v) <= 200]
    if bad:
        raise InputError(f"{what}: expected names as strings, got {checks.show(bad[0])}")
    if len(set(value)) != len(value):
        raise InputError(f"{what}: expected distinct names, got a repeated one")
    return value


def _parents(value: object, n: int, what: str) -> None:
    if not isinstance(value, list) or len(value) != n:
        got = f"{len(value)} items" if isinstance(value, list) else checks.show(value)
        raise InputError(f"{what}: expected a list of {n} parent indices, got {got}")
    for j, p in enumerate(value):
        checks.bounded_int(p, f"{what}[{j}]", -1 if j == 0 else 0, -1 if j == 0 else j - 1)


def _clips(value: object, what: str) -> None:
    """Each clip a JSON object whose poses follow the previous clip's (``first_pose``)."""
    if not isinstance(value, list) or not 1 <= len(value) <= MAX_CLIPS:
        got = f"{len(value)} items" if isinstance(value, list) else checks.show(value)
        raise InputError(f"{what}: expected a list of 1 to {MAX_CLIPS} clips, got {got}")
    first = 0
    for i, c in enumerate(value):
        where = f"{what}[{i}]"
        if not isinstance(c, dict):
            raise InputError(f"{where}: expected a JSON object, got {checks.show(c)}")
        for key in ("first_pose", "n_frames"):
            if key not in c:
                raise InputError(f"{where}: expected key {key!r}, got none")
        checks.bounded_int(c["first_pose"], f"{where} 'first_pose'", first, first)
        first += checks.bounded_int(c["n_frames"], f"{where} 'n_frames'", 1, checks.MAX_FRAMES)
        for key in _CLIP_TEXT:
            if key in c and not isinstance(c[key], str):
                raise InputError(
                    f"{where}: expected {key!r} as a string, got {checks.show(c[key])}"
                )
        if "mirrored" in c and not isinstance(c["mirrored"], bool):
            raise InputError(
                f"{where}: expected 'mirrored' true or false, got {checks.show(c['mirrored'])}"
            )
    if first > MAX_POSES:
        raise InputError(f"{what}: expected at most {MAX_POSES} poses in all, got {first}")


def _feature_joints(value: object, joints: list[str], what: str) -> None:
    if not isinstance(value, dict) or not 1 <= len(value) <= MAX_FEATURE_SETS:
        got = f"{len(value)} sets" if isinstance(value, dict) else checks.show(value)
        raise InputError(f"{what}: expected 1 to {MAX_FEATURE_SETS} feature sets, got {got}")
    for name, js in value.items():
        if not _NAME.fullmatch(name):
            raise InputError(
                f"{what}: expected feature-set names of letters, digits, '_', '+' or '-', got "
                f"{checks.show(name)}"
            )
        _names(js, f"{what}[{name!r}]", len(joints))
        unknown = [j for j in js if j not in joints]
        if unknown:
            raise InputError(
                f"{what}[{name!r}]: expected joints of 'joint_names', got {unknown[:3]}"
            )


def _choice(value: object, choices: tuple, what: str) -> None:
    if not isinstance(value, str) or value not in choices:
        raise InputError(f"{what}: expected one of {list(choices)}, got {checks.show(value)}")


def _settings(value: object, what: str) -> None:
    if not isinstance(value, dict):
        raise InputError(f"{what}: expected a JSON object, got {checks.show(value)}")
    unknown = sorted(set(value) - _SETTINGS - {"normalisation"})
    if unknown:
        raise InputError(f"{what}: expected keys among {sorted(_SETTINGS)}, got {unknown[:3]}")
    if "fps" in value:
        checks.fps_number(value["fps"], f"{what} 'fps'")
    for key, lo, hi in (
        ("az_step", 1e-3, 360.0),
        ("el_step", 1e-3, 180.0),
        ("el_max", -90.0, 90.0),
    ):
        if key in value:
            checks.finite_number(value[key], f"{what} {key!r}", lo, hi, "degrees")
    for key in ("features", "exclude"):
        v = value.get(key, [])
        if not isinstance(v, list) or not all(isinstance(s, str) for s in v) or len(v) > 10_000:
            raise InputError(f"{what} {key!r}: expected a list of strings, got {checks.show(v)}")
    if not isinstance(value.get("mirror", False), bool):
        raise InputError(
            f"{what} 'mirror': expected true or false, got {checks.show(value['mirror'])}"
        )
    if "normalisation" in value:
        _choice(value["normalisation"], NORMALISATIONS, f"{what} 'normalisation'")


def npy_header(path: Path) -> tuple[tuple[int, ...], np.dtype]:
    """Shape and dtype a ``.npy`` file declares, checked against the file's length."""
    problem = checks.file_problem(path, _NPY_BYTES)
    if problem:
        raise InputError(f"{path}: expected an existing knowledge-base array file, got {problem}")
    with open(path, "rb") as f:
        try:
            version = np.lib.format.read_magic(f)
            read = {(1, 0): np.lib.format.read_array_header_1_0}.get(
                version, np.lib.format.read_array_header_2_0
            )
            if version not in ((1, 0), (2, 0)):
                raise ValueError(f"version {version}")
            shape, _, dtype = read(f)
        except Exception as e:  # any bytes: numpy's header parser raises many kinds
            raise InputError(
                f"{path}: expected a .npy array file, got an unreadable header ({e})"
            ) from None
        offset = f.tell()
    if dtype.hasobject or dtype.kind not in "fiu":
        raise InputError(f"{path}: expected an array of numbers, got dtype {dtype}")
    need = offset + math.prod(shape) * dtype.itemsize
    size = os.path.getsize(path)
    if size < need:
        raise InputError(
            f"{path}: expected {need} bytes for an array of shape {tuple(shape)} {dtype}, got "
            f"{size} (the file is cut short)"
        )
    return tuple(shape), dtype


def load_array(folder: Path, name: str, kind: str, shape: tuple, mmap: bool) -> np.ndarray:
    """``folder/<name>.npy`` if its dtype is of ``kind`` ("f" float, "iu" integer) and its shape
    is ``shape`` (None where any length goes); memory-mapped when ``mmap``."""
    path = folder / f"{name}.npy"
    got, dtype = npy_header(path)
    if dtype.kind not in kind:
        want = "floats" if kind == "f" else "integers"
        raise InputError(f"{path}: expected {want}, got dtype {dtype}")
    if len(got) != len(shape) or any(
        s is not None and s != g for s, g in zip(shape, got, strict=False)
    ):
        want = "(" + ", ".join("n" if s is None else str(s) for s in shape) + ")"
        raise InputError(f"{path}: expected an array of shape {want}, got {got}")
    try:
        return np.load(path, mmap_mode="r" if mmap else None, allow_pickle=False)
    except (OSError, ValueError) as e:
        raise InputError(f"{path}: expected a readable .npy array file, got {e}") from None


def load_headings(folder: Path, n_poses: int, mmap: bool) -> np.ndarray | None:
    """``folder/headings.npy``, (n_poses,) radians within [-pi, pi], or None if the knowledge
    base was saved without it (before headings were kept)."""
    if not (folder / "headings.npy").exists():
        return None
    headings = load_array(folder, "headings", "f", (n_poses,), mmap)
    checks.finite_array(
        np.asarray(headings), f"{folder / 'headings.npy'}", math.pi + 1e-3, "radians"
    )
    return headings


def check_small_arrays(folder: Path, arrays: dict, clips: list) -> None:
    """The values of the small arrays: finite offsets and cameras in range, and the clip and
    frame of every pose numbering meta.json's clips in order."""
    checks.finite_array(arrays["offsets"], f"{folder / 'offsets.npy'}", checks.MAX_METRES, "m")
    cams = np.asarray(arrays["cameras"], dtype=np.float64)
    checks.finite_array(cams[:, 0], f"{folder / 'cameras.npy'} azimuths", 360.0, "degrees")
    checks.finite_array(cams[:, 1], f"{folder / 'cameras.npy'} elevations", 90.0, "degrees")
    n_frames = np.array([c["n_frames"] for c in clips], dtype=np.int64)
    clip_of = np.repeat(np.arange(len(clips)), n_frames)
    frame_of = np.arange(len(clip_of)) - np.repeat(np.cumsum(n_frames) - n_frames, n_frames)
    for name, want in (("clip_of_pose", clip_of), ("frame_of_pose", frame_of)):
        got = np.asarray(arrays[name])
        if not np.array_equal(got, want):
            i = int(np.flatnonzero(got != want)[0])
            raise InputError(
                f"{folder / (name + '.npy')}: expected {int(want[i])} at pose {i} (the poses of "
                f"meta.json's clips in order), got {int(got[i])}"
            )


def check_pose_values(folder: Path, n_poses: int) -> None:
    """positions.npy finite within ``MAX_POSE_M`` and rotations.npy unit quaternions, read a
    chunk of poses at a time with plain file reads (the headers already checked)."""
    for name, bound in (("positions", MAX_POSE_M), ("rotations", 1.0 + 1e-3)):
        path = folder / f"{name}.npy"
        shape, dtype = npy_header(path)
        row = math.prod(shape[1:])
        offset = os.path.getsize(path) - math.prod(shape) * dtype.itemsize
        with open(path, "rb") as f:
            for start in range(0, n_poses, _CHECK_ROWS):
                n = min(_CHECK_ROWS, n_poses - start)
                f.seek(offset + start * row * dtype.itemsize)
                a = np.fromfile(f, dtype=dtype, count=n * row).reshape((n,) + shape[1:])
                if np.abs(a).max() <= bound and (name == "positions" or _unit(a)):
                    continue  # the common case, in one pass (a NaN fails the comparison)
                checks.finite_array(a, f"{path} (pose {start} on)", bound, "m" * (bound > 2))
                norm = np.linalg.norm(a.astype(np.float64), axis=-1)
                i = np.unravel_index(int(np.argmax(np.abs(norm - 1.0))), norm.shape)
                raise InputError(
                    f"{path}: expected unit quaternions, got one of length {norm[i]:.6g} at "
                    f"pose {start + int(i[0])}"
                )


def _unit(q: np.ndarray) -> bool:
    """Whether every quaternion of q (..., 4) has a length within 1e-3 of 1."""
    sq = np.einsum("...i,...i->...", q, q, dtype=np.float64)
    return bool(np.abs(sq - 1.0).max() <= 2e-3)
