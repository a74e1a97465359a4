"""Speed of *Re-solve Around Frame* (``core.solve.resolve.resolve_window``) against the full solve
of the same clip, in one run. Prints figures; asserts nothing about time.

    .venv/bin/python benchmarks/bench_resolve.py                       # KB built here, 05_01
    .venv/bin/python benchmarks/bench_resolve.py --kb out/kb_eval \
        --clip ../shared/data/cmu_bvh/daz/02_01.bvh

Without ``--kb`` the knowledge base is built in memory from ``../shared/data/deepmimic`` and
``cmu_bvh/daz`` without CMU subjects 02 and 05 (about 6,000 poses on the seed's 252 cameras), and
the held-out walk 05_01 (149 frames at 30 fps) is solved. The clip's synthetic F5 tracks (azimuth
35, elevation 20, no noise) are solved in full (pfv), then the right wrist's marker is moved by
(25, -15) px on the middle frame (made a key frame) and the ``--window`` frames around it are
re-solved. Each is run ``--repeats`` times after one untimed warm-up; the medians are printed,
wall-clock and process CPU time (the machine is shared: CPU time is what one free core gives),
with the load average before and after. BLAS runs on one thread (``OPENBLAS_NUM_THREADS=1``
unless set), as in ``bench_video.py``.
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
from core.formats.tracks import Tracks  # noqa: E402
from core.ingest.mocap import load_clip, load_library  # noqa: E402
from core.knowledge.knowledge_base import (  # noqa: E402
    KBSettings,
    build_knowledge_base,
    load_knowledge_base,
)
from core.solve.config import load_solver_config  # noqa: E402
from core.solve.resolve import DEFAULT_WINDOW, resolve_window, window_span  # noqa: E402
from core.solve.video import solve_motion  # noqa: E402

DATA = ROOT.parent / "shared" / "data"


def load_average() -> str:
    return " ".join(f"{x:.2f}" for x in os.getloadavg())


def timed(fn, repeats: int):
    """(result, median wall s, median CPU s) of ``fn()`` over ``repeats`` runs after a warm-up."""
    fn()
    walls, cpus = [], []
    for _ in range(repeats):
        w, c = time.perf_counter(), time.process_time()
        out = fn()
        walls.append(time.perf_counter() - w)
        cpus.append(time.process_time() - c)
    return out, statistics.median(walls), statistics.median(cpus)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--kb", type=Path, default=None, help="a saved knowledge base folder")
    ap.add_argument("--clip", type=Path, default=DATA / "cmu_bvh" / "daz" / "05_01.bvh")
    ap.add_argument("--config", default="pfv")
    ap.add_argument("--window", type=int, default=DEFAULT_WINDOW)
    ap.add_argument("--repeats", type=int, default=3)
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
    frame = m // 2
    points = np.array(tracks.points)
    points[frame, tracks.joint_names.index("right_wrist")] += (25.0, -15.0)
    edited = Tracks(points, tracks.joint_names, tracks.fps, tracks.image_size, (frame,))
    print(
        f"knowledge base: {kb.n_poses} poses x {kb.n_cameras} cameras; clip {args.clip.name}, "
        f"{m} frames; {args.config}, k = {config.k}; load average {load_average()}"
    )
    full, full_wall, full_cpu = timed(lambda: solve_motion(kb, tracks, config), args.repeats)
    redo = lambda: resolve_window(kb, edited, full, frame, config, window=args.window)  # noqa: E731
    part, part_wall, part_cpu = timed(redo, args.repeats)
    first, end = window_span(m, frame, args.window)
    n = end - first
    print(f"load average after: {load_average()}")
    print(f"full solve, {m} frames: {1000 * full_wall:.0f} ms wall, {1000 * full_cpu:.0f} ms CPU")
    print(
        f"re-solve of frames {first}-{end - 1} ({n}): {1000 * part_wall:.0f} ms wall, "
        f"{1000 * part_cpu:.0f} ms CPU (retrieval {1000 * part.seconds['retrieval']:.0f}, "
        f"fit {1000 * part.seconds['solve']:.0f} ms wall in the last run)"
    )
    print(
        f"ratio re-solve / full: {part_wall / full_wall:.2f} wall, {part_cpu / full_cpu:.2f} CPU; "
        f"per frame {1000 * part_wall / n:.1f} vs {1000 * full_wall / m:.1f} ms wall"
    )


if __name__ == "__main__":
    main()
