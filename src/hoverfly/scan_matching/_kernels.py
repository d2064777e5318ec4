"""Private numba kernels of the scan matcher.

Call them only through the typed public functions of :mod:`points`, :mod:`likelihood`,
:mod:`search`, :mod:`covariance` and :mod:`batch`, which validate input.  Each kernel has a
plain-numpy reference there that a test compares it with (:func:`match_core`'s is
:func:`~hoverfly.scan_matching.matcher.match_table` itself).

Conventions shared by every kernel:

* A likelihood table ``T`` (H, W) uint8 covers the plane from ``(ox, oy)``: cell (u, v)
  holds x in [ox + u res, ox + (u + 1) res), y likewise, so x runs along rows and y
  along the contiguous axis.  A lookup outside the table reads 0 (the floor).
* The max-table pyramid is flattened into one uint8 array: level k (offset, height,
  width, shift sh) holds in cell (a, b) the maximum of level 0 over every cell that a
  candidate of a block of 2^k x 2^k translations, with corner at level-0 cell
  (a 2^sh, b 2^sh) or anywhere in that stride, reads (m = step / resolution cells per
  step); sh = 0 for the full-resolution levels (see :mod:`likelihood`).
* Candidates are integer triples (it, ix, iy), 0 <= it < nt etc., at offsets
  (it - ht, ix - hx, iy - hy) steps from the search centre.  :func:`prepare_cells`
  places every point p at every angle it in cell (U, V), translated to the window's
  low corner (ix = iy = 0); candidate (it, ix, iy) reads level-0 cell
  (U + ix m, V + iy m), and a block at level k with corner (bx, by) reads level k at
  ((U + bx m) >> sh, (V + by m) >> sh).  Points whose every read stays inside the
  table are kept as flat indices (no bounds tests in the inner loops); the others are
  read with tests.
* Scores are integer sums of table values, so every search sums them exactly and two
  searches agree bit for bit.  Ties are broken by :func:`cand_key` (lowest key wins).
"""

from __future__ import annotations

import math

import numba
import numpy as np

# ---------------------------------------------------------------------------------- points


@numba.njit(cache=True, nogil=True)
def thin_mask(p: np.ndarray, min_spacing_m: float) -> np.ndarray:
    """(N,) bool: keep a point when it is >= min_spacing_m from the last kept one, in order."""
    n = p.shape[0]
    keep = np.zeros(n, dtype=np.bool_)
    if n == 0:
        return keep
    keep[0] = True
    lx = p[0, 0]
    ly = p[0, 1]
    s2 = min_spacing_m * min_spacing_m
    for i in range(1, n):
        dx = p[i, 0] - lx
        dy = p[i, 1] - ly
        if dx * dx + dy * dy >= s2:
            keep[i] = True
            lx = p[i, 0]
            ly = p[i, 1]
    return keep


@numba.njit(cache=True, nogil=True)
def thin_mask_smoothed(p: np.ndarray, min_spacing_m: float, half_width: int) -> np.ndarray:
    """:func:`thin_mask` decided on the points smoothed by a centred moving average of up to ``half_width``
    neighbours each side (shrinking at the ends), computed from running sums as the numpy path does."""
    n = p.shape[0]
    c = np.zeros((n + 1, 2))
    for i in range(n):
        c[i + 1, 0] = c[i, 0] + p[i, 0]
        c[i + 1, 1] = c[i, 1] + p[i, 1]
    smooth = np.empty((n, 2))
    for i in range(n):
        h = min(min(i, n - 1 - i), half_width)
        smooth[i, 0] = (c[i + h + 1, 0] - c[i - h, 0]) / (2 * h + 1)
        smooth[i, 1] = (c[i + h + 1, 1] - c[i - h, 1]) / (2 * h + 1)
    return thin_mask(smooth, min_spacing_m)


# -------------------------------------------------------------------------------- contours


@numba.njit(cache=True, nogil=True)
def seg_dist(px: float, py: float, x0: float, y0: float, x1: float, y1: float) -> float:
    """Distance from (px, py) to the segment (x0, y0)-(x1, y1)."""
    dx = x1 - x0
    dy = y1 - y0
    l2 = dx * dx + dy * dy
    t = 0.0
    if l2 > 0.0:
        t = ((px - x0) * dx + (py - y0) * dy) / l2
        if t < 0.0:
            t = 0.0
        elif t > 1.0:
            t = 1.0
    ex = px - (x0 + t * dx)
    ey = py - (y0 + t * dy)
    return math.sqrt(ex * ex + ey * ey)


@numba.njit(cache=True, nogil=True)
def contour_segments(p: np.ndarray, chain_start: np.ndarray, gap_m: float, tol_m: float) -> np.ndarray:
    """Piece-wise linear contours (S, 4) [x0, y0, x1, y1] of ordered points p (N, 2).

    A chain breaks before point i when chain_start[i] or when p[i] is >= gap_m from
    p[i-1]; each chain is simplified by Douglas-Peucker (distance to the segment,
    tolerance tol_m, first farthest point on ties); a one-point chain gives a
    zero-length segment.
    """
    n = p.shape[0]
    out = np.empty((max(n, 1), 4))
    keep = np.zeros(n, dtype=np.bool_)
    stack = np.empty((max(2 * n, 2), 2), dtype=np.int64)
    g2 = gap_m * gap_m
    ns = 0
    a = 0
    while a < n:
        b = a + 1
        while b < n and not chain_start[b]:
            dx = p[b, 0] - p[b - 1, 0]
            dy = p[b, 1] - p[b - 1, 1]
            if dx * dx + dy * dy >= g2:
                break
            b += 1
        # chain [a, b)
        if b - a == 1:
            out[ns, 0] = p[a, 0]
            out[ns, 1] = p[a, 1]
            out[ns, 2] = p[a, 0]
            out[ns, 3] = p[a, 1]
            ns += 1
        else:
            keep[a] = True
            keep[b - 1] = True
            top = 0
            stack[0, 0] = a
            stack[0, 1] = b - 1
            top = 1
            while top > 0:
                top -= 1
                i = stack[top, 0]
                j = stack[top, 1]
                best = -1.0
                k = -1
                for q in range(i + 1, j):
                    d = seg_dist(p[q, 0], p[q, 1], p[i, 0], p[i, 1], p[j, 0], p[j, 1])
                    if d > best:
                        best = d
                        k = q
                if k >= 0 and best > tol_m:
                    keep[k] = True
                    stack[top, 0] = i
                    stack[top, 1] = k
                    stack[top + 1, 0] = k
                    stack[top + 1, 1] = j
                    top += 2
            last = a
            for q in range(a + 1, b):
                if keep[q]:
                    out[ns, 0] = p[last, 0]
                    out[ns, 1] = p[last, 1]
                    out[ns, 2] = p[q, 0]
                    out[ns, 3] = p[q, 1]
                    ns += 1
                    last = q
        a = b
    return out[:ns].copy()


# ---------------------------------------------------------------------------------- tables


@numba.njit(cache=True, nogil=True)
def rasterize(segs: np.ndarray, t: np.ndarray, ox: float, oy: float, res: float, dsat: float, qmax: int) -> None:
    """Fill the table t (h, w) uint8: round(qmax (1 - d / dsat)) for d < dsat, d the distance from the
    cell centre to the nearest segment of segs (S, 4), else 0 (:func:`~hoverfly.scan_matching.likelihood.
    rasterize_reference` is the numpy definition).  Per segment, the rows of its box, and in each row the
    chord of the capsule within dsat (or the whole row of a narrow box): an inner loop over a row's cells
    that LLVM vectorizes, the same operations cell by cell as ``seg_dist``, without branches."""
    h, w = t.shape
    t[:, :] = 0
    for s in range(segs.shape[0]):
        x0 = segs[s, 0]
        y0 = segs[s, 1]
        x1 = segs[s, 2]
        y1 = segs[s, 3]
        i0 = max(0, math.floor((min(x0, x1) - dsat - ox) / res))
        i1 = min(h - 1, math.floor((max(x0, x1) + dsat - ox) / res))
        j0 = max(0, math.floor((min(y0, y1) - dsat - oy) / res))
        j1 = min(w - 1, math.floor((max(y0, y1) + dsat - oy) / res))
        if i1 < i0 or j1 < j0:
            continue
        dx = x1 - x0
        dy = y1 - y0
        l2 = dx * dx + dy * dy
        length = math.sqrt(l2)
        # A narrow box: every cell of each row (cheaper than the row's chord), else the chord.
        narrow = j1 - j0 < 16
        for i in range(i0, i1 + 1):
            cx = ox + (i + 0.5) * res
            if narrow:
                _row(t[i], j0, j1, cx, oy, res, x0, y0, dx, dy, l2, dsat, qmax)
                continue
            # The row's chord of the capsule within dsat of the segment (a convex set): the hull of the
            # chords of the two end discs and of the band, as in the original kernel.
            ylo = math.inf
            yhi = -math.inf
            a = dsat * dsat - (cx - x0) * (cx - x0)
            if a > 0.0:
                r = math.sqrt(a)
                ylo = min(ylo, y0 - r)
                yhi = max(yhi, y0 + r)
            a = dsat * dsat - (cx - x1) * (cx - x1)
            if a > 0.0:
                r = math.sqrt(a)
                ylo = min(ylo, y1 - r)
                yhi = max(yhi, y1 + r)
            if length > 0.0 and dx != 0.0:
                ux = dx / length
                uy = dy / length
                lo = -math.inf
                hi = math.inf
                c0 = -uy * (cx - x0)
                ya = y0 + (-dsat - c0) / ux
                yb = y0 + (dsat - c0) / ux
                lo = max(lo, min(ya, yb))
                hi = min(hi, max(ya, yb))
                if uy != 0.0:
                    c1 = ux * (cx - x0)
                    ya = y0 + (0.0 - c1) / uy
                    yb = y0 + (length - c1) / uy
                    lo = max(lo, min(ya, yb))
                    hi = min(hi, max(ya, yb))
                elif not (0.0 <= ux * (cx - x0) <= length):
                    lo = math.inf
                if lo <= hi:
                    ylo = min(ylo, lo)
                    yhi = max(yhi, hi)
            elif length > 0.0:
                if abs(cx - x0) <= dsat:
                    ylo = min(ylo, min(y0, y1))
                    yhi = max(yhi, max(y0, y1))
            if ylo > yhi:
                continue
            ja = max(j0, math.floor((ylo - oy) / res - 0.5) - 1)
            jb = min(j1, math.floor((yhi - oy) / res - 0.5) + 2)
            if jb < ja:
                continue
            _row(t[i], ja, jb, cx, oy, res, x0, y0, dx, dy, l2, dsat, qmax)


@numba.njit(cache=True, nogil=True, inline="always")
def _row(
    row: np.ndarray,
    ja: int,
    jb: int,
    cx: float,
    oy: float,
    res: float,
    x0: float,
    y0: float,
    dx: float,
    dy: float,
    l2: float,
    dsat: float,
    qmax: int,
) -> None:
    """Cells ja..jb of one row (centre x cx): max(cell, round(qmax (1 - d / dsat))) for d < dsat, d the
    distance to the segment from (x0, y0) by (dx, dy) (l2 = dx^2 + dy^2), computed as ``seg_dist`` does."""
    ex0 = cx - x0
    # Unsigned indices: no negative-index wraparound test, so the loop vectorizes.
    if l2 > 0.0:
        for j in range(np.uint64(ja), np.uint64(jb + 1)):
            cy = oy + (j + 0.5) * res
            tt = (ex0 * dx + (cy - y0) * dy) / l2
            tt = min(max(tt, 0.0), 1.0)
            ex = cx - (x0 + tt * dx)
            ey = cy - (y0 + tt * dy)
            d = math.sqrt(ex * ex + ey * ey)
            qf = qmax * (1.0 - d / dsat) + 0.5
            qf = qf if d < dsat else 0.0
            row[j] = max(row[j], np.uint8(qf))
    else:
        for j in range(np.uint64(ja), np.uint64(jb + 1)):
            cy = oy + (j + 0.5) * res
            ex = cx - (x0 + 0.0 * dx)
            ey = cy - (y0 + 0.0 * dy)
            d = math.sqrt(ex * ex + ey * ey)
            qf = qmax * (1.0 - d / dsat) + 0.5
            qf = qf if d < dsat else 0.0
            row[j] = max(row[j], np.uint8(qf))


@numba.njit(cache=True, nogil=True)
def _colmax(r: np.ndarray, shift: int, o: np.ndarray) -> None:
    w = r.shape[0]
    sh = np.uint64(shift)
    n = np.uint64(w - shift) if shift < w else np.uint64(0)
    for j in range(n):
        o[j] = max(r[j], r[j + sh])
    for j in range(n, np.uint64(w)):
        o[j] = r[j]


@numba.njit(cache=True, nogil=True)
def pool(src: np.ndarray, shift: int, out: np.ndarray) -> None:
    """out[u, v] = max of src at (u, v), (u + shift, v), (u, v + shift), (u + shift, v + shift); outside reads 0.

    src and out are distinct C-contiguous (h, w) uint8 arrays.  One pass over the rows
    with a ring of shift + 1 column-maxima rows (which stays in cache); unsigned indices
    (no negative-index wraparound) let LLVM vectorize the loops.
    """
    h, w = src.shape
    ring = np.empty((shift + 1, w), dtype=np.uint8)
    for r in range(min(h, shift + 1)):
        _colmax(src[r], shift, ring[r])
    for i in range(h):
        a = ring[i % (shift + 1)]
        o = out[i]
        if i + shift < h:
            b = ring[(i + shift) % (shift + 1)]
            for j in range(np.uint64(w)):
                o[j] = max(a[j], b[j])
        else:
            o[:] = a
        if i + shift + 1 < h:
            _colmax(src[i + shift + 1], shift, ring[i % (shift + 1)])


@numba.njit(cache=True, nogil=True)
def pool_strided(src: np.ndarray, c: int, out: np.ndarray) -> None:
    """out[i, j] = max of src over rows {2i, 2i + 1, 2i + c, 2i + 1 + c} x the same columns; outside reads 0.

    out has shape (ceil(h / 2), ceil(w / 2)).  Applied to a level of stride s whose cells
    cover 2^k m cells of level 0 beyond their own block, with c = 2^k m / s, it gives the
    next level at stride 2 s (see the likelihood module).
    """
    h, w = src.shape
    ho, wo = out.shape
    tmp = np.empty(w, dtype=np.uint8)
    # Interior columns (all four inputs inside) without bounds tests, so that the loop vectorizes.
    j_int = max(0, min(wo, (w - 2 - c) // 2 + 1))
    for i in range(ho):
        tmp[:] = 0
        for a in (2 * i, 2 * i + 1, 2 * i + c, 2 * i + 1 + c):
            if a < h:
                r = src[a]
                for j in range(w):
                    tmp[j] = max(tmp[j], r[j])
        o = out[i]
        for j in range(j_int):
            j2 = 2 * j
            o[j] = max(max(tmp[j2], tmp[j2 + 1]), max(tmp[j2 + c], tmp[j2 + 1 + c]))
        for j in range(j_int, wo):
            v = tmp[2 * j]
            for b in (2 * j + 1, 2 * j + c, 2 * j + 1 + c):
                if b < w:
                    v = max(v, tmp[b])
            o[j] = v


# ---------------------------------------------------------------------------------- search


@numba.njit(cache=True, nogil=True)
def point_cells(
    p: np.ndarray,
    cos_t: np.ndarray,
    sin_t: np.ndarray,
    cx: float,
    cy: float,
    ox: float,
    oy: float,
    inv_res: float,
    du: int,
    dv: int,
) -> tuple[np.ndarray, np.ndarray]:
    """U, V (nt, N) int32: the cells of points p (N, 2) rotated by each angle and moved by (cx, cy), plus (du, dv).

    u = floor((cos inv_res) px - (sin inv_res) py + (cx - ox) inv_res), v likewise: every
    search computes cells with exactly these operations (see :func:`prepare_cells`).
    """
    nt = cos_t.shape[0]
    n = p.shape[0]
    uu = np.empty((nt, n), dtype=np.int32)
    vv = np.empty((nt, n), dtype=np.int32)
    fx = (cx - ox) * inv_res
    fy = (cy - oy) * inv_res
    for it in range(nt):
        c = cos_t[it] * inv_res
        s = sin_t[it] * inv_res
        for k in range(n):
            uu[it, k] = math.floor(c * p[k, 0] - s * p[k, 1] + fx) + du
            vv[it, k] = math.floor(s * p[k, 0] + c * p[k, 1] + fy) + dv
    return uu, vv


@numba.njit(cache=True, nogil=True)
def cos_sin(theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """cos and sin of theta (nt,) (one implementation for every search, so they agree exactly)."""
    c = np.empty_like(theta)
    s = np.empty_like(theta)
    for i in range(theta.shape[0]):
        c[i] = math.cos(theta[i])
        s[i] = math.sin(theta[i])
    return c, s


@numba.njit(cache=True, nogil=True)
def cand_key(it: int, ix: int, iy: int, ht: int, hx: int, hy: int, nt: int, nx: int, ny: int) -> int:
    """Tie-break key of candidate (it, ix, iy): smallest |theta offset| first, then the smallest
    squared translation offset, then the lowest (it, ix, iy)."""
    dt = abs(int(it) - ht)
    dx = int(ix) - hx
    dy = int(iy) - hy
    r2 = int(hx) * hx + int(hy) * hy + 1
    return ((dt * r2 + dx * dx + dy * dy) * nt + it) * (int(nx) * ny) + int(ix) * ny + iy


@numba.njit(cache=True, nogil=True)
def _min_abs(lo: int, hi: int) -> int:
    """min |v| over integers v in [lo, hi]."""
    if lo <= 0 <= hi:
        return 0
    return min(abs(lo), abs(hi))


@numba.njit(cache=True, nogil=True)
def block_key(it: int, bx: int, ex: int, by: int, ey: int, ht: int, hx: int, hy: int, nt: int, nx: int, ny: int) -> int:
    """A lower bound of cand_key over the block it x [bx, ex) x [by, ey) (clipped to the window)."""
    dt = abs(int(it) - ht)
    mx = int(_min_abs(bx - hx, ex - 1 - hx))
    my = int(_min_abs(by - hy, ey - 1 - hy))
    r2 = int(hx) * hx + int(hy) * hy + 1
    return ((dt * r2 + mx * mx + my * my) * nt + it) * (int(nx) * ny) + int(bx) * ny + by


@numba.njit(cache=True, nogil=True)
def prepare_cells(
    p: np.ndarray,
    cos_t: np.ndarray,
    sin_t: np.ndarray,
    cx: float,
    cy: float,
    ox: float,
    oy: float,
    inv_res: float,
    shift: int,
    h: int,
    w: int,
    span_u: int,
    span_v: int,
    slot_w: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Place the points for every angle (the cells of :func:`point_cells`, minus ``shift``), and sort
    them by where their lookups fall for shifts du in [0, span_u], dv in [0, span_v].

    Returns ``flat`` (S, nt, N) int32: for the points whose every lookup is inside the
    (h, w) table, their flat cell (u >> s) slot_w[s] + (v >> s) in a level of stride 2^s,
    for each slot s; their count ``n_in`` (nt,); then the points whose lookups are partly
    inside, ``pu``, ``pv`` (nt, N) int32 and their count ``n_part``.  Points never inside
    are dropped (they always read 0).  Separate passes keep each loop vectorizable.
    """
    nt = cos_t.shape[0]
    n = p.shape[0]
    ns = slot_w.shape[0]
    px = p[:, 0].copy()
    py = p[:, 1].copy()
    flat = np.empty((ns, nt, n), dtype=np.int32)
    pu = np.empty((nt, n), dtype=np.int32)
    pv = np.empty((nt, n), dtype=np.int32)
    n_in = np.zeros(nt, dtype=np.int64)
    n_part = np.zeros(nt, dtype=np.int64)
    uu = np.empty(n, dtype=np.int64)
    vv = np.empty(n, dtype=np.int64)
    fx = (cx - ox) * inv_res
    fy = (cy - oy) * inv_res
    for it in range(nt):
        c = cos_t[it] * inv_res
        s = sin_t[it] * inv_res
        for k in range(n):
            uu[k] = math.floor(c * px[k] - s * py[k] + fx) - shift
            vv[k] = math.floor(s * px[k] + c * py[k] + fy) - shift
        a = 0
        b = 0
        for k in range(n):
            u = uu[k]
            v = vv[k]
            if u >= 0 and u + span_u < h and v >= 0 and v + span_v < w:
                uu[a] = u
                vv[a] = v
                a += 1
            elif u + span_u >= 0 and u < h and v + span_v >= 0 and v < w:
                pu[it, b] = u
                pv[it, b] = v
                b += 1
        n_in[it] = a
        n_part[it] = b
        for sl in range(ns):
            sw = slot_w[sl]
            row = flat[sl, it]
            for k in range(a):
                row[k] = (uu[k] >> sl) * sw + (vv[k] >> sl)
    return flat, n_in, pu, pv, n_part


@numba.njit(cache=True, nogil=True)
def exhaustive(
    t0: np.ndarray,
    flat: np.ndarray,
    n_in: np.ndarray,
    pu: np.ndarray,
    pv: np.ndarray,
    n_part: np.ndarray,
    nx: int,
    ny: int,
    m: int,
    ht: int,
    hx: int,
    hy: int,
) -> tuple[int, int, int, int]:
    """Best (score, it, ix, iy) over every candidate.

    Points come from :func:`prepare_cells` (slot 0) with span_v covering ``nyp = ceil(ny / 16) 16``
    columns: rows of translations are summed 16 at a time into int16 partial sums over
    chunks of 128 points (128 * 255 < 2^15), with unsigned indices (no negative-index
    wraparound), so that LLVM vectorizes them; the padding columns are never read back.
    """
    h, w = t0.shape
    t = t0.reshape(h * w)
    nt = flat.shape[0]
    nyp = (ny + 15) // 16 * 16
    acc = np.zeros(nx * nyp, dtype=np.int32)
    acc16 = np.zeros(nx * nyp, dtype=np.int16)
    best = -1
    bkey = 0
    bt = bx = by = 0
    for it in range(nt):
        acc[:] = 0
        for c0 in range(0, n_in[it], 128):
            acc16[:] = 0
            c1 = min(n_in[it], c0 + 128)
            k = c0
            # Four points per pass over the accumulator rows: a quarter of the accumulator traffic.
            while k + 3 < c1:
                f1 = flat[it, k]
                f2 = flat[it, k + 1]
                f3 = flat[it, k + 2]
                f4 = flat[it, k + 3]
                for ix in range(nx):
                    o = ix * m * w
                    b1 = np.uint64(f1 + o)
                    b2 = np.uint64(f2 + o)
                    b3 = np.uint64(f3 + o)
                    b4 = np.uint64(f4 + o)
                    a0 = np.uint64(ix * nyp)
                    for iy in range(nyp):
                        j = np.uint64(iy * m)
                        acc16[a0 + np.uint64(iy)] += (np.int16(t[b1 + j]) + np.int16(t[b2 + j])) + (
                            np.int16(t[b3 + j]) + np.int16(t[b4 + j])
                        )
                k += 4
            while k < c1:
                f = flat[it, k]
                for ix in range(nx):
                    base = np.uint64(f + ix * m * w)
                    a0 = np.uint64(ix * nyp)
                    for iy in range(nyp):
                        acc16[a0 + np.uint64(iy)] += np.int16(t[base + np.uint64(iy * m)])
                k += 1
            for i in range(nx * nyp):
                acc[i] += acc16[i]
        for k in range(n_part[it]):
            u0 = pu[it, k]
            v0 = pv[it, k]
            for ix in range(nx):
                a = u0 + ix * m
                if a < 0 or a >= h:
                    continue
                for iy in range(ny):
                    b = v0 + iy * m
                    if b >= 0 and b < w:
                        acc[ix * nyp + iy] += t0[a, b]
        for ix in range(nx):
            for iy in range(ny):
                sc = int(acc[ix * nyp + iy])
                if sc >= best:
                    key = cand_key(it, ix, iy, ht, hx, hy, nt, nx, ny)
                    if sc > best or key < bkey:
                        best = sc
                        bkey = key
                        bt = it
                        bx = ix
                        by = iy
    return best, bt, bx, by


@numba.njit(cache=True, nogil=True)
def _lookup_sum(t: np.ndarray, uu: np.ndarray, vv: np.ndarray, it: int, du: int, dv: int) -> int:
    h, w = t.shape
    n = uu.shape[1]
    s = 0
    for k in range(n):
        a = uu[it, k] + du
        b = vv[it, k] + dv
        if a >= 0 and a < h and b >= 0 and b < w:
            s += t[a, b]
    return s


@numba.njit(cache=True, nogil=True)
def _node_sum(
    pyr: np.ndarray,
    off: int,
    lh: int,
    lw: int,
    sh: int,
    flat: np.ndarray,
    n_in: np.ndarray,
    pu: np.ndarray,
    pv: np.ndarray,
    n_part: np.ndarray,
    it: int,
    du: int,
    dv: int,
) -> int:
    """Sum over one angle's points (from prepare_cells) of pyramid level (off, lh, lw, stride 2^sh)
    at level-0 cells shifted by (du, dv); lookups outside the level read 0.

    ``flat`` is prepare_cells' slot sh (the points' flat cells in a level of that stride);
    du and dv are multiples of 2^sh (block corners), so the shift distributes over the sum.
    """
    s = 0
    base = (du >> sh) * lw + (dv >> sh) + off
    row = flat[it]
    for k in range(n_in[it]):
        s += pyr[np.uint64(row[k] + base)]
    for k in range(n_part[it]):
        a = (pu[it, k] + du) >> sh
        b = (pv[it, k] + dv) >> sh
        if a >= 0 and a < lh and b >= 0 and b < lw:
            s += pyr[np.uint64(a * lw + b + off)]
    return s


@numba.njit(cache=True, nogil=True)
def _better(b1: int, k1: int, b2: int, k2: int) -> bool:
    return b1 > b2 or (b1 == b2 and k1 < k2)


@numba.njit(cache=True, nogil=True)
def _heap_push(hb: np.ndarray, hk: np.ndarray, hn: np.ndarray, size: int, b: int, k: int, node: int) -> None:
    i = size
    while i > 0:
        parent = (i - 1) // 2
        if not _better(b, k, hb[parent], hk[parent]):
            break
        hb[i] = hb[parent]
        hk[i] = hk[parent]
        hn[i] = hn[parent]
        i = parent
    hb[i] = b
    hk[i] = k
    hn[i] = node


@numba.njit(cache=True, nogil=True)
def _heap_pop(hb: np.ndarray, hk: np.ndarray, hn: np.ndarray, size: int) -> None:
    """Remove the root of a heap of ``size`` entries (size - 1 remain)."""
    size -= 1
    b = hb[size]
    k = hk[size]
    node = hn[size]
    i = 0
    while True:
        c = 2 * i + 1
        if c >= size:
            break
        if c + 1 < size and _better(hb[c + 1], hk[c + 1], hb[c], hk[c]):
            c += 1
        if not _better(hb[c], hk[c], b, k):
            break
        hb[i] = hb[c]
        hk[i] = hk[c]
        hn[i] = hn[c]
        i = c
    hb[i] = b
    hk[i] = k
    hn[i] = node


_BITS = 14
_MASK = (1 << _BITS) - 1


@numba.njit(cache=True, nogil=True)
def branch_and_bound(
    pyr: np.ndarray,
    lv_off: np.ndarray,
    lv_h: np.ndarray,
    lv_w: np.ndarray,
    lv_sh: np.ndarray,
    flat: np.ndarray,
    n_in: np.ndarray,
    pu: np.ndarray,
    pv: np.ndarray,
    n_part: np.ndarray,
    nx: int,
    ny: int,
    m: int,
    ht: int,
    hx: int,
    hy: int,
    top: int,
    min_score: int,
) -> tuple[int, int, int, int, int, int]:
    """Exact best (score, it, ix, iy) by best-first branch and bound (Olson 2009), plus the
    number of coarse nodes and of leaves scored.  Candidates scoring below ``min_score``
    are not wanted: blocks bounded below it are dropped, and if no candidate reaches it
    the score returned is -1.

    Nodes are (level k, it, bx, by): the translations [bx, bx + 2^k) x [by, by + 2^k) at
    angle it; the bound sums level k of the pyramid at the block's corner.  Top-level
    blocks tile the window at every angle.  A node is expanded only if its (bound,
    block_key) beats the best leaf so far, so the result is the maximum score with the
    lowest cand_key.
    """
    nt = flat.shape[1]
    step = 1 << top
    cap = 1024 + 4 * nt * ((nx + step - 1) // step) * ((ny + step - 1) // step)
    hb = np.empty(cap, dtype=np.int64)
    hk = np.empty(cap, dtype=np.int64)
    hn = np.empty(cap, dtype=np.int64)
    size = 0
    nodes = 0
    leaves = 0
    for it in range(nt):
        for bx in range(0, nx, step):
            for by in range(0, ny, step):
                b = _node_sum(
                    pyr, lv_off[top], lv_h[top], lv_w[top], lv_sh[top],
                    flat[lv_sh[top]], n_in, pu, pv, n_part, it, bx * m, by * m,
                )  # fmt: skip
                nodes += 1
                if b < min_score:
                    continue
                k = block_key(it, bx, min(bx + step, nx), by, min(by + step, ny), ht, hx, hy, nt, nx, ny)
                node = (((top << _BITS) | it) << _BITS | bx) << _BITS | by
                _heap_push(hb, hk, hn, size, b, k, node)
                size += 1
    best = -1
    bkey = 0
    bt = bxx = byy = 0
    while size > 0:
        b = hb[0]
        k = hk[0]
        node = hn[0]
        if best >= 0 and not _better(b, k, best, bkey):
            break
        _heap_pop(hb, hk, hn, size)
        size -= 1
        by = node & _MASK
        bx = (node >> _BITS) & _MASK
        it = (node >> (2 * _BITS)) & _MASK
        lev = node >> (3 * _BITS)
        child = lev - 1
        half = 1 << child
        if size + 4 > hb.shape[0]:
            nb = np.empty(2 * hb.shape[0], dtype=np.int64)
            nk = np.empty(2 * hb.shape[0], dtype=np.int64)
            nn = np.empty(2 * hb.shape[0], dtype=np.int64)
            nb[:size] = hb[:size]
            nk[:size] = hk[:size]
            nn[:size] = hn[:size]
            hb = nb
            hk = nk
            hn = nn
        for qx in range(2):
            cx0 = bx + qx * half
            if cx0 >= nx:
                continue
            for qy in range(2):
                cy0 = by + qy * half
                if cy0 >= ny:
                    continue
                cb = _node_sum(
                    pyr, lv_off[child], lv_h[child], lv_w[child], lv_sh[child],
                    flat[lv_sh[child]], n_in, pu, pv, n_part, it, cx0 * m, cy0 * m,
                )  # fmt: skip
                if cb < min_score:
                    if child == 0:
                        leaves += 1
                    else:
                        nodes += 1
                    continue
                if child == 0:
                    leaves += 1
                    ck = cand_key(it, cx0, cy0, ht, hx, hy, nt, nx, ny)
                    if best < 0 or _better(cb, ck, best, bkey):
                        best = cb
                        bkey = ck
                        bt = it
                        bxx = cx0
                        byy = cy0
                else:
                    nodes += 1
                    ck = block_key(it, cx0, min(cx0 + half, nx), cy0, min(cy0 + half, ny), ht, hx, hy, nt, nx, ny)
                    if best < 0 or _better(cb, ck, best, bkey):
                        cnode = (((child << _BITS) | it) << _BITS | cx0) << _BITS | cy0
                        _heap_push(hb, hk, hn, size, cb, ck, cnode)
                        size += 1
    return best, bt, bxx, byy, nodes, leaves


@numba.njit(cache=True, nogil=True)
def score_grid(t0: np.ndarray, uu: np.ndarray, vv: np.ndarray, dxs: np.ndarray, dys: np.ndarray, m: int) -> np.ndarray:
    """Scores (nt, X, Y) int64 of the candidates (it, dxs[a], dys[b]) (cells shifted by dxs * m, dys * m)."""
    nt = uu.shape[0]
    out = np.empty((nt, dxs.shape[0], dys.shape[0]), dtype=np.int64)
    for it in range(nt):
        for a in range(dxs.shape[0]):
            for b in range(dys.shape[0]):
                out[it, a, b] = _lookup_sum(t0, uu, vv, it, dxs[a] * m, dys[b] * m)
    return out


# ------------------------------------------------------------------------------ refinement


@numba.njit(cache=True, nogil=True)
def _bucket_range(
    segs: np.ndarray, s: int, ox: float, oy: float, bucket_m: float, nbx: int, nby: int, pad_m: float
) -> tuple[int, int, int, int]:
    x0 = min(segs[s, 0], segs[s, 2]) - pad_m
    x1 = max(segs[s, 0], segs[s, 2]) + pad_m
    y0 = min(segs[s, 1], segs[s, 3]) - pad_m
    y1 = max(segs[s, 1], segs[s, 3]) + pad_m
    i0 = max(0, math.floor((x0 - ox) / bucket_m))
    i1 = min(nbx - 1, math.floor((x1 - ox) / bucket_m))
    j0 = max(0, math.floor((y0 - oy) / bucket_m))
    j1 = min(nby - 1, math.floor((y1 - oy) / bucket_m))
    return i0, i1, j0, j1


@numba.njit(cache=True, nogil=True)
def segment_buckets(
    segs: np.ndarray, ox: float, oy: float, bucket_m: float, nbx: int, nby: int, pad_m: float
) -> tuple[np.ndarray, np.ndarray]:
    """CSR lists (offsets (nbx nby + 1,), ids) of the segments whose box grown by pad_m overlaps each bucket."""
    ns = segs.shape[0]
    offsets = np.zeros(nbx * nby + 1, dtype=np.int64)
    for s in range(ns):
        i0, i1, j0, j1 = _bucket_range(segs, s, ox, oy, bucket_m, nbx, nby, pad_m)
        for i in range(i0, i1 + 1):
            for j in range(j0, j1 + 1):
                offsets[i * nby + j + 1] += 1
    for b in range(nbx * nby):
        offsets[b + 1] += offsets[b]
    ids = np.empty(offsets[nbx * nby], dtype=np.int32)
    fill = offsets[:-1].copy()
    for s in range(ns):
        i0, i1, j0, j1 = _bucket_range(segs, s, ox, oy, bucket_m, nbx, nby, pad_m)
        for i in range(i0, i1 + 1):
            for j in range(j0, j1 + 1):
                b = i * nby + j
                ids[fill[b]] = s
                fill[b] += 1
    return offsets, ids


@numba.njit(cache=True, nogil=True)
def pack_buckets(segs: np.ndarray, ids: np.ndarray) -> np.ndarray:
    """Per CSR entry k, the segment ids[k] as [x0, y0, dx, dy, dx^2 + dy^2] (M, 5): a bucket's segments
    lie next to each other in memory for :func:`nearest_on_segments`."""
    m = ids.shape[0]
    out = np.empty((m, 5))
    for k in range(m):
        s = ids[k]
        dx = segs[s, 2] - segs[s, 0]
        dy = segs[s, 3] - segs[s, 1]
        out[k, 0] = segs[s, 0]
        out[k, 1] = segs[s, 1]
        out[k, 2] = dx
        out[k, 3] = dy
        out[k, 4] = dx * dx + dy * dy
    return out


@numba.njit(cache=True, nogil=True)
def nearest_on_segments(
    qx: float,
    qy: float,
    packed: np.ndarray,
    offsets: np.ndarray,
    ids: np.ndarray,
    ox: float,
    oy: float,
    bucket_m: float,
    nbx: int,
    nby: int,
) -> tuple[float, float, float, int]:
    """Distance, closest point (x, y) and id of the nearest segment listed in q's bucket (inf, 0, 0, -1 if none).

    ``packed`` (M, 5) is :func:`pack_buckets` of the CSR lists (``offsets``, ``ids``)."""
    i = math.floor((qx - ox) / bucket_m)
    j = math.floor((qy - oy) / bucket_m)
    if i < 0 or i >= nbx or j < 0 or j >= nby:
        return math.inf, 0.0, 0.0, -1
    b = i * nby + j
    best = math.inf
    bx = 0.0
    by = 0.0
    bk = -1
    for k in range(offsets[b], offsets[b + 1]):
        x0 = packed[k, 0]
        y0 = packed[k, 1]
        dx = packed[k, 2]
        dy = packed[k, 3]
        l2 = packed[k, 4]
        t = 0.0
        if l2 > 0.0:
            t = ((qx - x0) * dx + (qy - y0) * dy) / l2
            if t < 0.0:
                t = 0.0
            elif t > 1.0:
                t = 1.0
        cx = x0 + t * dx
        cy = y0 + t * dy
        d2 = (qx - cx) * (qx - cx) + (qy - cy) * (qy - cy)
        if d2 < best:
            best = d2
            bx = cx
            by = cy
            bk = k
    if bk < 0:
        return math.inf, bx, by, -1
    return math.sqrt(best), bx, by, ids[bk]


@numba.njit(cache=True, nogil=True)
def refine_pose(
    p: np.ndarray,
    x: float,
    y: float,
    th: float,
    segs: np.ndarray,
    packed: np.ndarray,
    offsets: np.ndarray,
    ids: np.ndarray,
    ox: float,
    oy: float,
    bucket_m: float,
    nbx: int,
    nby: int,
    dsat: float,
    eps: float,
    iters: int,
    near_m: float,
) -> tuple[float, float, float, int, int, int, int]:
    """Gauss-Newton with L1 reweighting (w = 1 / max(d, eps)) of sum_i min(d_i, dsat): the distances of the
    points p (N, 2) at pose (x, y, th) to their nearest segments.  Returns the pose, the inliers (d < dsat)
    at the last iteration, the iterations run, and the inliers and points among the points closer than
    ``near_m`` to the sensor."""
    n = p.shape[0]
    it_done = 0
    n_in = 0
    n_in_near = 0
    n_near = 0
    near2 = near_m * near_m
    for k in range(n):
        if p[k, 0] * p[k, 0] + p[k, 1] * p[k, 1] < near2:
            n_near += 1
    for _ in range(iters):
        c = math.cos(th)
        s = math.sin(th)
        h00 = h01 = h02 = h11 = h12 = h22 = 0.0
        g0 = g1 = g2 = 0.0
        n_in = 0
        n_in_near = 0
        for k in range(n):
            px = p[k, 0]
            py = p[k, 1]
            qx = c * px - s * py + x
            qy = s * px + c * py + y
            d, cx, cy, sid = nearest_on_segments(qx, qy, packed, offsets, ids, ox, oy, bucket_m, nbx, nby)
            if not d < dsat:
                continue
            n_in += 1
            if px * px + py * py < near2:
                n_in_near += 1
            if d > 1e-12:
                nx = (qx - cx) / d
                ny = (qy - cy) / d
            else:
                # On the contour: the gradient of d is the segment normal (either side), r = 0.
                dx = segs[sid, 2] - segs[sid, 0]
                dy = segs[sid, 3] - segs[sid, 1]
                ll = math.sqrt(dx * dx + dy * dy)
                if ll == 0.0:
                    continue
                nx = -dy / ll
                ny = dx / ll
            jt = nx * (-s * px - c * py) + ny * (c * px - s * py)
            w = 1.0 / max(d, eps)
            h00 += w * nx * nx
            h01 += w * nx * ny
            h02 += w * nx * jt
            h11 += w * ny * ny
            h12 += w * ny * jt
            h22 += w * jt * jt
            g0 += w * nx * d
            g1 += w * ny * d
            g2 += w * jt * d
        it_done += 1
        # Solve H delta = -g (3 x 3, symmetric) by Cramer's rule.
        det = h00 * (h11 * h22 - h12 * h12) - h01 * (h01 * h22 - h12 * h02) + h02 * (h01 * h12 - h11 * h02)
        if not abs(det) > 1e-30:
            break
        a00 = h11 * h22 - h12 * h12
        a01 = h02 * h12 - h01 * h22
        a02 = h01 * h12 - h02 * h11
        a11 = h00 * h22 - h02 * h02
        a12 = h01 * h02 - h00 * h12
        a22 = h00 * h11 - h01 * h01
        d0 = -(a00 * g0 + a01 * g1 + a02 * g2) / det
        d1 = -(a01 * g0 + a11 * g1 + a12 * g2) / det
        d2 = -(a02 * g0 + a12 * g1 + a22 * g2) / det
        x += d0
        y += d1
        th += d2
        if abs(d0) < 1e-5 and abs(d1) < 1e-5 and abs(d2) < 1e-6:
            break
    return x, y, th, n_in, it_done, n_in_near, n_near


# ------------------------------------------------------------------------------ covariance


@numba.njit(cache=True, nogil=True)
def likelihood_moments(
    scores: np.ndarray, scale: float, ot: np.ndarray, ox: np.ndarray, oy: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Moments of the weights exp(scale (S - max S)) of a score grid S (A, B, C) with axis offsets
    theta (A,), x (B,), y (C,): the mean (3,) (x, y, theta), the covariance (3, 3) in that order and
    the marginals' edge fractions (3,) (theta, x, y).  See covariance.likelihood_moments_reference."""
    na, nb, nc = scores.shape
    smax = scores[0, 0, 0]
    for a in range(na):
        for b in range(nb):
            for c in range(nc):
                if scores[a, b, c] > smax:
                    smax = scores[a, b, c]
    w = np.empty((na, nb, nc))
    mt = np.zeros(na)
    mx = np.zeros(nb)
    my = np.zeros(nc)
    total = 0.0
    for a in range(na):
        for b in range(nb):
            for c in range(nc):
                v = math.exp(scale * (scores[a, b, c] - smax))
                w[a, b, c] = v
                mt[a] += v
                mx[b] += v
                my[c] += v
                total += v
    mean = np.zeros(3)
    for a in range(na):
        mt[a] /= total
        mean[2] += mt[a] * ot[a]
    for b in range(nb):
        mx[b] /= total
        mean[0] += mx[b] * ox[b]
    for c in range(nc):
        my[c] /= total
        mean[1] += my[c] * oy[c]
    cov = np.zeros((3, 3))
    for a in range(na):
        dt = ot[a] - mean[2]
        cov[2, 2] += mt[a] * dt * dt
    for b in range(nb):
        dx = ox[b] - mean[0]
        cov[0, 0] += mx[b] * dx * dx
    for c in range(nc):
        dy = oy[c] - mean[1]
        cov[1, 1] += my[c] * dy * dy
    cxy = 0.0
    cxt = 0.0
    cyt = 0.0
    for a in range(na):
        dt = ot[a] - mean[2]
        for b in range(nb):
            dx = ox[b] - mean[0]
            for c in range(nc):
                wn = w[a, b, c] / total
                dy = oy[c] - mean[1]
                cxy += wn * dx * dy
                cxt += wn * dt * dx
                cyt += wn * dt * dy
    cov[0, 1] = cov[1, 0] = cxy
    cov[0, 2] = cov[2, 0] = cxt
    cov[1, 2] = cov[2, 1] = cyt
    edges = np.zeros(3)
    if na > 1:
        edges[0] = mt[0] + mt[na - 1]
    if nb > 1:
        edges[1] = mx[0] + mx[nb - 1]
    if nc > 1:
        edges[2] = my[0] + my[nc - 1]
    return mean, cov, edges


# ------------------------------------------------------------------------------ beams to points


@numba.njit(cache=True, nogil=True)
def beam_points(
    r: np.ndarray,
    deflected: np.ndarray,
    angle_min: float,
    angle_inc: float,
    range_min: float,
    range_below: float,
    clip_max: float,
    roll: float,
    pitch: float,
    time_inc: float,
    twist: np.ndarray,
) -> np.ndarray:
    """Points (N, 2) of the beams with finite r > 0, range_min <= r < range_below, r <= clip_max, not
    deflected; levelled by roll and pitch, de-skewed by ``twist`` over ``time_inc`` per beam (0: not).
    See points.beam_points_reference."""
    n = r.shape[0]
    out = np.empty((n, 2))
    cr = math.cos(roll)
    sr = math.sin(roll)
    cp = math.cos(pitch)
    sp = math.sin(pitch)
    level = roll != 0.0 or pitch != 0.0
    m = 0
    for i in range(n):
        ri = r[i]
        if not (math.isfinite(ri) and ri > 0.0 and ri >= range_min and ri < range_below and ri <= clip_max):
            continue
        if deflected[i]:
            continue
        a = angle_min + angle_inc * float(i)
        x = ri * math.cos(a)
        y = ri * math.sin(a)
        if level:
            x, y = x * cp + y * (sr * sp), y * cr
        if time_inc != 0.0:
            tau = time_inc * float(i)
            wt = twist[2] * tau
            c = math.cos(wt)
            s = math.sin(wt)
            x, y = c * x - s * y + twist[0] * tau, s * x + c * y + twist[1] * tau
        out[m, 0] = x
        out[m, 1] = y
        m += 1
    return out[:m].copy()


@numba.njit(cache=True, nogil=True)
def table_arrays(
    pts: np.ndarray,
    starts: np.ndarray,
    tol_m: float,
    res: float,
    m: int,
    dsat: float,
    coarse_levels: int,
    full_res_levels: int,
    qmax: int,
    max_cells: int,
    bucket_m: float,
) -> tuple[
    np.ndarray,
    np.ndarray,
    np.ndarray,
    np.ndarray,
    float,
    float,
    np.ndarray,
    float,
    float,
    int,
    int,
    np.ndarray,
    np.ndarray,
    np.ndarray,
]:
    """The arrays of a likelihood table of points (P >= 1, 2) with chain starts (P,), exactly as
    :func:`~hoverfly.scan_matching.likelihood.build_likelihood_table_reference` computes them.

    Returns (pyramid, level offsets (L + 1,), level shapes (L + 1, 2), level shifts (L + 1,), origin x, y,
    contour segments (S, 4), then the segment index: origin x, y, bucket counts nbx, nby, CSR offsets, ids,
    packed).  If the table would exceed ``max_cells`` cells, the pyramid is empty and the shapes row 0 holds
    the refused (h, w).
    """
    segs = contour_segments(pts, starts, math.inf, tol_m)
    shifts = np.zeros(coarse_levels + 1, dtype=np.int64)
    for k in range(coarse_levels + 1):
        shifts[k] = max(0, k - full_res_levels)
    margin = math.ceil(dsat / res) + ((1 << coarse_levels) - 1) * m + (1 << shifts[coarse_levels]) + 2
    lo0 = math.inf
    lo1 = math.inf
    hi0 = -math.inf
    hi1 = -math.inf
    for s in range(segs.shape[0]):
        lo0 = min(lo0, min(segs[s, 0], segs[s, 2]))
        lo1 = min(lo1, min(segs[s, 1], segs[s, 3]))
        hi0 = max(hi0, max(segs[s, 0], segs[s, 2]))
        hi1 = max(hi1, max(segs[s, 1], segs[s, 3]))
    ox = lo0 - margin * res
    oy = lo1 - margin * res
    h = math.ceil((hi0 - lo0) / res) + 2 * margin + 1
    w = math.ceil((hi1 - lo1) / res) + 2 * margin + 1
    shapes = np.zeros((coarse_levels + 1, 2), dtype=np.int64)
    shapes[0, 0] = h
    shapes[0, 1] = w
    offsets = np.zeros(coarse_levels + 2, dtype=np.int64)
    empty_i = np.zeros(0, dtype=np.int64)
    if h * w > max_cells:
        return (
            np.zeros(0, dtype=np.uint8),
            offsets[:-1].copy(),
            shapes,
            shifts,
            ox,
            oy,
            segs,
            0.0,
            0.0,
            0,
            0,
            empty_i,
            np.zeros(0, dtype=np.int32),
            np.zeros((0, 5)),
        )
    for k in range(1, coarse_levels + 1):
        if shifts[k] == 0:
            shapes[k, 0] = shapes[k - 1, 0]
            shapes[k, 1] = shapes[k - 1, 1]
        else:
            shapes[k, 0] = (shapes[k - 1, 0] + 1) // 2
            shapes[k, 1] = (shapes[k - 1, 1] + 1) // 2
    for k in range(coarse_levels + 1):
        offsets[k + 1] = offsets[k] + shapes[k, 0] * shapes[k, 1]
    pyramid = np.empty(offsets[coarse_levels + 1], dtype=np.uint8)
    rasterize(segs, pyramid[offsets[0] : offsets[1]].reshape((h, w)), ox, oy, res, dsat, qmax)
    for k in range(1, coarse_levels + 1):
        src = pyramid[offsets[k - 1] : offsets[k]].reshape((shapes[k - 1, 0], shapes[k - 1, 1]))
        dst = pyramid[offsets[k] : offsets[k + 1]].reshape((shapes[k, 0], shapes[k, 1]))
        if shifts[k] == 0:
            pool(src, (1 << (k - 1)) * m, dst)
        else:
            pool_strided(src, ((1 << (k - 1)) * m) >> shifts[k - 1], dst)
    # The segment index (likelihood.SegmentIndex.build), padded by dsat.
    pad = dsat
    ilo0 = lo0 - pad
    ilo1 = lo1 - pad
    nbx = int((hi0 + pad - ilo0) // bucket_m) + 1
    nby = int((hi1 + pad - ilo1) // bucket_m) + 1
    b_off, ids = segment_buckets(segs, ilo0, ilo1, bucket_m, nbx, nby, pad)
    packed = pack_buckets(segs, ids)
    return pyramid, offsets[:-1].copy(), shapes, shifts, ox, oy, segs, ilo0, ilo1, nbx, nby, b_off, ids, packed


# ---------------------------------------------------------------------------------- batch matching
# (hoverfly.scan_matching.batch: one scan matched against many references on threads)


@numba.njit(cache=True, nogil=True)
def crop_chains(
    pts: np.ndarray, starts: np.ndarray, offsets: np.ndarray, x0: float, y0: float, x1: float, y1: float
) -> tuple[np.ndarray, np.ndarray]:
    """The points of several scans (pts (P, 2), scan j in rows offsets[j]..offsets[j + 1]) inside the box
    [x0, x1] x [y0, y1], in order, and their chain starts (M,): a kept point starts a chain if it started
    one (``starts`` (P,)) or the point before it in its scan was not kept."""
    n = pts.shape[0]
    out = np.empty((n, 2))
    st = np.empty(n, dtype=np.bool_)
    k = 0
    for j in range(offsets.shape[0] - 1):
        prev_kept = False
        for i in range(offsets[j], offsets[j + 1]):
            px = pts[i, 0]
            py = pts[i, 1]
            keep = px >= x0 and px <= x1 and py >= y0 and py <= y1
            if keep:
                out[k, 0] = px
                out[k, 1] = py
                st[k] = starts[i] or not prev_kept
                k += 1
            prev_kept = keep
    return out[:k].copy(), st[:k].copy()


@numba.njit(cache=True, nogil=True)
def wrap(a: float) -> float:
    """:func:`hoverfly.transform.wrap_angle` of one angle, in numba."""
    return (a + np.pi) % (2.0 * np.pi) - np.pi


@numba.njit(cache=True, nogil=True)
def match_core(
    pyr: np.ndarray,
    lv_off: np.ndarray,
    lv_h: np.ndarray,
    lv_w: np.ndarray,
    lv_sh: np.ndarray,
    slot_w: np.ndarray,
    tox: float,
    toy: float,
    res: float,
    m: int,
    n_coarse: int,
    segs: np.ndarray,
    packed: np.ndarray,
    b_off: np.ndarray,
    ids: np.ndarray,
    iox: float,
    ioy: float,
    bucket_m: float,
    nbx: int,
    nby: int,
    dsat: float,
    q: np.ndarray,
    cx: float,
    cy: float,
    ct: float,
    hxy: int,
    ht: int,
    step_xy: float,
    step_t: float,
    min_units: int,
    refine_iters: int,
    near_m: float,
    min_points: int,
    cov_k: int,
    beta_nats: float,
    edge_fraction: float,
    ext_xy: int,
) -> tuple[int, np.ndarray, np.ndarray, np.ndarray, int, int, int, int, int, int]:
    """The steps of :func:`hoverfly.scan_matching.matcher.match_table` for a multi-resolution table and
    thinned points q (N, 2), with the same kernels in the same order (so the same numbers bit for bit): the
    branch-and-bound search around (cx, cy, ct) in a window of +-hxy, +-ht steps, the continuous
    refinement and the covariance of :func:`hoverfly.scan_matching.covariance.estimate_covariance`
    (``fit_peak`` False, its support reaching ``ext_xy`` steps in x and y where that is past the window).

    Returns (status, grid pose (3,), refined pose (3,), covariance (3, 3), score units, inliers, inliers
    near, points near, candidates of the covariance, nodes + leaves of the search).  Status 1: done; 2: the
    best score is below ``min_units`` (refined pose and covariance unset); 0: the refinement left the best
    cell's neighbourhood or kept too few inliers (match_table then takes the sub-grid peak fit: call it).
    """
    nt = 2 * ht + 1
    nx = 2 * hxy + 1
    theta = np.empty(nt)
    for a in range(nt):
        theta[a] = ct + step_t * float(a - ht)
    cos_t, sin_t = cos_sin(theta)
    span = (nx - 1) * m
    flat, n_in, pu, pv, n_part = prepare_cells(
        q, cos_t, sin_t, cx, cy, tox, toy, 1.0 / res, hxy * m, lv_h[0], lv_w[0], span, span, slot_w
    )
    top = 0
    while (1 << top) < nx:
        top += 1
    top = min(n_coarse, max(1, top))
    score, it, ix, iy, nodes, leaves = branch_and_bound(
        pyr, lv_off, lv_h, lv_w, lv_sh, flat, n_in, pu, pv, n_part, nx, nx, m, ht, hxy, hxy, top, min_units
    )
    grid = np.empty(3)
    fine = np.zeros(3)
    cov = np.zeros((3, 3))
    b_t = it - ht
    b_x = ix - hxy
    b_y = iy - hxy
    if score < 0:
        grid[0] = cx
        grid[1] = cy
        grid[2] = ct
    else:
        grid[0] = cx + float(b_x) * step_xy
        grid[1] = cy + float(b_y) * step_xy
        grid[2] = wrap(ct + float(b_t) * step_t)
    if score < min_units:
        return 2, grid, fine, cov, score, 0, 0, 0, 0, nodes + leaves
    x, y, th, n_inl, _, n_in_near, n_near = refine_pose(
        q, grid[0], grid[1], grid[2], segs, packed, b_off, ids, iox, ioy, bucket_m, nbx, nby, dsat, 1e-3,
        refine_iters, near_m,
    )  # fmt: skip
    fine[0] = x
    fine[1] = y
    fine[2] = wrap(th)
    d2 = wrap(fine[2] - grid[2])
    if not (
        max(abs(fine[0] - grid[0]), abs(fine[1] - grid[1])) <= 4.0 * step_xy
        and abs(d2) <= 4.0 * step_t
        and n_inl >= min_points
    ):
        return 0, grid, fine, cov, score, n_inl, n_in_near, n_near, 0, nodes + leaves
    # estimate_covariance(fit_peak=False): a (2k + 1)^3 grid around the best, strides doubled along the
    # axes whose likelihood has not decayed at the grid's edge.
    k = cov_k
    t0 = pyr[lv_off[0] : lv_off[0] + lv_h[0] * lv_w[0]].reshape((lv_h[0], lv_w[0]))
    reach = max(hxy, ext_xy)
    caps = (max(1, math.ceil(ht / k)), max(1, math.ceil(reach / k)), max(1, math.ceil(reach / k)))
    st0 = 1
    st1 = 1
    st2 = 1
    n_scored = 0
    na = 2 * k + 1
    ot = np.empty(na, dtype=np.int64)
    oxs = np.empty(na, dtype=np.int64)
    oys = np.empty(na, dtype=np.int64)
    at = np.empty(na)
    ax = np.empty(na)
    ay = np.empty(na)
    th_k = np.empty(na)
    while True:
        for a in range(na):
            o = a - k
            ot[a] = b_t + st0 * o
            oxs[a] = b_x + st1 * o
            oys[a] = b_y + st2 * o
            th_k[a] = ct + step_t * float(ot[a])
            at[a] = float(ot[a] - b_t) * step_t
            ax[a] = float(oxs[a] - b_x) * step_xy
            ay[a] = float(oys[a] - b_y) * step_xy
        c_k, s_k = cos_sin(th_k)
        uu, vv = point_cells(q, c_k, s_k, cx, cy, tox, toy, 1.0 / res, 0, 0)
        scores = score_grid(t0, uu, vv, oxs, oys, m)
        n_scored += scores.size
        _, cv, edges = likelihood_moments(scores.astype(np.float64), beta_nats, at, ax, ay)
        g0 = edges[0] > edge_fraction and st0 < caps[0]
        g1 = edges[1] > edge_fraction and st1 < caps[1]
        g2 = edges[2] > edge_fraction and st2 < caps[2]
        if not (g0 or g1 or g2):
            break
        if g0:
            st0 = min(2 * st0, caps[0])
        if g1:
            st1 = min(2 * st1, caps[1])
        if g2:
            st2 = min(2 * st2, caps[2])
    # cov + diag(floor), floor the variance of a uniform error over one (strided) grid cell.
    floor = ((st1 * step_xy) ** 2 / 12.0, (st2 * step_xy) ** 2 / 12.0, (st0 * step_t) ** 2 / 12.0)
    for r in range(3):
        for c in range(3):
            cov[r, c] = cv[r, c] + (floor[r] if r == c else 0.0)
    return 1, grid, fine, cov, score, n_inl, n_in_near, n_near, n_scored, nodes + leaves
