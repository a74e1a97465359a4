"""The quadruped evaluation protocol (seed ch. 8.5.2.1): held-out clips seen from a grid of views.

For every held-out clip (never in the knowledge base: checked by clip id) and every test view
(azimuth 0-5-180 x elevation 0-10-60 in the seed, azimuth 0 = the animal's right side), the
clip's normalised ground-truth poses are projected by a virtual orthographic camera into
synthetic 2D tracks (``synthetic_tracks``, pixels with an optional Gaussian noise), the solver
reconstructs them (``reconstruction.solve_quadruped``) and the naive baseline averages the K
nearest knowledge-base poses (``reconstruction.naive_baseline``). The error is the seed's
"average Euclidean distance in centimeters between the estimated 3D pose and the ground truth
pose relative to the root joint (the marker Withers)" over all markers (eq. 4.13), after the
seed's alignment: both poses normalised (withers at the origin, sacrum on the x-z plane).
Frames are grouped by gait (``gait.gait_labels``: walk, trot, pace, canter, other).

The root trajectory (``root_cm``, the human solve's world placement, ``placement.world_motion``):
by default the tracks also follow the clip's withers path (``view_root_path``: its displacement,
turned so the animal starts with the view's heading) through a weak perspective camera at
least ``CAMERA_DISTANCE_M`` from its mean (``camera_distance``), whose focal length the solve is
told; the error is the
mean distance of the solve's withers path from the truth's after removing their mean offset.
The normalised poses' errors do not see the path (both sides are normalised).

``tracked`` says which markers the synthetic tracks give the solver: "all" (every marker of the
set, as the Blender marker set places them) or "F5" (the feature markers only, the seed's
protocol). Retrieval, and so the baseline, uses the feature markers either way.

``write_heatmap`` draws the error over azimuth x elevation as a PNG with OpenCV (Fig. 8.8).
"""

import time
from dataclasses import replace

import numpy as np

from ..body.projection import camera_axes, project, view_direction
from ..errors import InputError
from .clip import QuadrupedClip
from .gait import GAITS, gait_labels
from .knowledge_base import QuadrupedKB
from .normalisation import normalise_poses, rotation_z
from .placement import world_motion
from .reconstruction import (
    QuadrupedSolverConfig,
    control_tracks,
    naive_baseline,
    solve_quadruped,
)

SEED_AZIMUTHS = tuple(float(a) for a in range(0, 181, 5))
SEED_ELEVATIONS = tuple(float(e) for e in range(0, 61, 10))
IMAGE_CENTRE = (640.0, 360.0)
IMAGE_SIZE = (1280, 720)
SCALE_PX_PER_M = 600.0  # a 1 m dog about half a 1280-pixel frame wide
CAMERA_DISTANCE_M = 10.0
"""The moving protocol's least camera distance from the withers' mean position (focal length
``SCALE_PX_PER_M x CAMERA_DISTANCE_M`` = 6000 px, a 12-degree lens across 1280 px)."""


def check_held_out(kb: QuadrupedKB, clips: list[QuadrupedClip]) -> None:
    """InputError naming any test clip whose clip id is in the knowledge base."""
    in_kb = {c["clip_id"] for c in kb.clips}
    leaked = sorted({c.meta.get("clip_id", c.name) for c in clips} & in_kb)
    if leaked:
        raise InputError(
            f"expected held-out clips outside the knowledge base, got clip ids {leaked} in it "
            "(build it with exclude=[...] for them)"
        )


def synthetic_tracks(
    normalised: np.ndarray,
    azimuth: float,
    elevation: float,
    scale: float = SCALE_PX_PER_M,
    noise_px: float = 0.0,
    rng: np.random.Generator | None = None,
    root: np.ndarray | None = None,
    distance: float = CAMERA_DISTANCE_M,
) -> np.ndarray:
    """2D tracks of normalised poses seen by one orthographic camera, optionally moving.

    Parameters
    ----------
    normalised : (M, n_markers, 3) normalised poses, metres.
    azimuth, elevation : the view in degrees (``core.body.projection``; 0, 0 = the right side).
    scale : pixels per metre; noise_px : standard deviation of Gaussian pixel noise.
    root : (M, 3) the withers' path in the world of the camera turned to azimuth 0 (whose
        poses are the normalised ones turned by -azimuth), or None: the withers stays on the
        image centre. With a path the camera is a weak perspective one ``distance`` metres from
        the path's mean: per frame ``scale * distance / depth`` pixels per metre, depth the
        withers' distance along the view (focal length ``scale * distance`` pixels).

    Returns
    -------
    (M, n_markers, 2) image (right, up) pixels around ``IMAGE_CENTRE``.
    """
    cam = np.array([[azimuth, elevation]], dtype=np.float64)
    pts = project(np.asarray(normalised, dtype=np.float64), cam)[:, 0] * scale
    if root is not None:
        r = np.asarray(root, dtype=np.float64)
        depth = distance + (r - r.mean(axis=0)) @ view_direction(0.0, elevation)
        if np.any(depth <= 0.1 * distance):
            raise InputError(
                f"expected the animal in front of the camera, got a depth of {depth.min():.2f} m "
                f"with the camera {distance:g} m away"
            )
        frame_scale = distance / depth  # (M,) relative to ``scale``
        lateral = r @ camera_axes(0.0, elevation).T * scale
        pts = (pts + lateral[:, None, :]) * frame_scale[:, None, None]
    pts = pts + np.array(IMAGE_CENTRE)
    if noise_px > 0:
        rng = rng or np.random.default_rng(0)
        pts = pts + rng.normal(scale=noise_px, size=pts.shape)
    return pts


def view_root_path(positions: np.ndarray, marker_set, azimuth: float) -> np.ndarray:
    """(M, 3) a clip's withers path for the moving protocol: its displacement from frame 0,
    turned so that the first frame's heading is -azimuth (the heading of the normalised poses
    seen from ``azimuth`` in the camera's world, ``synthetic_tracks``); starts at 0."""
    _, root, heading = normalise_poses(positions, marker_set)
    turn = rotation_z(np.radians(-azimuth) - heading[0])
    return (root - root[0]) @ turn.T


def camera_distance(root: np.ndarray, elevation: float) -> float:
    """The moving protocol's camera distance (metres) from the mean of a withers path (M, 3):
    ``CAMERA_DISTANCE_M``, or twice the path's farthest reach along the view towards the camera
    if that is more (an animal walking 9 m at the camera stays at least half the distance
    away)."""
    along = (root - root.mean(axis=0)) @ view_direction(0.0, elevation)
    return max(CAMERA_DISTANCE_M, 2.0 * float(np.max(-along)))


def root_error_cm(pred: np.ndarray, true: np.ndarray) -> np.ndarray:
    """(M,) distance in centimetres of a root path (M, 3) from the truth's, after removing the
    mean offset between them (the world's origin is arbitrary)."""
    d = np.asarray(pred, dtype=np.float64) - np.asarray(true, dtype=np.float64)
    return 100.0 * np.linalg.norm(d - d.mean(axis=0), axis=-1)


def tracked_markers(kb: QuadrupedKB, tracked: str) -> tuple[str, ...]:
    """The markers of the synthetic tracks: "all" of the set or the "F5" feature markers."""
    if tracked == "all":
        return kb.marker_names
    if tracked in kb.feature_joints:
        return tuple(kb.feature_joints[tracked])
    raise InputError(
        f"expected tracked markers 'all' or {sorted(kb.feature_joints)}, got {tracked!r}"
    )


def per_frame_error_cm(pred: np.ndarray, true: np.ndarray) -> np.ndarray:
    """(M,) mean marker distance in centimetres of normalised poses (M, n_markers, 3)."""
    return 100.0 * np.linalg.norm(np.asarray(pred) - np.asarray(true), axis=-1).mean(axis=-1)


def evaluate_view(
    kb: QuadrupedKB,
    truth: np.ndarray,
    gaits: np.ndarray,
    azimuth: float,
    elevation: float,
    config: QuadrupedSolverConfig,
    noise_px: float = 0.0,
    rng: np.random.Generator | None = None,
    tracked: str = "all",
    root: np.ndarray | None = None,
) -> dict:
    """One clip seen from one view: solve and baseline errors overall and per gait, the root
    trajectory's error, solve fps.

    Parameters
    ----------
    truth : (M, n_markers, 3) the clip's normalised poses; gaits : (M,) its gait labels.
    tracked : "all" markers or the "F5" feature markers in the tracks.
    root : (M, 3) the withers' true path (``view_root_path``) the tracks follow through a weak
        perspective camera (``synthetic_tracks``), or None: a static withers, the seed's
        orthographic protocol. The solve is told the camera's focal length.
    """
    distance = CAMERA_DISTANCE_M if root is None else camera_distance(root, elevation)
    tracks = synthetic_tracks(
        truth, azimuth, elevation, noise_px=noise_px, rng=rng, root=root, distance=distance
    )
    names = tracked_markers(kb, tracked)
    tracks = tracks[:, kb.marker_set.index(names)]
    config = replace(config, focal_px=SCALE_PX_PER_M * distance)
    start = time.perf_counter()
    result = solve_quadruped(kb, tracks, names, config)
    seconds = time.perf_counter() - start
    ctrl, cidx = control_tracks(kb, tracks, names, config)
    path = world_motion(result, ctrl, cidx, kb.marker_set, IMAGE_SIZE, config.focal_px)
    err_root = root_error_cm(
        path.root_trajectory, np.zeros((len(truth), 3)) if root is None else root
    )
    base = naive_baseline(kb, tracks, names, config.k)
    err = per_frame_error_cm(result.positions, truth)
    err_base = per_frame_error_cm(base, truth)
    row = {
        "azimuth": float(azimuth),
        "elevation": float(elevation),
        "n_frames": len(truth),
        "error_cm": float(err.mean()),
        "baseline_cm": float(err_base.mean()),
        "root_cm": float(err_root.mean()),
        "camera_distance_m": distance,
        "seconds": seconds,
        "fps": len(truth) / seconds,
    }
    for g in GAITS:
        m = gaits == g
        row[f"frames_{g}"] = int(m.sum())
        row[f"sum_{g}"] = float(err[m].sum())
        row[f"sum_baseline_{g}"] = float(err_base[m].sum())
        row[f"sum_root_{g}"] = float(err_root[m].sum())
    return row


def evaluate_quadruped(
    kb: QuadrupedKB,
    clips: list[QuadrupedClip],
    azimuths=SEED_AZIMUTHS,
    elevations=SEED_ELEVATIONS,
    config: QuadrupedSolverConfig | None = None,
    noise_px: float = 0.0,
    progress=None,
    tracked: str = "all",
    root_motion: bool = True,
) -> dict:
    """The protocol over held-out clips and a grid of views.

    root_motion: the tracks follow each clip's withers path (``view_root_path``) through a
    weak perspective camera, and ``root_cm`` scores the solve's root trajectory against it;
    False keeps the withers on the image centre under one orthographic scale (the seed's
    protocol, as measured before the root trajectory was solved; ``root_cm`` then scores the
    solve's path against standing still). The pose errors are of the normalised poses either way.

    Returns
    -------
    {"rows": one dict per (clip, view) from ``evaluate_view`` plus "clip"; "summary": totals
    per gait and overall for solve and baseline, the root error, the solve's frames per second}.
    """
    config = config or QuadrupedSolverConfig()
    check_held_out(kb, clips)
    tracked_markers(kb, tracked)
    rng = np.random.default_rng(0)
    rows = []
    views = [(a, e) for e in elevations for a in azimuths]
    for ci, clip in enumerate(clips):
        truth = normalise_poses(clip.positions, kb.marker_set)[0]
        gaits = gait_labels(clip.positions, kb.marker_set, clip.fps)
        for vi, (a, e) in enumerate(views):
            root = view_root_path(clip.positions, kb.marker_set, a) if root_motion else None
            row = evaluate_view(kb, truth, gaits, a, e, config, noise_px, rng, tracked, root)
            rows.append({"clip": clip.meta.get("clip_id", clip.name), "tracked": tracked, **row})
            if progress:
                progress((ci * len(views) + vi + 1) / (len(clips) * len(views)), rows[-1])
    return {"rows": rows, "summary": summarise(rows)}


def summarise(rows: list[dict]) -> dict:
    """Frame-weighted mean errors per gait and overall (solve, baseline, gain, root trajectory),
    solve fps."""
    out = {}
    frames = sum(r["n_frames"] for r in rows)
    for g in GAITS + ("all",):
        if g == "all":
            n = frames
            s = sum(r["error_cm"] * r["n_frames"] for r in rows)
            b = sum(r["baseline_cm"] * r["n_frames"] for r in rows)
            root = sum(r["root_cm"] * r["n_frames"] for r in rows)
        else:
            n = sum(r[f"frames_{g}"] for r in rows)
            s = sum(r[f"sum_{g}"] for r in rows)
            b = sum(r[f"sum_baseline_{g}"] for r in rows)
            root = sum(r[f"sum_root_{g}"] for r in rows)
        if n:
            out[g] = {
                "frames": n,
                "solve_cm": s / n,
                "baseline_cm": b / n,
                "gain": 1.0 - s / b if b > 0 else 0.0,
                "root_cm": root / n,
            }
    seconds = sum(r["seconds"] for r in rows)
    out["fps"] = frames / seconds if seconds > 0 else 0.0
    return out


def error_grid(rows: list[dict], azimuths, elevations, key: str = "error_cm") -> np.ndarray:
    """Frame-weighted mean ``key`` per view, (n_elevations, n_azimuths); NaN where no row."""
    az, el = list(azimuths), list(elevations)
    sums = np.zeros((len(el), len(az)))
    count = np.zeros_like(sums)
    for r in rows:
        i, j = el.index(r["elevation"]), az.index(r["azimuth"])
        sums[i, j] += r[key] * r["n_frames"]
        count[i, j] += r["n_frames"]
    return np.where(count > 0, sums / np.maximum(count, 1), np.nan)


def write_heatmap(grid_cm: np.ndarray, azimuths, elevations, path, title: str = "") -> None:
    """Error over azimuth (x) x elevation (y, up) as a PNG, blue (low) to red (high), with
    OpenCV's colour map and ``cv2.imwrite`` (as the seed's Fig. 8.8)."""
    import cv2

    g = np.asarray(grid_cm, dtype=np.float64)
    if g.shape != (len(elevations), len(azimuths)) or not np.isfinite(g).any():
        raise InputError(
            f"expected a grid of shape ({len(elevations)}, {len(azimuths)}) with values, "
            f"got {g.shape}"
        )
    lo, hi = np.nanmin(g), np.nanmax(g)
    norm = np.nan_to_num((g - lo) / max(hi - lo, 1e-9))
    cell = 20
    img = cv2.applyColorMap((255 * norm[::-1]).astype(np.uint8), cv2.COLORMAP_JET)
    img[~np.isfinite(g[::-1])] = 160
    img = cv2.resize(img, (cell * g.shape[1], cell * g.shape[0]), interpolation=cv2.INTER_NEAREST)
    left, bottom, top, right = 50, 40, 30, 100
    canvas = np.full((img.shape[0] + top + bottom, img.shape[1] + left + right, 3), 255, np.uint8)
    canvas[top : top + img.shape[0], left : left + img.shape[1]] = img
    font, black = cv2.FONT_HERSHEY_SIMPLEX, (0, 0, 0)
    for j, a in enumerate(azimuths):
        if j % max(1, len(azimuths) // 6) == 0:
            xy = (left + j * cell, top + img.shape[0] + 15)
            cv2.putText(canvas, f"{a:g}", xy, font, 0.35, black, 1)
    for i, e in enumerate(elevations):
        y = top + (len(elevations) - 1 - i) * cell + cell // 2 + 4
        cv2.putText(canvas, f"{e:g}", (10, y), font, 0.35, black, 1)
    cv2.putText(canvas, "azimuth (deg)", (left, canvas.shape[0] - 8), font, 0.4, black, 1)
    cv2.putText(canvas, title or "mean marker error (cm)", (left, 18), font, 0.45, black, 1)
    x0 = left + img.shape[1] + 10
    cv2.putText(canvas, f"{hi:.1f} cm", (x0, top + 10), font, 0.4, black, 1)
    cv2.putText(canvas, f"{lo:.1f} cm", (x0, top + img.shape[0]), font, 0.4, black, 1)
    if not cv2.imwrite(str(path), canvas):
        raise InputError(f"expected a writable PNG path, got {path}")
