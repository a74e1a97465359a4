"""Peak memory of a long video solve: ``python -m core solve video`` on 1 k, 10 k, 100 k frames.

Prints figures; asserts nothing.

    .venv/bin/python benchmarks/bench_memory.py                        # 1000 10000 100000 frames
    .venv/bin/python benchmarks/bench_memory.py --frames 1000 10000 --unwindowed 1000 10000

The tracks are a real MoCap clip (CMU 02_01, walking, held out of the knowledge base) projected
by a virtual camera (azimuth 30, elevation 15, 1 px noise: ``python -m core synth``) and played
forwards and backwards in turn until the clip has N frames (the motion stays continuous). The
knowledge base is the tests' one (DeepMimic and CMU Daz without 02_01, 20 x 15 degree cameras),
built into ``--kb`` if that folder has none. Each solve is one subprocess of the command line
with the ``pfv`` preset (k = 4096, two-way OLNG); its peak resident memory is the child's
``ru_maxrss`` (``os.wait4``). The streamed solve (``stream_frames`` = 256, the default) is run
for ``--frames``; the un-windowed one (``stream_frames`` = N: one window, what the solver did
before) for ``--unwindowed``, in the same run. KiB per frame is (peak - the 1 k-frame
streamed solve's peak) / (N - 1000), and the whole peak over N for 1 k; CPU seconds are the
child's user + system time. ``--max-nfev`` lowers the LM evaluations per frame for a quicker
run (the memory does not depend on it). BLAS runs on one
thread (``OPENBLAS_NUM_THREADS=1``), as on two shared cores its threads only compete.
"""

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
DATA = ROOT.parent / "shared" / "data"
CLIP = DATA / "cmu_bvh" / "daz" / "02_01.bvh"
PYTHON = sys.executable


def _run(args: list[str]) -> tuple[float, float, str]:
    """Run ``python -m core ARGS``; (peak RSS MiB, CPU seconds, stdout). Raises on failure."""
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1", PYTHONPATH=str(ROOT))
    with tempfile.TemporaryFile("w+") as out, tempfile.TemporaryFile("w+") as err:
        p = subprocess.Popen(
            [PYTHON, "-m", "core", *args], cwd=ROOT, env=env, stdout=out, stderr=err
        )
        _, status, usage = os.wait4(p.pid, 0)  # the child's own rusage: its peak RSS
        p.returncode = os.waitstatus_to_exitcode(status)
        out.seek(0)
        err.seek(0)
        if p.returncode:
            raise SystemExit(f"python -m core {' '.join(args)} failed: {err.read().strip()[-500:]}")
        return usage.ru_maxrss / 1024, usage.ru_utime + usage.ru_stime, out.read()


def _tiled_tracks(source: Path, n: int, out: Path) -> None:
    """The track file ``source`` played forwards and backwards in turn to ``n`` frames."""
    d = json.loads(source.read_text())
    frames = d["frames"][1:]  # the cgspeed conversions start with a T-pose frame
    loop = frames + frames[::-1][1:-1]
    d["frames"] = [loop[i % len(loop)] for i in range(n)]
    for key in ("weights", "keyframes"):
        d.pop(key, None)
    out.write_text(json.dumps(d))


def _ensure_kb(kb: Path) -> None:
    if (kb / "meta.json").is_file():
        return
    _run(
        [
            "kb", "build", "--mocap", str(DATA / "deepmimic"), str(DATA / "cmu_bvh" / "daz"),
            "--exclude", "cmu_02_01", "--az-step", "20", "--el-step", "15", "--out", str(kb),
        ]
    )  # fmt: skip


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--kb", type=Path, default=ROOT / "out" / "kb_memory")
    p.add_argument("--frames", type=int, nargs="+", default=[1000, 10000, 100000])
    p.add_argument("--unwindowed", type=int, nargs="*", default=[1000, 10000])
    p.add_argument("--config", default="pfv", help="solver preset name (presets/solver)")
    p.add_argument(
        "--max-nfev",
        type=int,
        default=None,
        help="LM evaluations per frame instead of the preset's (time only: memory does not "
        "depend on it)",
    )
    args = p.parse_args()
    _ensure_kb(args.kb)
    rows = []
    with tempfile.TemporaryDirectory(prefix="pfv-bench-memory-") as tmp:
        tmp = Path(tmp)
        _run(["synth", "--bvh", str(CLIP), "--az", "30", "--el", "15", "--noise", "1",
              "--out", str(tmp / "clip.json")])  # fmt: skip
        runs = [(n, "streamed") for n in args.frames] + [(n, "one window") for n in args.unwindowed]
        for n, mode in sorted(runs):
            tracks = tmp / f"tracks_{n}.json"
            if not tracks.is_file():
                _tiled_tracks(tmp / "clip.json", n, tracks)
            solve = ["solve", "video", "--kb", str(args.kb), "--tracks", str(tracks),
                     "--out", str(tmp / "r.npz"), "--bvh", str(tmp / "r.bvh")]  # fmt: skip
            config = tmp / f"{mode.replace(' ', '_')}_{n}.toml"
            config.write_text(
                _config_text(args.config, n if mode == "one window" else None, args.max_nfev)
            )
            solve += ["--config", str(config)]
            peak, seconds, out = _run(solve)
            rows.append((n, mode, peak, seconds, json.loads(out)["k"]))
            print(
                f"{n:>7} frames {mode:>10}: peak {peak:8.1f} MiB, {seconds:7.1f} CPU s", flush=True
            )
    _table(rows)


def _config_text(name: str, stream_frames: int | None, max_nfev: int | None) -> str:
    """The preset ``name`` with ``stream_frames`` and ``max_nfev`` set (None: as it is)."""
    lines = (ROOT / "presets" / "solver" / f"{name}.toml").read_text().split("\n")
    head = []
    if stream_frames is not None:
        head.append(f"stream_frames = {stream_frames}")
    if max_nfev is not None:
        lines = [x for x in lines if not x.startswith("max_nfev")]
        head.append(f"max_nfev = {max_nfev}")
    return "\n".join(head + lines)


def _table(rows: list) -> None:
    base = {mode: peak for n, mode, peak, _, _ in rows if n == min(r[0] for r in rows)}
    print("\n| frames | solve | k | peak RSS MiB | KiB per frame | vs one window | CPU s |")
    print("|---:|---|---:|---:|---:|---:|---:|")
    for n, mode, peak, seconds, k in rows:
        n0 = min(r[0] for r in rows if r[1] == mode)
        per = peak * 1024 / n if n == n0 else (peak - base[mode]) * 1024 / (n - n0)
        other = [r[2] for r in rows if r[0] == n and r[1] != mode]
        ratio = f"{peak / other[0]:.3f}" if mode == "streamed" and other else ""
        print(f"| {n} | {mode} | {k} | {peak:.0f} | {per:.1f} | {ratio} | {seconds:.0f} |")


if __name__ == "__main__":
    main()
