"""Durable file operations of a cache: checksums, fsync, no-clobber publishing.

Every fsync and rename of a cache goes through `os` (and the shards' bytes through
`pyarrow.parquet.write_table`, the manifest's through `os.write`), so tests can make each one
fail on purpose (tests/test_cache_faults.py).
"""

from __future__ import annotations

import errno
import hashlib
import os
from pathlib import Path

from mapdata.errors import InputError


def sha256_file(path: str | Path) -> str:
    """Hex sha256 of a file's bytes, read in 1 MiB blocks."""
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def fsync_file(path: str | Path) -> None:
    """Flush a written file's data to the disk."""
    with open(path, "rb+") as handle:
        os.fsync(handle.fileno())


def fsync_dir(directory: str | Path) -> None:
    """Make a rename in `directory` durable."""
    fd = os.open(directory, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def write_all(path: str | Path, data: bytes) -> None:
    """Write `data` to a new or truncated file and fsync it."""
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
    try:
        view = memoryview(data)
        while view:
            view = view[os.write(fd, view) :]
        os.fsync(fd)
    finally:
        os.close(fd)


def publish_no_clobber(tmp: Path, path: Path) -> None:
    """Move a finished file into place, refusing to replace an existing one."""
    try:
        os.link(tmp, path)
    except FileExistsError:
        tmp.unlink()
        raise InputError(
            path, None, "shard already exists: two writers were given the same shard name"
        ) from None
    except OSError as error:
        if error.errno not in (errno.EPERM, errno.ENOTSUP, errno.EOPNOTSUPP, errno.EXDEV):
            raise
        # File systems without hard links: rename, after an existence check.
        if path.exists():
            tmp.unlink()
            raise InputError(path, None, "shard already exists") from None
        os.rename(tmp, path)
    else:
        tmp.unlink()
    fsync_dir(path.parent)
