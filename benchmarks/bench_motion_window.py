"""The motion window's cost per frame beside the kNN query's, same clip and run.

    .venv/bin/python benchmarks/bench_motion_window.py --kb KB [--pool 1024] [--repeats 3]

Synthetic F5 tracks of the held-out CMU walk 02_01 (azimuth 35, elevation 20, no noise); the kNN
query (K = 4,096) is timed once, the rerank to ``--pool`` rows (``motion_window.motion_rerank``,
pfv's window: -10 ... +10 every 5 frames) ``--repeats`` times; process CPU time per frame, with
the load average. Prints figures; asserts nothing.
"""

import argparse
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # before numpy loads OpenBLAS

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from core.body.canonical import CANONICAL_JOINTS  # noqa: E402
from core.evaluation.synthetic import SyntheticConfig, synthesize_tracks  # noqa: E402
from core.ingest.mocap import load_clip  # noqa: E402
from core.knowledge.knowledge_base import load_knowledge_base  # noqa: E402
from core.knowledge.motion_window import motion_rerank  # noqa: E402
from core.knowledge.retrieval import query_tracks  # noqa: E402
from core.solve.config import load_solver_config  # noqa: E402
from core.solve.neighbours import retriever_for  # noqa: E402

CLIP = ROOT.parent / "shared" / "data" / "cmu_bvh" / "daz" / "02_01.bvh"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--kb", type=Path, required=True)
    ap.add_argument("--pool", type=int, default=1024)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    kb = load_knowledge_base(args.kb)
    pfv = load_solver_config("pfv")
    clip = load_clip(CLIP, fps=kb.settings.fps)
    synth = SyntheticConfig(azimuth_deg=35.0, elevation_deg=20.0, fps=clip.fps)
    tracks = synthesize_tracks(clip.positions, CANONICAL_JOINTS, synth)
    points, m = tracks.image_up(), tracks.n_frames
    retriever = retriever_for(kb, "F5")
    query_tracks({"F5": retriever}, points[:2], tracks.joint_names, 16)  # warm the tree
    t0 = time.process_time()
    nb = query_tracks({"F5": retriever}, points, tracks.joint_names, pfv.k)
    knn = (time.process_time() - t0) / m
    print(f"{kb.n_poses} poses x {kb.n_cameras} cameras, {m} frames, K = {pfv.k}")
    print(f"kNN query: {1e3 * knn:.1f} ms CPU per frame (load {os.getloadavg()[0]:.1f})")
    for _ in range(args.repeats):
        t0 = time.process_time()
        motion_rerank(
            kb, points, tracks.joint_names, nb, args.pool, pfv.motion_window, pfv.motion_step
        )
        t = (time.process_time() - t0) / m
        print(
            f"motion rerank: {1e3 * t:.1f} ms CPU per frame, {t / knn:.2f}x the kNN query "
            f"(load {os.getloadavg()[0]:.1f})"
        )


if __name__ == "__main__":
    main()
