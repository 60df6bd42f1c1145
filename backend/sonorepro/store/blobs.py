"""Content-addressed blob store: files named by their SHA-256 in a folder.

A blob is written to a temporary file in the same folder, fsynced, then renamed into place, so a reader never
sees a half-written blob and a crash leaves at most a temporary file (cleared on the next start).
"""

from __future__ import annotations

import hashlib
import os
import re
import shutil
import tempfile
from collections.abc import Iterable
from pathlib import Path
from typing import BinaryIO

_SHA256 = re.compile(r"^[0-9a-f]{64}$")
_CHUNK = 1024 * 1024


class BlobNotFoundError(LookupError):
    """No blob with that hash is stored."""


class BlobTooLargeError(ValueError):
    """A stream was longer than the limit given to :meth:`BlobStore.put_stream`; nothing was stored."""


class BlobStore:
    """Blobs under ``root/ab/abcdef...`` addressed by their lowercase hex SHA-256."""

    def __init__(self, root: str | Path) -> None:
        self.root = Path(root)
        self._tmp = self.root / "tmp"
        self._tmp.mkdir(parents=True, exist_ok=True)

    def clear_temporary(self) -> int:
        """Remove temporary files left by a crash; returns how many were removed."""
        removed = 0
        for path in self._tmp.iterdir():
            path.unlink(missing_ok=True)
            removed += 1
        return removed

    def path(self, sha256: str) -> Path:
        """Where the blob ``sha256`` lives (it may not exist); refuses anything that is not a SHA-256."""
        if not _SHA256.match(sha256):
            raise ValueError(f"expected a lowercase hex SHA-256 of 64 characters, got {sha256!r}")
        return self.root / sha256[:2] / sha256

    def exists(self, sha256: str) -> bool:
        return self.path(sha256).is_file()

    def open(self, sha256: str) -> BinaryIO:
        """Open the blob for reading; raises :class:`BlobNotFoundError`."""
        path = self.path(sha256)
        if not path.is_file():
            raise BlobNotFoundError(f"blob {sha256} is not in {self.root}")
        return path.open("rb")

    def read_bytes(self, sha256: str) -> bytes:
        with self.open(sha256) as handle:
            return handle.read()

    def put_bytes(self, data: bytes) -> str:
        """Store ``data``; returns its SHA-256. Storing the same bytes twice keeps one copy."""
        return self.put_chunks([data])

    def put_file(self, path: str | Path) -> str:
        """Store a copy of the file at ``path``; returns its SHA-256."""
        with Path(path).open("rb") as handle:
            return self.put_stream(handle)

    def put_stream(self, stream: BinaryIO, *, max_bytes: int | None = None) -> str:
        """Store everything read from ``stream``; raises :class:`BlobTooLargeError` past ``max_bytes``."""
        return self.put_chunks(iter(lambda: stream.read(_CHUNK), b""), max_bytes=max_bytes)

    def put_chunks(self, chunks: Iterable[bytes], *, max_bytes: int | None = None) -> str:
        """Store the concatenated ``chunks`` atomically; returns their SHA-256."""
        digest = hashlib.sha256()
        size = 0
        fd, tmp_name = tempfile.mkstemp(dir=self._tmp)
        tmp = Path(tmp_name)
        try:
            with os.fdopen(fd, "wb") as handle:
                for chunk in chunks:
                    size += len(chunk)
                    if max_bytes is not None and size > max_bytes:
                        raise BlobTooLargeError(f"larger than the limit of {max_bytes} bytes")
                    digest.update(chunk)
                    handle.write(chunk)
                handle.flush()
                os.fsync(handle.fileno())
            sha = digest.hexdigest()
            target = self.path(sha)
            target.parent.mkdir(exist_ok=True)
            os.replace(tmp, target)
            _fsync_dir(target.parent)
            return sha
        finally:
            tmp.unlink(missing_ok=True)

    def copy_to(self, sha256: str, destination: str | Path) -> Path:
        """Copy the blob to ``destination`` (for libraries that want a path) and return it."""
        with self.open(sha256) as source, Path(destination).open("wb") as target:
            shutil.copyfileobj(source, target, _CHUNK)
        return Path(destination)

    def delete(self, sha256: str) -> None:
        """Remove a blob no row refers to any more (a rolled-back upload); absent blobs are ignored."""
        self.path(sha256).unlink(missing_ok=True)


def _fsync_dir(directory: Path) -> None:
    # The rename is durable only once the directory entry is on disk.
    fd = os.open(directory, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)
