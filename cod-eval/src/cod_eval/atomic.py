"""Atomic file writes (the one atomic writer of COD) and checks of a write target.

A write goes to a temporary file in the target's folder, is flushed to disk and renamed over
the target (``os.replace``), so a reader sees the old file or the new one, never half of
one. The file gets the permissions ``open()`` would give it (``0666`` less the umask:
``0644`` under the usual umask 022), not ``mkstemp``'s ``0600``.

Other packages import :func:`write_text_atomic` / :func:`write_bytes_atomic` from here
(cod-eval never imports torch, so this costs nothing).
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import numpy as np

__all__ = [
    "atomic_write_bytes",
    "atomic_write_text",
    "check_dir_target",
    "check_file_target",
    "write_bytes_atomic",
    "write_text_atomic",
]


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


_UMASK = _umask()  # read once: os.umask can only be read by setting it


def write_bytes_atomic(path: str | os.PathLike[str], data: bytes | memoryview | np.ndarray) -> Path:
    """Write ``data`` (bytes, or a contiguous array's buffer as is) to ``path`` atomically.

    Creates missing parent folders. Returns ``path`` as a :class:`~pathlib.Path`.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if isinstance(data, np.ndarray):
        data = memoryview(np.ascontiguousarray(data)).cast("B")
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        os.chmod(tmp, 0o666 & ~_UMASK)
        with os.fdopen(fd, "wb") as handle:
            handle.write(data)
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def write_text_atomic(path: str | os.PathLike[str], text: str) -> Path:
    """UTF-8 ``text`` to ``path`` atomically (see :func:`write_bytes_atomic`)."""
    return write_bytes_atomic(path, text.encode("utf-8"))


atomic_write_bytes = write_bytes_atomic  # earlier names, kept for existing callers
atomic_write_text = write_text_atomic


def _existing_ancestor(path: Path) -> Path:
    for parent in path.parents:
        if parent.exists():
            return parent
    return Path(".")  # pragma: no cover - "." always exists


def _check_creatable(path: Path) -> None:
    """The first existing folder above ``path`` is a folder we may write into."""
    ancestor = _existing_ancestor(path)
    if not ancestor.is_dir():
        raise NotADirectoryError(0, f"cannot create it: {ancestor} is a file, not a folder", path)
    if not os.access(ancestor, os.W_OK | os.X_OK):
        raise PermissionError(0, f"cannot write into {ancestor} (permission denied)", path)


def check_file_target(path: str | os.PathLike[str]) -> Path:
    """Fail early (an :class:`OSError` naming ``path``) if a file cannot be written there.

    Checks that ``path`` is not a folder, that an existing file is writable, and that its
    nearest existing parent is a writable folder. Writes nothing.
    """
    path = Path(path)
    if path.is_dir():
        raise IsADirectoryError(0, "is a folder, not a file", path)
    if path.exists() and not os.access(path, os.W_OK):
        raise PermissionError(0, "not writable (permission denied)", path)
    _check_creatable(path)
    return path


def check_dir_target(path: str | os.PathLike[str]) -> Path:
    """Fail early (an :class:`OSError` naming ``path``) if files cannot be written into it."""
    path = Path(path)
    if path.exists():
        if not path.is_dir():
            raise NotADirectoryError(0, "is a file, not a folder", path)
        if not os.access(path, os.W_OK | os.X_OK):
            raise PermissionError(0, "cannot write into it (permission denied)", path)
        return path
    _check_creatable(path)
    return path
