"""Per-tick logs as columns that spill to disk (hoverfly.runtime.columns)."""

from __future__ import annotations

import gc

import numpy as np
import pytest

from hoverfly.messages import LaserScan, ScanReference
from hoverfly.runtime.columns import Column, RaggedColumn, ReferenceStore, ScanStore, _SpillDir


@pytest.mark.parametrize("spill", [True, False])
def test_a_column_reads_as_the_list_it_replaces(spill: bool) -> None:
    rng = np.random.default_rng(0)
    rows = [rng.normal(size=(6, 6)) for _ in range(23)]
    col = Column((6, 6), spill=spill, chunk_rows=5)
    scalars = Column(spill=spill, chunk_rows=5)
    flags = Column((), np.bool_, spill=spill, chunk_rows=5)
    assert not col and len(col) == 0 and np.array(col).shape == (0, 6, 6)
    for k, r in enumerate(rows):
        col.append(r)
        scalars.append(float(k) / 3.0)
        flags.append(k % 3 == 0)
    assert len(col) == 23 and bool(col)
    np.testing.assert_array_equal(np.array(col), np.array(rows))  # bit for bit, across the spilled chunks
    np.testing.assert_array_equal(col[-1], rows[-1])
    np.testing.assert_array_equal(col[7], rows[7])
    assert scalars[4] == 4 / 3.0 and isinstance(scalars[4], float)
    assert flags[3] is True and flags[4] is False
    assert [bool(f) for f in reversed(flags)][:3] == [False, True, False]  # reversed() works on it (22, 21, 20)
    assert list(scalars) == [k / 3.0 for k in range(23)]
    np.testing.assert_array_equal(np.column_stack([scalars, scalars]).shape, (23, 2))
    with pytest.raises(IndexError, match="out of range"):
        col[23]
    assert len(col._files) == (4 if spill else 0)


def test_spilled_chunks_leave_memory_and_their_files_go_with_the_column() -> None:
    col = Column((3,), chunk_rows=100)
    for k in range(1000):
        col.append((k, k + 0.5, -k))
    files = list(col._files)
    assert len(files) == 10 and all(f.parent == _SpillDir.get() and f.is_file() for f in files)
    assert not isinstance(col._full[0], np.ndarray) or isinstance(col._full[0], np.memmap)
    assert float(np.array(col)[999, 1]) == 999.5
    del col
    gc.collect()
    assert not any(f.exists() for f in files)


def test_a_scan_store_gives_back_equal_scans() -> None:
    rng = np.random.default_rng(1)
    store = ScanStore(chunk_rows=4)
    given = []
    for k in range(11):
        n = 7 if k != 5 else 9  # one scan of another beam count is kept as it is
        ranges = rng.uniform(0.1, 5.0, n)
        ranges[0] = np.inf
        mask = np.zeros(n, dtype=bool)
        mask[:2] = True
        s = LaserScan(0.025 * k, -1.0, 0.01 * (k + 1), 0.05, 30.0, ranges, mask, 1e-4)
        store.append((s, 0.01 * k, -0.02 * k))
        given.append((s, 0.01 * k, -0.02 * k))
    assert len(store) == 11
    for (a, ra, pa), (b, rb, pb) in zip(given, store, strict=True):
        assert (ra, pa) == (rb, pb)
        for f in ("stamp_s", "angle_min_rad", "angle_increment_rad", "range_min_m", "range_max_m", "time_increment_s"):
            assert getattr(a, f) == getattr(b, f)
        np.testing.assert_array_equal(a.ranges_m, b.ranges_m)
        np.testing.assert_array_equal(a.deflected_mask, b.deflected_mask)
    assert store[-1][0].stamp_s == given[-1][0].stamp_s


@pytest.mark.parametrize("spill", [True, False])
def test_ragged_rows_come_back_exactly_across_chunks(spill: bool) -> None:
    rng = np.random.default_rng(3)
    rows = [rng.normal(size=(int(n), 2)) for n in rng.integers(0, 12, size=40)]  # some empty, some past a chunk
    col = RaggedColumn((2,), spill=spill, chunk_rows=7)
    for r in rows:
        col.append(r)
    assert len(col) == 40
    for i in (0, 1, 17, 39, -1):
        np.testing.assert_array_equal(col[i], rows[i])
        assert col[i].shape == rows[i].shape
    assert [r.shape[0] for r in col] == [r.shape[0] for r in rows]
    assert col.nbytes == sum(r.nbytes for r in rows) + 40 * 8
    with pytest.raises(IndexError, match="out of range"):
        col[40]
    # extend and rows on a plain column agree with appends
    flat = Column((2,), spill=spill, chunk_rows=7)
    flat.extend(np.concatenate(rows))
    np.testing.assert_array_equal(flat.rows(5, 30), np.concatenate(rows)[5:30])
    with pytest.raises(IndexError, match="out of range"):
        flat.rows(3, len(flat) + 1)


def test_a_reference_store_gives_back_equal_references() -> None:
    rng = np.random.default_rng(4)
    refs = [
        ScanReference(rng.normal(size=(n, 2)), rng.random(n) < 0.2, rng.normal(size=(n // 2, 2)))
        for n in (5, 0, 300, 41)
    ]
    store = ReferenceStore()
    for r in refs:
        store.append(r)
    assert len(store) == 4 and len(store[1:3]) == 2
    for a, b in zip(store, refs, strict=True):
        np.testing.assert_array_equal(a.points, b.points)
        np.testing.assert_array_equal(a.starts, b.starts)
        assert a.starts.dtype == np.bool_
        np.testing.assert_array_equal(a.query, b.query)
