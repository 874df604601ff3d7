"""Output files written whole or not at all.

Every file emdyn writes for a user (a result's CSV or NPZ, a figure, a comparison's summary,
an optimized input table, an animation) goes through :func:`replace_atomically`: the text
or bytes go to a temporary file in the target's folder, which is flushed to disk and then
renamed over the target. A failed write (a full disk, a file-size limit, Ctrl-C) leaves
the earlier file untouched and no temporary file behind; a reader never sees a half file.
"""

from __future__ import annotations

import contextlib
import functools
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path


@contextlib.contextmanager
def replace_atomically(path, mode: str = "w") -> Iterator:
    """Open a temporary file beside ``path`` for writing (``mode`` ``"w"`` text, UTF-8, or
    ``"wb"``); on a clean exit of the ``with`` block it replaces ``path``, on any exception
    (KeyboardInterrupt included) it is removed and ``path`` is left as it was.

    The new file keeps the permissions of the file it replaces, or gets those a plain
    ``open(path, "w")`` would give it (0666 less the umask), not the temporary file's
    private 0600.
    """
    if mode not in ("w", "wb"):
        raise ValueError(f"mode must be 'w' or 'wb', got {mode!r}")
    target = Path(path)
    folder = target.parent
    fd, temporary = tempfile.mkstemp(dir=folder, prefix=f".{target.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, mode, **({"encoding": "utf-8", "newline": ""} if mode == "w" else {})) as fh:
            yield fh
            fh.flush()
            os.fsync(fh.fileno())
        try:
            permissions = os.stat(target).st_mode & 0o7777
        except FileNotFoundError:
            permissions = 0o666 & ~_umask()
        os.chmod(temporary, permissions)
        os.replace(temporary, target)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(temporary)
        raise


@contextlib.contextmanager
def replaced_path(path) -> Iterator[Path]:
    """A temporary path beside ``path``, with its suffix, for writers that want a file name
    (matplotlib's animation writers, ``savefig`` by suffix); renamed over ``path`` on a clean
    exit, removed on any exception."""
    target = Path(path)
    fd, temporary = tempfile.mkstemp(dir=target.parent, prefix=f".{target.stem}.", suffix=target.suffix)
    os.close(fd)
    try:
        yield Path(temporary)
        try:
            permissions = os.stat(target).st_mode & 0o7777
        except FileNotFoundError:
            permissions = 0o666 & ~_umask()
        os.chmod(temporary, permissions)
        os.replace(temporary, target)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(temporary)
        raise


def write_text(path, text: str) -> None:
    """``path`` replaced by ``text`` (UTF-8), atomically."""
    with replace_atomically(path) as fh:
        fh.write(text)


@functools.lru_cache(maxsize=1)
def _umask() -> int:
    """The process's umask, read once (by setting and restoring it: POSIX has no getter)."""
    mask = os.umask(0o022)
    os.umask(mask)
    return mask
