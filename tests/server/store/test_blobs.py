from __future__ import annotations

import hashlib
import io
from pathlib import Path

import pytest

from sonorepro.store.blobs import BlobNotFoundError, BlobStore, BlobTooLargeError


def test_a_blob_is_named_by_its_sha256_and_reads_back(tmp_path: Path) -> None:
    store = BlobStore(tmp_path)
    data = bytes(range(256)) * 1000
    sha = store.put_bytes(data)
    assert sha == hashlib.sha256(data).hexdigest()
    assert store.read_bytes(sha) == data
    assert store.put_stream(io.BytesIO(data)) == sha  # same content, one copy
    assert [p for p in tmp_path.rglob("*") if p.is_file()] == [store.path(sha)]


def test_too_large_stream_leaves_nothing(tmp_path: Path) -> None:
    store = BlobStore(tmp_path)
    with pytest.raises(BlobTooLargeError):
        store.put_stream(io.BytesIO(b"x" * 5000), max_bytes=4096)
    assert [p for p in tmp_path.rglob("*") if p.is_file()] == []


def test_a_failing_source_leaves_nothing(tmp_path: Path) -> None:
    store = BlobStore(tmp_path)

    def chunks():
        yield b"first part"
        raise OSError("the client went away")

    with pytest.raises(OSError, match="went away"):
        store.put_chunks(chunks())
    assert [p for p in tmp_path.rglob("*") if p.is_file()] == []


def test_unknown_and_malformed_hashes(tmp_path: Path) -> None:
    store = BlobStore(tmp_path)
    with pytest.raises(BlobNotFoundError):
        store.open("0" * 64)
    with pytest.raises(ValueError, match="SHA-256"):
        store.path("../../etc/passwd")


def test_temporary_files_of_a_crash_are_cleared(tmp_path: Path) -> None:
    store = BlobStore(tmp_path)
    (tmp_path / "tmp" / "leftover").write_bytes(b"half")
    assert store.clear_temporary() == 1
    assert not any((tmp_path / "tmp").iterdir())
