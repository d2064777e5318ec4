"""float32 message fields read as the decimals they print as.

A ``sensor_msgs/LaserScan`` stores its ranges and angles as float32.  Widening a float32 to float64 keeps
its binary value, which is a few micrometres (a few 1e-8 rad) off the decimal that a driver or a log
converter put in: 1.138 m comes back as 1.13800001144...  :func:`as_printed` gives instead the float64
of the shortest decimal that round-trips the float32 (what ``ros2 topic echo`` and ``repr`` show): the
same float32 once narrowed again, so nothing the message held is lost, and a bag made from a text log
(CARMEN, GMapping) reads exactly as the text log does.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]
# 9 significant digits round-trip every float32.
_MAX_DIGITS = 9


def as_printed(values: ArrayLike) -> FloatArray:
    """The float64 of the shortest decimal whose float32 is each value's float32 (inf and NaN kept).

    Vectorised: for 1, 2, ... 9 significant digits, the nearest decimal of that many digits (an integer
    over a power of ten, so its division is the correctly rounded decimal, as a text reader parses it)
    is kept where it narrows back to the same float32.
    """
    x32 = np.asarray(values, dtype=np.float32)
    shape = x32.shape
    f32 = x32.ravel()
    out = f32.astype(np.float64)
    where = np.nonzero(np.isfinite(out) & (out != 0.0))[0]
    v = out[where]
    w32 = f32[where]
    exp = np.floor(np.log10(np.abs(v))).astype(np.int64)
    for digits in range(1, _MAX_DIGITS + 1):
        if where.size == 0:
            break
        n = digits - 1 - exp  # decimals after the point
        scale = 10.0 ** np.abs(n)
        cand = np.where(n >= 0, np.rint(v * scale) / scale, np.rint(v / scale) * scale)
        ok = cand.astype(np.float32) == w32
        out[where[ok]] = cand[ok]
        keep = ~ok
        where, v, w32, exp = where[keep], v[keep], w32[keep], exp[keep]
    return out.reshape(shape)
