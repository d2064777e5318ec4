"""Opening log files as text, plain, gzipped or bzip2-compressed, detected by the magic bytes rather than the name."""

from __future__ import annotations

import bz2
import gzip
import io
import queue
import threading
import zlib
from pathlib import Path
from typing import IO, BinaryIO

GZIP_MAGIC = b"\x1f\x8b"
BZ2_MAGIC = b"BZh"


def compression_of(path: str | Path) -> str | None:
    """``"gzip"``, ``"bz2"`` or None (plain), from the file's first bytes."""
    with open(path, "rb") as f:
        head = f.read(4)
    if head[:2] == GZIP_MAGIC:
        return "gzip"
    if head[:3] == BZ2_MAGIC and head[3:4].isdigit():
        return "bz2"
    return None


def _open_binary(p: Path) -> BinaryIO:
    kind = compression_of(p)
    if kind == "gzip":
        return gzip.open(p, "rb")  # type: ignore[return-value]
    if kind == "bz2":
        return bz2.open(p, "rb")  # type: ignore[return-value]
    return open(p, "rb")


def open_text(path: str | Path, errors: str = "replace") -> IO[str]:
    """A text stream over ``path``, decompressed when it is gzip or bz2 (undecodable bytes replaced by default)."""
    return io.TextIOWrapper(_open_binary(Path(path)), errors=errors)


def head_bytes(path: str | Path, n: int = 4096) -> bytes:
    """The first ``n`` bytes of the (decompressed) content."""
    with _open_binary(Path(path)) as f:
        return f.read(n)


class _Bz2Streams:
    """bz2 decompression over a file of several streams (each flush of the writer ends one)."""

    def __init__(self) -> None:
        self._d = bz2.BZ2Decompressor()
        self.eof = True  # no stream begun and not ended

    def decompress(self, data: bytes) -> bytes:
        out: list[bytes] = []
        while data:
            out.append(self._d.decompress(data))
            if self._d.eof:
                data = self._d.unused_data
                self._d = bz2.BZ2Decompressor()
                self.eof = True
            else:
                data = b""
                self.eof = False
        return b"".join(out)


def read_text_tolerant(path: str | Path, errors: str = "strict") -> tuple[str, bool]:
    """The whole (decompressed) text of ``path`` and whether a compressed stream was cut short.

    A gzip or bz2 file that a killed writer left without its end (the flight log of a crashed run) gives the
    text decompressed up to the cut instead of an error.
    """
    p = Path(path)
    kind = compression_of(p)
    if kind is None:
        with open(p, "rb") as f:
            return f.read().decode("utf-8", errors=errors), False
    parts: list[bytes] = []
    if kind == "bz2":
        b = _Bz2Streams()
        with open(p, "rb") as f:
            try:
                while chunk := f.read(1 << 20):
                    parts.append(b.decompress(chunk))
            except OSError:  # corrupt data after the last complete stream
                return b"".join(parts).decode("utf-8", errors=errors), True
        return b"".join(parts).decode("utf-8", errors=errors), not b.eof
    d = zlib.decompressobj(wbits=31)
    with open(p, "rb") as f:
        while chunk := f.read(1 << 20):
            parts.append(d.decompress(chunk))
            while d.eof and d.unused_data:  # a file of several gzip members
                rest = d.unused_data
                d = zlib.decompressobj(wbits=31)
                parts.append(d.decompress(rest))
    try:
        parts.append(d.flush())
    except zlib.error:
        pass
    return b"".join(parts).decode("utf-8", errors=errors), not d.eof


class _Bz2SyncFile:
    """A bz2 file written as a series of streams: ``flush`` ends the current one, so the file decompresses
    (with Python's bz2, bzip2 -d, or any multi-stream reader) up to the last flush even if the process dies."""

    def __init__(self, path: Path, compresslevel: int) -> None:
        self._f = open(path, "wb")
        self._level = compresslevel
        self._c: bz2.BZ2Compressor | None = None

    def write(self, data: bytes) -> None:
        if self._c is None:
            self._c = bz2.BZ2Compressor(self._level)
        self._f.write(self._c.compress(data))

    def flush(self) -> None:
        if self._c is not None:
            self._f.write(self._c.flush())
            self._c = None
        self._f.flush()

    def close(self) -> None:
        self.flush()
        self._f.close()


class CompressedTextWriter:
    """Text written compressed by a worker thread: zlib and bz2 release the GIL while they compress, so the
    compression runs beside the caller (a simulation) instead of inside its time.

    ``kind`` is ``"gzip"`` or ``"bz2"``.  ``write`` gathers text and hands it over every ``chunk_chars``;
    ``flush`` hands over what is gathered and makes a sync point (gzip: a zlib sync flush; bz2: the end of a
    stream), so the file decompresses up to there even if the process dies after it; ``close`` waits for the
    worker.  An error of the worker is raised by the next call.
    """

    _SYNC = b""

    def __init__(
        self, path: str | Path, compresslevel: int = 6, chunk_chars: int = 1 << 20, kind: str = "gzip"
    ) -> None:
        self._gz: gzip.GzipFile | _Bz2SyncFile
        if kind == "gzip":
            self._gz = gzip.GzipFile(Path(path), "wb", compresslevel=compresslevel)
        elif kind == "bz2":
            self._gz = _Bz2SyncFile(Path(path), compresslevel)
        else:
            raise ValueError(f"unknown compression {kind!r} (gzip or bz2)")
        self._parts: list[str] = []
        self._size = 0
        self._chunk = chunk_chars
        self._queue: queue.Queue[bytes | None] = queue.Queue(maxsize=16)
        self._error: BaseException | None = None
        self.closed = False
        self._thread = threading.Thread(target=self._work, name=f"{kind}-writer", daemon=True)
        self._thread.start()

    def _work(self) -> None:
        while True:
            item = self._queue.get()
            if item is None:
                return
            if self._error is not None:
                continue
            try:
                if item is self._SYNC:
                    self._gz.flush()
                else:
                    self._gz.write(item)
            except BaseException as e:  # handed to the caller's next call
                self._error = e

    def _check(self) -> None:
        if self._error is not None:
            raise self._error

    def _hand_over(self) -> None:
        if self._parts:
            self._queue.put("".join(self._parts).encode("utf-8"))
            self._parts = []
            self._size = 0

    def write(self, text: str) -> int:
        self._check()
        self._parts.append(text)
        self._size += len(text)
        if self._size >= self._chunk:
            self._hand_over()
        return len(text)

    def flush(self) -> None:
        self._check()
        self._hand_over()
        self._queue.put(self._SYNC)

    def close(self) -> None:
        if self.closed:
            return
        self.closed = True
        self._hand_over()
        self._queue.put(None)
        self._thread.join()
        self._gz.close()
        self._check()
