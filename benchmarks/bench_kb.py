"""Knowledge-base benchmark: build time, peak memory, load time and kNN query time.

Prints figures; asserts nothing about time. Each heavy stage runs in its own subprocess so its
peak resident memory (``VmHWM``) is its own.

    .venv/bin/python benchmarks/bench_kb.py            # all shared human data x 252 cameras
    .venv/bin/python benchmarks/bench_kb.py --scale    # >= 300k poses x 252 (120 Hz, mirrored)

The held-out clip cmu_02_01 (all its conversions) is excluded from the knowledge base; its
``cmu_bvh/daz/02_01.bvh`` version, seen at azimuth 35, elevation 20, gives the query frames.
Resampling at 120 Hz and mirroring are only a device to scale the data up.
"""

import argparse
import inspect
import json
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from core.body.canonical import CANONICAL_JOINTS  # noqa: E402
from core.evaluation.synthetic import SyntheticConfig, synthesize_tracks  # noqa: E402
from core.ingest.mocap import load_clip, load_library  # noqa: E402
from core.knowledge.knowledge_base import (  # noqa: E402
    KBSettings,
    build_knowledge_base,
    load_knowledge_base,
    save_knowledge_base,
)
from core.knowledge.retrieval import Retriever, clear_tree_cache  # noqa: E402
from core.knowledge.selection import select_neighbours  # noqa: E402
from core.parallel import usable_cores  # noqa: E402

DATA = ROOT.parent / "shared" / "data"
HELD_OUT = "cmu_02_01"
QUERY_CLIP = DATA / "cmu_bvh" / "daz" / "02_01.bvh"
SCALE_POSES = 300_000
N_QUERY = 300
KS = (256, 4096)


def peak_gb() -> float:
    """This process's peak resident memory (VmHWM) in GB."""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) * 1024 / 1e9
    return float("nan")


def folder_bytes(folder: Path) -> int:
    return sum(p.stat().st_size for p in Path(folder).iterdir() if p.is_file())


# --- stages (each runs in a subprocess and prints one JSON line) -------------------------------


def stage_build(work: Path, scale: bool) -> dict:
    fps = 120.0 if scale else 30.0
    t0 = time.perf_counter()
    # as `python -m core kb build` does by default: one worker process per usable core
    clips, skipped = load_library([DATA], fps=fps, exclude=(HELD_OUT,), workers=usable_cores())
    out = {"load_s": time.perf_counter() - t0, "load_peak_gb": peak_gb()}
    n = sum(c.n_frames for c in clips)
    out.update(n_clips_all=len(clips), n_poses_all=n)
    mirror = False
    if scale:
        mirror = n < SCALE_POSES
        per_frame = 2 if mirror else 1
        total, keep = 0, 0
        while total < SCALE_POSES and keep < len(clips):  # the first clips that pass 300k
            total += per_frame * clips[keep].n_frames
            keep += 1
        clips = clips[:keep]
    settings = KBSettings(fps=fps, mirror=mirror, exclude=(HELD_OUT,))
    t0 = time.perf_counter()
    kb = build_knowledge_base(clips, settings)
    out.update(build_s=time.perf_counter() - t0, build_peak_gb=peak_gb())
    out.update(n_clips=len(clips), mirror=mirror, fps=fps, n_poses=kb.n_poses)
    out.update(n_cameras=kb.n_cameras, n_rows=kb.n_poses * kb.n_cameras)
    kb.meta["skipped"] = skipped
    t0 = time.perf_counter()
    save_knowledge_base(kb, work / "kb", "bench")
    out.update(save_s=time.perf_counter() - t0, save_peak_gb=peak_gb())
    out["bytes_on_disk"] = folder_bytes(work / "kb")
    return out


def stage_load(work: Path, scale: bool) -> dict:
    times = []
    for _ in range(5):
        t0 = time.perf_counter()
        kb = load_knowledge_base(work / "kb")
        times.append(time.perf_counter() - t0)
    del kb
    return {"kb_load_s": min(times), "kb_load_first_s": times[0], "kb_load_peak_gb": peak_gb()}


def stage_tree(work: Path, scale: bool, leafsize: int) -> dict:
    kb = load_knowledge_base(work / "kb")
    base = peak_gb()
    t0 = time.perf_counter()
    r = Retriever(kb, "F5", leafsize=leafsize)
    out = {"tree_s": time.perf_counter() - t0, "tree_peak_gb": peak_gb(), "base_gb": base}
    out["tree_nodes"] = int(r.tree.size)
    path = work / f"tree_F5_{leafsize}.pkl"
    t0 = time.perf_counter()
    r.save_tree(path)
    out.update(tree_save_s=time.perf_counter() - t0, tree_bytes=path.stat().st_size)
    return out


def stage_tree_load(work: Path, scale: bool, leafsize: int) -> dict:
    kb = load_knowledge_base(work / "kb")
    t0 = time.perf_counter()
    Retriever.load_tree(kb, work / f"tree_F5_{leafsize}.pkl", "F5")
    return {"tree_load_s": time.perf_counter() - t0, "tree_load_peak_gb": peak_gb()}


def query_points(joints: tuple[str, ...], fps: float) -> np.ndarray:
    """(N_QUERY, len(joints), 2) image points of the held-out clip at az 35, el 20."""
    clip = load_clip(QUERY_CLIP, fps=120.0)  # 120 Hz gives >= 300 frames for either KB
    config = SyntheticConfig(joints=joints, azimuth_deg=35.0, elevation_deg=20.0)
    tracks = synthesize_tracks(clip.positions, CANONICAL_JOINTS, config)
    return tracks.image_up()[:N_QUERY]


def time_queries(r: Retriever, pts: np.ndarray, k: int, single: bool) -> tuple[float, object]:
    """ms per frame: one batch call (all frames) or one call per frame."""
    r.query(pts[:5], k)  # warm up
    t0 = time.perf_counter()
    if single:
        for t in range(len(pts)):
            nb = r.query(pts[t : t + 1], k)
    else:
        nb = r.query(pts, k)
    return 1000 * (time.perf_counter() - t0) / len(pts), nb


class _Prefix:
    """The first ``n_poses`` poses of a knowledge base (what Retriever and OLNG read)."""

    def __init__(self, kb, n_poses: int) -> None:
        c = kb.n_cameras
        self.cameras = kb.cameras
        self.normalisation = kb.normalisation
        self.feature_joints = kb.feature_joints
        self.features = {"F5": kb.features["F5"][: n_poses * c]}
        self.clip_of_pose = kb.clip_of_pose[:n_poses]
        self.frame_of_pose = kb.frame_of_pose[:n_poses]


def stage_query(work: Path, scale: bool, leafsize: int) -> dict:
    kb = load_knowledge_base(work / "kb")
    r = Retriever.load_tree(kb, work / f"tree_F5_{leafsize}.pkl", "F5")
    pts = query_points(r.joints, kb.settings.fps)
    out = {"n_query": len(pts)}
    for k in KS:
        out[f"batch_ms_{k}"], nb = time_queries(r, pts, k, single=False)
        out[f"single_ms_{k}"], _ = time_queries(r, pts, k, single=True)
        if k == 4096:
            t0 = time.perf_counter()
            select_neighbours(kb, nb, k_hat=256)
            out["olng_ms_4096_256"] = 1000 * (time.perf_counter() - t0) / len(pts)
    # query time against size: sub-trees on prefixes of the poses
    del r
    clear_tree_cache()
    rows = []
    for frac in (0.25, 0.5):
        sub = _Prefix(kb, int(round(frac * kb.n_poses)))
        t0 = time.perf_counter()
        rs = Retriever(sub, "F5", leafsize=leafsize)
        row = {"frac": frac, "n_rows": rs.n_rows, "tree_s": time.perf_counter() - t0}
        for k in KS:
            row[f"batch_ms_{k}"], _ = time_queries(rs, pts, k, single=False)
            row[f"single_ms_{k}"], _ = time_queries(rs, pts, k, single=True)
        rows.append(row)
        del rs
        clear_tree_cache()
    full = {"frac": 1.0, "n_rows": kb.n_poses * kb.n_cameras, "tree_s": float("nan")}
    full.update({key: out[key] for key in out if key.startswith(("batch", "single"))})
    out["by_size"] = rows + [full]
    return out


STAGES = {
    "build": stage_build,
    "load": stage_load,
    "tree": stage_tree,
    "tree_load": stage_tree_load,
    "query": stage_query,
}


def run_stage(name: str, work: Path, scale: bool, leafsize: int) -> dict:
    cmd = [sys.executable, __file__, "--stage", name, "--work", str(work), "--leafsize"]
    cmd += [str(leafsize)] + (["--scale"] if scale else [])
    t0 = time.perf_counter()
    res = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT)
    if res.returncode:
        sys.stderr.write(res.stderr)
        raise SystemExit(f"stage {name} failed ({res.returncode})")
    out = json.loads(res.stdout.strip().splitlines()[-1])
    out[f"{name}_wall_s"] = time.perf_counter() - t0
    return out


# --- report ------------------------------------------------------------------------------------


def machine() -> str:
    cpu = platform.processor() or "?"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    mem = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES") / 2**30
    return f"nproc {os.cpu_count()}, {cpu}, {mem:.0f} GiB RAM"


def report(r: dict, scale: bool, leafsize: int) -> str:
    title = "scale-up" if scale else "full shared human data"
    lines = [
        f"## {title}: {r['n_poses']:,} poses x {r['n_cameras']} cameras = {r['n_rows']:,} rows, "
        f"F5, leafsize {leafsize}",
        f"{time.strftime('%Y-%m-%d')}, {machine()}",
        f"library: {r['n_clips']} of {r['n_clips_all']} clips loaded ({r['n_poses_all']:,} poses)"
        f" at {r['fps']:g} Hz by {usable_cores()} worker processes (peak RSS: the parent's),"
        f" mirror {r['mirror']}, held out {HELD_OUT}",
        "",
        "| stage | seconds | peak RSS GB |",
        "|---|---:|---:|",
        f"| library load | {r['load_s']:.1f} | {r['load_peak_gb']:.2f} |",
        f"| knowledge-base build (features) | {r['build_s']:.1f} | {r['build_peak_gb']:.2f} |",
        f"| save | {r['save_s']:.1f} | {r['save_peak_gb']:.2f} |",
        f"| load (memory-mapped, warm cache) | {r['kb_load_s']:.4f} | {r['kb_load_peak_gb']:.2f} |",
        f"| kd-tree build | {r['tree_s']:.1f} | {r['tree_peak_gb']:.2f} |",
        f"| kd-tree pickle save | {r['tree_save_s']:.1f} | |",
        f"| kd-tree pickle load | {r['tree_load_s']:.2f} | {r['tree_load_peak_gb']:.2f} |",
        "",
        f"KB on disk {r['bytes_on_disk'] / 1e9:.2f} GB; tree pickle {r['tree_bytes'] / 1e9:.2f} GB"
        f" ({r['tree_nodes']:,} nodes)",
        f"KB build + kd-tree: {r['build_s'] + r['tree_s']:.1f} s; from the MoCap files (library "
        f"load + KB build + kd-tree): {r['load_s'] + r['build_s'] + r['tree_s']:.1f} s; "
        "peak RSS max(build, tree) "
        f"{max(r['build_peak_gb'], r['save_peak_gb'], r['tree_peak_gb']):.2f} GB",
    ]
    if scale:
        lines.append("targets: build <= 60 s, <= 6 GB; K=256 query <= 10 ms")
    lines += [
        "",
        f"query ms per frame ({r['n_query']} frames of {QUERY_CLIP.name} at az 35 el 20; "
        "batch = one call, single = one call per frame, 1 thread):",
        "",
        "| rows | tree s | batch K=256 | single K=256 | batch K=4096 | single K=4096 |",
        "|---:|---:|---:|---:|---:|---:|",
    ]
    for row in r["by_size"]:
        tree_s = r["tree_s"] if row["frac"] == 1.0 else row["tree_s"]
        lines.append(
            f"| {row['n_rows']:,} ({row['frac']:.0%}) | {tree_s:.1f} | {row['batch_ms_256']:.2f} |"
            f" {row['single_ms_256']:.2f} | {row['batch_ms_4096']:.2f} |"
            f" {row['single_ms_4096']:.2f} |"
        )
    lines += ["", f"OLNG K=4096 -> 256: {r['olng_ms_4096_256']:.2f} ms per frame"]
    return "\n".join(lines)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scale", action="store_true", help=">= 300k poses (120 Hz, mirrored)")
    ap.add_argument("--leafsize", type=int, default=None, help="kd-tree leaf size")
    ap.add_argument("--work", type=Path, default=None, help="scratch folder (default: temp)")
    ap.add_argument("--keep", action="store_true", help="keep the scratch folder")
    ap.add_argument("--json", type=Path, default=None, help="also write the raw figures here")
    ap.add_argument("--stage", choices=sorted(STAGES), help=argparse.SUPPRESS)
    args = ap.parse_args()
    leafsize = args.leafsize or inspect.signature(Retriever).parameters["leafsize"].default
    if args.stage:
        fn = STAGES[args.stage]
        extra = {} if args.stage in ("build", "load") else {"leafsize": leafsize}
        print(json.dumps(fn(args.work, args.scale, **extra)))
        return 0
    work = args.work or Path(tempfile.mkdtemp(prefix="bench_kb."))
    work.mkdir(parents=True, exist_ok=True)
    results: dict = {}
    try:
        for name in ("build", "load", "tree", "tree_load", "query"):
            print(f"[{name}] ...", file=sys.stderr, flush=True)
            results.update(run_stage(name, work, args.scale, leafsize))
    finally:
        if not args.keep:
            shutil.rmtree(work, ignore_errors=True)
    if args.json:
        args.json.write_text(json.dumps(results, indent=1))
    print(report(results, args.scale, leafsize))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
