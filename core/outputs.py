"""All the outputs of a command or none of them: temporary files renamed into place together.

::

    with outputs([npz_path, bvh_path]) as (npz_tmp, bvh_tmp):
        result.save_npz(npz_tmp)
        result.save_bvh(bvh_tmp)

Each temporary file is made in its output's folder (the rename stays on one file system, so it is
atomic), named ``.<name>.<random>.tmp<suffix>``: writers that go by the suffix (``np.savez``,
OpenCV) still see theirs. When the block ends normally the old outputs are moved aside, every
temporary file is renamed onto its output and the old files are deleted. When the block raises
(Ctrl-C included) or a rename fails, the temporary files are deleted and the old outputs put
back: afterwards either every output is new or every output is as it was.
"""

import os
import secrets
import tempfile
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path

from .checks import output_file
from .errors import InputError


@contextmanager
def outputs(
    paths: Sequence[str | os.PathLike | None], what: str = "output"
) -> Iterator[list[Path | None]]:
    """Temporary paths, one per output path (None for None: an output not asked for).

    The paths are checked first (``checks.output_file``: not a folder, in an existing writable
    folder) and must be distinct; ``what`` names them in messages.
    """
    finals = [None if p is None else output_file(p, what) for p in paths]
    given = [os.path.abspath(p) for p in finals if p is not None]
    if len(set(given)) != len(given):
        raise InputError(f"expected distinct output paths, got {[str(p) for p in paths]}")
    temps: list[Path | None] = []
    try:
        for p in finals:
            temps.append(None if p is None else _reserve(p))
        yield temps
        _commit([(p, t) for p, t in zip(finals, temps, strict=True) if p is not None])
    finally:
        for t in temps:
            if t is not None:
                t.unlink(missing_ok=True)


def _reserve(path: Path) -> Path:
    try:
        fd, name = tempfile.mkstemp(
            dir=path.parent, prefix=f".{path.name}.", suffix=f".tmp{path.suffix}"
        )
    except OSError as e:  # a name too long for the file system, a full disk
        raise InputError(
            f"{path}: expected a file name the folder can take, got {e.strerror or e}"
        ) from None
    os.close(fd)
    return Path(name)


def _commit(pairs: list[tuple[Path, Path]]) -> None:
    """Rename every temporary file onto its output; on any failure undo the renames done."""
    token = secrets.token_hex(4)
    moved: list[tuple[Path, Path]] = []  # (output, its old file moved aside)
    placed: list[Path] = []
    try:
        for final, tmp in pairs:
            if final.exists() or final.is_symlink():
                old = final.with_name(f".{final.name}.{token}.old")
                os.replace(final, old)
                moved.append((final, old))
            os.replace(tmp, final)
            placed.append(final)
    except BaseException:
        for final in placed:
            final.unlink(missing_ok=True)
        for final, old in moved:
            os.replace(old, final)
        raise
    for _, old in moved:
        old.unlink(missing_ok=True)
