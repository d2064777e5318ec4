"""Opening log files as text, plain or gzipped, detected by the gzip magic bytes rather than the name."""

from __future__ import annotations

import gzip
import io
import queue
import threading
import zlib
from pathlib import Path
from typing import IO

GZIP_MAGIC = b"\x1f\x8b"


def is_gzip(path: str | Path) -> bool:
    with open(path, "rb") as f:
        return f.read(2) == GZIP_MAGIC


def open_text(path: str | Path, errors: str = "replace") -> IO[str]:
    """A text stream over ``path``, decompressed when it is gzip (undecodable bytes replaced by default)."""
    p = Path(path)
    if is_gzip(p):
        return io.TextIOWrapper(gzip.open(p, "rb"), errors=errors)
    return open(p, errors=errors)


def head_bytes(path: str | Path, n: int = 4096) -> bytes:
    """The first ``n`` bytes of the (decompressed) content."""
    p = Path(path)
    if is_gzip(p):
        with gzip.open(p, "rb") as g:
            return g.read(n)
    with open(p, "rb") as f:
        return f.read(n)


def read_text_tolerant(path: str | Path, errors: str = "strict") -> tuple[str, bool]:
    """The whole (decompressed) text of ``path`` and whether a gzip stream was cut short.

    A gzip file that a killed writer left without its end (the flight log of a crashed run) gives the
    text decompressed up to the cut instead of an error.
    """
    p = Path(path)
    if not is_gzip(p):
        with open(p, "rb") as f:
            return f.read().decode("utf-8", errors=errors), False
    d = zlib.decompressobj(wbits=31)
    parts: list[bytes] = []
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


class GzipTextWriter:
    """Text written gzip-compressed by a worker thread: zlib releases the GIL while it compresses, so the
    compression runs beside the caller (a simulation) instead of inside its time.

    ``write`` gathers text and hands it over every ``chunk_chars``; ``flush`` hands over what is gathered
    and makes a zlib sync point (the file decompresses up to there even if the process dies after it);
    ``close`` waits for the worker.  An error of the worker is raised by the next call.
    """

    _SYNC = b""

    def __init__(self, path: str | Path, compresslevel: int = 6, chunk_chars: int = 1 << 20) -> None:
        self._gz = gzip.GzipFile(Path(path), "wb", compresslevel=compresslevel)
        self._parts: list[str] = []
        self._size = 0
        self._chunk = chunk_chars
        self._queue: queue.Queue[bytes | None] = queue.Queue(maxsize=16)
        self._error: BaseException | None = None
        self.closed = False
        self._thread = threading.Thread(target=self._work, name="gzip-writer", daemon=True)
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
