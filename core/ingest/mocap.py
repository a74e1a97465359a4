"""MoCap library ingest: find clips, recognise their skeleton family, convert to the canonical
skeleton in metres with Z up, resample to one frame rate.

The one place where source axes (BVH's Y up) become core's Z up (``zup_from_yup``) and source
units become metres. Families are data presets in ``presets/skeletons/*.toml``.
"""

import csv
import fnmatch
import numbers
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .. import checks
from ..body.canonical import CANONICAL_JOINTS, CanonicalClip, canonical_clip_from_positions
from ..body.canonical_detail import (
    CANONICAL_INDEX,
    DETAIL_INDEX,
    DETAIL_JOINTS,
    DETAILED_JOINTS,
    DetailedClip,
    detailed_clip_from_positions,
)
from ..body.skeleton import Motion
from ..checks import MAX_FRAMES, MAX_METRES, finite_array, fps_number
from ..errors import InputError
from ..presets import (
    BOOLEAN,
    PRESETS_DIR,
    STRING,
    STRINGS,
    Table,
    Value,
    integer,
    load_preset,
    number,
    one_of,
)
from .asf_amc import hdm05_clip_info, read_amc
from .bvh import BvhFile, motion_from_bvh, read_bvh

PRESET_DIR = PRESETS_DIR / "skeletons"
# Candidate file units (metres per unit) for automatic detection: metres, centimetres, inches,
# CMU units (1/0.45 inch) and millimetres.
UNIT_CANDIDATES = {"m": 1.0, "cm": 0.01, "inch": 0.0254, "cmu": 0.0254 / 0.45, "mm": 0.001}
TYPICAL_LEG_M = 0.85  # hip to ankle of an adult, used only to pick among UNIT_CANDIDATES
MAX_BODY_M = 5.0  # a loaded joint's distance from the pelvis (the shared data stays under 1.2 m)
_CMU_TRIAL = re.compile(r"^(\d{1,3})_(\d{1,3})$")


@dataclass(frozen=True)
class SkeletonPreset:
    """How one source family maps onto the canonical skeleton (presets/skeletons/NAME.toml)."""

    name: str
    description: str
    detect: tuple[str, ...]
    reject: tuple[str, ...]
    joints: dict
    unit_scale: float | str = "auto"
    up_axis: str = "y"
    skip_first_frames: int = 0
    fps_overrides: dict = field(default_factory=dict)
    root_position_relative: bool = False  # root position channels add to the root OFFSET
    detail: dict = field(default_factory=dict)  # detail joint -> source spec (31-joint loads)

    def source_joints(self, detail: bool = False) -> set[str]:
        """Source joint names the ``[joints]`` table (and with ``detail`` the ``[detail]``
        table) reads."""
        names = set()
        for spec in list(self.joints.values()) + (list(self.detail.values()) if detail else []):
            if isinstance(spec, str):
                names.add(spec)
            else:
                names.update(spec.get("between", spec.get("mean", [])))
        return names


def _joint_spec(x: object) -> bool:
    if isinstance(x, str):
        return True
    if not isinstance(x, dict):
        return False
    if set(x) == {"mean"}:
        return STRINGS.accepts(x["mean"]) and len(x["mean"]) > 0
    return (
        "between" in x
        and set(x) <= {"between", "t"}
        and STRINGS.accepts(x["between"])
        and len(x["between"]) == 2
        and _T.accepts(x.get("t", 0.5))
    )


_T = number(-10.0, 10.0)  # between = [a, b]: a + t (b - a)
_JOINT_SPEC = Value(
    "a source joint name, { mean = [names] } or { between = [a, b], t = a number in [-10, 10] }",
    _joint_spec,
)
SKELETON_SCHEMA = Table(
    keys={
        "name": STRING,
        "description": STRING,
        "detect": STRINGS,
        "reject": STRINGS,
        "unit_scale": Value(
            "a number in [1e-06, 1e+06] or 'auto'",
            lambda x: x == "auto" or number(1e-6, 1e6).accepts(x),
        ),
        "up_axis": one_of("y", "z"),
        "skip_first_frames": integer(0, checks.MAX_FRAMES),
        "fps_overrides": Table(values=number(*checks.FPS_RANGE, "frames per second")),
        "root_position_relative": BOOLEAN,
        "joints": Table(
            keys={j: _JOINT_SPEC for j in CANONICAL_JOINTS}, required=tuple(CANONICAL_JOINTS)
        ),
        "detail": Table(keys={j: _JOINT_SPEC for j in DETAIL_JOINTS}),
    },
    required=("name", "joints"),
)
"""A skeleton-family preset (presets/skeletons/NAME.toml), fields as :class:`SkeletonPreset`."""


def load_skeleton_presets(folder: Path | None = None) -> dict[str, SkeletonPreset]:
    """All skeleton presets in ``folder`` (default presets/skeletons), by name."""
    folder = Path(folder) if folder else PRESET_DIR
    presets = {}
    for path in sorted(folder.glob("*.toml")):
        d = load_preset(path, SKELETON_SCHEMA, "skeleton preset")
        presets[d["name"]] = SkeletonPreset(
            name=d["name"],
            description=d.get("description", ""),
            detect=tuple(d.get("detect", ())),
            reject=tuple(d.get("reject", ())),
            joints=dict(d["joints"]),
            unit_scale=d.get("unit_scale", "auto"),
            up_axis=d.get("up_axis", "y"),
            skip_first_frames=d.get("skip_first_frames", 0),
            fps_overrides=dict(d.get("fps_overrides", {})),
            root_position_relative=d.get("root_position_relative", False),
            detail=dict(d.get("detail", {})),
        )
    return presets


def strip_namespace(name: str) -> str:
    """'mixamorig:Hips' -> 'Hips': rig namespaces do not matter for matching."""
    return name.rsplit(":", 1)[-1]


def detect_preset(joint_names, presets: dict[str, SkeletonPreset]) -> SkeletonPreset:
    """The preset whose detection joints are all present (most specific wins)."""
    names = {strip_namespace(n) for n in joint_names}
    fits = [
        p
        for p in presets.values()
        if p.detect
        and set(p.detect) <= names
        and not (set(p.reject) & names)
        and p.source_joints() <= names
    ]
    if not fits:
        shown = sorted(names)[:12]
        raise InputError(
            f"expected a skeleton of a known family ({', '.join(sorted(presets))}), got joints "
            f"{shown}{' ...' if len(names) > 12 else ''}; add a preset in presets/skeletons/"
        )
    return max(fits, key=lambda p: len(p.detect))


def zup_from_yup(points: np.ndarray) -> np.ndarray:
    """Y-up (x, y, z) to Z-up (x, -z, y); a BVH character facing +Z then faces -Y."""
    p = np.asarray(points, dtype=np.float64)
    return np.stack([p[..., 0], -p[..., 2], p[..., 1]], axis=-1)


# Z up -> Y up is a rotation of -90 degrees about X: (x, y, z) -> (x, z, -y).
_YUP_FROM_ZUP = np.array([np.cos(-np.pi / 4), np.sin(-np.pi / 4), 0.0, 0.0])


def yup_from_zup(points: np.ndarray) -> np.ndarray:
    """Z-up (x, y, z) to Y-up (x, z, -y), the inverse of ``zup_from_yup``."""
    p = np.asarray(points, dtype=np.float64)
    return np.stack([p[..., 0], p[..., 2], -p[..., 1]], axis=-1)


def motion_yup_from_zup(motion: Motion) -> Motion:
    """The same motion expressed with Y up (for BVH files): every frame conjugated."""
    from ..body import quaternion as quat
    from ..body.skeleton import Skeleton

    c = _YUP_FROM_ZUP
    rot = quat.multiply(quat.multiply(c, motion.rotations), quat.conjugate(c))
    skel = Skeleton(
        motion.skeleton.names, motion.skeleton.parents, yup_from_zup(motion.skeleton.offsets)
    )
    return Motion(
        skel, rot, yup_from_zup(motion.translations), motion.fps, motion.name, dict(motion.meta)
    )


def read_source(path: Path, root_position_relative: bool = False) -> Motion:
    """Read a BVH, AMC (on its ASF) or DeepMimic JSON motion in its own units and axes."""
    return _source_motion(_read_raw(Path(path)), root_position_relative)


def _read_raw(path: Path) -> BvhFile | Motion:
    """A BVH file as read (channels not yet turned into rotations), an AMC or DeepMimic file's
    Motion."""
    if path.suffix.lower() == ".bvh":
        return read_bvh(path)
    if path.suffix.lower() == ".amc":  # ASF/AMC hook: the ASF is found beside the AMC
        return read_amc(path)
    from .deepmimic import read_deepmimic

    return read_deepmimic(path)


def _source_motion(raw: BvhFile | Motion, root_position_relative: bool, keep=None) -> Motion:
    """The Motion of a ``_read_raw`` result; for a BVH file only the joints whose names (without
    namespace) are in ``keep`` and their ancestors when ``keep`` is given."""
    if isinstance(raw, Motion):
        return raw
    if keep is not None:
        raw = raw.subset([n for n in raw.skeleton.names if strip_namespace(n) in keep])
    return motion_from_bvh(raw, add_offsets=root_position_relative)


def canonical_positions(positions: np.ndarray, joint_names, preset: SkeletonPreset) -> np.ndarray:
    """Map source joint positions (n_frames, n_src, 3) to canonical ones (n_frames, 19, 3)."""
    return _mapped_positions(positions, joint_names, preset, preset.joints, CANONICAL_JOINTS)


def detail_positions(positions: np.ndarray, joint_names, preset: SkeletonPreset) -> np.ndarray:
    """Map source joint positions (n_frames, n_src, 3) to the detail joints (n_frames, 12, 3).

    Raises InputError naming the detail joints the preset's ``[detail]`` table does not map.
    """
    require_detail(preset)
    return _mapped_positions(positions, joint_names, preset, preset.detail, DETAIL_JOINTS)


def require_detail(preset: SkeletonPreset, source: str = "") -> None:
    """Raise InputError (prefixed with ``source``, e.g. a file name) unless ``preset`` maps all
    12 detail joints: a 31-joint clip holds no invented joints, so partial detail is refused."""
    missing = [j for j in DETAIL_JOINTS if j not in preset.detail]
    if missing:
        raise InputError(
            f"{source + ': ' if source else ''}expected all {len(DETAIL_JOINTS)} detail joints "
            f"of the 31-joint skeleton, got {len(DETAIL_JOINTS) - len(missing)} in family "
            f"{preset.name}; missing {missing}"
        )


def _with_detail(
    canon: np.ndarray, positions: np.ndarray, joint_names, preset: SkeletonPreset, source: str
) -> np.ndarray:
    """Canonical positions (n_frames, 19, 3) and their source (n_frames, n_src, 3) to detailed
    positions (n_frames, 31, 3); errors name ``source``."""
    try:
        extra = detail_positions(positions, joint_names, preset)
    except InputError as e:
        raise InputError(f"{source}: {e}") from None
    full = np.empty((canon.shape[0], len(DETAILED_JOINTS), 3))
    full[:, CANONICAL_INDEX] = canon
    full[:, DETAIL_INDEX] = extra
    return full


def _mapped_positions(
    positions: np.ndarray, joint_names, preset: SkeletonPreset, specs: dict, targets
) -> np.ndarray:
    """Positions (n_frames, len(targets), 3) of the ``targets`` joints by their ``specs``."""
    index = {strip_namespace(n): i for i, n in enumerate(joint_names)}

    def at(name: str) -> np.ndarray:
        if name not in index:
            raise InputError(f"preset {preset.name}: expected source joint {name!r}, not found")
        return positions[:, index[name]]

    out = np.empty((positions.shape[0], len(targets), 3))
    for j, canon in enumerate(targets):
        spec = specs[canon]
        if isinstance(spec, str):
            out[:, j] = at(spec)
        elif "between" in spec:
            a, b = spec["between"]
            t = float(spec.get("t", 0.5))
            out[:, j] = (1.0 - t) * at(a) + t * at(b)
        elif "mean" in spec:
            out[:, j] = np.mean([at(n) for n in spec["mean"]], axis=0)
        else:
            raise InputError(
                f"preset {preset.name}: joint {canon} expects a name, "
                f"'between' or 'mean', got {spec}"
            )
    return out


def detect_unit_scale(canon_positions: np.ndarray) -> float:
    """Metres per file unit, from the median hip-to-ankle length (n_frames, 19, 3)."""
    j = {n: i for i, n in enumerate(CANONICAL_JOINTS)}
    p = canon_positions
    leg = np.median(
        np.linalg.norm(p[:, j["left_knee"]] - p[:, j["left_hip"]], axis=-1)
        + np.linalg.norm(p[:, j["left_ankle"]] - p[:, j["left_knee"]], axis=-1)
    )
    if not np.isfinite(leg) or leg <= 0:
        raise InputError(f"expected a leg of positive length to detect units, got {leg}")
    ratios = {k: abs(np.log(leg * s / TYPICAL_LEG_M)) for k, s in UNIT_CANDIDATES.items()}
    best = min(ratios, key=ratios.get)
    if ratios[best] < np.log(1.35):
        return UNIT_CANDIDATES[best]
    return TYPICAL_LEG_M / leg  # an unusual unit: scale to a typical adult


def nominal_fps(fps: float) -> float:
    """The whole frame rate a rounded frame time stands for (0.008333 s -> 120, not 120.0048).

    Without this a 30 fps file loaded at 30 fps drifts: frames blend with their neighbours and
    the last one is lost. Rates further than 1e-4 (relative) from a whole number stay as given.
    """
    whole = round(fps)
    return float(whole) if whole > 0 and abs(fps - whole) <= 1e-4 * whole else float(fps)


def resample_positions(positions: np.ndarray, fps_in: float, fps_out: float) -> np.ndarray:
    """Linear resampling of (n_frames, n_joints, 3) positions from fps_in to fps_out.

    Both rates must lie in ``checks.FPS_RANGE`` (1 to 1000 frames per second) and the result
    may hold at most ``checks.MAX_FRAMES`` frames: a source "frame time" of 100 s would
    otherwise turn 40 frames into 117,000.
    """
    n = positions.shape[0]
    if n == 0:
        raise InputError("expected at least one frame to resample, got 0")
    fps_in = fps_number(fps_in, "the source frame rate")
    fps_out = fps_number(fps_out, "the frame rate to resample to")
    if abs(fps_in - fps_out) < 1e-9:
        return positions.copy()
    duration = (n - 1) / fps_in
    n_out = int(np.floor(duration * fps_out + 1e-6)) + 1
    if n_out > MAX_FRAMES:
        raise InputError(
            f"expected at most {MAX_FRAMES} frames after resampling, got {n_out} ({n} frames "
            f"from {fps_in:g} to {fps_out:g} frames per second)"
        )
    t = np.arange(n_out) * (fps_in / fps_out)
    i0 = np.clip(np.floor(t).astype(int), 0, n - 1)
    i1 = np.minimum(i0 + 1, n - 1)
    w = (t - i0)[:, None, None]
    return (1.0 - w) * positions[i0] + w * positions[i1]


def clip_info(path: Path) -> dict:
    """Clip id, subject and label of a file: from a MANIFEST.tsv above it, else its name.

    CMU trials ("02_01") share one clip id across families, so holding out a clip holds out all
    of its conversions.
    """
    path = Path(path).resolve()
    info = {"clip_id": path.stem, "subject": "", "label": "", "path": str(path)}
    m = _CMU_TRIAL.match(path.stem)
    if m:
        info["clip_id"] = f"cmu_{int(m.group(1)):02d}_{int(m.group(2)):02d}"
        info["subject"] = f"cmu_{int(m.group(1)):02d}"
    info.update(hdm05_clip_info(path))  # ASF/AMC hook: HDM_<actor>_<class>_<take>_<fps>
    row = _manifest_row(path)
    if row:
        info["subject"] = row.get("subject") or info["subject"]
        info["label"] = row.get("motion_description", "")
    if not info["subject"]:
        stem = path.stem
        info["subject"] = stem.rsplit("_subject", 1)[-1] if "_subject" in stem else stem
    return info


_MANIFESTS: dict[Path, dict] = {}


def _manifest_row(path: Path) -> dict | None:
    for parent in path.parents:
        manifest = parent / "MANIFEST.tsv"
        if manifest.is_file():
            if manifest not in _MANIFESTS:
                with open(manifest, newline="", encoding="utf-8") as f:
                    rows = csv.DictReader(f, delimiter="\t")
                    _MANIFESTS[manifest] = {r["relative_path"]: r for r in rows}
            return _MANIFESTS[manifest].get(path.relative_to(parent).as_posix())
    return None


def load_clip(
    path: Path,
    fps: float = 30.0,
    presets: dict[str, SkeletonPreset] | None = None,
    preset: str | None = None,
    detail: bool = False,
) -> CanonicalClip | DetailedClip:
    """Read one MoCap file and convert it to a canonical clip at ``fps``.

    With ``detail`` the clip is on the 31-joint detailed skeleton (core/body/canonical_detail.py):
    a DetailedClip whose 19 canonical joints have exactly the positions of the 19-joint load.
    Raises InputError (naming the file) for unreadable files and unknown skeletons, and with
    ``detail`` for a family whose preset does not map all 12 detail joints (no partial detail).
    """
    path = Path(path)
    presets = presets if presets is not None else load_skeleton_presets()
    raw = _read_raw(path)
    if preset is not None:
        if preset not in presets:
            raise InputError(f"expected a preset of {sorted(presets)}, got {preset!r}")
        chosen = presets[preset]
    else:
        try:
            chosen = detect_preset(raw.skeleton.names, presets)
        except InputError as e:
            raise InputError(f"{path.name}: {e}") from None
    if detail:
        require_detail(chosen, path.name)
    # Only the joints the preset reads: the rest (fingers, face, twist bones) cannot change them.
    motion = _source_motion(raw, chosen.root_position_relative, chosen.source_joints(detail))
    src_fps = nominal_fps(motion.fps)
    for pattern, value in chosen.fps_overrides.items():
        if fnmatch.fnmatch(path.name, pattern):
            src_fps = float(value)
    positions = motion.positions()[chosen.skip_first_frames :]
    if positions.shape[0] < 2:
        raise InputError(f"{path.name}: expected at least 2 frames, got {positions.shape[0]}")
    canon = canonical_positions(positions, motion.skeleton.names, chosen)
    scale = chosen.unit_scale
    scale = detect_unit_scale(canon) if scale == "auto" else float(scale)
    if detail:
        canon = _with_detail(canon, positions, motion.skeleton.names, chosen, path.name)
    canon = canon * scale
    if chosen.up_axis == "y":
        canon = zup_from_yup(canon)
    _check_metres(canon, path.name)
    try:
        canon = resample_positions(canon, src_fps, fps)
    except InputError as e:
        raise InputError(f"{path.name}: {e}") from None
    meta = clip_info(path)
    meta.update(family=chosen.name, source_fps=src_fps, unit_scale=scale)
    if detail:
        return detailed_clip_from_positions(canon, fps, name=path.stem, meta=meta)
    return canonical_clip_from_positions(canon, fps, name=path.stem, meta=meta)


def _check_metres(canon: np.ndarray, name: str) -> None:
    """InputError naming the file unless its joints (n_frames, n_joints, 3) are finite, within
    ``checks.MAX_METRES`` of the origin and ``MAX_BODY_M`` of the pelvis: an End Site offset of
    1e20 would otherwise put knowledge-base poses at 1e18 m."""
    finite_array(canon, f"{name}: joint positions", MAX_METRES, "m")
    reach = np.linalg.norm(canon - canon[:, :1], axis=-1)
    far = np.argwhere(reach > MAX_BODY_M)
    if far.size:
        t, j = (int(i) for i in far[0])
        names = CANONICAL_JOINTS if canon.shape[1] == len(CANONICAL_JOINTS) else DETAILED_JOINTS
        raise InputError(
            f"{name}: expected a body, its joints within {MAX_BODY_M:g} m of the pelvis, got "
            f"{names[j]} {reach[t, j]:.3g} m away at frame {t}"
        )


def discover_mocap(paths) -> list[Path]:
    """MoCap files under ``paths`` (files or folders, recursive): BVH, AMC (their ASF
    skeletons are read with them, not listed) and DeepMimic JSON."""
    found = []
    for p in paths:
        p = Path(p)
        if not p.exists():
            raise InputError(f"expected a MoCap file or folder, got missing path {p}")
        candidates = [p] if p.is_file() else sorted(p.rglob("*"))
        for f in candidates:
            if f.suffix.lower() in (".bvh", ".amc"):  # ASF/AMC hook: .amc
                found.append(f)
            elif f.suffix.lower() in (".txt", ".json") and _looks_like_deepmimic(f):
                found.append(f)
    return found


def _looks_like_deepmimic(path: Path) -> bool:
    try:
        with open(path, encoding="utf-8", errors="replace") as f:
            head = f.read(256)
    except OSError:
        return False
    return head.lstrip().startswith("{") and '"Frames"' in head


def load_library(
    paths, fps: float = 30.0, exclude=(), detail: bool = False, workers: int = 1
) -> tuple[list[CanonicalClip] | list[DetailedClip], list]:
    """Load every clip under ``paths``; returns (clips, skipped) with skipped = [(path, reason)].

    ``exclude`` holds glob patterns matched against the file path, file name, clip id and subject;
    excluded files are listed in skipped with reason "excluded". With ``detail`` the clips are
    DetailedClips (31 joints) and files of a family without the detail are skipped, the reason
    naming the missing joints.

    ``workers`` is how many files load at once. 1, the default, loads them one after another in
    this process: safe anywhere, Blender included. More starts that many worker processes
    ("spawn": fresh interpreters, the caller is never forked), for command-line tools
    (``python -m core kb build --workers N``) and scripts whose top level is guarded by
    ``if __name__ == "__main__"``; not inside Blender, whose executable is not a Python. Clips,
    their order and the skipped list are the same for any number of workers.
    """
    if isinstance(workers, bool) or not isinstance(workers, numbers.Integral) or workers < 1:
        raise InputError(f"expected workers a whole number >= 1, got {workers!r}")
    presets = load_skeleton_presets()
    files = discover_mocap(paths)
    outcomes = [(None, "excluded")] * len(files)  # (clip or None, reason) per file
    todo = []
    for i, f in enumerate(files):
        try:
            if not _excluded(f, exclude):
                todo.append(i)
        except Exception as e:  # e.g. an unreadable MANIFEST.tsv: this file is skipped, not all
            outcomes[i] = (None, _failure(f, e))
    loaded = _load_files([files[i] for i in todo], fps, detail, presets, int(workers))
    for i, outcome in zip(todo, loaded, strict=True):
        outcomes[i] = outcome
    clips, skipped = [], []
    for f, (clip, reason) in zip(files, outcomes, strict=True):
        if clip is None:
            skipped.append((str(f), reason))
        else:
            clips.append(clip)
    return clips, skipped


def _excluded(path: Path, exclude) -> bool:
    info = clip_info(path)
    keys = (str(path), path.name, path.stem, info["clip_id"], info["subject"])
    return any(fnmatch.fnmatch(k, pat) for pat in exclude for k in keys)


def _load_outcome(path: Path, fps: float, detail: bool, presets: dict) -> tuple:
    """(clip, "") for a clip that loads, (None, the reason) for a file load_clip refuses or fails
    on: one bad file skips that file, the library still loads."""
    try:
        return load_clip(path, fps=fps, presets=presets, detail=detail), ""
    except InputError as e:
        return None, str(e)
    except Exception as e:  # a reader's bug or MemoryError: reported with the file, not raised
        return None, _failure(path, e)


def _size(path: Path) -> int:
    try:
        return path.stat().st_size
    except OSError:  # a broken link or an unreadable path: load_clip says why, in its worker
        return 0


def _failure(path: Path, e: Exception) -> str:
    """One line: the file, the exception's type and message."""
    text = " ".join(str(e).split())
    return f"{Path(path).name}: failed to load ({type(e).__name__}: {text[:300]})"


def _load_files(files: list[Path], fps: float, detail: bool, presets: dict, workers: int) -> list:
    """``_load_outcome`` of each file, in order; by ``workers`` spawned processes if > 1."""
    if workers == 1 or len(files) < 2:
        return [_load_outcome(f, fps, detail, presets) for f in files]
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor
    from concurrent.futures.process import BrokenProcessPool

    # Largest files first, so that no long file starts last while the other workers idle.
    sizes = [_size(f) for f in files]
    order = sorted(range(len(files)), key=lambda i: -sizes[i])
    context = multiprocessing.get_context("spawn")
    pool = ProcessPoolExecutor(min(workers, len(files)), mp_context=context)
    try:
        futures = {i: pool.submit(_load_outcome, files[i], fps, detail, presets) for i in order}
        return [futures[i].result() for i in range(len(files))]
    except BrokenProcessPool as e:
        raise RuntimeError(
            f"expected {workers} MoCap loading processes to run, got them stopped abruptly: a "
            "script run without 'if __name__ == \"__main__\":' re-runs in every worker (or "
            "memory ran out); load with workers=1"
        ) from e
    finally:
        pool.shutdown(wait=True, cancel_futures=True)
