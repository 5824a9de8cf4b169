"""Atomic file output: a reader never sees a half-written config, report, CSV or recording."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path
from typing import IO


def _read_umask() -> int:
    # os.umask can only be read by setting it: do it once, at import, before any threads exist.
    mask = os.umask(0)
    os.umask(mask)
    return mask


_UMASK = _read_umask()


def write_atomic(path: str | os.PathLike[str], data: str | bytes) -> Path:
    """Write ``data`` to a temporary file beside ``path``, fsync it, then rename it into place."""
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    raw = data.encode("utf-8") if isinstance(data, str) else data
    fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent)
    try:
        # mkstemp creates 0600; give the file the permissions a plain open() would have.
        os.chmod(tmp, 0o666 & ~_UMASK)
        with os.fdopen(fd, "wb") as fh:
            fh.write(raw)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, target)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return target


class AtomicFile:
    """A file written as a stream (a recording, as the run goes) and moved into place whole:
    ``stream`` is a temporary file beside ``path``; :meth:`commit` fsyncs it and renames it
    over ``path``, :meth:`discard` deletes it. ``path`` never holds a partial file."""

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.target = Path(path)
        self.target.parent.mkdir(parents=True, exist_ok=True)
        fd, self.tmp = tempfile.mkstemp(prefix=f".{self.target.name}.", suffix=".tmp",
                                        dir=self.target.parent)
        os.chmod(self.tmp, 0o666 & ~_UMASK)
        self.stream: IO[bytes] = os.fdopen(fd, "wb")

    def commit(self) -> Path:
        try:
            self.stream.flush()
            os.fsync(self.stream.fileno())
            self.stream.close()
            os.replace(self.tmp, self.target)
        except BaseException:
            self.discard()
            raise
        return self.target

    def discard(self) -> None:
        self.stream.close()
        Path(self.tmp).unlink(missing_ok=True)
