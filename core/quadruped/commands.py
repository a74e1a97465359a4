"""The quadruped side of the command line (``core.cli`` parses; these do the work).

- ``kb build --species dog --mocap DIR --out KB``: :func:`build_kb`, cached as the human
  knowledge base is (``knowledge_base.load_or_build``: rebuilt only when the files, the presets or
  the settings change), in its own folder whose ``meta.json`` says the species;
- ``synth --species dog --bvh CLIP``: :func:`synth_tracks`, a clip's normalised marker poses seen
  by one orthographic camera, written as a ``"marker_set": "dog"`` track file;
- ``solve video --kb DOG_KB``: :func:`solve_tracks`, the species taken from the knowledge base,
  the file's key frames and known 3D poses used (``video.solve_video``), normalised and world
  poses and the root trajectory written (:func:`result_arrays`); a track file of another marker
  set, one without the feature markers or a wrong known pose is refused in one line;
- ``evaluate video --kb DOG_KB --clips ...``: :func:`evaluate_clips`, the ch. 8 protocol
  (``evaluation.evaluate_quadruped``) on held-out clips, solve against the naive baseline.

:func:`kb_species` tells a knowledge-base folder's species ("human" for the human one) from its
``meta.json`` without loading it, so each command can pick its path.
"""

import json
import time
from pathlib import Path

import numpy as np

from .. import checks
from ..errors import InputError
from ..formats.marker_sets import HUMAN
from ..formats.tracks import Tracks, read_tracks
from .evaluation import (
    SCALE_PX_PER_M,
    SEED_AZIMUTHS,
    SEED_ELEVATIONS,
    error_grid,
    evaluate_quadruped,
    synthetic_tracks,
    write_heatmap,
)
from .knowledge_base import FORMAT, QuadrupedKBSettings, load_or_build, load_quadruped_kb
from .markers import load_marker_set
from .normalisation import normalise_poses
from .readers import read_quadruped
from .reconstruction import QuadrupedSolverConfig
from .video import solve_video

SEED_VIEWS = "az0:180:5,el0:60:10"
"""The seed's ch. 8 test grid (Fig. 8.8): azimuth 0-5-180 x elevation 0-10-60."""


def kb_species(folder: str | Path) -> str:
    """ "human" for a human knowledge-base folder, the marker set's name ("dog") for a quadruped
    one (from ``meta.json``); InputError if the folder has no readable meta.json."""
    meta_path = Path(folder) / "meta.json"
    try:
        meta = json.loads(meta_path.read_text())
    except FileNotFoundError:
        raise InputError(f"expected a knowledge-base folder with meta.json, got {folder}") from None
    except (OSError, ValueError) as e:
        raise InputError(f"{meta_path}: expected a readable JSON file, got {e}") from None
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        return HUMAN
    return str(meta.get("species") or Path(str(meta.get("marker_set", "dog"))).stem)


def build_kb(
    mocap: list[str],
    out: str | Path,
    species: str,
    fps: float = 30.0,
    az_step: float = 10.0,
    el_step: float = 10.0,
    exclude: tuple[str, ...] = (),
) -> dict:
    """Build (or reuse the cache of) a quadruped knowledge base; returns its summary.

    Parameters
    ----------
    mocap : quadruped files or folders (MANN BVH, DeepMimic dog3d, keypoint CSV).
    out : the knowledge-base folder (replaced when the inputs changed).
    species : the marker set, ``presets/quadruped/<species>.toml``.
    fps, az_step, el_step : frame rate and camera grid (the seed's: 30, 10, 10 up to 90).
    exclude : globs of held-out files or clip ids.
    """
    for p in mocap:
        if not Path(p).exists():
            raise InputError(f"{p}: expected a quadruped MoCap file or folder, got nothing there")
    settings = QuadrupedKBSettings(
        fps=fps, az_step=az_step, el_step=el_step, exclude=tuple(exclude), marker_set=species
    )
    t0 = time.perf_counter()
    kb, built = load_or_build(list(mocap), out, settings)
    return {
        "out": str(out),
        "species": kb.marker_set.name,
        "built": built,
        "seconds": round(time.perf_counter() - t0, 2),
        "n_poses": kb.n_poses,
        "n_clips": len(kb.clips),
        "n_cameras": kb.n_cameras,
        "markers": list(kb.marker_names),
        "feature_markers": {k: list(v) for k, v in kb.feature_joints.items()},
        "exclude": list(settings.exclude),
        "skipped": [{"path": p, "reason": r} for p, r in kb.meta.get("skipped", [])],
    }


def kb_info(folder: str | Path) -> dict:
    """Summary of a saved quadruped knowledge base."""
    kb = load_quadruped_kb(folder)
    return {
        "folder": str(folder),
        "species": kb.marker_set.name,
        "n_poses": kb.n_poses,
        "n_clips": len(kb.clips),
        "n_cameras": kb.n_cameras,
        "fps": kb.settings.fps,
        "markers": list(kb.marker_names),
        "clips": [c["clip_id"] for c in kb.clips],
    }


def synth_tracks(
    source: str | Path,
    species: str,
    azimuth: float,
    elevation: float,
    noise_px: float = 0.0,
    fps: float = 30.0,
    image_size: tuple[int, int] = (1280, 720),
    seed: int = 0,
) -> Tracks:
    """A quadruped clip's normalised marker poses (withers at the origin, as the evaluation
    protocol sees them) projected by one orthographic camera at ``SCALE_PX_PER_M`` pixels per
    metre into a ``"marker_set"`` track file of all its markers; meta names the camera."""
    clip = read_quadruped(source, fps=fps)
    marker_set = load_marker_set(species)
    if tuple(clip.marker_names) != marker_set.markers:
        raise InputError(
            f"{source}: expected a clip of marker set {species!r}, got markers "
            f"{list(clip.marker_names)}"
        )
    truth = normalise_poses(clip.positions, marker_set)[0]
    rng = np.random.default_rng(seed)
    pts = synthetic_tracks(truth, azimuth, elevation, noise_px=noise_px, rng=rng)
    pts[..., 0] += image_size[0] / 2 - 640.0
    pts[..., 1] = image_size[1] / 2 + (360.0 - pts[..., 1])  # image up -> pixel rows down
    meta = {
        "camera": {"azimuth_deg": azimuth, "elevation_deg": elevation, "model": "orthographic"},
        "scale_px_per_m": SCALE_PX_PER_M,
        "source": str(source),
        "clip_id": clip.meta.get("clip_id", clip.name),
    }
    return Tracks(pts, marker_set.markers, fps, image_size, meta=meta, marker_set=marker_set.name)


def solve_tracks(kb_folder: str | Path, tracks_path: str | Path, config=None):
    """Solve a quadruped track file (its key frames and known 3D poses too) against the
    knowledge base in ``kb_folder``.

    Returns
    -------
    (result, tracks, kb): ``video.QuadrupedVideoResult`` (normalised and world poses, the root
    trajectory), the read tracks, the kb.

    Raises
    ------
    InputError naming the track file when its marker set is not the knowledge base's species,
    when it lacks feature markers, when its frame rate differs or a known pose is wrong.
    """
    kb = load_quadruped_kb(kb_folder)
    tracks = read_tracks(tracks_path)
    check_species(tracks, kb.marker_set.name, tracks_path, kb_folder)
    try:
        result = solve_video(kb, tracks, config or QuadrupedSolverConfig())
    except InputError as e:
        raise InputError(f"{tracks_path}: {e}") from None
    return result, tracks, kb


def check_species(tracks: Tracks, species: str, tracks_path, kb_folder) -> None:
    """InputError unless ``tracks`` are of marker set ``species`` (the knowledge base's)."""
    if tracks.marker_set != species:
        raise InputError(
            f"{tracks_path}: expected marker_set {species!r} (the species of the knowledge base "
            f"{kb_folder}), got {tracks.marker_set!r} tracks; use a {tracks.marker_set} "
            "knowledge base or tracks of its markers"
        )


def result_arrays(result, tracks: Tracks, kb) -> dict:
    """The arrays of a quadruped solve's .npz (a ``video.QuadrupedVideoResult``): normalised
    marker positions, the world ones with the root (withers) trajectory, the camera and the
    per-frame residual (image units)."""
    solve = result.solve
    return {
        "positions": solve.positions,
        "world_positions": result.world,
        "root_trajectory": result.root_trajectory,
        "solved": solve.solved,
        "azimuth_deg": solve.azimuth,
        "elevation_deg": solve.elevation,
        "scale": solve.scale,
        "residual_px": result.residual,
        "known_frames": np.array(
            [] if result.known is None else result.known.frames, dtype=np.int64
        ),
        "marker_names": np.array(kb.marker_names),
        "species": np.array(kb.marker_set.name),
        "fps": np.array(tracks.fps),
    }


def parse_grid(spec: str) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """(azimuths, elevations) of a views spec: 'seed' (ch. 8: azimuth 0-5-180 x elevation
    0-10-60), 'coarse' (0-30-180 x 0-20-60) or 'az0:180:30,el0:60:20' / 'az30,el15'."""
    if spec == "seed":
        return SEED_AZIMUTHS, SEED_ELEVATIONS
    if spec == "coarse":
        spec = "az0:180:30,el0:60:20"
    try:
        az_part, el_part = spec.split(",")
        out = []
        for part, prefix in ((az_part, "az"), (el_part, "el")):
            if not part.startswith(prefix):
                raise ValueError
            nums = [float(x) for x in part[len(prefix) :].split(":")]
            if len(nums) not in (1, 3) or not all(abs(x) <= 360.0 for x in nums):
                raise ValueError
            if len(nums) == 3 and not (nums[2] > 0 and (nums[1] - nums[0]) / nums[2] <= 720):
                raise ValueError
            values = nums if len(nums) == 1 else np.arange(nums[0], nums[1] + 1e-9, nums[2])
            out.append(tuple(float(v) for v in values))
    except ValueError:
        raise InputError(
            "expected --views 'seed', 'coarse', 'az0:180:5,el0:60:10' or 'az30,el15' (angles "
            f"within +-360, a positive step), got {spec!r}"
        ) from None
    if not out[0] or not out[1] or any(abs(e) > 90 for e in out[1]):
        raise InputError(f"expected elevations within +-90 degrees in --views, got {spec!r}")
    return out[0], out[1]


def evaluate_clips(
    kb_folder: str | Path,
    clip_paths: list[str],
    views: str = "seed",
    frames: int | None = None,
    noise_px: float = 0.0,
    config: QuadrupedSolverConfig | None = None,
    progress=None,
    tracked: str = "all",
    root_motion: bool = True,
) -> dict:
    """The ch. 8 protocol on held-out clips; {"rows", "summary", "azimuths", "elevations"}.

    ``frames`` keeps each clip's first frames; ``tracked``: the markers the synthetic tracks
    give the solver ("all" or "F5"); ``root_motion``: the tracks follow each clip's withers
    path (``evaluation.evaluate_quadruped``). The clips must not be in the knowledge base
    (checked by clip id).
    """
    kb = load_quadruped_kb(kb_folder)
    azimuths, elevations = parse_grid(views)
    clips = []
    for p in clip_paths:
        c = read_quadruped(checks.existing_file(p, "quadruped MoCap"), fps=kb.settings.fps)
        if frames is not None:
            c = type(c)(c.positions[:frames], c.marker_names, c.fps, c.name, c.meta)
        if tuple(c.marker_names) != kb.marker_names:
            raise InputError(
                f"{p}: expected a clip of the knowledge base's marker set {kb.marker_set.name!r}, "
                f"got markers {list(c.marker_names)}"
            )
        clips.append(c)
    report = evaluate_quadruped(
        kb, clips, azimuths, elevations, config, noise_px, progress, tracked, root_motion
    )
    report["azimuths"], report["elevations"] = list(azimuths), list(elevations)
    report["species"] = kb.marker_set.name
    return report


def write_report_heatmap(report: dict, path: str | Path, key: str = "error_cm") -> None:
    """The PNG of ``key`` (the solve's error, or "baseline_cm") over the report's views."""
    az, el = report["azimuths"], report["elevations"]
    what = "solve" if key == "error_cm" else "naive baseline"
    title = f"{report['species']}, {what}: mean marker error (cm)"
    write_heatmap(error_grid(report["rows"], az, el, key), az, el, path, title)
