"""Campaigns: spec errors, job expansion, the statistics on known numbers, and small real campaigns run
locally and on Ray (identical metrics), resumed (no work), with a killed job (redone) and stopped by SIGINT."""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from hoverfly.campaign import CampaignError, SpecError, expand_jobs, load_spec, run_campaign, spec_from_dict, summarize
from hoverfly.campaign.folders import is_timing_key
from hoverfly.campaign.stats import describe, paired_wilcoxon

SHORT_EXPLORE = {
    "pipeline": "explore",
    "set": {"duration_s": 3, "write_log": False},
    "axes": {"worlds": ["room", "lab"], "seeds": [1, 2]},
    "metrics": ["explored_fraction", "pos_error_mean_m", "distance_m"],
    "compare": ["worlds"],
}


def _spec_file(tmp_path: Path, data: Any, name: str = "spec.yaml") -> Path:
    p = tmp_path / name
    p.write_text(yaml.safe_dump(data, sort_keys=False) if not isinstance(data, str) else data)
    return p


def _fly(seeds: str, duration_s: float = 3.0) -> dict[str, Any]:
    return {
        "pipeline": "fly",
        "set": {"duration_s": duration_s, "write_log": False},
        "axes": {"worlds": ["room"], "seeds": seeds},
        "metrics": ["pos_error_mean_m"],
    }


# --- specs --------------------------------------------------------------------------------------

GOOD = {"pipeline": "explore", "axes": {"worlds": ["room"], "seeds": [1]}, "metrics": ["explored_fraction"]}


@pytest.mark.parametrize(
    ("change", "match"),
    [
        ({"axis": {}}, r"spec\.yaml: axis: unknown field"),
        ({"pipeline": "soak"}, r"spec\.yaml: pipeline: 'soak': must be one of"),
        ({"axes": {"seeds": "0..x"}}, r"spec\.yaml: axes\.seeds: '0\.\.x': expected a list of integers"),
        ({"axes": {"seeds": [1, 1]}}, r"axes\.seeds: .*a seed appears twice"),
        ({"axes": {"colours": [1]}}, r"axes\.colours: unknown axis 'colours'"),
        ({"axes": {"worlds": ["nowhere"]}}, r"axes\.worlds\.nowhere: 'nowhere': no such file"),
        ({"set": {"slam.rbpf.particle": 3}}, r"spec\.yaml: set: .*unknown field\(s\) \['particle'\]"),
        ({"axes": {"slam.rbpf.particles": [30, -1]}}, r"axes\.slam\.rbpf\.particles\.-1: .*particles"),
        ({"axes": {"strategies": ["paper", "wild"]}}, r"axes\.strategies\.wild: .*strategy"),
        ({"metrics": []}, r"spec\.yaml: metrics: .*non-empty list"),
        ({"compare": ["seeds"]}, r"compare\[0\]: 'seeds' is not a non-seed axis"),
        ({"compare": ["worlds"]}, r"compare\[0\]: axis worlds has one value"),
        ({"preset": "fast"}, r"spec\.yaml: preset: 'fast': no such preset"),
    ],
)
def test_bad_specs_name_the_file_and_field(tmp_path: Path, change: dict[str, Any], match: str) -> None:
    data = {**GOOD, **change}
    with pytest.raises(SpecError, match=match):
        load_spec(_spec_file(tmp_path, data))


def test_more_bad_specs(tmp_path: Path) -> None:
    with pytest.raises(SpecError, match=r"spec\.yaml: axes\.strategies: pipeline 'replay' has no strategy"):
        load_spec(_spec_file(tmp_path, {"pipeline": "replay", "axes": {"strategies": ["a"]}, "metrics": ["x"]}))
    with pytest.raises(SpecError, match=r"axes\.logs\.nolog: 'nolog\.log': no such file"):
        logs = {"pipeline": "replay", "axes": {"logs": {"nolog": "nolog.log"}}, "metrics": ["x"]}
        load_spec(_spec_file(tmp_path, logs))
    no_seeds = {"pipeline": "explore", "axes": {"worlds": ["room", "lab"]}, "metrics": ["x"], "compare": ["worlds"]}
    with pytest.raises(SpecError, match=r"compare: paired comparisons pair jobs by seed"):
        load_spec(_spec_file(tmp_path, no_seeds))
    with pytest.raises(SpecError, match=r"spec\.yaml: expected a mapping of sections"):
        load_spec(_spec_file(tmp_path, "- a\n- b\n"))
    with pytest.raises(SpecError, match=r"missing\.yaml: no such campaign spec"):
        load_spec(tmp_path / "missing.yaml")


def test_shipped_specs_load_and_name_generated_buildings() -> None:
    """Every spec in benchmarks/campaigns loads; a generated building (office-3) is a world name, not a file."""
    specs = sorted((Path(__file__).resolve().parents[1] / "benchmarks" / "campaigns").glob("*.yaml"))
    assert len(specs) >= 4
    for path in specs:
        assert load_spec(path).axes, path
    corpus = load_spec(specs[[p.stem for p in specs].index("corpus")])
    worlds = next(a for a in corpus.axes if a.name == "worlds")
    labels = [v.label for v in worlds.values]
    assert len(labels) == 43 and "office-1" in labels and "corridor-903" in labels and "intel" in labels
    assert next(v for v in worlds.values if v.label == "lab-2").overrides == {"run.world": "lab-2"}


def test_jobs_are_the_product_named_by_their_parameters(tmp_path: Path) -> None:
    spec = spec_from_dict(
        {
            "pipeline": "explore",
            "set": {"duration_s": 5},
            "axes": {
                "worlds": ["room", "lab"],
                "settings": {"slow/a b": {"mission.cruise_speed_mps": 0.3}, "fast": {"mission.cruise_speed_mps": 0.8}},
                "slam.rbpf.particles": [10, 20],
                "seeds": [1, 10],
            },
            "metrics": ["explored_fraction"],
        },
        "inline",
    )
    jobs = expand_jobs(spec)
    assert len(jobs) == 16
    assert jobs[0].name == "room_slow-a-b_particles-10_s01" and jobs[-1].name == "lab_fast_particles-20_s10"
    assert [j.name for j in expand_jobs(spec)] == [j.name for j in jobs]  # stable
    assert len({j.name for j in jobs}) == len({j.fingerprint for j in jobs}) == 16
    j = jobs[1]
    assert j.seed == 10
    assert j.params == {"world": "room", "setting": "slow/a b", "slam.rbpf.particles": "10", "seed": "10"}
    assert j.overrides["run.duration_s"] == 5 and j.overrides["run.seed"] == 10 and j.overrides["run.world"] == "room"
    assert j.overrides["slam.rbpf.particles"] == 10 and j.preset == "flight"
    assert spec.group_columns() == ["world", "setting", "slam.rbpf.particles"]
    seeds = spec_from_dict({**GOOD, "axes": {"seeds": "3..5"}}, "inline")
    assert [j.name for j in expand_jobs(seeds)] == ["s3", "s4", "s5"]


# --- statistics -----------------------------------------------------------------------------------


def test_describe_on_known_numbers() -> None:
    d = describe([1.0, 2.0, 3.0, 4.0, 5.0, None, math.nan])
    assert d.n == 5 and d.mean == 3.0 and d.median == 3.0 and d.min == 1.0 and d.max == 5.0
    assert d.std == pytest.approx(math.sqrt(2.5))
    half = 2.7764451051977987 * math.sqrt(2.5) / math.sqrt(5)  # t(0.975, 4)
    assert (d.ci95_low, d.ci95_high) == pytest.approx((3.0 - half, 3.0 + half))
    one = describe([2.0])
    assert one.n == 1 and one.mean == 2.0 and math.isnan(one.std) and math.isnan(one.ci95_low)
    assert describe([]).n == 0


def test_wilcoxon_on_known_numbers() -> None:
    a = np.zeros(6)
    t = paired_wilcoxon(a, [1, 2, 3, 4, 5, 6])
    # All six differences positive: W = 0, exact two-sided p = 2 / 2^6.
    assert (t.n, t.statistic, t.method, t.b_higher, t.b_lower) == (6, 0.0, "exact", 6, 0)
    assert t.p_value == pytest.approx(0.03125) and t.mean_diff == 3.5 and t.median_diff == 3.5
    t = paired_wilcoxon([1, 2, 3, math.nan], [2, 0, 7, 7])  # the pair with NaN is dropped
    # Differences 1, -2, 4: ranks 1, 2, 3, W = min(1 + 3, 2) = 2; P(W <= 2) = 3 of the 8 sign patterns, twice.
    assert t.n == 3 and t.statistic == 2.0 and t.p_value == pytest.approx(0.75)
    assert paired_wilcoxon([1, 2], [1, 2]).p_value == 1.0
    assert paired_wilcoxon([1, 2, 3], [2, 3, 4]).method == "normal approximation"  # ties
    with pytest.raises(ValueError, match="pair up"):
        paired_wilcoxon([1, 2], [1])


def test_summary_of_a_campaign_folder_on_known_numbers(tmp_path: Path) -> None:
    # A campaign folder written by hand: two strategies over six seeds, x = seed (paper), seed + seed (nearest).
    jobs = []
    for strategy in ("paper", "nearest"):
        for seed in range(1, 7):
            name = f"{strategy}_s{seed}"
            (tmp_path / name).mkdir()
            x = float(seed) if strategy == "paper" else 2.0 * seed
            (tmp_path / name / "metrics.json").write_text(json.dumps({"ended": "complete", "x": x}))
            params = {"strategy": strategy, "seed": str(seed)}
            jobs.append({"name": name, "params": params, "seed": seed, "state": "done"})
    jobs.append({"name": "paper_s7", "params": {"strategy": "paper", "seed": "7"}, "seed": 7, "state": "failed"})
    status = {
        "name": "known",
        "columns": ["strategy", "seed"],
        "group_columns": ["strategy"],
        "metrics": ["x", "absent"],
        "comparisons": [{"column": "strategy", "a": "paper", "b": "nearest"}],
        "jobs": jobs,
    }
    (tmp_path / "campaign.json").write_text(json.dumps(status))
    md = summarize(tmp_path).read_text()
    rows = (tmp_path / "summary" / "x.csv").read_text().splitlines()
    assert rows[0] == "strategy,jobs,n,mean,median,std,ci95_low,ci95_high,min,max"
    paper = rows[1].split(",")
    assert paper[:3] == ["paper", "7", "6"] and float(paper[3]) == 3.5 and float(paper[4]) == 3.5
    assert float(paper[5]) == pytest.approx(np.std(np.arange(1, 7), ddof=1))
    comp = (tmp_path / "summary" / "compare.csv").read_text().splitlines()
    x_row = next(r for r in comp if ",x," in r).split(",")
    assert x_row[5] == "6" and float(x_row[13]) == pytest.approx(0.03125) and x_row[14] == "exact"
    assert "Wilcoxon signed-rank" in md and "Student's t" in md and "Not in any run's metrics.json: absent" in md
    assert "paper_s7: failed" in md
    assert (tmp_path / "summary" / "x.png").stat().st_size > 1000


# --- real campaigns -------------------------------------------------------------------------------


def _same(a: Path, b: Path) -> None:
    for job in sorted(p.name for p in a.iterdir() if (p / "job.json").exists()):
        ma = json.loads((a / job / "metrics.json").read_text())
        mb = json.loads((b / job / "metrics.json").read_text())
        assert {k: v for k, v in ma.items() if not is_timing_key(k)} == {
            k: v for k, v in mb.items() if not is_timing_key(k)
        }, job


@pytest.fixture(scope="module")
def local_campaign(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("campaign") / "local"
    r = run_campaign(spec_from_dict(SHORT_EXPLORE, "short"), out, jobs=2, quiet=True)
    assert (r.exit_code, r.done, r.failed, r.skipped) == (0, 4, 0, 0)
    return out


def test_local_campaign_writes_runs_and_summary_and_reruns_nothing(local_campaign: Path) -> None:
    out = local_campaign
    names = ["room_s1", "room_s2", "lab_s1", "lab_s2"]
    for n in names:
        assert {"config.yaml", "metrics.json", "job.json", "job.log"} <= {p.name for p in (out / n).iterdir()}
    status = json.loads((out / "campaign.json").read_text())
    assert [j["state"] for j in status["jobs"]] == ["done"] * 4
    stamps = {n: (out / n / "metrics.json").stat().st_mtime_ns for n in names}
    r = run_campaign(spec_from_dict(SHORT_EXPLORE, "short"), out, jobs=2, quiet=True)
    assert (r.exit_code, r.done, r.skipped) == (0, 0, 4)
    assert stamps == {n: (out / n / "metrics.json").stat().st_mtime_ns for n in names}
    assert {p.name for p in (out / "summary").iterdir()} >= {"summary.md", "runs.csv", "compare.csv", "distance_m.png"}
    # The same job with another configuration is refused, not overwritten or reused.
    changed = {**SHORT_EXPLORE, "set": {"duration_s": 2, "write_log": False}}
    with pytest.raises(CampaignError, match=r"room_s1: ran with another configuration .*run\.duration_s: 3 -> 2"):
        run_campaign(spec_from_dict(changed, "short"), out, quiet=True)


def test_ray_local_gives_the_same_metrics(local_campaign: Path, tmp_path: Path) -> None:
    pytest.importorskip("ray", reason="Ray is not installed (pip install 'hoverfly[ray]'): Ray campaign not tested")
    r = run_campaign(spec_from_dict(SHORT_EXPLORE, "short"), tmp_path / "ray", jobs=2, ray="local", quiet=True)
    assert (r.exit_code, r.done, r.failed) == (0, 4, 0)
    _same(local_campaign, tmp_path / "ray")


def _cli(spec: Path, out: Path, *args: str) -> subprocess.Popen[bytes]:
    cmd = [sys.executable, "-m", "hoverfly.cli", "campaign", str(spec), "--out", str(out), "-q", *args]
    return subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)


def _running_pids(out: Path, n: int, timeout_s: float = 60.0) -> list[int]:
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout_s:
        try:
            jobs = json.loads((out / "campaign.json").read_text())["jobs"]
        except (OSError, ValueError, KeyError):
            jobs = []
        pids = [j["pid"] for j in jobs if j.get("state") == "running" and j.get("pid")]
        if len(pids) >= n:
            return pids
        time.sleep(0.1)
    raise AssertionError(f"{n} jobs never ran at once")


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    return True


def test_killed_job_is_recorded_and_redone(tmp_path: Path) -> None:
    spec = _spec_file(tmp_path, _fly("0..1"))
    out = tmp_path / "out"
    p = _cli(spec, out, "--jobs", "1")
    (pid,) = _running_pids(out, 1)
    time.sleep(1.0)
    os.kill(pid, signal.SIGKILL)
    assert p.wait(120) == 1, p.stderr.read() if p.stderr else ""
    jobs = {j["name"]: j for j in json.loads((out / "campaign.json").read_text())["jobs"]}
    assert jobs["room_s0"]["state"] == "failed" and "SIGKILL" in jobs["room_s0"]["reason"]
    assert jobs["room_s1"]["state"] == "done"
    r = run_campaign(load_spec(spec), out, quiet=True, summary=False)
    assert (r.exit_code, r.done, r.skipped) == (0, 1, 1)
    jobs = {j["name"]: j for j in json.loads((out / "campaign.json").read_text())["jobs"]}
    assert jobs["room_s0"]["state"] == "done" and jobs["room_s0"]["attempts"] == 2


def test_sigint_stops_every_job_and_the_next_call_finishes(tmp_path: Path) -> None:
    spec = _spec_file(tmp_path, _fly("0..1", duration_s=5.0))
    out = tmp_path / "out"
    p = _cli(spec, out, "--jobs", "2")
    pids = _running_pids(out, 2)
    t0 = time.monotonic()
    while not all((out / n / "config.yaml").exists() for n in ("room_s0", "room_s1")) and time.monotonic() - t0 < 60:
        time.sleep(0.1)  # both pipelines flying
    p.send_signal(signal.SIGINT)
    assert p.wait(120) == 130
    assert not any(_alive(pid) for pid in pids)
    status = json.loads((out / "campaign.json").read_text())
    assert [j["state"] for j in status["jobs"]] == ["interrupted", "interrupted"]
    assert all("campaign stopped" in j["reason"] for j in status["jobs"])
    assert status["calls"][-1]["stopped_by"] == "SIGINT"
    r = run_campaign(load_spec(spec), out, jobs=2, quiet=True, summary=False)
    assert (r.exit_code, r.done, r.skipped) == (0, 2, 0)


def test_sigint_stops_ray_jobs_gracefully(tmp_path: Path) -> None:
    pytest.importorskip("ray", reason="Ray is not installed (pip install 'hoverfly[ray]'): Ray campaign not tested")
    # 600 s of flight (half a minute of wall time or more): still flying when the SIGINT comes 6 s after both
    # started (a 60 s flight could end first on an idle machine).  Under load a job once ended "failed": the
    # worker's SIGINT raised a KeyboardInterrupt inside a numba kernel (a SystemError); the worker now takes
    # it as a stop request (hoverfly.signals), so the load no longer matters.
    spec = _spec_file(tmp_path, _fly("0..1", duration_s=600.0))
    out = tmp_path / "out"
    p = _cli(spec, out, "--ray", "local", "--jobs", "2")
    t0 = time.monotonic()
    while time.monotonic() - t0 < 120:
        try:
            jobs = json.loads((out / "campaign.json").read_text())["jobs"]
        except (OSError, ValueError, KeyError):
            jobs = []
        if sum(j.get("state") == "running" for j in jobs) == 2:
            break
        time.sleep(0.2)
    time.sleep(6.0)  # the flights under way
    p.send_signal(signal.SIGINT)
    t_stop = time.monotonic()
    assert p.wait(120) == 130
    # Stopped through the tasks' stop flag (SIGINT to each job), well before the 20 s grace would kill them.
    assert time.monotonic() - t_stop < 15.0
    jobs = json.loads((out / "campaign.json").read_text())["jobs"]
    assert [j["state"] for j in jobs] == ["interrupted", "interrupted"]
    assert not any("TaskCancelled" in j["reason"] for j in jobs)
