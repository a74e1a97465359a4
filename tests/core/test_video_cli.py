"""``python -m core solve video`` on a real track file (from ``python -m core synth``) and a
knowledge base folder: both solvers, the result files, progress lines, a known scale, bad
input and Ctrl-C (a real SIGINT to a real process)."""

import json
import os
import re
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from core.body.canonical import CANONICAL_JOINTS
from core.cli import main
from core.evaluation.video import normalised_truth
from core.ingest.mocap import load_clip
from core.knowledge.knowledge_base import save_knowledge_base

from .conftest import HELD_OUT

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def kb_folder(solver_kb, tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("kb") / "kb"
    save_knowledge_base(solver_kb, folder)
    return folder


@pytest.fixture(scope="module")
def track_file(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("tracks") / "walk.json"
    argv = ["synth", "--bvh", str(HELD_OUT), "--az", "35", "--el", "20", "--out", str(path)]
    assert main(argv) == 0
    return path


def _solve(capsys, kb_folder, track_file, out: Path, *extra: str):
    capsys.readouterr()
    argv = ["solve", "video", "--kb", str(kb_folder), "--tracks", str(track_file)]
    code = main(argv + ["--out", str(out), "--k", "512", *extra])
    captured = capsys.readouterr()
    return code, captured.out, captured.err


@pytest.mark.parametrize("config", ["ch4", "ch5", None])
def test_both_solvers_write_the_result_and_a_bvh(
    config, solver_kb, kb_folder, track_file, tmp_path, capsys
):
    out, bvh = tmp_path / "walk.npz", tmp_path / "walk.bvh"
    extra = ["--bvh", str(bvh)] + ([] if config is None else ["--config", config])
    code, stdout, stderr = _solve(capsys, kb_folder, track_file, out, *extra)
    assert code == 0 and stderr == ""
    summary = json.loads(stdout)
    assert summary["config"] == (config or "pfv")  # pfv is the default
    assert sorted(p.name for p in tmp_path.iterdir()) == ["walk.bvh", "walk.npz"]
    r = np.load(out)
    n = summary["n_frames"]
    assert r["positions"].shape == (n, 19, 3) and r["rotations"].shape == (n, 19, 4)
    np.testing.assert_allclose(np.linalg.norm(r["rotations"], axis=-1), 1.0, atol=1e-9)
    assert tuple(r["joint_names"]) == CANONICAL_JOINTS and r["parents"].shape == (19,)
    assert float(r["fps"]) == 30.0 and r["residual_px"].shape == (n,)
    assert np.nanmean(r["residual_px"]) < 10.0
    clip = load_clip(HELD_OUT)
    error = 100 * np.linalg.norm(r["normalised"] - normalised_truth(solver_kb, clip), axis=-1)
    assert error.mean() < 5.0  # measured 3.45 (ch4), 2.85 (ch5), 2.56 cm (pfv)
    back = load_clip(bvh)
    assert back.n_frames == n


def test_progress_lines_go_to_stderr(kb_folder, track_file, tmp_path, capsys):
    code, stdout, stderr = _solve(capsys, kb_folder, track_file, tmp_path / "w.npz", "--progress")
    assert code == 0 and json.loads(stdout)["n_frames"] > 0
    lines = stderr.splitlines()
    assert all(re.fullmatch(r"\[ *\d+\.\d%\] (retrieval|frame \d+/\d+)", x) for x in lines)
    assert lines[0].endswith("retrieval") and lines[-1].startswith("[100.0%] frame")


def test_a_known_scale_is_kept_and_bad_intrinsics_are_refused(
    kb_folder, track_file, tmp_path, capsys
):
    code, _, _ = _solve(capsys, kb_folder, track_file, tmp_path / "s.npz", "--scale", "250")
    assert code == 0
    np.testing.assert_allclose(np.load(tmp_path / "s.npz")["camera"][:, 2], 250.0, rtol=1e-3)
    for flag in ("--scale", "--focal-px"):
        code, stdout, stderr = _solve(capsys, kb_folder, track_file, tmp_path / "b.npz", flag, "-3")
        assert code == 2 and stdout == ""
        assert stderr == f"error: expected {flag} as a finite number in [1, 1e+06], got -3.0\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s.npz"]


def test_a_corrupt_track_file_exits_2_and_writes_nothing(kb_folder, tmp_path, capsys):
    bad = tmp_path / "bad.json"
    bad.write_text('{"format": "pose_from_video.tracks/1", "fps": 30, "frames": [')
    code, stdout, stderr = _solve(capsys, kb_folder, bad, tmp_path / "r.npz")
    assert code == 2 and stdout == "" and stderr.startswith("error: ") and "bad.json" in stderr
    assert [p.name for p in tmp_path.iterdir()] == ["bad.json"]


def _default_sigint() -> None:
    """In the child before exec: SIGINT at its default and unblocked, whatever the test process
    passes on (a shell without job control starts a background command, e.g. ``bash .ci/run &``,
    with SIGINT ignored, and a child inherits that: the interrupt then never arrives)."""
    signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def test_ctrl_c_stops_and_keeps_nothing(kb_folder, track_file, tmp_path):
    out = tmp_path / "r.npz"
    command = [sys.executable, "-m", "core", "solve", "video", "--kb", str(kb_folder)]
    command += ["--tracks", str(track_file), "--out", str(out), "--progress", "--config", "ch5"]
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    proc = subprocess.Popen(
        command, cwd=ROOT, env=env, stderr=subprocess.PIPE, text=True, preexec_fn=_default_sigint
    )
    seen = []
    for line in proc.stderr:  # interrupt once the per-frame solve is under way
        seen.append(line)
        if "frame" in line:
            proc.send_signal(signal.SIGINT)
            break
    rest = proc.stderr.read()
    assert proc.wait(timeout=120) == 130
    assert seen and "frame" in seen[-1]
    assert rest.strip().splitlines()[-1] == "cancelled"
    assert list(tmp_path.iterdir()) == []  # neither the result nor a partial one
