"""Files that survive interruption: atomic writes, and zips read only once checked whole.

A write goes to a temporary file in the target's directory, is fsynced, then renamed onto the
target (``os.replace``): a process killed at any point leaves either the previous file or the new
one, never a mix; what it can leave is a temporary file named ``.NAME.XXXXXXXX.tmp`` beside the
target, which readers ignore (they never look for that name).
"""

from __future__ import annotations

import contextlib
import json
import os
import tempfile
import zipfile
import zlib
from collections.abc import Callable
from typing import IO, Any

TEMP_SUFFIX = ".tmp"


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def atomic_write(path: str | os.PathLike, write: Callable[[IO[bytes]], Any]) -> None:
    """Call ``write(f)`` on a temporary file beside ``path``, fsync it, rename it onto ``path``."""
    path = os.fspath(path)
    directory = os.path.dirname(os.path.abspath(path))
    fd, tmp = tempfile.mkstemp(dir=directory, prefix="." + os.path.basename(path) + ".", suffix=TEMP_SUFFIX)
    try:
        os.fchmod(fd, 0o666 & ~_umask())  # the permissions a plain open() would give, not mkstemp's 0600
        with os.fdopen(fd, "wb") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
    # The rename itself reaches the disk with the directory's entry.
    with contextlib.suppress(OSError):
        dfd = os.open(directory, os.O_RDONLY)
        try:
            os.fsync(dfd)
        finally:
            os.close(dfd)


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> None:
    atomic_write(path, lambda f: f.write(data))


def atomic_write_json(path: str | os.PathLike, obj: Any) -> None:
    """``obj`` as indented JSON (NaN and infinities refused: make them ``None`` first)."""
    atomic_write_bytes(path, json.dumps(obj, indent=1, allow_nan=False).encode())


def read_checked_zip(
    path: str, member: str, required: tuple[str, ...], error: type[Exception], kind: str, missing: str
) -> Any:
    """The JSON in ``member`` of the zip at ``path``, read once the zip is checked whole (every
    member's CRC) and holds the ``required`` members. Any failure raises ``error`` naming the file:
    a corrupt or unreadable ``kind`` (``"zip"``, ``"checkpoint"``), or ``missing`` (what the zip is
    not, when a required member is absent)."""
    try:
        with zipfile.ZipFile(path) as z:
            bad = z.testzip()
            if bad is not None:
                raise error(f"{path}: corrupt {kind} (member {bad!r} fails its CRC check)")
            absent = [m for m in required if m not in z.namelist()]
            if absent:
                raise error(f"{path}: {missing} (no {absent})")
            return json.loads(z.read(member).decode("utf-8"))
    except error:
        raise
    except (zipfile.BadZipFile, zlib.error, EOFError, OSError, ValueError, NotImplementedError) as e:
        raise error(f"{path}: not a readable {kind}, truncated or corrupt ({type(e).__name__}: {e})") from None
