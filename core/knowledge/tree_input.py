"""The kd-tree's input (``retrieval``): a knowledge base's stored pose-major features expressed in
their feature set's basis, in camera-major row order, filled chunk by chunk with plain file reads
from a memory-mapped ``.npy`` (pages touched through the map would count in the process's
resident memory), every value checked finite and bounded on the way.
"""

import os
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from ..errors import InputError
from ..parallel import usable_cores

_CHUNK_ROWS = 1 << 20  # rows per chunk when filling the tree input (40 MB of F5 float32)
_MAX_FEATURE = 1e6  # normalised 2D poses are of order 1 (a tiny height can make them larger)


def _mapped_file(features: np.ndarray) -> tuple[str, int] | None:
    """(path, byte offset) when ``features`` is a whole memory-mapped ``.npy`` (not a slice of
    the map), which is then better read with plain file reads; else None."""
    path = getattr(features, "filename", None)
    offset = getattr(features, "offset", None)
    if (
        isinstance(features, np.memmap)
        and path is not None
        and offset is not None
        and features.flags.c_contiguous
        and os.path.getsize(path) == offset + features.nbytes
    ):
        return path, int(offset)
    return None


def _row_chunks(features: np.ndarray, chunk: int):
    """Yield (start, rows) of a 2-D array chunk by chunk.

    A memory-mapped ``.npy`` (``np.load(mmap_mode="r")``) is read with plain file reads instead:
    pages touched through the map would count in this process's resident memory.
    """
    n = len(features)
    mapped = _mapped_file(features)
    if mapped is None:
        for start in range(0, n, chunk):
            yield start, np.asarray(features[start : start + chunk])
        return
    path, offset = mapped
    buf = np.empty((min(chunk, n), features.shape[1]), dtype=features.dtype)
    with open(path, "rb") as f:
        f.seek(offset)
        for start in range(0, n, chunk):
            part = buf[: min(chunk, n - start)]
            if f.readinto(memoryview(part).cast("B")) != part.nbytes:
                raise InputError(f"{path}: features file ends early (row {start} of {n})")
            yield start, part


def reduced_features(
    features: np.ndarray, basis: np.ndarray, chunk: int = _CHUNK_ROWS
) -> np.ndarray:
    """(n_rows, D) float64 ``features @ basis``, computed chunk by chunk."""
    out = np.empty((len(features), basis.shape[1]), dtype=np.float64)
    for start, part in _row_chunks(features, chunk):
        np.matmul(part.astype(np.float64), basis, out=out[start : start + len(part)])
    return out


def _read_rows(features: np.ndarray, start: int, stop: int) -> np.ndarray:
    """Rows [start, stop) of a 2-D array as a fresh in-memory array (thread-safe).

    A whole memory-mapped ``.npy`` is read with ``os.pread`` (see :func:`_row_chunks`).
    """
    mapped = _mapped_file(features)
    if mapped is None:
        return np.array(features[start:stop])
    path, offset = mapped
    part = np.empty((stop - start, features.shape[1]), dtype=features.dtype)
    row_bytes = features.shape[1] * features.dtype.itemsize
    fd = os.open(path, os.O_RDONLY)
    try:
        view, done = memoryview(part).cast("B"), 0
        while done < part.nbytes:
            got = os.preadv(fd, [view[done:]], offset + start * row_bytes + done)
            if got <= 0:
                raise InputError(f"{path}: features file ends early (row {start} of {stop})")
            done += got
    finally:
        os.close(fd)
    return part


def tree_input(
    features: np.ndarray, basis: np.ndarray, n_cameras: int, workers: int | None = None
) -> np.ndarray:
    """The kd-tree's input: ``features @ basis`` in camera-major row order.

    Parameters
    ----------
    features : (N * C, 2F) stored pose-major features (row ``p * C + c``).
    basis : (2F, D) from ``features.feature_basis``.
    n_cameras : C.
    workers : threads (default: the cores this process may use); numpy releases the GIL.

    Returns
    -------
    (N * C, D) float64, row ``c * N + p`` = stored row ``p * C + c`` in ``basis`` coordinates.
    """
    n_rows = len(features)
    if n_cameras < 1 or n_rows % n_cameras:
        raise InputError(f"expected a multiple of {n_cameras} rows, got {n_rows}")
    n_poses = n_rows // n_cameras
    out = np.empty((n_rows, basis.shape[1]), dtype=np.float64)
    out3 = out.reshape(n_cameras, n_poses, basis.shape[1])
    step = max(1, _CHUNK_ROWS // n_cameras)  # poses per chunk

    def fill(p0: int) -> None:
        p1 = min(p0 + step, n_poses)
        part = _read_rows(features, p0 * n_cameras, p1 * n_cameras).astype(np.float64)
        if not np.abs(part).max(initial=0.0) <= _MAX_FEATURE:  # NaN fails the comparison too
            where = getattr(features, "filename", None) or "the knowledge base's features"
            raise InputError(
                f"{where}: expected finite features within +-{_MAX_FEATURE:g} (normalised 2D "
                f"poses), got {show_bad(part)} in rows {p0 * n_cameras} to {p1 * n_cameras - 1}"
            )
        part = part.reshape(p1 - p0, n_cameras, -1)
        for c in range(n_cameras):  # one product per camera writes its rows in place
            np.matmul(part[:, c], basis, out=out3[c, p0:p1])

    with ThreadPoolExecutor(max(1, int(workers or usable_cores()))) as pool:
        list(pool.map(fill, range(0, n_poses, step)))
    return out


def show_bad(a: np.ndarray) -> str:
    """The first entry of ``a`` that is not finite, else its largest magnitude, as text."""
    bad = ~np.isfinite(a)
    return f"{a[bad].flat[0]}" if bad.any() else f"{np.abs(a).max():g}"


def transposed_rows(rows: np.ndarray, n_inner: int, n_outer: int) -> np.ndarray:
    """Row ``a * n_inner + b`` of an (n_outer, n_inner) table as a row of its transpose,
    ``b * n_outer + a``: knowledge-base rows (pose * C + camera) to tree rows (camera * N + pose)
    with n_inner = C, and back with n_inner = N."""
    rows = np.asarray(rows, dtype=np.int64)
    return (rows % n_inner) * n_outer + rows // n_inner
