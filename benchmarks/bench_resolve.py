"""Speed and accuracy of *Re-solve Around Frame* (``core.solve.resolve.resolve_window``): the
uncached re-solve ("old": the window solved again from the result) against the cached one
("new": from the full solve's ``resolve_cache.ResolveCache``), in one run. Prints figures;
asserts nothing about time.

    .venv/bin/python benchmarks/bench_resolve.py                       # KB built here, 05_01
    .venv/bin/python benchmarks/bench_resolve.py --kb out/kb_eval \\
        --clip ../shared/data/cmu_bvh/daz/02_01.bvh

Without ``--kb`` the knowledge base is built in memory from ``../shared/data/deepmimic`` and
``cmu_bvh/daz`` without CMU subjects 02 and 05 (about 6,000 poses on the seed's 252 cameras), and
the held-out walk 05_01 (149 frames at 30 fps) is solved. Its synthetic F5 tracks (azimuth 35,
elevation 20, no noise) are solved in full (pfv), then the right wrist's marker is moved by
(25, -15) px on the middle frame (made a key frame) and the ``--window`` frames around it are
re-solved, old and new. Each is timed ``--repeats`` times after one untimed warm-up (the new
one each time from a fresh cache of the same solve: a used cache has nothing left to do);
medians of wall-clock and process CPU time (the machine is shared: CPU time is what one free
core gives), with the load average before and after. BLAS runs on one thread
(``OPENBLAS_NUM_THREADS=1`` unless set), as in ``bench_video.py``.

Accuracy (eq. 4.13, cm, normalised poses, the re-solved window's frames against the truth) on
``--frames`` edited frames and two edits: "move" is the timed one (the marker moved off the
truth), "fix" solves tracks whose wrist is off by (25, -15) px on the frame and then puts it
back on the truth (what a user does). With the naive baseline of the same run: per frame the
mean of the neighbours the new re-solve fits (the OLNG's selection of the edited tracks).
"""

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # before numpy loads OpenBLAS

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from core.body.canonical import CANONICAL_JOINTS  # noqa: E402
from core.evaluation.synthetic import F5, SyntheticConfig, synthesize_tracks  # noqa: E402
from core.evaluation.video import normalised_truth  # noqa: E402
from core.formats.tracks import Tracks  # noqa: E402
from core.ingest.mocap import load_clip, load_library  # noqa: E402
from core.knowledge.knowledge_base import (  # noqa: E402
    KBSettings,
    build_knowledge_base,
    load_knowledge_base,
)
from core.solve.config import load_solver_config  # noqa: E402
from core.solve.neighbours import neighbour_mean  # noqa: E402
from core.solve.resolve import DEFAULT_WINDOW, resolve_window, window_span  # noqa: E402
from core.solve.resolve_cache import solve_with_cache  # noqa: E402
from core.solve.video import solve_motion  # noqa: E402

DATA = ROOT.parent / "shared" / "data"
MOVE = (25.0, -15.0)


def load_average() -> str:
    return " ".join(f"{x:.2f}" for x in os.getloadavg())


def timed(fn, repeats: int):
    """(last result, median wall s, median CPU s) of ``fn(i)`` for i = 1..repeats, after an
    untimed ``fn(0)``."""
    fn(0)
    walls, cpus = [], []
    for i in range(1, repeats + 1):
        w, c = time.perf_counter(), time.process_time()
        out = fn(i)
        walls.append(time.perf_counter() - w)
        cpus.append(time.process_time() - c)
    return out, statistics.median(walls), statistics.median(cpus)


def moved(tracks: Tracks, frame: int, by) -> Tracks:
    """The tracks with the right wrist moved by ``by`` px on ``frame``, that frame a key frame."""
    points = np.array(tracks.points)
    points[frame, tracks.joint_names.index("right_wrist")] += by
    return Tracks(points, tracks.joint_names, tracks.fps, tracks.image_size, (frame,))


def error_cm(result, truth: np.ndarray, span) -> float:
    a, b = span
    return float(100 * np.linalg.norm(result.normalised[a:b] - truth[a:b], axis=-1).mean())


def marker_px(result, tracks: Tracks, kb, frame: int) -> float:
    j = tracks.joint_names.index("right_wrist")
    px = result.projected_px(tracks.image_size)[frame, kb.joint_indices(["right_wrist"])[0]]
    return float(np.linalg.norm(px - tracks.points[frame, j]))


def speed(kb, tracks, config, frame: int, window: int, repeats: int) -> None:
    """The timed run: full solve (without and with its cache), old and new re-solve."""
    m = tracks.n_frames
    edited = moved(tracks, frame, MOVE)
    full, full_wall, full_cpu = timed(lambda i: solve_motion(kb, tracks, config), repeats)
    (_, cache), keep_wall, keep_cpu = timed(lambda i: solve_with_cache(kb, tracks, config), repeats)
    caches = [solve_with_cache(kb, tracks, config) for _ in range(repeats + 1)]
    print(f"load average before the re-solves: {load_average()}")
    redo = lambda i: resolve_window(kb, edited, full, frame, config, window=window)  # noqa: E731
    old, old_wall, old_cpu = timed(redo, repeats)

    def cached(i: int):
        result, cache = caches[i]
        return resolve_window(kb, edited, result, frame, config, window=window, cache=cache)

    new, new_wall, new_cpu = timed(cached, repeats)
    last = caches[repeats][1].last
    first, end = window_span(m, frame, window)
    n = end - first
    print(f"load average after: {load_average()}")
    print(f"full solve, {m} frames: {1000 * full_wall:.0f} ms wall, {1000 * full_cpu:.0f} ms CPU")
    print(
        f"full solve keeping its cache: {1000 * keep_wall:.0f} ms wall, {1000 * keep_cpu:.0f} ms "
        f"CPU ({keep_cpu / full_cpu:.2f}x); history {cache.history.nbytes(m, cache.k) >> 20} MiB"
    )
    print(
        f"old re-solve of frames {first}-{end - 1} ({n}): {1000 * old_wall:.0f} ms wall, "
        f"{1000 * old_cpu:.0f} ms CPU (retrieval {1000 * old.seconds['retrieval']:.0f}, fit "
        f"{1000 * old.seconds['solve']:.0f} ms wall in the last run)"
    )
    s0, s1 = last["refit"]
    print(
        f"new re-solve: {1000 * new_wall:.0f} ms wall, {1000 * new_cpu:.0f} ms CPU (retrieval "
        f"{1000 * new.seconds['retrieval']:.0f}, fit {1000 * new.seconds['solve']:.0f} ms wall "
        f"in the last run); frames queried again {last['requeried'].tolist()}, refitted "
        f"{s0}-{s1 - 1}"
    )
    print(
        f"ratio new / old: {new_wall / old_wall:.2f} wall, {new_cpu / old_cpu:.2f} CPU; "
        f"old / full {old_cpu / full_cpu:.2f} CPU"
    )
    out = np.r_[0:first, end:m]
    same = all(
        np.array_equal(getattr(new, k)[out], getattr(full, k)[out], equal_nan=True)
        for k in ("positions", "rotations", "root_trajectory", "camera", "residual_px")
    )
    print(f"new re-solve: frames outside the window bit-identical to the full solve: {same}")


def accuracy(kb, tracks, truth, config, frames, window: int) -> None:
    """Old and new re-solve against the truth on each edited frame, both edits."""
    m = tracks.n_frames
    rows = {"move": [], "fix": []}
    plain, plain_cache = solve_with_cache(kb, tracks, config)
    del plain_cache
    for frame in frames:
        span = window_span(m, frame, window)
        for edit in rows:
            if edit == "move":
                start, edited = tracks, moved(tracks, frame, MOVE)
                before, cache = plain, solve_with_cache(kb, start, config)[1]
            else:
                start, edited = moved(tracks, frame, MOVE), moved(tracks, frame, (0.0, 0.0))
                before, cache = solve_with_cache(kb, start, config)
            old = resolve_window(kb, edited, before, frame, config, window=window)
            new = resolve_window(kb, edited, before, frame, config, window=window, cache=cache)
            sel = cache.history.selection
            a, b = span
            base = neighbour_mean(kb, sel.poses[a:b], sel.cameras[a:b])
            base_cm = float(100 * np.linalg.norm(base - truth[a:b], axis=-1).mean())
            row = (
                error_cm(before, truth, span),
                error_cm(old, truth, span),
                error_cm(new, truth, span),
                base_cm,
                marker_px(old, edited, kb, frame),
                marker_px(new, edited, kb, frame),
            )
            rows[edit].append(row)
            print(
                f"{edit} frame {frame:3d}: before {row[0]:.3f} cm, old {row[1]:.3f}, new "
                f"{row[2]:.3f}, baseline {row[3]:.3f}; marker {row[4]:.1f} / {row[5]:.1f} px"
            )
    for edit, r in rows.items():
        r = np.array(r)
        mean = r.mean(axis=0)
        print(
            f"{edit}, mean of {len(r)}: before {mean[0]:.3f} cm, old {mean[1]:.3f}, new "
            f"{mean[2]:.3f} (new / old {mean[2] / mean[1]:.3f}), baseline {mean[3]:.3f}; "
            f"marker old {mean[4]:.2f} px, new {mean[5]:.2f} px"
        )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--kb", type=Path, default=None, help="a saved knowledge base folder")
    ap.add_argument("--clip", type=Path, default=DATA / "cmu_bvh" / "daz" / "05_01.bvh")
    ap.add_argument("--config", default="pfv")
    ap.add_argument("--window", type=int, default=DEFAULT_WINDOW)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument(
        "--frames", type=int, nargs="*", default=None, help="edited frames of the accuracy part"
    )
    ap.add_argument("--no-accuracy", action="store_true")
    args = ap.parse_args()
    if args.kb is None:
        clips, _ = load_library(
            [DATA / "deepmimic", DATA / "cmu_bvh" / "daz"], exclude=["cmu_02", "cmu_05"]
        )
        kb = build_knowledge_base(clips, KBSettings())
    else:
        kb = load_knowledge_base(args.kb)
    clip = load_clip(args.clip, fps=kb.settings.fps)
    if clip.meta.get("clip_id") in {c["clip_id"] for c in kb.clips}:
        raise SystemExit(f"{args.clip.name} is in the knowledge base; it must be held out")
    camera = SyntheticConfig(joints=F5, azimuth_deg=35.0, elevation_deg=20.0, fps=clip.fps)
    tracks = synthesize_tracks(clip.positions, CANONICAL_JOINTS, camera)
    config = load_solver_config(args.config)
    m = tracks.n_frames
    print(
        f"knowledge base: {kb.n_poses} poses x {kb.n_cameras} cameras; clip {args.clip.name}, "
        f"{m} frames; {args.config}, k = {config.k}; load average {load_average()}"
    )
    speed(kb, tracks, config, m // 2, args.window, args.repeats)
    if not args.no_accuracy:
        frames = args.frames if args.frames is not None else [m // 6 * i for i in range(1, 6)]
        accuracy(kb, tracks, normalised_truth(kb, clip), config, frames, args.window)


if __name__ == "__main__":
    main()
