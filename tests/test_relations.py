"""Relations files and the relation error (Kümmerle et al. 2009)."""

from __future__ import annotations

import gzip
import json
import math
from pathlib import Path

import numpy as np
import pytest

from hoverfly.eval.relations import (
    Relations,
    RelationsFormatError,
    interpolate_se2,
    near_pair_errors,
    near_pairs,
    read_relations,
    relation_errors,
    sample_near_relations,
    sample_relations,
)
from hoverfly.transform import se2_compose

REAL = Path("/work/shared/data/real")
INTEL_RELATIONS = REAL / "relations" / "intel.relations"
INTEL_CORRECTED_JSON = REAL / "gfs" / "intel_corrected_log.json.gz"
INTEL_LOG = REAL / "carmen_corrected" / "intel-corrected.log.gz"
INTEL_OFFSET_S = 976052857.337


def _loop(n: int = 60) -> tuple[np.ndarray, np.ndarray]:
    a = np.linspace(0.0, 2 * math.pi, n, endpoint=False)
    xyt = np.column_stack([5 * np.cos(a), 5 * np.sin(a), a + math.pi / 2])
    return np.arange(n, dtype=float), xyt


def test_read_relations_runs_of_spaces_and_comments(tmp_path: Path) -> None:
    p = tmp_path / "r.relations"
    p.write_text("# c\n1.0  2.0   0.5 0.1 0 0 0   0.2\n\n3 4 1 2 0 0 0 -0.1\n")
    r = read_relations(p)
    assert len(r) == 2
    np.testing.assert_allclose(r.rel_xyt[0], [0.5, 0.1, 0.2])
    assert r.kind == "file"


@pytest.mark.parametrize(
    ("text", "why"), [("1 2 3 4 5 6 7\n", "expected 8 values"), ("1 2 3 4 5 6 7 x\n", "non-numeric")]
)
def test_read_relations_malformed_names_file_and_line(tmp_path: Path, text: str, why: str) -> None:
    p = tmp_path / "bad.relations"
    p.write_text("1 2 0 0 0 0 0 0\n" + text)
    with pytest.raises(RelationsFormatError, match=rf"bad.relations:2: {why}"):
        read_relations(p)


def test_read_relations_missing_file(tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError, match="no such relations file"):
        read_relations(tmp_path / "nope")


def test_interpolation_hits_samples_and_midpoints_and_unsorted() -> None:
    t = np.array([2.0, 0.0, 1.0])
    x = np.array([[2.0, 0, math.pi - 0.1], [0.0, 0, 0.0], [1.0, 0, math.pi - 0.3]])
    q, inside = interpolate_se2(t, x, [0.0, 1.5, 2.0, 3.0])
    assert inside.tolist() == [True, True, True, False]
    np.testing.assert_allclose(q[0], [0, 0, 0])
    np.testing.assert_allclose(q[1], [1.5, 0, math.pi - 0.2])
    np.testing.assert_allclose(q[2], x[0])
    assert np.all(np.isnan(q[3]))


def test_interpolation_wraps_heading() -> None:
    q, _ = interpolate_se2([0.0, 1.0], [[0, 0, math.pi - 0.1], [0, 0, -math.pi + 0.1]], [0.5])
    assert abs(abs(q[0, 2]) - math.pi) < 1e-9


def test_reference_scores_zero_and_a_known_perturbation_scores_it() -> None:
    t, ref = _loop()
    rel = sample_relations(t, ref, offsets=(1, 5))
    assert rel.kind == "sampled from the reference"
    assert len(rel) == 59 + 55
    e = relation_errors(t, ref, rel)
    assert e.used == len(rel) and e.skipped == 0
    assert float(e.trans_err_m.max()) < 1e-9 and float(e.rot_err_rad.max()) < 1e-9
    # Move one pose by 0.1 m along its own x: relations ending there see 0.1 m, others 0.
    est = ref.copy()
    est[10] = se2_compose(ref[10], [0.1, 0.0, 0.0])
    e = relation_errors(t, est, rel)
    touched = (rel.t1_s == 10) | (rel.t2_s == 10)
    np.testing.assert_allclose(e.trans_err_m[touched], 0.1, atol=1e-9)
    assert float(e.trans_err_m[~touched].max()) < 1e-9
    # A rigid transform of the whole estimate changes nothing.
    moved = se2_compose(np.array([3.0, -2.0, 0.7]), ref)
    assert float(relation_errors(t, moved, rel).trans_err_m.max()) < 1e-9
    s = e.summary()
    assert s["relations_used"] == len(rel) and s["relations_kind"] == "sampled from the reference"


def test_relations_outside_the_span_are_skipped_and_tolerance_matching() -> None:
    t, ref = _loop(10)
    rel = Relations(np.array([0.0, 8.0, 2.5]), np.array([1.0, 12.0, 3.0]), np.zeros((3, 3)))
    e = relation_errors(t, ref, rel)
    assert e.used == 2 and e.skipped == 1
    e = relation_errors(t, ref, rel, match_tolerance_s=0.01)
    assert e.used == 1 and e.skipped == 2
    with pytest.raises(ValueError, match="match_tolerance_s"):
        relation_errors(t, ref, rel, match_tolerance_s=-1.0)


def test_bad_shapes() -> None:
    with pytest.raises(ValueError, match=r"\(N, 3\)"):
        interpolate_se2([0.0], [[0.0, 0.0]], [0.0])
    with pytest.raises(ValueError, match="offsets"):
        sample_relations([0.0, 1.0], np.zeros((2, 3)), offsets=(0,))


@pytest.mark.skipif(not INTEL_RELATIONS.exists() or not INTEL_CORRECTED_JSON.exists(), reason="Intel data missing")
def test_intel_relations_against_the_corrected_poses() -> None:
    rel = read_relations(INTEL_RELATIONS)
    assert len(rel) == 2984
    with gzip.open(INTEL_CORRECTED_JSON, "rt") as f:
        d = json.load(f)["map"]
    t = np.array([float(k) for k in d])
    x = np.array([[v["x"], v["y"], v["theta"]] for v in d.values()])
    e = relation_errors(t, x, rel, match_tolerance_s=1e-4)
    assert e.used == 90
    s = e.summary()
    assert abs(float(s["trans_error_mean_m"]) - 0.036) < 0.002
    assert abs(float(s["rot_error_mean_deg"]) - 0.42) < 0.02
    # Interpolating the ~1 m-apart scans at every relation stamp: all but one relation inside the
    # span, at a much larger error (the robot turns between scans): 0.126 m, 4.1 deg.
    e_all = relation_errors(t, x, rel)
    assert e_all.used == 2983
    assert 0.10 < float(np.mean(e_all.trans_err_m)) < 0.15


@pytest.mark.skipif(not INTEL_RELATIONS.exists() or not INTEL_LOG.exists(), reason="Intel data missing")
def test_intel_log_time_offset() -> None:
    from hoverfly.io.carmen_log import read_carmen_log

    log = read_carmen_log(INTEL_LOG)
    rel = read_relations(INTEL_RELATIONS).shifted(INTEL_OFFSET_S)
    # The log's printed stamps (10 ms) find 119 relations within 5 ms at both ends; the error
    # is larger than with the exact JSON stamps because some ends pick a neighbour.
    e = relation_errors(log.raw_stamps_s, log.laser_pose_xyt, rel, match_tolerance_s=0.005)
    assert e.used >= 90
    assert float(np.median(e.trans_err_m)) < 0.06


def test_near_pairs_join_close_poses_and_revisits() -> None:
    # Out along x in 0.4 m steps and back along y = 0.3: neighbours within 1 m, and each return pose with
    # the outbound poses beside it.
    out = [[0.4 * i, 0.0, 0.0] for i in range(10)]
    back = [[0.4 * i, 0.3, math.pi] for i in range(9, -1, -1)]
    ref = np.array(out + back)
    pairs = near_pairs(ref, 1.0)
    d = np.hypot(*(ref[pairs[:, 0], :2] - ref[pairs[:, 1], :2]).T)
    assert np.all(d <= 1.0) and np.all(pairs[:, 0] < pairs[:, 1])
    # Every pair within 1 m is there, none twice.
    i, j = np.triu_indices(ref.shape[0], 1)
    full = np.hypot(*(ref[i, :2] - ref[j, :2]).T) <= 1.0
    assert pairs.shape[0] == int(full.sum()) == np.unique(pairs, axis=0).shape[0]
    assert np.any(pairs[:, 1] - pairs[:, 0] > 5)  # revisits
    rel = sample_near_relations(np.arange(ref.shape[0], dtype=float), ref, 1.0)
    assert len(rel) == pairs.shape[0] and rel.kind == "sampled near pairs"
    # The reference scores zero on its own relations.
    assert relation_errors(np.arange(ref.shape[0], dtype=float), ref, rel).summary()["trans_error_mean_m"] < 1e-9
    with pytest.raises(ValueError, match="max_distance_m"):
        near_pairs(ref, 0.0)
    with pytest.raises(ValueError, match="near_pairs"):
        near_pairs(ref[:, :2])
    with pytest.raises(ValueError, match="sample_near_relations"):
        sample_near_relations(np.arange(3, dtype=float), ref)


def test_near_pair_errors_count_the_pairs_that_see_a_moved_pose() -> None:
    ref = np.array([[0.4 * i, 0.0, 0.1 * i] for i in range(10)])
    est = ref.copy()
    est[4, :2] += [0.06, -0.08]  # 0.1 m off: every near pair with pose 4 errs by 0.1 m, the others by 0
    pairs = near_pairs(ref, 1.0)
    m = near_pair_errors(est, ref, 1.0)
    k = int(np.sum(np.any(pairs == 4, axis=1)))
    assert m["near_relations_used"] == pairs.shape[0]
    assert m["near_trans_error_mean_m"] == pytest.approx(0.1 * k / pairs.shape[0])
    assert m["near_rot_error_mean_deg"] == pytest.approx(0.0, abs=1e-9)
    far = near_pair_errors(ref[::5], ref[::5], 1.0)  # 2 m apart: no pair
    assert far["near_relations_used"] == 0 and math.isnan(far["near_trans_error_mean_m"])
