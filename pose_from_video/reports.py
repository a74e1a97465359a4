"""Blender's errors as one line: what an operator's ``RuntimeError`` comes down to, and an
exporter run onto a path whose failure is one ``InputError`` naming that path.

An operator called through ``bpy.ops`` that reports an error, or raises, gives a RuntimeError
whose text may hold a whole Python traceback (Blender's own exporters print theirs) and end in
``Location: .../bpy/ops.py:109``. The add-on's operators and the batch commands show one line
instead: the last line of the traceback, the exception itself. ``captured_stderr`` keeps an
exporter's own traceback (printed by Blender on the process's stderr) out of a batch command's
output when it fails: the command's one ``error:`` line says it.
"""

import contextlib
import ctypes
import os
import sys
import tempfile

from ..core.errors import InputError


def last_line(error: BaseException) -> str:
    """The last non-empty line of ``error``'s text, without Blender's ``Location:`` lines and
    its ``Error: `` prefix; the error's type when it has no text."""
    lines = [line.strip() for line in str(error).splitlines() if line.strip()]
    lines = [line for line in lines if not line.startswith("Location:")]
    return lines[-1].removeprefix("Error: ") if lines else type(error).__name__


def run_exporter(operator, path, shown=None, **options) -> None:
    """Run the exporter ``operator`` (e.g. ``bpy.ops.export_scene.fbx``) onto ``path`` with
    ``options``; InputError naming ``shown`` (default ``path``) if it fails or does not finish."""
    shown = path if shown is None else shown
    name = operator.idname_py()
    try:
        done = operator(filepath=str(path), **options)
    except RuntimeError as e:
        raise InputError(f"{shown}: expected {name} to write it, got {last_line(e)}") from None
    if done != {"FINISHED"}:
        raise InputError(f"{shown}: expected {name} to finish, got {sorted(done)}")


@contextlib.contextmanager
def captured_stderr():
    """The process's stdout and stderr (file descriptors 1 and 2: Python's and Blender's C
    output, its log included) held back for the block: written out on stderr when the block
    succeeds, dropped when it raises (the error says what failed)."""
    _flush()
    saved = [os.dup(1), os.dup(2)]
    with tempfile.TemporaryFile() as held:
        for fd in (1, 2):
            os.dup2(held.fileno(), fd)
        try:
            yield
        except BaseException:
            _restore(saved)
            raise
        _restore(saved)
        held.seek(0)
        sys.stderr.write(held.read().decode("utf-8", "replace"))
        sys.stderr.flush()


def _flush() -> None:
    """Flush Python's and C's buffers of stdout and stderr (Blender prints through C's)."""
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(OSError, ValueError, AttributeError):
            stream.flush()
    with contextlib.suppress(OSError, AttributeError, TypeError):
        ctypes.CDLL(None).fflush(None)


def _restore(saved: list[int]) -> None:
    _flush()
    for fd, copy in zip((1, 2), saved, strict=True):
        os.dup2(copy, fd)
        os.close(copy)
