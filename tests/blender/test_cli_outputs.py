"""The batch commands write all their outputs or none (issue 16): reconstruct's .blend, BVH and
FBX and retarget's .blend and FBX go to temporary files beside them, renamed into place only
when every one is written.

Bad output paths (a folder, a path under a file, a name too long) stop the command before any
work with one ``error:`` line. Real failures late in the command come from the operating system:
the script runs in a subprocess whose file-size limit (``RLIMIT_FSIZE``, 100 kB) lets the BVH
(about 20 kB) be written and refuses the FBX and the .blend (about 180 kB each), so the
exporter or Blender's save fails after another output was written. Each must leave one
``error:`` line naming the output, no traceback, a non-zero exit, no output and no temporary
file; an output that existed before stays as it was.
"""

import resource
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from tests.blender.helpers_result import kb_cache  # noqa: F401 (fixture)
from tests.blender.test_cli import (  # noqa: F401 (fixtures)
    FAST,
    SCRIPT,
    _argv,
    _fails,
    base,
    frames_and_tracks,
    saved_kb,
)
from tests.blender.test_retarget_cli import files  # noqa: F401 (fixture)

LIMIT = 100_000  # bytes: more than the BVH, less than the FBX and the .blend


def _files(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir())


def _limited() -> None:
    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # a write over the limit fails, EFBIG
    resource.setrlimit(resource.RLIMIT_FSIZE, (LIMIT, LIMIT))


def _run_limited(argv: list[str], cwd: Path) -> subprocess.CompletedProcess:
    command = [sys.executable, str(SCRIPT), *argv, *FAST]
    return subprocess.run(
        command, capture_output=True, text=True, timeout=300, cwd=cwd, preexec_fn=_limited
    )


def _one_error_line(stderr: str, match: str) -> None:
    lines = stderr.strip().splitlines()
    errors = [line for line in lines if line.startswith("error")]
    assert len(errors) == 1 and lines[-1] == errors[0], lines[-5:]
    assert match in errors[0], errors[0]
    assert "Traceback" not in stderr and "Location:" not in stderr, stderr[-2000:]


@pytest.fixture
def outdir(tmp_path) -> Path:
    folder = tmp_path / "out"
    folder.mkdir()
    (folder / "result.bvh").write_text("the user's old BVH\n")
    return folder


def test_an_fbx_the_system_refuses_leaves_no_output(base, outdir):  # noqa: F811 (fixture)
    out, bvh, fbx = outdir / "result.blend", outdir / "result.bvh", outdir / "result.fbx"
    argv = _argv(**{**base, "out": str(out)}, bvh=str(bvh), fbx=str(fbx))
    done = _run_limited(argv, outdir.parent)
    assert done.returncode != 0
    _one_error_line(done.stderr, f"{fbx}: expected export_scene.fbx to write it, got")
    assert "File too large" in done.stderr
    assert _files(outdir) == ["result.bvh"]  # no .blend, no FBX, no temporary file
    assert bvh.read_text() == "the user's old BVH\n"
    assert done.stdout == ""


def test_a_blend_the_system_refuses_leaves_no_output(base, outdir):  # noqa: F811 (fixture)
    out, bvh = outdir / "result.blend", outdir / "result.bvh"
    done = _run_limited(_argv(**{**base, "out": str(out)}, bvh=str(bvh)), outdir.parent)
    assert done.returncode != 0
    _one_error_line(done.stderr, f"{out}: expected Blender to save the .blend, got")
    assert _files(outdir) == ["result.bvh"]
    assert bvh.read_text() == "the user's old BVH\n"


@pytest.mark.parametrize(
    ("option", "where", "match"),
    [
        ("fbx", "under a file", "r.fbx: expected a folder"),
        ("out", "a folder", "out: expected a path for the .blend file, got a folder"),
        ("bvh", "a long name", "expected a path for the BVH file, got File name too long"),
    ],
)
def test_bad_output_paths_stop_before_any_work(base, outdir, capsys, option, where, match):  # noqa: F811 (fixture)
    out, bvh = outdir / "result.blend", outdir / "result.bvh"
    paths = {"out": str(out), "bvh": str(bvh)}
    if where == "under a file":
        paths[option] = str(bvh / "r.fbx")
    elif where == "a folder":
        paths[option] = str(outdir)
    else:
        paths[option] = str(outdir / ("x" * 300 + ".bvh"))
    _fails(_argv(**{**base, **paths}), capsys, match)
    assert "pose_from_video: solving" not in capsys.readouterr().err
    assert _files(outdir) == ["result.bvh"]
    assert bvh.read_text() == "the user's old BVH\n"


def test_every_output_is_written_when_all_succeed(base, outdir, capsys):  # noqa: F811 (fixture)
    from core.ingest.bvh import read_bvh
    from pose_from_video import cli

    out, bvh, fbx = outdir / "result.blend", outdir / "result.bvh", outdir / "result.fbx"
    argv = _argv(**{**base, "out": str(out)}, bvh=str(bvh), fbx=str(fbx))
    assert cli.main([*argv, *FAST]) == 0
    assert _files(outdir) == ["result.blend", "result.bvh", "result.fbx"]  # no .blend1
    assert read_bvh(bvh).n_frames == 30  # the old BVH replaced
    assert fbx.stat().st_size > 10_000 and out.stat().st_size > 10_000


def test_a_retarget_the_system_refuses_leaves_no_output(files, tmp_path):  # noqa: F811 (fixture)
    """retarget --out --fbx under the same limit: the FBX or the .blend is refused after the
    other was written; neither is left, nor a temporary file."""
    folder = files["folder"]
    out, fbx = tmp_path / "retargeted.blend", tmp_path / "retargeted.fbx"
    argv = ["retarget", "--result", str(folder / "result.blend")]
    argv += ["--target", f"{folder / 'rig.blend'}:Hero", "--out", str(out), "--fbx", str(fbx)]
    command = [sys.executable, str(SCRIPT), *argv]
    done = subprocess.run(
        command, capture_output=True, text=True, timeout=300, cwd=tmp_path, preexec_fn=_limited
    )
    assert done.returncode != 0
    _one_error_line(done.stderr, "retargeted.")
    assert "File too large" in done.stderr.strip().splitlines()[-1]
    assert _files(tmp_path) == []
