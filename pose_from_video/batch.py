"""What the batch sub-commands of ``cli.py`` share: progress lines, checked paths, operators run
as steps of a command.

Every check raises core's ``InputError`` with what was expected and what arrived; ``cli.main``
prints it as one ``error: ...`` line and exits 2.
"""

import sys
from pathlib import Path

import bpy

from ..core.checks import output_file
from ..core.errors import InputError
from .reports import captured_stderr, last_line

PROG = "pose_from_video"
"""The command's name, in its usage and at the start of each progress line."""


def say(message: str) -> None:
    """One progress line on stderr."""
    print(f"{PROG}: {message}", file=sys.stderr, flush=True)


def existing_path(path: str | None, what: str, folder: bool = False) -> Path | None:
    """``path`` as a Path if it exists (a folder if ``folder``); InputError otherwise."""
    if path is None:
        return None
    p = Path(path)
    if not (p.is_dir() if folder else p.is_file()):
        kind = "folder" if folder else "file"
        raise InputError(f"expected an existing {what} {kind}, got {path!r} (no such {kind})")
    return p


def output_path(path: str | None, what: str, suffix: str) -> Path | None:
    """``path`` as an absolute Path ending in ``suffix`` where a file can be written: not a
    folder, in an existing writable folder (``checks.output_file``); InputError otherwise."""
    if path is None:
        return None
    p = output_file(Path(path).resolve(), what)
    if p.suffix.lower() != suffix:
        raise InputError(f"expected a {what} file path ending in {suffix}, got {path!r}")
    return p


def save_blend(path: Path, shown: Path | None = None) -> None:
    """Save the session as a copy at ``path`` (the session keeps its own file name); InputError
    naming ``shown`` (default ``path``) if Blender cannot write it. ``path`` may be the empty
    temporary file of ``core.outputs``: it is removed first, or Blender would keep it as a
    ``.blend1`` backup."""
    Path(path).unlink(missing_ok=True)
    try:
        with captured_stderr():
            run_operator(bpy.ops.wm.save_as_mainfile, filepath=str(path), copy=True)
    except InputError as e:
        raise InputError(f"{shown or path}: expected Blender to save the .blend, got {e}") from None


def run_operator(operator, **kwargs) -> None:
    """Run a bpy operator; its error report (RuntimeError) or a cancel becomes an InputError."""
    try:
        done = operator(**kwargs)
    except RuntimeError as e:
        raise InputError(last_line(e)) from None
    if done != {"FINISHED"}:
        raise InputError(f"expected {operator.idname_py()} to finish, got {sorted(done)}")
