"""Video-solver speed: frames per second of ``solve_motion`` and where the time goes.

Prints figures; asserts nothing about time.

    .venv/bin/python benchmarks/bench_video.py                  # ch5, ch4, pfv on out/kb_eval
    .venv/bin/python benchmarks/bench_video.py --configs ch5 --repeats 5
    .venv/bin/python benchmarks/bench_video.py --configs ch5 --repeats 1 --profile 25
    .venv/bin/python benchmarks/bench_video.py --configs ch5 out/ch5_nfev10.toml --leafsize 32

The knowledge base is ``out/kb_eval``: the full shared human data (56,335 poses x 252 cameras,
F5 and F14) with six test clips held out, among them cmu_02_01 and cmu_49_06, whose synthetic tracks
(azimuth 35, elevation 20, no noise) are solved here. The kd-tree is loaded from its saved
pickle (built by the first solve on that folder) and warmed by one untimed solve before any
timing. Each (config, clip) is solved ``--repeats`` times; the load average (``uptime``) is
recorded before and after every run because the machine is shared, and the process CPU time
beside the wall time shows how much of the wall time was spent waiting for a core ("cpu fps" =
frames per CPU second: what one otherwise idle core would give). BLAS runs on one thread
(``OPENBLAS_NUM_THREADS=1`` unless set): on 2 loaded cores its own threads only compete.
``--profile N`` runs cProfile over the last solve of each (config, clip) and prints the N
functions with the most own time.

The split comes from ``SolveResult.seconds``: retrieval (kNN query + OLNG), camera (view votes,
scale and root), solve (per-frame local model + energy minimisation + gap blending) and the
rest (assembling the world motion). A separate untimed-by-the-solver pass times the kNN query
and OLNG alone on the same tracks.
"""

import argparse
import cProfile
import io
import json
import os
import pstats
import subprocess
import sys
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # before numpy loads OpenBLAS

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from core.body.canonical import CANONICAL_JOINTS  # noqa: E402
from core.evaluation.synthetic import F5, SyntheticConfig, synthesize_tracks  # noqa: E402
from core.ingest.mocap import load_clip  # noqa: E402
from core.knowledge.knowledge_base import load_knowledge_base  # noqa: E402
from core.knowledge.retrieval import cached_retriever, query_tracks  # noqa: E402
from core.knowledge.selection import select_neighbours  # noqa: E402
from core.solve.config import load_solver_config  # noqa: E402
from core.solve.neighbours import retriever_for, use_retriever  # noqa: E402
from core.solve.video import solve_motion  # noqa: E402

DATA = ROOT.parent / "shared" / "data"
CLIPS = {
    "02_01 walk": DATA / "cmu_bvh" / "daz" / "02_01.bvh",
    "49_06 cartwheel": DATA / "cmu_deepmimic" / "49_06.txt",
}
AZ, EL = 35.0, 20.0


def uptime() -> str:
    return subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip()


def load_average() -> str:
    """The 1/5/15-minute load averages."""
    return " ".join(f"{x:.2f}" for x in os.getloadavg())


def clip_tracks(kb, path: Path):
    clip = load_clip(path, fps=kb.settings.fps)
    held = {c["clip_id"] for c in kb.clips}
    if clip.meta.get("clip_id") in held:
        raise SystemExit(f"{path.name} is in the knowledge base; it must be held out")
    config = SyntheticConfig(joints=F5, azimuth_deg=AZ, elevation_deg=EL, fps=clip.fps)
    return synthesize_tracks(clip.positions, CANONICAL_JOINTS, config)


def time_solve(kb, tracks, config, profile: int = 0) -> dict:
    before = load_average()
    prof = cProfile.Profile() if profile else None
    c0 = time.process_time()
    if prof:
        prof.enable()
    result = solve_motion(kb, tracks, config)
    if prof:
        prof.disable()
    cpu = time.process_time() - c0
    s = dict(result.seconds)
    s["assemble"] = s["total"] - s["retrieval"] - s["camera"] - s["solve"]
    return {
        "fps": tracks.n_frames / s["total"],
        "seconds": s,
        "cpu_seconds": cpu,
        "cpu_fps": tracks.n_frames / cpu,
        "load_before": before,
        "load_after": load_average(),
        "profile": _top_functions(prof, profile) if prof else None,
    }


def _top_functions(prof: cProfile.Profile, n: int) -> str:
    buf = io.StringIO()
    pstats.Stats(prof, stream=buf).sort_stats("tottime").print_stats(n)
    return buf.getvalue()


def time_retrieval_parts(kb, tracks, config) -> dict:
    """ms per frame of the kNN query and of OLNG alone (best of 3)."""
    r = retriever_for(kb, "F5")
    k = min(config.k, r.n_rows)
    knn, olng = [], []
    for _ in range(3):
        t0 = time.perf_counter()
        nb = query_tracks({"F5": r}, tracks.image_up(), tracks.joint_names, k)
        t1 = time.perf_counter()
        if config.use_olng:
            select_neighbours(
                kb, nb, window=config.window, k_hat=min(config.k_hat, k), two_way=config.two_way
            )
        t2 = time.perf_counter()
        knn.append(t1 - t0)
        olng.append(t2 - t1)
    m = tracks.n_frames
    return {"knn_ms": 1000 * min(knn) / m, "olng_ms": 1000 * min(olng) / m}


def machine() -> str:
    cpu = next(
        (ln.split(":", 1)[1].strip() for ln in open("/proc/cpuinfo") if "model name" in ln), "?"
    )
    return f"nproc {os.cpu_count()}, {cpu}"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--kb", type=Path, default=ROOT / "out" / "kb_eval")
    ap.add_argument("--configs", nargs="+", default=["ch5", "ch4", "pfv"])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--json", type=Path, default=None, help="also write the raw figures here")
    ap.add_argument("--profile", type=int, default=0, help="print the N top functions (cProfile)")
    ap.add_argument(
        "--leafsize",
        type=int,
        default=None,
        help="kd-tree leaf size of the F5 tree (default: the solver's own, 64); a tree of another "
        "leaf size is built once and kept beside the knowledge base like the default one",
    )
    args = ap.parse_args()

    blas = os.environ.get("OPENBLAS_NUM_THREADS")
    print(f"machine: {machine()}; OPENBLAS_NUM_THREADS={blas}; uptime: {uptime()}")
    t0 = time.perf_counter()
    kb = load_knowledge_base(args.kb)
    print(
        f"knowledge base {args.kb}: {len(kb.positions):,} poses x {len(kb.cameras)} cameras, "
        f"loaded in {time.perf_counter() - t0:.2f} s"
    )
    tracks = {name: clip_tracks(kb, path) for name, path in CLIPS.items()}
    t0 = time.perf_counter()
    if args.leafsize is not None:  # the solver's retriever_for then finds this tree
        r = cached_retriever(kb, kb.meta["folder"], "F5", leafsize=args.leafsize)
        use_retriever(kb, r)
    print(f"kd-tree leafsize {retriever_for(kb, 'F5').leafsize}")
    print(f"kd-tree ready (pickle load, untimed below) in {time.perf_counter() - t0:.1f} s")
    solve_motion(kb, tracks["02_01 walk"], load_solver_config("ch5"))  # warm-up, untimed

    out = []
    for cfg_name in args.configs:
        config = load_solver_config(cfg_name)
        for clip_name, tr in tracks.items():
            runs = [
                time_solve(kb, tr, config, args.profile if i == args.repeats - 1 else 0)
                for i in range(args.repeats)
            ]
            parts = time_retrieval_parts(kb, tr, config)
            out.append(
                {
                    "config": cfg_name,
                    "clip": clip_name,
                    "n_frames": tr.n_frames,
                    "runs": runs,
                    **parts,
                }
            )
            fps = sorted(r["fps"] for r in runs)
            med = runs[int(np.argsort([r["fps"] for r in runs])[len(runs) // 2])]
            ms = {k: 1000 * v / tr.n_frames for k, v in med["seconds"].items()}
            print(
                f"{cfg_name} K={config.k}->{config.k_hat} {'OLNG' if config.use_olng else 'kNN'} "
                f"{clip_name} ({tr.n_frames} frames): fps min {fps[0]:.1f} median "
                f"{fps[len(fps) // 2]:.1f} max {fps[-1]:.1f} | median run ms/frame: retrieval "
                f"{ms['retrieval']:.1f} (kNN {parts['knn_ms']:.1f} + OLNG {parts['olng_ms']:.1f} "
                f"alone), camera {ms['camera']:.1f}, solve {ms['solve']:.1f}, assemble "
                f"{ms['assemble']:.1f}, total {ms['total']:.1f}; cpu/wall "
                f"{med['cpu_seconds'] / med['seconds']['total']:.2f}, cpu fps {med['cpu_fps']:.1f}"
            )
            for i, r in enumerate(runs):
                print(
                    f"    run {i + 1}: {r['fps']:.1f} fps, load before {r['load_before']} "
                    f"after {r['load_after']}"
                )
            if runs[-1]["profile"]:
                print(runs[-1]["profile"])
    print(f"uptime at the end: {uptime()}")
    if args.json:
        args.json.write_text(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
