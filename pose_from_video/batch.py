"""What the batch sub-commands of ``cli.py`` share: progress lines, checked paths, operators run
as steps of a command.

Every check raises core's ``InputError`` with what was expected and what arrived; ``cli.main``
prints it as one ``error: ...`` line and exits 2.
"""

import sys
from pathlib import Path

from ..core.errors import InputError
from .reports import last_line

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
    """``path`` as an absolute Path ending in ``suffix`` in an existing folder; InputError
    otherwise."""
    if path is None:
        return None
    p = Path(path).resolve()
    if p.suffix.lower() != suffix:
        raise InputError(f"expected a {what} path ending in {suffix}, got {path!r}")
    if not p.parent.is_dir():
        raise InputError(f"expected the {what}'s folder to exist, got {str(p.parent)!r}")
    return p


def run_operator(operator, **kwargs) -> None:
    """Run a bpy operator; its error report (RuntimeError) or a cancel becomes an InputError."""
    try:
        done = operator(**kwargs)
    except RuntimeError as e:
        raise InputError(last_line(e)) from None
    if done != {"FINISHED"}:
        raise InputError(f"expected {operator.idname_py()} to finish, got {sorted(done)}")
