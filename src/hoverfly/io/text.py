"""Opening log files as text, plain or gzipped, detected by the gzip magic bytes rather than the name."""

from __future__ import annotations

import gzip
import io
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
