"""Summary statistics of a campaign's runs: pure functions over arrays, no files.

* :func:`describe`: n, mean, median, standard deviation (n - 1 in the denominator), min, max and
  the 95 % confidence interval of the mean by Student's t: mean ± t(0.975, n - 1) · s / √n
  (defined for n >= 2; it assumes the per-seed values are roughly normal, or n large).
* :func:`paired_wilcoxon`: two settings over the same seeds, the Wilcoxon signed-rank test
  (two-sided) on the differences b - a.  Zero differences are dropped (Wilcoxon's own
  treatment).  The p-value is exact (the signed-rank distribution) for up to 50 non-zero
  differences without ties, else from the normal approximation with the tie correction and no
  continuity correction; ``method`` says which.  All differences zero: p = 1.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]
EXACT_MAX_N = 50


@dataclass(frozen=True)
class Describe:
    """Summary of the finite values of one metric over a group of runs."""

    n: int
    mean: float
    median: float
    std: float
    ci95_low: float
    ci95_high: float
    min: float
    max: float


def finite(values: ArrayLike) -> FloatArray:
    """The finite entries of ``values`` (None and NaN dropped) as floats."""
    a = np.array([math.nan if v is None else v for v in np.asarray(values, dtype=object).ravel()], dtype=np.float64)
    return a[np.isfinite(a)]


def describe(values: ArrayLike) -> Describe:
    """:class:`Describe` of the finite ``values``; NaN where undefined (no value; std and CI need two)."""
    from scipy import stats

    v = finite(values)
    n = int(v.size)
    nan = math.nan
    if n == 0:
        return Describe(0, nan, nan, nan, nan, nan, nan, nan)
    mean = float(np.mean(v))
    std = float(np.std(v, ddof=1)) if n > 1 else nan
    half = float(stats.t.ppf(0.975, n - 1)) * std / math.sqrt(n) if n > 1 else nan
    return Describe(n, mean, float(np.median(v)), std, mean - half, mean + half, float(np.min(v)), float(np.max(v)))


@dataclass(frozen=True)
class PairedTest:
    """b against a over ``n`` pairs: means, the mean and median of b - a, how many pairs have b < a and b > a,
    and the Wilcoxon signed-rank statistic (the smaller rank sum) with its two-sided p-value."""

    n: int
    mean_a: float
    mean_b: float
    mean_diff: float
    median_diff: float
    b_lower: int
    b_higher: int
    statistic: float
    p_value: float
    method: str


def paired_wilcoxon(a: ArrayLike, b: ArrayLike) -> PairedTest:
    """Wilcoxon signed-rank test of ``b - a`` over the pairs where both are finite (see the module doc)."""
    from scipy import stats

    x = np.asarray(a, dtype=np.float64).ravel()
    y = np.asarray(b, dtype=np.float64).ravel()
    if x.shape != y.shape:
        raise ValueError(f"paired_wilcoxon: a and b must pair up, got {x.size} and {y.size} values")
    ok = np.isfinite(x) & np.isfinite(y)
    x, y = x[ok], y[ok]
    d = y - x
    n = int(d.size)
    nan = math.nan
    if n == 0:
        return PairedTest(0, nan, nan, nan, nan, 0, 0, nan, nan, "no pairs")
    base = (n, float(np.mean(x)), float(np.mean(y)), float(np.mean(d)), float(np.median(d)))
    lower, higher = int(np.sum(d < 0)), int(np.sum(d > 0))
    nz = d[d != 0]
    if nz.size == 0:
        return PairedTest(*base, lower, higher, 0.0, 1.0, "all differences zero")
    ties = np.unique(np.abs(nz)).size < nz.size
    if nz.size <= EXACT_MAX_N and not ties:
        method = "exact"
        res = stats.wilcoxon(nz, method="exact")
    else:
        method = "normal approximation"
        try:
            res = stats.wilcoxon(nz, method="asymptotic", correction=False)
        except ValueError:  # scipy < 1.13 names it "approx"
            res = stats.wilcoxon(nz, method="approx", correction=False)
    return PairedTest(*base, lower, higher, float(res.statistic), float(res.pvalue), method)
