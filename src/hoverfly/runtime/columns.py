"""Per-tick logs of a flight kept as columns of numbers that spill to disk, so memory stays bounded.

A flight keeps, for its metrics and its run folder, a row for every control tick (the estimate and its
covariance), every motion-capture sample (the truth) and every scan (the matcher's report).  As Python lists
of small numpy arrays these cost 100-400 bytes a row and grew a process by about 0.6 GB an hour of flight
(docs/results.md, "Soak").  A :class:`Column` holds its rows in fixed-size numpy chunks instead; every full
chunk is written to a temporary file and memory-mapped back, so the pages it occupies are the page cache's
to drop, not the process's.  The flight's own memory then stays what the last chunk of each column takes.

A column reads like the list it replaces: ``append``, ``len``, ``col[i]`` (a float for a scalar column, a
fresh array of the row's shape otherwise), iteration, and ``np.array(col)`` (all rows, shape
``(n, *shape)``).  Values are stored as they are given, in float64 (or the column's dtype): nothing is
rounded.
"""

from __future__ import annotations

import shutil
import tempfile
import weakref
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any, Protocol, overload

import numpy as np
from numpy.typing import DTypeLike, NDArray

from hoverfly.messages import LaserScan, ScanReference

CHUNK_ROWS = 8192
"""Rows a chunk holds before it is spilled (8192 rows of a 6 x 6 covariance: 2.4 MB)."""


def checked_index(i: int, n: int, what: str) -> int:
    """Index ``i`` (negative: from the end) into ``n`` rows as 0..n-1, or IndexError naming ``what``."""
    i = int(i)
    if i < 0:
        i += n
    if not 0 <= i < n:
        raise IndexError(f"{what} index {i} out of range for {n} rows")
    return i


class _SpillDir:
    """One temporary folder per process for every column's spilled chunks, removed at exit."""

    path: Path | None = None
    _finalizer: Any = None

    @classmethod
    def get(cls) -> Path:
        if cls.path is None or not cls.path.is_dir():
            cls.path = Path(tempfile.mkdtemp(prefix="hoverfly-columns-"))
            cls._finalizer = weakref.finalize(cls, shutil.rmtree, str(cls.path), True)
        return cls.path


class Column:
    """Rows of ``shape`` (``()`` for one number a row) appended one at a time; see the module doc.

    ``spill`` False keeps every chunk in memory (a short flight, or a test of the column itself).
    """

    def __init__(
        self,
        shape: tuple[int, ...] = (),
        dtype: DTypeLike = np.float64,
        spill: bool = True,
        chunk_rows: int = CHUNK_ROWS,
    ) -> None:
        if chunk_rows < 1:
            raise ValueError(f"Column: chunk_rows must be >= 1, got {chunk_rows}")
        self.shape = tuple(int(s) for s in shape)
        self.dtype = np.dtype(dtype)
        self._chunk_rows = int(chunk_rows)
        self._spill = spill
        self._full: list[NDArray[Any]] = []  # spilled (memory-mapped) or kept chunks, each chunk_rows long
        self._files: list[Path] = []
        self._cur = np.empty((self._chunk_rows, *self.shape), dtype=self.dtype)
        self._n_cur = 0
        weakref.finalize(self, _unlink, self._files)

    def append(self, value: Any) -> None:
        self._cur[self._n_cur] = value
        self._n_cur += 1
        if self._n_cur == self._chunk_rows:
            self._retire()

    def extend(self, rows: Any) -> None:
        """Append the rows of an array (K, *shape) in order (as K appends would)."""
        a = np.asarray(rows, dtype=self.dtype).reshape(-1, *self.shape)
        i = 0
        while i < a.shape[0]:
            k = min(self._chunk_rows - self._n_cur, a.shape[0] - i)
            self._cur[self._n_cur : self._n_cur + k] = a[i : i + k]
            self._n_cur += k
            i += k
            if self._n_cur == self._chunk_rows:
                self._retire()

    def rows(self, start: int, stop: int) -> NDArray[Any]:
        """A fresh array of rows ``start`` to ``stop`` (exclusive), shape (stop - start, *shape)."""
        n = len(self)
        if not 0 <= start <= stop <= n:
            raise IndexError(f"Column rows {start}:{stop} out of range for {n} rows")
        c = self._chunk_rows
        parts = []
        i = start
        while i < stop:
            k, j = divmod(i, c)
            m = min(c - j, stop - i)
            chunk = self._full[k] if k < len(self._full) else self._cur
            parts.append(chunk[j : j + m])
            i += m
        if not parts:
            return np.empty((0, *self.shape), dtype=self.dtype)
        return np.array(parts[0]) if len(parts) == 1 else np.concatenate(parts, axis=0)

    @property
    def nbytes(self) -> int:
        """Bytes of the rows held (in memory or spilled)."""
        return len(self) * self.dtype.itemsize * int(np.prod(self.shape, dtype=np.int64))

    def _retire(self) -> None:
        chunk = self._cur
        if self._spill:
            f = _SpillDir.get() / f"c{id(self):x}-{len(self._full)}.npy"
            np.save(f, chunk)
            self._files.append(f)
            chunk = np.load(f, mmap_mode="r")
        self._full.append(chunk)
        self._cur = np.empty((self._chunk_rows, *self.shape), dtype=self.dtype)
        self._n_cur = 0

    def __len__(self) -> int:
        return len(self._full) * self._chunk_rows + self._n_cur

    def _row(self, i: int) -> NDArray[Any]:
        k, j = divmod(checked_index(i, len(self), "Column"), self._chunk_rows)
        return self._full[k][j] if k < len(self._full) else self._cur[j]

    def __getitem__(self, i: int) -> Any:
        row = self._row(int(i))
        if self.shape == ():
            return row.item()
        return np.array(row)

    def __iter__(self) -> Iterator[Any]:
        for i in range(len(self)):
            yield self[i]

    def __array__(self, dtype: DTypeLike | None = None, copy: bool | None = None) -> NDArray[Any]:
        parts = [*self._full, self._cur[: self._n_cur]]
        out = np.concatenate(parts, axis=0) if len(parts) > 1 else np.array(parts[0])
        return out if dtype is None else out.astype(dtype, copy=False)

    def __repr__(self) -> str:
        return f"Column(shape={self.shape}, rows={len(self)}, spilled={len(self._files)})"


class RaggedColumn:
    """Rows of varying length, each an array (n_i, *shape), kept as one spilling :class:`Column` of their
    elements and one of their ends: ``append``, ``len``, ``col[i]`` (a fresh array), iteration."""

    def __init__(
        self, shape: tuple[int, ...] = (), dtype: DTypeLike = np.float64, spill: bool = True, chunk_rows: int = 65536
    ) -> None:
        self.shape = tuple(int(s) for s in shape)
        self.dtype = np.dtype(dtype)
        self._data = Column(self.shape, self.dtype, spill=spill, chunk_rows=chunk_rows)
        self._ends = Column((), np.int64, spill=spill, chunk_rows=CHUNK_ROWS)

    def append(self, value: Any) -> None:
        self._data.extend(value)
        self._ends.append(len(self._data))

    def __len__(self) -> int:
        return len(self._ends)

    def __getitem__(self, i: int) -> NDArray[Any]:
        i = checked_index(i, len(self), "RaggedColumn")
        start = int(self._ends[i - 1]) if i else 0
        return self._data.rows(start, int(self._ends[i]))

    def __iter__(self) -> Iterator[NDArray[Any]]:
        for i in range(len(self)):
            yield self[i]

    @property
    def nbytes(self) -> int:
        return self._data.nbytes + self._ends.nbytes


class ReferenceStore(Sequence[ScanReference]):
    """:class:`~hoverfly.messages.ScanReference` rows (reference points, chain starts, query points) in spilling
    ragged columns, as SLAM keeps one for every processed scan: ``store[i]`` gives back an equal reference
    (a slice, a list of them)."""

    def __init__(self, spill: bool = True) -> None:
        self._points = RaggedColumn((2,), spill=spill)
        self._starts = RaggedColumn((), np.bool_, spill=spill)
        self._query = RaggedColumn((2,), spill=spill)

    def append(self, ref: ScanReference) -> None:
        self._points.append(ref.points)
        self._starts.append(ref.starts)
        self._query.append(ref.query)

    def __len__(self) -> int:
        return len(self._points)

    @overload
    def __getitem__(self, i: int) -> ScanReference: ...

    @overload
    def __getitem__(self, i: slice) -> list[ScanReference]: ...

    def __getitem__(self, i: int | slice) -> ScanReference | list[ScanReference]:
        if isinstance(i, slice):
            return [self[k] for k in range(*i.indices(len(self)))]
        return ScanReference(self._points[i], self._starts[i], self._query[i])

    def __iter__(self) -> Iterator[ScanReference]:
        for i in range(len(self)):
            yield self[i]

    @property
    def nbytes(self) -> int:
        return self._points.nbytes + self._starts.nbytes + self._query.nbytes


def _unlink(files: list[Path]) -> None:
    for f in files:
        f.unlink(missing_ok=True)


class ScanRows(Protocol):
    """What reads ``(scan, roll_rad, pitch_rad)`` rows by index: a :class:`ScanStore` or a list."""

    def __len__(self) -> int: ...

    def __getitem__(self, i: int, /) -> tuple[LaserScan, float, float]: ...


class ScanStore:
    """``(scan, roll_rad, pitch_rad)`` rows, as SLAM keeps every processed scan for its map, with the ranges
    and deflected-beam masks in spilling :class:`Column` s; ``store[i]`` gives back an equal LaserScan.

    Scans whose beam count differs from the first's are kept in memory as they are (a flight has one laser).
    """

    _META = 8  # stamp, angle_min, angle_increment, range_min, range_max, time_increment, roll, pitch

    def __init__(self, spill: bool = True, chunk_rows: int = 1024) -> None:
        self._spill = spill
        self._chunk_rows = chunk_rows
        self._meta = Column((self._META,), spill=spill, chunk_rows=chunk_rows)
        self._ranges: Column | None = None
        self._mask: Column | None = None
        self._odd: dict[int, tuple[LaserScan, float, float]] = {}

    def append(self, item: tuple[LaserScan, float, float]) -> None:
        scan, roll, pitch = item
        n = scan.n_beams
        if self._ranges is None:
            self._ranges = Column((n,), spill=self._spill, chunk_rows=self._chunk_rows)
            self._mask = Column((n,), np.bool_, spill=self._spill, chunk_rows=self._chunk_rows)
        assert self._mask is not None
        if n != self._ranges.shape[0]:
            self._odd[len(self._meta)] = item
            self._ranges.append(np.inf)
            self._mask.append(False)
        else:
            self._ranges.append(scan.ranges_m)
            self._mask.append(scan.deflected_mask)
        self._meta.append(
            (
                scan.stamp_s,
                scan.angle_min_rad,
                scan.angle_increment_rad,
                scan.range_min_m,
                scan.range_max_m,
                scan.time_increment_s,
                roll,
                pitch,
            )
        )

    def __len__(self) -> int:
        return len(self._meta)

    def __getitem__(self, i: int) -> tuple[LaserScan, float, float]:
        i = int(i)
        if i < 0:
            i += len(self)
        if i in self._odd:
            return self._odd[i]
        assert self._ranges is not None and self._mask is not None
        t, a0, da, lo, hi, dt, roll, pitch = self._meta[i].tolist()
        scan = LaserScan(t, a0, da, lo, hi, self._ranges[i], self._mask[i], dt)
        return scan, roll, pitch

    def __iter__(self) -> Iterator[tuple[LaserScan, float, float]]:
        for i in range(len(self)):
            yield self[i]

    @property
    def nbytes(self) -> int:
        """Bytes of the ranges held (in memory or spilled)."""
        return 0 if self._ranges is None else self._ranges.nbytes
