"""Private numba kernels of the log writers (call them through :mod:`hoverfly.io.carmen`)."""

from __future__ import annotations

import numba
import numpy as np


@numba.njit(cache=True)
def format_mm(mm: np.ndarray, out: np.ndarray) -> int:
    """Write each non-negative integer of ``mm`` (K,) int64 as metres with 3 decimals and a trailing space
    ("1234" -> "1.234 ") into ``out`` (uint8, at least 22 K bytes); returns the number of bytes written."""
    n = 0
    digits = np.empty(20, dtype=np.uint8)
    for i in range(mm.shape[0]):
        v = mm[i]
        whole = v // 1000
        frac = v - whole * 1000
        k = 0
        while True:
            digits[k] = 48 + whole % 10
            whole //= 10
            k += 1
            if whole == 0:
                break
        for j in range(k - 1, -1, -1):
            out[n] = digits[j]
            n += 1
        out[n] = 46  # "."
        out[n + 1] = 48 + frac // 100
        out[n + 2] = 48 + (frac // 10) % 10
        out[n + 3] = 48 + frac % 10
        out[n + 4] = 32  # " "
        n += 5
    return n
