"""The quadruped knowledge base (seed ch. 8.3): normalised marker poses and their feature sets.

Per pose (a frame of a MoCap clip, normalised by ``normalisation.normalise_poses``):

- 3D feature sets (ch. 8.3.1, Tab. 8.2) of the F5 markers (head and the four paws):
  ``F5p`` their normalised positions (m), ``F5v`` their velocities (m/s) and ``F5a`` their
  accelerations (m/s^2). Velocities and accelerations are the world-frame derivatives (central
  differences within a clip) turned into the pose's heading frame, so they keep the speed of
  travel that tells a trot from a walk (ch. 8.5.1.2) but not the direction. (N, 15) float32.
- The 2D feature set ``F5`` (ch. 8.3.2, "F5^syn"): the F5 markers projected by a grid of virtual
  orthographic cameras (``core.body.projection``; the seed's azimuth 0-10-350 x elevation 0-10-90,
  360 cameras) and normalised by ``normalize_2d`` ("rms": centred on their centroid as the seed's
  video features are, and scaled, since a video's scale is unknown). (N * C, 10) float32, row
  ``p * C + c`` = pose p seen by camera c, the layout ``core.knowledge.retrieval.Retriever``
  reads, so the human retriever and OLNG serve this knowledge base unchanged.

Not mirrored: ch. 8 does not mirror its horse data (the human knowledge base can).

On disk: a folder of ``.npy`` arrays and ``meta.json`` written atomically (a temp folder renamed
into place); ``load_or_build`` reuses it while a digest of the input files, the presets read and
the settings is unchanged.
"""

import hashlib
import json
import os
import shutil
import tempfile
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from ..body.projection import camera_grid
from ..errors import InputError
from ..knowledge.knowledge_base import check_grid_settings, project_features
from .clip import DEFAULT_FPS, QuadrupedClip
from .markers import PRESET_DIR, SOURCE_DIR, MarkerSet, load_marker_set
from .normalisation import normalise_poses, rotation_z

FORMAT = "pose_from_video.quadruped_kb/1"
FEATURES_3D = ("F5p", "F5v", "F5a")
_ARRAYS = ("positions", "clip_of_pose", "frame_of_pose", "cameras")


@dataclass(frozen=True)
class QuadrupedKBSettings:
    """Everything that changes a quadruped knowledge base (part of its cache key).

    fps: frame rate of the clips; az_step / el_step / el_max: the camera grid (degrees);
    feature_set: the marker set's feature set (F5); normalisation: ``normalize_2d`` mode;
    exclude: glob patterns of held-out files or clip ids; marker_set: the marker set's name.
    """

    fps: float = DEFAULT_FPS
    az_step: float = 10.0
    el_step: float = 10.0
    el_max: float = 90.0
    feature_set: str = "F5"
    normalisation: str = "rms"
    exclude: tuple[str, ...] = ()
    marker_set: str = "dog"

    def __post_init__(self) -> None:
        check_grid_settings(self.normalisation, self.fps)
        object.__setattr__(self, "exclude", tuple(self.exclude))


@dataclass(frozen=True, eq=False)
class QuadrupedKB:
    """Normalised marker poses (N), cameras (C) and feature sets.

    positions: (N, n_markers, 3) float32 normalised poses (metres). clip_of_pose, frame_of_pose:
    (N,) int32. clips: one dict per clip (name, clip_id, label, source, path, first_pose,
    n_frames). cameras: (C, 2) azimuth, elevation in degrees. feature_joints: {"F5": markers};
    features: {"F5": (N * C, 10)} float32 2D; features_3d: {"F5p"|"F5v"|"F5a": (N, 15)}.
    """

    marker_set: MarkerSet
    positions: np.ndarray
    clip_of_pose: np.ndarray
    frame_of_pose: np.ndarray
    clips: list
    cameras: np.ndarray
    feature_joints: dict
    features: dict
    features_3d: dict
    normalisation: str
    settings: QuadrupedKBSettings
    meta: dict = field(default_factory=dict)

    @property
    def marker_names(self) -> tuple[str, ...]:
        return self.marker_set.markers

    @property
    def n_poses(self) -> int:
        return self.positions.shape[0]

    @property
    def n_cameras(self) -> int:
        return self.cameras.shape[0]

    def pose_rows(self, clip: int) -> np.ndarray:
        """Pose indices (n_frames,) of clip number ``clip``."""
        c = self.clips[clip]
        return np.arange(c["first_pose"], c["first_pose"] + c["n_frames"])

    def labels_of_poses(self) -> np.ndarray:
        """(N,) object array: each pose's clip label."""
        labels = np.array([c["label"] for c in self.clips], dtype=object)
        return labels[np.asarray(self.clip_of_pose)]


def feature_markers(marker_set: MarkerSet, feature_set: str = "F5") -> tuple[str, ...]:
    """The markers of ``feature_set`` in ``marker_set``; InputError naming the known sets."""
    if feature_set not in marker_set.features:
        raise InputError(
            f"expected a feature set of marker set {marker_set.name!r} "
            f"{sorted(marker_set.features)}, got {feature_set!r}"
        )
    return marker_set.features[feature_set]


def features_3d(clip: QuadrupedClip, marker_set: MarkerSet, feature_set: str = "F5") -> dict:
    """The 3D feature sets of one clip.

    Returns
    -------
    {"F5p": (F, 3n) normalised positions, "F5v": (F, 3n) velocities, "F5a": (F, 3n)
    accelerations}, float64, n = the feature set's markers; derivatives in the heading frame.
    """
    _check_clip(clip, marker_set)
    idx = marker_set.index(feature_markers(marker_set, feature_set))
    norm, _, heading = normalise_poses(clip.positions, marker_set)
    world = clip.positions[:, idx]
    edge = 2 if clip.n_frames > 2 else 1
    vel = np.gradient(world, 1.0 / clip.fps, axis=0, edge_order=edge)
    acc = np.gradient(vel, 1.0 / clip.fps, axis=0, edge_order=edge)
    unturn = rotation_z(-heading)
    n = clip.n_frames
    return {
        "F5p": norm[:, idx].reshape(n, -1),
        "F5v": np.einsum("fij,fmj->fmi", unturn, vel).reshape(n, -1),
        "F5a": np.einsum("fij,fmj->fmi", unturn, acc).reshape(n, -1),
    }


def _check_clip(clip: QuadrupedClip, marker_set: MarkerSet) -> None:
    if tuple(clip.marker_names) != marker_set.markers:
        raise InputError(
            f"{clip.name}: expected the markers of set {marker_set.name!r} "
            f"{list(marker_set.markers)}, got {list(clip.marker_names)}"
        )
    bad = np.flatnonzero(~np.isfinite(clip.positions).all(axis=(1, 2)))
    if bad.size:
        raise InputError(
            f"{clip.name}: expected every marker in every frame for the knowledge base, got "
            f"missing markers in frames {bad[:5].tolist()}{' ...' if bad.size > 5 else ''}"
        )


def build_quadruped_kb(
    clips: list[QuadrupedClip], settings: QuadrupedKBSettings, marker_set: MarkerSet | None = None
) -> QuadrupedKB:
    """The knowledge base of ``clips`` (already at ``settings.fps``)."""
    if not clips:
        raise InputError("expected at least one quadruped clip for the knowledge base, got none")
    marker_set = marker_set or load_marker_set(settings.marker_set)
    off = [c.name for c in clips if abs(c.fps - settings.fps) > 1e-9]
    if off:
        raise InputError(f"expected clips at {settings.fps} fps, got other rates for {off[:5]}")
    markers = feature_markers(marker_set, settings.feature_set)
    parts, f3d, clip_of, frame_of, rows = [], {k: [] for k in FEATURES_3D}, [], [], []
    first = 0
    for ci, clip in enumerate(clips):
        feats = features_3d(clip, marker_set, settings.feature_set)
        parts.append(normalise_poses(clip.positions, marker_set)[0])
        for k in FEATURES_3D:
            f3d[k].append(feats[k])
        clip_of.append(np.full(clip.n_frames, ci, dtype=np.int32))
        frame_of.append(np.arange(clip.n_frames, dtype=np.int32))
        meta = clip.meta
        rows.append(
            {
                "name": clip.name,
                "clip_id": meta.get("clip_id", clip.name),
                "label": meta.get("label", ""),
                "source": meta.get("source", ""),
                "path": meta.get("path", ""),
                "first_pose": first,
                "n_frames": clip.n_frames,
            }
        )
        first += clip.n_frames
    positions = np.concatenate(parts)
    cameras = camera_grid(settings.az_step, settings.el_step, settings.el_max)
    idx = marker_set.index(markers)
    return QuadrupedKB(
        marker_set=marker_set,
        positions=positions.astype(np.float32),
        clip_of_pose=np.concatenate(clip_of),
        frame_of_pose=np.concatenate(frame_of),
        clips=rows,
        cameras=cameras,
        feature_joints={settings.feature_set: markers},
        features={
            settings.feature_set: project_features(positions, idx, cameras, settings.normalisation)
        },
        features_3d={k: np.concatenate(v).astype(np.float32) for k, v in f3d.items()},
        normalisation=settings.normalisation,
        settings=settings,
    )


def save_quadruped_kb(kb: QuadrupedKB, folder: str | Path, inputs_digest: str = "") -> int:
    """Write ``kb`` to ``folder`` atomically (a temp folder renamed into place); returns bytes."""
    folder = Path(folder)
    folder.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=folder.name + ".", dir=folder.parent))
    try:
        for name in _ARRAYS:
            np.save(tmp / f"{name}.npy", np.ascontiguousarray(getattr(kb, name)))
        for name, arr in kb.features.items():
            np.save(tmp / f"features_{name}.npy", np.ascontiguousarray(arr))
        for name, arr in kb.features_3d.items():
            np.save(tmp / f"features3d_{name}.npy", np.ascontiguousarray(arr))
        meta = {
            "format": FORMAT,
            "species": kb.marker_set.name,
            "marker_set": kb.marker_set.path or kb.marker_set.name,
            "marker_names": list(kb.marker_names),
            "clips": kb.clips,
            "feature_joints": {k: list(v) for k, v in kb.feature_joints.items()},
            "features_3d": list(kb.features_3d),
            "normalisation": kb.normalisation,
            "settings": _jsonable(asdict(kb.settings)),
            "inputs_digest": inputs_digest,
            "created": time.strftime("%Y-%m-%dT%H:%M:%S"),
            "skipped": kb.meta.get("skipped", []),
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


def _jsonable(d: dict) -> dict:
    return {k: list(v) if isinstance(v, tuple) else v for k, v in d.items()}


def load_quadruped_kb(folder: str | Path, mmap: bool = True) -> QuadrupedKB:
    """Load a saved quadruped knowledge base; arrays are memory-mapped unless ``mmap`` is False."""
    folder = Path(folder)
    meta_path = folder / "meta.json"
    try:
        meta = json.loads(meta_path.read_text())
    except FileNotFoundError:
        raise InputError(
            f"expected a quadruped knowledge-base folder with meta.json, got {folder}"
        ) from None
    except json.JSONDecodeError as e:
        raise InputError(f"{meta_path}: expected JSON, got {e}") from None
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        got = meta.get("format") if isinstance(meta, dict) else type(meta).__name__
        raise InputError(f"{meta_path}: expected format {FORMAT!r}, got {got!r}")
    mode = "r" if mmap else None
    try:
        arrays = {n: np.load(folder / f"{n}.npy", mmap_mode=mode) for n in _ARRAYS}
        features = {
            n: np.load(folder / f"features_{n}.npy", mmap_mode=mode) for n in meta["feature_joints"]
        }
        f3d = {n: np.load(folder / f"features3d_{n}.npy", mmap_mode=mode) for n in FEATURES_3D}
        s = meta["settings"]
        settings = QuadrupedKBSettings(**{**s, "exclude": tuple(s["exclude"])})
        marker_set = load_marker_set(meta["marker_set"])
    except (OSError, ValueError, KeyError, TypeError) as e:
        raise InputError(
            f"{folder}: quadruped knowledge base is incomplete or corrupt ({e})"
        ) from None
    if list(marker_set.markers) != meta["marker_names"]:
        raise InputError(
            f"{meta_path}: expected the markers of set {marker_set.name!r}, got "
            f"{meta['marker_names']}"
        )
    return QuadrupedKB(
        marker_set=marker_set,
        positions=arrays["positions"],
        clip_of_pose=arrays["clip_of_pose"],
        frame_of_pose=arrays["frame_of_pose"],
        clips=meta["clips"],
        cameras=np.asarray(arrays["cameras"]),
        feature_joints={k: tuple(v) for k, v in meta["feature_joints"].items()},
        features=features,
        features_3d=f3d,
        normalisation=meta["normalisation"],
        settings=settings,
        meta={
            "inputs_digest": meta.get("inputs_digest", ""),
            "skipped": meta.get("skipped", []),
            "folder": str(folder),
        },
    )


def inputs_digest(files, settings: QuadrupedKBSettings, presets=()) -> str:
    """Cache key: the settings, the input files (path, size, mtime) and the preset files' bytes."""
    h = hashlib.sha1()
    h.update(json.dumps(_jsonable(asdict(settings)), sort_keys=True).encode())
    for f in sorted(str(Path(p).resolve()) for p in files):
        st = os.stat(f)
        h.update(f"{f}|{st.st_size}|{st.st_mtime_ns}\n".encode())
    for p in sorted(str(p) for p in presets):
        h.update(Path(p).read_bytes())
    return h.hexdigest()


def load_or_build(paths, folder: str | Path, settings: QuadrupedKBSettings):
    """The knowledge base cached in ``folder`` if its digest matches, else built and saved.

    Parameters
    ----------
    paths : quadruped files or folders (``readers.discover_quadruped``).
    folder : the cache folder (its own, beside the human knowledge base's).
    settings : the knowledge base's settings; ``exclude`` holds out files and clip ids.

    Returns
    -------
    (kb, built: bool)
    """
    from .readers import discover_quadruped, load_quadruped_library

    files = discover_quadruped(paths)
    presets = [PRESET_DIR / f"{settings.marker_set}.toml", *sorted(SOURCE_DIR.glob("*.toml"))]
    digest = inputs_digest(files, settings, [p for p in presets if p.is_file()])
    folder = Path(folder)
    if (folder / "meta.json").is_file():
        try:
            kb = load_quadruped_kb(folder)
            if kb.meta.get("inputs_digest") == digest:
                return kb, False
        except InputError:
            pass  # a corrupt cache is rebuilt
    clips, skipped = load_quadruped_library(paths, fps=settings.fps, exclude=settings.exclude)
    kb = build_quadruped_kb(clips, settings)
    kb.meta["skipped"] = skipped
    save_quadruped_kb(kb, folder, digest)
    return load_quadruped_kb(folder), True
