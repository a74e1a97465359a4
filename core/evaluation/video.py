"""Evaluation protocols on held-out clips (clips whose id is not in the knowledge base).

``evaluate_retrieval`` measures how often retrieval finds the true pose: each held-out clip is
normalised like the knowledge base, seen by test cameras (off the virtual-camera grid), turned
into synthetic 2D tracks and queried; a frame is a hit when the chosen pose is within
``hit_cm`` mean joint error of the truth (seed eq. 4.13, root-relative).
"""

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..body import quaternion as quat
from ..body.canonical import CANONICAL_JOINTS, CanonicalClip
from ..errors import InputError
from ..formats.tracks import Tracks
from ..knowledge.features import load_feature_sets
from ..knowledge.knowledge_base import KnowledgeBase, normalise_rotations, normalised_positions
from ..knowledge.retrieval import Retriever, query_tracks
from ..knowledge.selection import select_neighbours
from .metrics import heading_aligned_joint_error_cm
from .synthetic import SyntheticConfig, synthesize_tracks


def check_held_out(kb: KnowledgeBase, clips: list[CanonicalClip]) -> None:
    """Refuse clips whose clip id (or file name) is part of the knowledge base."""
    in_kb = {c["clip_id"] for c in kb.clips} | {c["name"] for c in kb.clips}
    inside = [c.name for c in clips if c.meta.get("clip_id", c.name) in in_kb or c.name in in_kb]
    if inside:
        raise InputError(
            f"expected held-out clips (not in the knowledge base), got {inside} which the "
            f"knowledge base contains; rebuild it with --exclude"
        )


def normalised_truth(kb: KnowledgeBase, clip: CanonicalClip) -> np.ndarray:
    """The clip's poses normalised exactly like knowledge-base poses, (n_frames, 19, 3)."""
    rot = normalise_rotations(clip.local_rotations())
    return normalised_positions(rot, np.asarray(kb.offsets))


_MAX_VIEWS_PER_AXIS = 3600  # a step of 0.1 degree over a full turn


def parse_views(spec: str) -> np.ndarray:
    """'seed' → azimuth 0-5-180 x elevation 0-10-90; 'az0:180:5,el0:90:10' → that grid;
    'az30,el15' → one view. Returns (n_views, 2) degrees: finite angles within +-360, a
    positive step, at most 3600 views per axis."""
    if spec == "seed":
        spec = "az0:180:5,el0:90:10"
    try:
        az_part, el_part = spec.split(",")
        axes = []
        for part, prefix in ((az_part, "az"), (el_part, "el")):
            if not part.startswith(prefix):
                raise ValueError
            nums = [float(x) for x in part[len(prefix) :].split(":")]
            if not all(math.isfinite(x) and abs(x) <= 360.0 for x in nums):
                raise ValueError
            if len(nums) == 1:
                axes.append(np.array(nums))
            else:
                lo, hi, step = nums
                if not (step > 0 and (hi - lo) / step <= _MAX_VIEWS_PER_AXIS):
                    raise ValueError
                axes.append(np.arange(lo, hi + 1e-9, step))
    except ValueError:
        raise InputError(
            f"expected views like 'seed', 'az0:180:5,el0:90:10' or 'az30,el15' (angles within "
            f"+-360, a positive step, at most {_MAX_VIEWS_PER_AXIS} views an axis), got {spec!r}"
        ) from None
    ee, aa = np.meshgrid(axes[1], axes[0], indexing="ij")
    return np.stack([aa.ravel(), ee.ravel()], axis=1)


def _hits(kb, poses: np.ndarray, truth: np.ndarray, hit_cm: float) -> np.ndarray:
    """(M,) mean joint error in cm of the chosen pose per frame (inf where invalid)."""
    err = np.full(len(poses), np.inf)
    ok = poses >= 0
    chosen = np.asarray(kb.positions[poses[ok]], dtype=np.float64)
    err[ok] = 100.0 * np.linalg.norm(chosen - truth[ok], axis=-1).mean(axis=-1)
    return err


def _best_of_k_cm(kb, poses: np.ndarray, truth: np.ndarray, chunk: int = 32) -> np.ndarray:
    """(M,) smallest mean joint error (cm) among each frame's K neighbours."""
    best = np.full(len(poses), np.inf)
    for s in range(0, len(poses), chunk):
        p = poses[s : s + chunk]
        cand = np.asarray(kb.positions[np.maximum(p, 0)], dtype=np.float32)
        err = np.linalg.norm(cand - truth[s : s + chunk, None].astype(np.float32), axis=-1)
        err = np.where(p >= 0, err.mean(axis=-1), np.inf)
        best[s : s + chunk] = 100.0 * err.min(axis=1)
    return best


@dataclass(frozen=True)
class RetrievalProtocol:
    """Settings of ``evaluate_retrieval``.

    Attributes
    ----------
    feature_sets : names of the feature sets to evaluate (keys of ``kb.features``), e.g. ("F5",).
    k : neighbours retrieved per frame (plain kNN).
    k_hat : neighbours OLNG keeps per frame (at most ``k``).
    noise_px : standard deviation of the Gaussian pixel noise of the synthetic tracks, pixels.
    hit_cm : a frame is a hit when the chosen pose is within this mean joint error, cm.
    seed : seed of the noise generator (``np.random.default_rng``).
    """

    feature_sets: Sequence[str] = ("F5",)
    k: int = 256
    k_hat: int = 64
    noise_px: float = 0.0
    hit_cm: float = 5.0
    seed: int = 0


_RETRIEVAL_SUMMARY = (
    "knn_hit",
    "olng_hit",
    "oracle_hit",
    "knn_err_cm",
    "olng_err_cm",
    "ms_query_per_frame",
    "ms_olng_per_frame",
)


def evaluate_retrieval(
    kb: KnowledgeBase,
    clips: list[CanonicalClip],
    views: np.ndarray,
    protocol: RetrievalProtocol | None = None,
) -> dict:
    """Retrieval hit rates of plain kNN (top hit) vs OLNG (best-weighted node) per feature set.

    Parameters
    ----------
    kb : the knowledge base to retrieve from.
    clips : held-out clips (``check_held_out``).
    views : (n_views, 2) test cameras, azimuth and elevation in degrees (``parse_views``).
    protocol : feature sets, k, k_hat, noise, hit threshold, seed; default
        ``RetrievalProtocol()``.

    Returns
    -------
    A dict with per-(clip, view, feature set) rows and a summary per feature set:
    ``knn_hit``, ``olng_hit`` (shares of frames within ``hit_cm``), ``oracle_hit`` (share of
    frames where any of the K neighbours is within ``hit_cm``), mean errors and timings.
    """
    protocol = protocol or RetrievalProtocol()
    check_held_out(kb, clips)
    rng = np.random.default_rng(protocol.seed)
    rows = []
    for fs in protocol.feature_sets:
        retriever = Retriever(kb, fs)
        for clip in clips:
            truth = normalised_truth(kb, clip)
            for az, el in views:
                synth = SyntheticConfig(
                    joints=retriever.joints,
                    azimuth_deg=float(az),
                    elevation_deg=float(el),
                    noise_px=protocol.noise_px,
                    fps=clip.fps,
                )
                tracks = synthesize_tracks(clip.positions, CANONICAL_JOINTS, synth, rng)
                rows.append(_retrieval_row(kb, retriever, clip, tracks, truth, protocol))
    return {
        "k": protocol.k,
        "k_hat": protocol.k_hat,
        "hit_cm": protocol.hit_cm,
        "noise_px": protocol.noise_px,
        "summary": _retrieval_summary(rows, protocol.feature_sets),
        "rows": rows,
    }


def _retrieval_row(
    kb: KnowledgeBase,
    retriever: Retriever,
    clip: CanonicalClip,
    tracks: Tracks,
    truth: np.ndarray,
    protocol: RetrievalProtocol,
) -> dict:
    """Query one clip's synthetic tracks and score the top kNN hit, the OLNG choice and the
    best of the K neighbours against the truth (n_frames, 19, 3); the row names the view
    of the tracks' true camera."""
    k, hit_cm, fs = protocol.k, protocol.hit_cm, retriever.feature_set
    t0 = time.perf_counter()
    nb = query_tracks({fs: retriever}, tracks.image_up(), tracks.joint_names, k)
    t1 = time.perf_counter()
    sel = select_neighbours(kb, nb, k_hat=min(protocol.k_hat, k))
    t2 = time.perf_counter()
    knn_err = _hits(kb, nb.poses[:, 0], truth, hit_cm)
    best = np.argmax(sel.weights, axis=1)
    olng_err = _hits(kb, sel.poses[np.arange(len(best)), best], truth, hit_cm)
    all_err = _best_of_k_cm(kb, nb.poses, truth)
    camera = tracks.meta["camera"]
    return {
        "clip": clip.name,
        "label": clip.meta.get("label", ""),
        "azimuth": camera["azimuth_deg"],
        "elevation": camera["elevation_deg"],
        "feature_set": fs,
        "n_frames": clip.n_frames,
        "knn_hit": float(np.mean(knn_err < hit_cm)),
        "olng_hit": float(np.mean(olng_err < hit_cm)),
        "oracle_hit": float(np.mean(all_err < hit_cm)),
        "knn_err_cm": float(np.mean(knn_err)),
        "olng_err_cm": float(np.mean(olng_err)),
        "ms_query_per_frame": 1000 * (t1 - t0) / clip.n_frames,
        "ms_olng_per_frame": 1000 * (t2 - t1) / clip.n_frames,
    }


def _retrieval_summary(rows: list[dict], feature_sets: Sequence[str]) -> dict:
    """Per feature set, the frame-weighted means of the rows' hit rates, errors and timings."""
    summary = {}
    for fs in feature_sets:
        r = [x for x in rows if x["feature_set"] == fs]
        w = np.array([x["n_frames"] for x in r], dtype=float)
        summary[fs] = {
            key: float(np.average([x[key] for x in r], weights=w)) for key in _RETRIEVAL_SUMMARY
        }
    return summary


def evaluate_video(
    kb: KnowledgeBase,
    clips: list[CanonicalClip],
    views: np.ndarray,
    config,
    noises=(0.0,),
    seed: int = 0,
    progress=None,
    tracked: str = "F5",
) -> dict:
    """The seed's video protocol (ch. 4.5 / 5.6): for each held-out clip, test view and noise
    level, synthesise the F5 tracks, solve, and report the mean joint error relative to the
    root (cm, eq. 4.13) on normalised poses. ``tracked`` names another feature set of
    ``presets/features.toml`` to track instead (e.g. F14: what more markers give).

    Returns rows per (clip, view, noise) — error, reprojection residual, frames per second, the
    mean absolute error of the estimated view (azimuth relative to the figure's heading,
    elevation; degrees) and ``baseline_error_cm``, the same error of the naive baseline (per
    frame the unweighted mean of the K neighbours the solve fitted, from the same retrieval) —
    a summary per motion label and noise, and the mean error over clips per view (for the heat
    map).
    """
    from ..solve.neighbours import retrieve
    from ..solve.video import solve_motion

    joints = _tracked_joints(tracked)
    check_held_out(kb, clips)
    rng = np.random.default_rng(seed)
    rows = []
    total = len(clips) * len(views) * len(noises)
    for clip in clips:
        truth = normalised_truth(kb, clip)
        heading = np.degrees(quat.yaw_about_z(clip.local_rotations()[:, 0]))  # (F,)
        for noise in noises:
            for az, el in views:
                synth = SyntheticConfig(
                    joints=joints,
                    azimuth_deg=float(az),
                    elevation_deg=float(el),
                    noise_px=float(noise),
                    fps=clip.fps,
                )
                tracks = synthesize_tracks(clip.positions, CANONICAL_JOINTS, synth, rng)
                t0 = time.perf_counter()
                neighbours = retrieve(kb, tracks, config)
                t_retrieval = time.perf_counter() - t0
                result = solve_motion(kb, tracks, config, neighbours=neighbours)
                row = _video_row(clip, truth, heading, tracks, result)
                row.update(_baseline_scores(kb, neighbours, truth))
                row.update(_knn_baseline_scores(kb, tracks, config, truth))
                row["fps"] = clip.n_frames / (t_retrieval + result.seconds["total"])
                rows.append(row)
                if progress:
                    progress(len(rows) / total, f"{clip.name} az {az} el {el} noise {noise}")
    az_axis = sorted({float(a) for a in views[:, 0]})
    el_axis = sorted({float(e) for e in views[:, 1]})
    grid = view_grid(rows, noises, az_axis, el_axis)
    return {
        "config": getattr(config, "name", str(config)),
        "tracked": tracked,
        "noises": list(noises),
        "azimuths": az_axis,
        "elevations": el_axis,
        "grid_cm": grid.tolist(),
        "summary": _video_summary(rows, noises),
        "rows": rows,
    }


def _tracked_joints(tracked: str) -> tuple[str, ...]:
    """The joints of feature set ``tracked`` (``presets/features.toml``)."""
    sets = load_feature_sets()
    if tracked not in sets:
        raise InputError(f"expected a feature set of {sorted(sets)} to track, got {tracked!r}")
    return sets[tracked]


def _video_row(
    clip: CanonicalClip, truth: np.ndarray, heading: np.ndarray, tracks: Tracks, result
) -> dict:
    """Score one solve (a ``SolveResult``) of ``clip``'s synthetic ``tracks``: joint errors
    against the truth (n_frames, 19, 3), the residual, the speed and the error of the estimated
    view against the tracks' true camera, given the figure's heading (n_frames,) degrees."""
    az, el = tracks.meta["camera"]["azimuth_deg"], tracks.meta["camera"]["elevation_deg"]
    noise = tracks.meta["noise_px"]
    err = 100.0 * np.linalg.norm(result.normalised - truth, axis=-1).mean()
    aligned = heading_aligned_joint_error_cm(result.normalised, truth).mean()
    # The view the solver estimated vs the true one relative to the figure: a camera
    # at azimuth az sees a figure turned by its heading h from azimuth az - h.
    d_az = (result.camera[:, 0] - (az - heading) + 180.0) % 360.0 - 180.0
    return {
        "clip": clip.name,
        "label": clip.meta.get("label", ""),
        "azimuth": float(az),
        "elevation": float(el),
        "noise_px": float(noise),
        "error_cm": float(err),
        "heading_aligned_error_cm": float(aligned),
        "n_frames": clip.n_frames,
        "residual_px": float(np.nanmean(result.residual_px)),
        "azimuth_error_deg": float(np.mean(np.abs(d_az))),
        "elevation_error_deg": float(np.mean(np.abs(result.camera[:, 1] - el))),
        "fps": clip.n_frames / result.seconds["total"],
    }


def _baseline_scores(kb: KnowledgeBase, neighbours, truth: np.ndarray) -> dict:
    """The naive baseline of one solve: per frame the unweighted mean of the K neighbours the
    solve fitted (``neighbours.neighbour_mean``), scored like the solve (eq. 4.13, cm) against
    the truth (n_frames, 19, 3), on the frames that have neighbours."""
    from ..solve.neighbours import neighbour_mean

    ok = np.asarray(neighbours.valid, dtype=bool)
    mean = neighbour_mean(kb, neighbours.poses[ok], neighbours.cameras[ok])
    err = 100.0 * np.linalg.norm(mean - truth[ok], axis=-1).mean()
    return {
        "baseline_error_cm": float(err),
        "baseline_k": int(neighbours.poses.shape[1]),
        "baseline_frames": int(ok.sum()),
    }


KNN_BASELINE_K = 256
"""Poses in the kNN baseline: the issue's naive baseline, the mean of the 256 nearest."""


def _knn_baseline_scores(kb: KnowledgeBase, tracks: Tracks, config, truth: np.ndarray) -> dict:
    """The naive baseline that no part of the solve shapes: per frame the unweighted mean of
    the ``KNN_BASELINE_K`` knowledge-base rows nearest to the frame's 2D features (plain kNN:
    no OLNG, no motion window), scored like the solve against the truth (n_frames, 19, 3)."""
    from dataclasses import replace

    from ..solve.neighbours import neighbour_mean, retrieve

    plain = replace(config, k=KNN_BASELINE_K, k_hat=KNN_BASELINE_K, use_olng=False, motion_window=0)
    nb = retrieve(kb, tracks, plain)
    ok = np.asarray(nb.valid, dtype=bool)
    mean = neighbour_mean(kb, nb.poses[ok], nb.cameras[ok])
    err = 100.0 * np.linalg.norm(mean - truth[ok], axis=-1).mean()
    return {"knn_baseline_error_cm": float(err), "knn_baseline_k": int(nb.poses.shape[1])}


def _video_summary(rows: list[dict], noises) -> dict:
    """Per noise level, the mean error of the solve and of the naive baseline (the mean of the
    K neighbours) over all rows and per motion label, and the mean speed."""
    summary: dict = {}
    for noise in noises:
        sel = [r for r in rows if r["noise_px"] == noise]
        level: dict = {}
        for key, name in (
            ("error_cm", ""),
            ("baseline_error_cm", "baseline_"),
            ("knn_baseline_error_cm", "knn_baseline_"),
        ):
            by_label: dict = {}
            for r in sel:
                by_label.setdefault(r["label"] or r["clip"], []).append(r[key])
            level[f"{name}mean_cm"] = float(np.mean([r[key] for r in sel]))
            level[f"{name}by_label_cm"] = {
                k: float(np.mean(v)) for k, v in sorted(by_label.items())
            }
        level["baseline_k"] = sel[0]["baseline_k"] if sel else 0
        level["fps"] = float(np.mean([r["fps"] for r in sel]))
        summary[str(noise)] = level
    return summary


def view_grid(rows: list[dict], noises, azimuths, elevations) -> np.ndarray:
    """Mean ``error_cm`` over the clips per view, (n_noises, n_elevations, n_azimuths); NaN
    where no row has that view. ``rows`` are ``evaluate_video`` rows whose views lie on the
    given axes (a running pairwise mean would weight later clips more)."""
    az_axis, el_axis = list(azimuths), list(elevations)
    sums = np.zeros((len(noises), len(el_axis), len(az_axis)))
    count = np.zeros_like(sums)
    for n, noise in enumerate(noises):
        for r in (r for r in rows if r["noise_px"] == noise):
            i, j = el_axis.index(r["elevation"]), az_axis.index(r["azimuth"])
            sums[n, i, j] += r["error_cm"]
            count[n, i, j] += 1
    return np.where(count > 0, sums / np.maximum(count, 1), np.nan)


def draw_heatmap(grid_cm: np.ndarray, azimuths, elevations, path, title: str = "") -> None:
    """Error over azimuth x elevation as a PNG (like the seed's Fig. 4.8 / 5.6), with OpenCV."""
    import cv2

    g = np.asarray(grid_cm, dtype=np.float64)
    lo, hi = np.nanmin(g), np.nanmax(g)
    norm = np.nan_to_num((g - lo) / max(hi - lo, 1e-9))
    cell = 24
    img = cv2.applyColorMap((255 * norm[::-1]).astype(np.uint8), cv2.COLORMAP_JET)
    img[~np.isfinite(g[::-1])] = 160  # views without a result: grey, not the lowest colour
    img = cv2.resize(img, (cell * g.shape[1], cell * g.shape[0]), interpolation=cv2.INTER_NEAREST)
    pad_l, pad_b, pad_t = 60, 40, 30
    canvas = np.full((img.shape[0] + pad_b + pad_t, img.shape[1] + pad_l + 90, 3), 255, np.uint8)
    canvas[pad_t : pad_t + img.shape[0], pad_l : pad_l + img.shape[1]] = img
    font = cv2.FONT_HERSHEY_SIMPLEX
    for j, a in enumerate(azimuths):
        if j % max(1, len(azimuths) // 6) == 0:
            cv2.putText(
                canvas,
                f"{a:g}",
                (pad_l + j * cell, pad_t + img.shape[0] + 15),
                font,
                0.35,
                (0, 0, 0),
                1,
            )
    for i, e in enumerate(elevations):
        y = pad_t + (len(elevations) - 1 - i) * cell + cell // 2 + 4
        cv2.putText(canvas, f"{e:g}", (10, y), font, 0.35, (0, 0, 0), 1)
    cv2.putText(canvas, "azimuth (deg)", (pad_l, canvas.shape[0] - 8), font, 0.4, (0, 0, 0), 1)
    cv2.putText(canvas, title or "mean joint error (cm)", (pad_l, 18), font, 0.45, (0, 0, 0), 1)
    x0 = pad_l + img.shape[1] + 15
    cv2.putText(canvas, f"{hi:.1f} cm", (x0, pad_t + 10), font, 0.4, (0, 0, 0), 1)
    cv2.putText(canvas, f"{lo:.1f} cm", (x0, pad_t + img.shape[0]), font, 0.4, (0, 0, 0), 1)
    if not cv2.imwrite(str(path), canvas):
        raise InputError(f"expected a writable PNG path, got {path}")
