"""Opening log files as text, plain or gzipped, detected by the gzip magic bytes rather than the name."""

from __future__ import annotations

import gzip
import io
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
