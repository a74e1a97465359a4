"""Quadruped benchmark (seed ch. 8.5): knowledge base, retrieval, logical search, reconstruction.

Prints markdown tables (pasted into benchmarks/QUADRUPED_RESULTS.md) and writes the error heat
maps; asserts nothing.

    python benchmarks/bench_quadruped.py                     # the seed's 37 x 7 test views
    python benchmarks/bench_quadruped.py --views coarse      # azimuth 0-30-180 x elevation 0-20-60
    python benchmarks/bench_quadruped.py --tracked F5        # only head and paws tracked (seed)

Knowledge base: the 41 MANN dog BVH clips at 30 fps minus the held-out test clips (by clip id),
the seed's 360 cameras (azimuth 0-10-350 x elevation 0-10-90). Test clips: their first
``--frames`` frames, every frame labelled by its gait (core/quadruped/gait.py). One BLAS thread:
on this shared 2-core machine a threaded BLAS makes small matrix work 10-100x slower.
"""

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from collections import Counter  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from core.quadruped.evaluation import (  # noqa: E402
    SEED_AZIMUTHS,
    SEED_ELEVATIONS,
    error_grid,
    evaluate_quadruped,
    write_heatmap,
)
from core.quadruped.gait import gait_labels  # noqa: E402
from core.quadruped.knowledge_base import (  # noqa: E402
    QuadrupedKBSettings,
    features_3d,
    load_or_build,
)
from core.quadruped.logical_search import logical_search  # noqa: E402
from core.quadruped.readers import load_quadruped_library, read_quadruped  # noqa: E402
from core.quadruped.reconstruction import QuadrupedSolverConfig  # noqa: E402
from core.quadruped.retrieval import Retriever3D, lng_select, retriever_2d  # noqa: E402

DATA = ROOT.parent / "shared" / "data" / "quadruped"
MANN = DATA / "mann_dog_bvh"
# walk + canter (dog_walk00), walk + trot (dog_walk03), canter (dog_run00), sit and stand
TEST = ("D1_007_KAN01_001", "D1_009_KAN01_001", "D1_010_KAN01_001", "D1_004_KAN01_001")
COARSE = (tuple(float(a) for a in range(0, 181, 30)), (0.0, 20.0, 40.0, 60.0))


def peak_gb() -> float:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) * 1024 / 1e9
    return float("nan")


def stride_frames(heights: np.ndarray, lo: int = 8, hi: int = 40) -> int:
    """The lag (frames) of the strongest autocorrelation of (n, 4) paw heights in [lo, hi]."""
    h = heights - heights.mean(axis=0)
    ac = [np.sum(h[:-lag] * h[lag:]) for lag in range(lo, hi + 1)]
    return lo + int(np.argmax(ac))


def kb_gaits(kb, clips) -> np.ndarray:
    """(N,) gait of every knowledge-base pose (clips in the kb's order)."""
    by_id = {c.meta["clip_id"]: c for c in clips}
    out = []
    for row in kb.clips:
        clip = by_id[row["clip_id"]]
        out.append(gait_labels(clip.positions, kb.marker_set, clip.fps))
    return np.concatenate(out)


def retrieval_section(kb, tests, gaits_kb) -> None:
    print("\n## Retrieval on one cycle per gait (K = 256)\n")
    print(
        "| gait | clip, frames | feature set | kNN: neighbours of the gait | LNG (Z = 10): "
        "weight on the gait | logical search: iterations, new per iteration | segments | "
        "frames of the gait | s |"
    )
    print("|---|---|---|---:|---:|---|---:|---:|---:|")
    for gait in ("walk", "trot", "canter"):
        found = None
        for clip in tests:
            labels = gait_labels(clip.positions, kb.marker_set, clip.fps)
            run = np.flatnonzero(labels == gait)
            if len(run) >= 40:
                found = (clip, labels, run[len(run) // 2 - 10])
                break
        if found is None:
            print(f"| {gait} | no held-out run | | | | | | | |")
            continue
        clip, labels, start = found
        paws = clip.positions[:, kb.marker_set.index(kb.marker_set.paws), 2]
        length = stride_frames(paws[start : start + 60])
        stop = start + length
        for fset in ("F5p", "F5v", "F5a"):
            r = Retriever3D(kb, fset)
            query = features_3d(clip, kb.marker_set)[fset][start:stop]
            poses, dist = r.query(query, 256)
            knn = float(np.mean(gaits_kb[poses] == gait))
            sel = lng_select(kb, poses, dist, window=10, k_hat=256)
            w = sel.weights
            lng = float(np.sum(w * (gaits_kb[sel.poses] == gait)) / max(w.sum(), 1e-12))
            t = time.perf_counter()
            res = logical_search(r, query, k=256)
            sec = time.perf_counter() - t
            first = [kb.clips[s.clip]["first_pose"] for s in res.segments]
            spans = [
                np.arange(f + s.start, f + s.stop) for f, s in zip(first, res.segments, strict=True)
            ]
            frames = np.concatenate(spans) if spans else np.zeros(0, dtype=int)
            precision = float(np.mean(gaits_kb[frames] == gait)) if len(frames) else float("nan")
            print(
                f"| {gait} | {clip.meta['clip_id']} {start}-{stop - 1} | {fset} | {knn:.2f} | "
                f"{lng:.2f} | {res.iterations}, {res.new_per_iteration} | {len(res.segments)} | "
                f"{precision:.2f} of {len(frames)} | {sec:.1f} |"
            )


def reconstruction_section(kb, tests, azimuths, elevations, out: Path, tracked: str) -> dict:
    config = QuadrupedSolverConfig()
    t = time.perf_counter()
    report = evaluate_quadruped(kb, tests, azimuths, elevations, config, tracked=tracked)
    seconds = time.perf_counter() - t
    s = report["summary"]
    print(
        f"\n## Reconstruction: {len(azimuths)} x {len(elevations)} views, tracked {tracked}, "
        f"{seconds:.0f} s\n"
    )
    print("| gait | frames (all views) | solve cm | naive baseline cm | solve better by |")
    print("|---|---:|---:|---:|---:|")
    for g in ("walk", "trot", "pace", "canter", "other", "all"):
        if g in s:
            v = s[g]
            print(
                f"| {g} | {v['frames']} | {v['solve_cm']:.2f} | {v['baseline_cm']:.2f} | "
                f"{100 * v['gain']:.1f} % |"
            )
    print(
        f"\nsolve frames per second (retrieval + LNG + camera + PCA + least squares): "
        f"{s['fps']:.0f}"
    )
    per_clip = {}
    for r in report["rows"]:
        d = per_clip.setdefault(r["clip"], [0, 0.0, 0.0])
        d[0] += r["n_frames"]
        d[1] += r["error_cm"] * r["n_frames"]
        d[2] += r["baseline_cm"] * r["n_frames"]
    print("\n| clip | solve cm | baseline cm |\n|---|---:|---:|")
    for name, (n, e, b) in per_clip.items():
        print(f"| {name} | {e / n:.2f} | {b / n:.2f} |")
    for key, name in (("error_cm", "solve"), ("baseline_cm", "baseline")):
        grid = error_grid(report["rows"], azimuths, elevations, key)
        path = out / f"heat_quadruped_{name}{'' if tracked == 'all' else '_' + tracked}.png"
        write_heatmap(grid, azimuths, elevations, path, f"dog, {name}: mean marker error (cm)")
        print(
            f"\n{name} error by view (rows: elevation {elevations[0]:g}..{elevations[-1]:g}; "
            f"written {path.name}): min {np.nanmin(grid):.2f}, max {np.nanmax(grid):.2f} cm"
        )
        side = grid[:, [0, -1]].mean()
        mid = grid[:, len(azimuths) // 2].mean()
        print(
            f"side views (azimuth {azimuths[0]:g}, {azimuths[-1]:g}) {side:.2f} cm, "
            f"azimuth {azimuths[len(azimuths) // 2]:g} {mid:.2f} cm; elevation "
            f"{elevations[0]:g} {grid[0].mean():.2f}, {elevations[-1]:g} {grid[-1].mean():.2f}"
        )
    return report


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--views", choices=("seed", "coarse"), default="seed")
    ap.add_argument("--frames", type=int, default=300, help="frames per test clip (30 fps)")
    ap.add_argument("--kb", type=Path, default=Path("/tmp/pfv_quadruped_kb"), help="cache folder")
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks")
    ap.add_argument("--json", type=Path, default=None, help="write every row here")
    ap.add_argument("--tracked", default="all", help="markers tracked: all, or F5 (the seed's)")
    ap.add_argument("--no-retrieval", action="store_true", help="skip the retrieval section")
    args = ap.parse_args()
    azimuths, elevations = (SEED_AZIMUTHS, SEED_ELEVATIONS) if args.views == "seed" else COARSE

    t = time.perf_counter()
    kb, built = load_or_build([MANN], args.kb, QuadrupedKBSettings(exclude=TEST))
    kb_s = time.perf_counter() - t
    t = time.perf_counter()
    retriever_2d(kb)
    tree_s = time.perf_counter() - t
    print("# Quadruped benchmark\n")
    print(
        f"knowledge base: {kb.n_poses} poses of {len(kb.clips)} clips x {kb.n_cameras} cameras "
        f"= {kb.n_poses * kb.n_cameras} F5 rows; {'built' if built else 'loaded'} in {kb_s:.1f} s,"
        f" 2D kd-tree {tree_s:.1f} s; peak memory {peak_gb():.2f} GB"
    )
    clips, _ = load_quadruped_library([MANN], exclude=TEST)
    gaits_kb = kb_gaits(kb, clips)
    print("knowledge-base poses by gait:", dict(Counter(gaits_kb).most_common()))
    tests = []
    for name in TEST:
        c = read_quadruped(MANN / f"{name}.bvh")
        tests.append(type(c)(c.positions[: args.frames], c.marker_names, c.fps, c.name, c.meta))
    for c in tests:
        g = Counter(gait_labels(c.positions, kb.marker_set, c.fps))
        print(f"test {c.meta['clip_id']} ({c.meta['label']}): {c.n_frames} frames, {dict(g)}")
    if not args.no_retrieval:
        retrieval_section(kb, tests, gaits_kb)
    report = reconstruction_section(kb, tests, azimuths, elevations, args.out, args.tracked)
    print(f"\npeak memory {peak_gb():.2f} GB")
    if args.json:
        args.json.write_text(json.dumps(report, indent=1))


if __name__ == "__main__":
    main()
