"""The knowledge base: normalised 3D poses of a MoCap library and their 2D projections.

Seed ch. 4.3, 6.3 and 7.4.1. Every canonical clip becomes a run of *normalised poses* (root at the
origin, heading removed, joint angles re-posed on one average skeleton); every pose is projected
by a grid of virtual orthographic cameras and the projected feature joints are normalised
(``projection.normalize_2d``) into the 2D pose space that retrieval searches. Row ``r`` of a
feature array is pose ``r // n_cameras`` seen by camera ``r % n_cameras``, so no per-row index is
stored.

On disk a knowledge base is a folder of ``.npy`` arrays plus ``meta.json``; loading memory-maps
the arrays, so it takes milliseconds whatever the library size.
"""

import hashlib
import json
import os
import shutil
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from ..body import quaternion as quat
from ..body.canonical import (
    CANONICAL_JOINTS,
    CANONICAL_PARENTS,
    MIRROR_INDEX,
    CanonicalClip,
    symmetric_offsets,
)
from ..body.projection import NORMALISATIONS, camera_axes, camera_grid, normalize_2d
from ..body.skeleton import forward_kinematics
from ..errors import InputError
from ..parallel import usable_cores
from . import kb_files
from .features import load_feature_sets

FORMAT = "pose_from_video.kb/1"
_CHUNK_POSES = 2048  # poses per projection chunk (F5 x 252 cameras: 20 MB float32)


def check_grid_settings(normalisation: str, fps: float) -> None:
    """InputError unless ``normalisation`` is one of ``NORMALISATIONS`` and ``fps`` positive (the
    settings every knowledge base, human or quadruped, is built with)."""
    if normalisation not in NORMALISATIONS:
        raise InputError(f"expected a normalisation of {NORMALISATIONS}, got {normalisation!r}")
    if not fps > 0:
        raise InputError(f"expected a positive knowledge-base frame rate, got {fps}")


@dataclass(frozen=True)
class KBSettings:
    """Everything that changes the content of a knowledge base (part of its cache key)."""

    fps: float = 30.0
    az_step: float = 10.0
    el_step: float = 15.0
    el_max: float = 90.0
    features: tuple[str, ...] = ("F5",)
    mirror: bool = False
    exclude: tuple[str, ...] = ()
    normalisation: str = "rms"

    def __post_init__(self) -> None:
        check_grid_settings(self.normalisation, self.fps)
        object.__setattr__(self, "features", tuple(self.features))
        object.__setattr__(self, "exclude", tuple(self.exclude))


@dataclass(frozen=True, eq=False)
class KnowledgeBase:
    """Normalised poses (N), cameras (C) and 2D features (N*C rows per feature set).

    positions: (N, 19, 3) float32 metres, root-relative, heading removed, Z up.
    rotations: (N, 19, 4) float32 local w-x-y-z quaternions on ``offsets``.
    offsets: (19, 3) the average (symmetric) canonical skeleton.
    clip_of_pose, frame_of_pose: (N,) int32.
    cameras: (C, 2) azimuth, elevation in degrees.
    features: name -> (N*C, 2 * len(feature_joints[name])) float32.
    headings: (N,) float32 radians in (-pi, pi], the heading (twist about Z) each pose had in
        its clip before it was removed; None for a knowledge base saved without them. The
        motion windows turn a clip's other frames by their heading change.
    """

    joint_names: tuple[str, ...]
    parents: np.ndarray
    offsets: np.ndarray
    positions: np.ndarray
    rotations: np.ndarray
    clip_of_pose: np.ndarray
    frame_of_pose: np.ndarray
    clips: list
    cameras: np.ndarray
    feature_joints: dict
    features: dict
    normalisation: str
    settings: KBSettings
    meta: dict = field(default_factory=dict)
    headings: np.ndarray | None = None

    @property
    def n_poses(self) -> int:
        return self.positions.shape[0]

    @property
    def n_cameras(self) -> int:
        return self.cameras.shape[0]

    def joint_indices(self, names) -> np.ndarray:
        try:
            return np.array([self.joint_names.index(n) for n in names], dtype=np.int64)
        except ValueError:
            unknown = [n for n in names if n not in self.joint_names]
            raise InputError(
                f"expected joints of {list(self.joint_names)}, got unknown {unknown}"
            ) from None

    def pose_rows(self, clip: int) -> np.ndarray:
        """Pose indices (n_frames,) of clip number ``clip``."""
        c = self.clips[clip]
        return np.arange(c["first_pose"], c["first_pose"] + c["n_frames"])

    def poses_by_family(self) -> dict[str, int]:
        """Poses per skeleton family of the source files (``cgspeed_daz``, ``hdm05_asf``, ...),
        mirrored clips counted with their family."""
        counts: dict[str, int] = {}
        for c in self.clips:
            family = c.get("family") or "unknown"
            counts[family] = counts.get(family, 0) + int(c["n_frames"])
        return dict(sorted(counts.items()))

    def info(self) -> dict:
        """Summary for ``kb info``: sizes, feature sets, joints, bytes."""
        arrays = [self.positions, self.rotations, self.clip_of_pose, self.frame_of_pose]
        arrays += list(self.features.values())
        return {
            "format": FORMAT,
            "n_poses": self.n_poses,
            "n_cameras": self.n_cameras,
            "n_rows": self.n_poses * self.n_cameras,
            "n_clips": len(self.clips),
            "poses_by_family": self.poses_by_family(),
            "feature_sets": {k: list(v) for k, v in self.feature_joints.items()},
            "joint_names": list(self.joint_names),
            "normalisation": self.normalisation,
            "settings": _jsonable(asdict(self.settings)),
            "bytes_in_memory": int(sum(a.nbytes for a in arrays)),
            "bytes_on_disk": int(self.meta.get("bytes_on_disk", 0)),
        }


def _jsonable(d: dict) -> dict:
    return {k: list(v) if isinstance(v, tuple) else v for k, v in d.items()}


def average_offsets(clips: list[CanonicalClip]) -> np.ndarray:
    """Frame-weighted mean of the clips' canonical bone vectors, left/right symmetric (19, 3)."""
    if not clips:
        raise InputError("expected at least one MoCap clip, got none")
    w = np.array([c.n_frames for c in clips], dtype=np.float64)
    mean = np.einsum("c,cjk->jk", w / w.sum(), np.stack([c.offsets for c in clips]))
    return symmetric_offsets(mean)


def normalise_rotations(local_rotations: np.ndarray) -> np.ndarray:
    """Remove the root's heading (twist about Z) from local rotations (n, 19, 4)."""
    q = np.array(local_rotations, dtype=np.float64)
    yaw = root_headings(q)
    unyaw = quat.from_axis_angle(np.array([0.0, 0.0, 1.0]), -yaw)
    q[:, 0] = quat.multiply(unyaw, q[:, 0])
    return q


def root_headings(local_rotations: np.ndarray) -> np.ndarray:
    """(n,) radians in (-pi, pi]: the root's heading (twist about Z) of local rotations
    (n, 19, 4), what ``normalise_rotations`` removes."""
    yaw = quat.yaw_about_z(np.asarray(local_rotations, dtype=np.float64)[:, 0])
    return np.pi - np.mod(np.pi - yaw, 2.0 * np.pi)


def mirror_rotations(local_rotations: np.ndarray) -> np.ndarray:
    """Reflect poses across the X = 0 plane: swap left/right, (w, x, y, z) -> (w, x, -y, -z)."""
    q = np.asarray(local_rotations)[:, MIRROR_INDEX].copy()
    q[..., 2:] *= -1.0
    return q


def normalised_positions(rotations: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    """Root-relative FK positions (n, 19, 3) of normalised rotations on ``offsets``."""
    tra = np.broadcast_to(offsets, rotations.shape[:-1] + (3,)).copy()
    tra[:, 0] = 0.0
    return forward_kinematics(CANONICAL_PARENTS, rotations, tra)[0]


def project_features(
    positions: np.ndarray,
    joint_idx: np.ndarray,
    cameras: np.ndarray,
    normalisation: str,
    workers: int | None = None,
) -> np.ndarray:
    """Normalised 2D features of poses seen by every camera, pose-major.

    Parameters
    ----------
    positions : (n, 19, 3) root-relative normalised poses.
    joint_idx : (F,) the feature set's joints.
    cameras : (C, 2) azimuth, elevation in degrees.
    normalisation : a ``projection.normalize_2d`` mode.
    workers : threads over chunks of poses (default: the usable cores; numpy releases the GIL).

    Returns
    -------
    (n * C, 2F) float32, row ``p * C + c`` = pose p seen by camera c, flattened (x0, y0, x1, ...).
    Orthographic projection is linear, so "rms" and "centre" centre the joints in 3D before
    projecting (the same as centring each projection) and project one chunk with one matrix
    product; float32 throughout, like the stored result.
    """
    if normalisation not in NORMALISATIONS:
        raise InputError(f"expected a normalisation of {NORMALISATIONS}, got {normalisation!r}")
    n, c, f = positions.shape[0], cameras.shape[0], len(joint_idx)
    out = np.empty((n, c, f, 2), dtype=np.float32)
    axes = camera_axes(cameras[:, 0], cameras[:, 1]).reshape(2 * c, 3).T.astype(np.float32)

    def fill(start: int) -> None:
        stop = min(start + _CHUNK_POSES, n)
        pts = positions[start:stop, joint_idx].astype(np.float32)
        if normalisation != "height":
            pts = pts - pts.mean(axis=1, keepdims=True)
        proj = (pts.reshape(-1, 3) @ axes).reshape(stop - start, f, c, 2).transpose(0, 2, 1, 3)
        if normalisation == "rms":
            rms = np.sqrt(np.einsum("mcfd,mcfd->mc", proj, proj) / f)
            np.multiply(proj, 1.0 / np.maximum(rms, 1e-9)[..., None, None], out=out[start:stop])
        elif normalisation == "centre":
            out[start:stop] = proj
        else:
            out[start:stop] = normalize_2d(proj, normalisation)

    with ThreadPoolExecutor(max(1, int(workers or usable_cores()))) as pool:
        list(pool.map(fill, range(0, n, _CHUNK_POSES)))
    return out.reshape(n * c, 2 * f)


def build_knowledge_base(
    clips: list[CanonicalClip],
    settings: KBSettings,
    feature_sets: dict[str, tuple[str, ...]] | None = None,
    progress=None,
) -> KnowledgeBase:
    """Build the knowledge base of ``clips`` (already at ``settings.fps``).

    progress: optional callable(fraction: float, message: str); it may raise to cancel.
    """
    if not clips:
        raise InputError("expected at least one MoCap clip for the knowledge base, got none")
    if feature_sets is None:
        feature_sets = load_feature_sets()
    unknown = [f for f in settings.features if f not in feature_sets]
    if unknown:
        raise InputError(f"expected feature sets of {sorted(feature_sets)}, got {unknown}")
    offsets = average_offsets(clips)
    rotations, headings, clip_rows, clip_of, frame_of = _normalised_clips(
        clips, settings.mirror, progress
    )
    positions = normalised_positions(rotations, offsets)
    cameras = camera_grid(settings.az_step, settings.el_step, settings.el_max)
    joints = {name: tuple(feature_sets[name]) for name in settings.features}
    features = {}
    for i, name in enumerate(settings.features):
        idx = np.array([CANONICAL_JOINTS.index(j) for j in joints[name]])
        features[name] = project_features(positions, idx, cameras, settings.normalisation)
        if progress:
            progress(0.3 + 0.7 * (i + 1) / len(settings.features), f"projected {name}")
    return KnowledgeBase(
        joint_names=CANONICAL_JOINTS,
        parents=CANONICAL_PARENTS.copy(),
        offsets=offsets,
        positions=positions.astype(np.float32),
        rotations=rotations.astype(np.float32),
        clip_of_pose=clip_of,
        frame_of_pose=frame_of,
        clips=clip_rows,
        cameras=cameras,
        feature_joints=joints,
        features=features,
        normalisation=settings.normalisation,
        settings=settings,
        headings=headings.astype(np.float32),
    )


def _normalised_clips(clips: list[CanonicalClip], mirror: bool, progress=None):
    """Every clip's normalised rotations, and with ``mirror`` its mirror image after it.

    Returns
    -------
    rotations : (N, 19, 4) float64, the clips' poses in order.
    headings : (N,) float64 radians, the heading each pose had (negated in a mirror image).
    clips : one dict per clip (and mirrored clip): name, clip_id, subject, label, family, path,
        mirrored, first_pose, n_frames, source_index.
    clip_of_pose, frame_of_pose : (N,) int32.
    """
    rot_parts, yaw_parts, clip_rows, clip_of, frame_of = [], [], [], [], []
    first = 0
    variants = [False, True] if mirror else [False]
    for ci, clip in enumerate(clips):
        local = clip.local_rotations()
        base, yaw = normalise_rotations(local), root_headings(local)
        for mirrored in variants:
            rot = mirror_rotations(base) if mirrored else base
            rot_parts.append(rot)
            # the mirror across X = 0 turns the other way: (w, x, y, z) -> (w, x, -y, -z)
            yaw_parts.append(-yaw if mirrored else yaw)
            n = rot.shape[0]
            clip_of.append(np.full(n, len(clip_rows), dtype=np.int32))
            frame_of.append(np.arange(n, dtype=np.int32))
            meta = clip.meta
            clip_rows.append(
                {
                    "name": clip.name + ("~mirror" if mirrored else ""),
                    "clip_id": meta.get("clip_id", clip.name),
                    "subject": meta.get("subject", ""),
                    "label": meta.get("label", ""),
                    "family": meta.get("family", ""),
                    "path": meta.get("path", ""),
                    "mirrored": mirrored,
                    "first_pose": first,
                    "n_frames": n,
                    "source_index": ci,
                }
            )
            first += n
        if progress:
            progress(0.3 * (ci + 1) / len(clips), f"normalised {clip.name}")
    return (
        np.concatenate(rot_parts),
        np.concatenate(yaw_parts),
        clip_rows,
        np.concatenate(clip_of),
        np.concatenate(frame_of),
    )


_ARRAYS = ("offsets", "positions", "rotations", "clip_of_pose", "frame_of_pose", "cameras")


def save_knowledge_base(kb: KnowledgeBase, folder: Path, inputs_digest: str = "") -> int:
    """Write ``kb`` to ``folder`` atomically (a temp folder renamed into place); returns bytes."""
    folder = Path(folder)
    folder.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=folder.name + ".", dir=folder.parent))
    try:
        for name in _ARRAYS:
            np.save(tmp / f"{name}.npy", np.ascontiguousarray(getattr(kb, name)))
        for name, arr in kb.features.items():
            np.save(tmp / f"features_{name}.npy", np.ascontiguousarray(arr))
        if kb.headings is not None:
            np.save(tmp / "headings.npy", np.ascontiguousarray(kb.headings, dtype=np.float32))
        meta = {
            "format": FORMAT,
            "joint_names": list(kb.joint_names),
            "parents": kb.parents.tolist(),
            "clips": kb.clips,
            "feature_joints": {k: list(v) for k, v in kb.feature_joints.items()},
            "normalisation": kb.normalisation,
            "settings": _jsonable(asdict(kb.settings)),
            "inputs_digest": inputs_digest,
            "created": time.strftime("%Y-%m-%dT%H:%M:%S"),
            **{
                k: v
                for k, v in kb.meta.items()
                if k not in ("bytes_on_disk", "inputs_digest", "folder")
            },
        }
        (tmp / "meta.json").write_text(json.dumps(meta, indent=1))
        size = sum(p.stat().st_size for p in tmp.iterdir())
        if folder.exists():
            shutil.rmtree(folder)
        os.replace(tmp, folder)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return size


def load_knowledge_base(folder: Path, mmap: bool = True) -> KnowledgeBase:
    """Load a saved knowledge base; arrays are memory-mapped unless ``mmap`` is False.

    Every file is checked first (``kb_files``): meta.json field by field, each array's dtype,
    shape and length against meta.json and the other arrays. Raises InputError, one line naming
    the file and the field, for a folder that is none, a corrupt or hostile meta.json, or an
    array that is missing, cut short or of another shape or dtype.
    """
    folder = Path(folder)
    meta = kb_files.read_meta(folder, FORMAT, _META_KEYS - {"inputs_digest"})
    joints = len(meta["joint_names"])
    n = sum(c["n_frames"] for c in meta["clips"])
    load = kb_files.load_array
    arrays = {
        "offsets": load(folder, "offsets", "f", (joints, 3), mmap),
        "positions": load(folder, "positions", "f", (n, joints, 3), mmap),
        "rotations": load(folder, "rotations", "f", (n, joints, 4), mmap),
        "clip_of_pose": load(folder, "clip_of_pose", "iu", (n,), mmap),
        "frame_of_pose": load(folder, "frame_of_pose", "iu", (n,), mmap),
        "cameras": load(folder, "cameras", "f", (None, 2), mmap),
    }
    n_cameras = len(arrays["cameras"])
    if not 1 <= n_cameras <= kb_files.MAX_CAMERAS:
        raise InputError(
            f"{folder / 'cameras.npy'}: expected 1 to {kb_files.MAX_CAMERAS} cameras, got "
            f"{n_cameras}"
        )
    kb_files.check_small_arrays(folder, arrays, meta["clips"])
    kb_files.check_pose_values(folder, n)
    headings = kb_files.load_headings(folder, n, mmap)
    features = {
        name: load(folder, f"features_{name}", "f", (n * n_cameras, 2 * len(js)), mmap)
        for name, js in meta["feature_joints"].items()
    }
    s = meta["settings"]
    settings = KBSettings(
        **{**s, "features": tuple(s.get("features", ())), "exclude": tuple(s.get("exclude", ()))}
    )
    size = sum(p.lstat().st_size for p in folder.iterdir())
    extra = {k: v for k, v in meta.items() if k not in _META_KEYS}
    return KnowledgeBase(
        joint_names=tuple(meta["joint_names"]),
        parents=np.asarray(meta["parents"], dtype=np.int64),
        offsets=np.asarray(arrays["offsets"]),
        positions=arrays["positions"],
        rotations=arrays["rotations"],
        clip_of_pose=arrays["clip_of_pose"],
        frame_of_pose=arrays["frame_of_pose"],
        clips=meta["clips"],
        cameras=np.asarray(arrays["cameras"]),
        feature_joints={k: tuple(v) for k, v in meta["feature_joints"].items()},
        features=features,
        normalisation=meta["normalisation"],
        settings=settings,
        meta={
            **extra,
            "inputs_digest": meta.get("inputs_digest", ""),
            "bytes_on_disk": size,
            "folder": str(folder),
        },
        headings=headings,
    )


_META_KEYS = {
    "format",
    "joint_names",
    "parents",
    "clips",
    "feature_joints",
    "normalisation",
    "settings",
    "inputs_digest",
}


def inputs_digest(files, settings: KBSettings) -> str:
    """Cache key: the files (path, size, mtime) and the settings."""
    h = hashlib.sha1()
    h.update(json.dumps(_jsonable(asdict(settings)), sort_keys=True).encode())
    for f in sorted(str(Path(p).resolve()) for p in files):
        try:
            st = os.stat(f)
        except OSError:  # a broken link or unreadable path (skipped by the load): its absence
            h.update(f"{f}|unreadable\n".encode())
            continue
        h.update(f"{f}|{st.st_size}|{st.st_mtime_ns}\n".encode())
    return h.hexdigest()


def load_or_build(mocap_paths, folder: Path, settings: KBSettings, progress=None):
    """Load the knowledge base cached in ``folder`` if its inputs and settings are unchanged
    (and it keeps the poses' headings: a cache saved before them is rebuilt once), else build
    and save it. Returns (kb, built: bool, skipped files)."""
    from ..ingest.mocap import discover_mocap, load_library

    files = discover_mocap(mocap_paths)
    digest = inputs_digest(files, settings)
    folder = Path(folder)
    if (folder / "meta.json").is_file():
        try:
            kb = load_knowledge_base(folder)
            if kb.meta.get("inputs_digest") == digest and kb.headings is not None:
                return kb, False, kb.meta.get("skipped", [])
        except InputError:
            pass  # a corrupt cache is rebuilt
    clips, skipped = load_library(mocap_paths, fps=settings.fps, exclude=settings.exclude)
    if progress:
        progress(0.0, f"loaded {len(clips)} clips")
    kb = build_knowledge_base(clips, settings, progress=progress)
    kb.meta["skipped"] = skipped
    save_knowledge_base(kb, folder, digest)
    return load_knowledge_base(folder), True, skipped
