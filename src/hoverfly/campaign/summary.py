"""A campaign folder's summary: tables per metric, paired comparisons, box plots.

Written to ``DIR/summary/``:

* ``runs.csv``: one row per job (its parameters, state, and every metric of the spec);
* ``<metric>.csv`` and a section of ``summary.md`` per metric: grouped by the non-seed axes,
  jobs in the group, n (runs done with a finite value), mean, median, std, the 95 % confidence
  interval of the mean by Student's t (:func:`hoverfly.campaign.stats.describe`), min, max;
* ``compare.csv`` and a section of ``summary.md`` per comparison of the spec: b against a of one
  axis, per group of the other non-seed axes, paired by seed over the runs where both have the
  metric; Wilcoxon signed-rank test, two-sided (:func:`hoverfly.campaign.stats.paired_wilcoxon`);
* ``<metric>.png``: a box plot per group (median, quartiles, whiskers at 1.5 IQR) with the runs
  as points.

Only runs that are done count; the others are in ``runs.csv`` with their state.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Sequence
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

from hoverfly.campaign.executors import CampaignError
from hoverfly.campaign.folders import read_metrics
from hoverfly.campaign.runner import read_status
from hoverfly.campaign.stats import Describe, PairedTest, describe, paired_wilcoxon


@dataclass(frozen=True)
class RunResult:
    """One job of a campaign folder: its parameters (column -> label), state and metrics (None unless done)."""

    name: str
    params: dict[str, str]
    seed: int | None
    state: str
    reason: str
    metrics: dict[str, Any] | None


def load_results(out: Path) -> list[RunResult]:
    """Every job recorded in ``out/campaign.json``, in the spec's order, with the metrics of the done ones."""
    status = read_status(Path(out))
    if not status:
        raise CampaignError(f"{out}: no campaign.json: not a campaign folder")
    res = []
    for rec in status.get("jobs", []):
        state = str(rec.get("state", "pending"))
        metrics = read_metrics(Path(out) / rec["name"]) if state == "done" else None
        res.append(
            RunResult(
                rec["name"], dict(rec.get("params", {})), rec.get("seed"), state, str(rec.get("reason", "")), metrics
            )
        )
    return res


def _value(r: RunResult, metric: str) -> float:
    v = None if r.metrics is None else r.metrics.get(metric)
    return float(v) if isinstance(v, (int, float)) and not isinstance(v, bool) else math.nan


def _groups(results: Sequence[RunResult], columns: Sequence[str]) -> dict[tuple[str, ...], list[RunResult]]:
    out: dict[tuple[str, ...], list[RunResult]] = {}
    for r in results:
        out.setdefault(tuple(r.params.get(c, "") for c in columns), []).append(r)
    return out


@dataclass(frozen=True)
class MetricRow:
    group: tuple[str, ...]
    jobs: int
    stats: Describe


@dataclass(frozen=True)
class ComparisonRow:
    metric: str
    column: str
    a: str
    b: str
    group: tuple[str, ...]
    test: PairedTest


def metric_table(results: Sequence[RunResult], columns: Sequence[str], metric: str) -> list[MetricRow]:
    """Per group of ``columns``: the statistics of ``metric`` over the done runs."""
    return [
        MetricRow(g, len(rs), describe([_value(r, metric) for r in rs if r.state == "done"]))
        for g, rs in _groups(results, columns).items()
    ]


def comparisons(
    results: Sequence[RunResult], columns: Sequence[str], metric: str, column: str, a: str, b: str
) -> list[ComparisonRow]:
    """``b`` against ``a`` of axis ``column``, per group of the other ``columns``, paired by seed."""
    others = [c for c in columns if c != column]
    rows = []
    for g, rs in _groups([r for r in results if r.state == "done"], others).items():
        by_seed: dict[int | None, dict[str, float]] = {}
        for r in rs:
            by_seed.setdefault(r.seed, {})[r.params.get(column, "")] = _value(r, metric)
        pairs = [(d[a], d[b]) for d in by_seed.values() if a in d and b in d]
        test = paired_wilcoxon([p[0] for p in pairs], [p[1] for p in pairs])
        rows.append(ComparisonRow(metric, column, a, b, g, test))
    return rows


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return "–" if not math.isfinite(v) else f"{v:.4g}"
    return str(v)


def _csv(path: Path, header: list[str], rows: list[list[Any]]) -> None:
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(header)
        for row in rows:
            w.writerow(["" if isinstance(v, float) and not math.isfinite(v) else v for v in row])


def _md(header: list[str], rows: list[list[Any]], numeric_from: int) -> list[str]:
    align = ["---" if i < numeric_from else "---:" for i in range(len(header))]
    lines = ["| " + " | ".join(header) + " |", "| " + " | ".join(align) + " |"]
    lines += ["| " + " | ".join(_fmt(v) for v in row) + " |" for row in rows]
    return lines


STAT_FIELDS = [f.name for f in fields(Describe)]
TEST_FIELDS = [f.name for f in fields(PairedTest)]


def summarize(out: Path) -> Path:
    """Write ``out/summary/`` (see the module docstring) from the campaign folder ``out``; the path of
    ``summary.md``."""
    from hoverfly.campaign.plot import box_plot

    out = Path(out)
    status = read_status(out)
    results = load_results(out)
    columns: list[str] = list(status.get("group_columns", []))
    all_columns: list[str] = list(status.get("columns", []))
    metrics: list[str] = list(status.get("metrics", []))
    folder = out / "summary"
    folder.mkdir(exist_ok=True)
    _csv(
        folder / "runs.csv",
        ["job", *all_columns, "state", "reason", *metrics],
        [
            [r.name, *(r.params.get(c, "") for c in all_columns), r.state, r.reason, *(_value(r, m) for m in metrics)]
            for r in results
        ],
    )
    states = {s: sum(r.state == s for r in results) for s in ("done", "failed", "interrupted", "pending", "running")}
    md = [
        f"# Campaign {status.get('name', out.name)}",
        "",
        f"Spec `{status.get('spec', '')}`, pipeline `{status.get('pipeline', '')}`: {len(results)} jobs, "
        + ", ".join(f"{v} {k}" for k, v in states.items() if v)
        + ".",
        "",
        "Per metric: n is the number of done runs with a finite value; std has n - 1 in the denominator; the 95 % "
        "confidence interval of the mean is Student's t: mean ± t(0.975, n - 1) · std / √n.",
    ]
    missing = [m for m in metrics if not any(r.metrics and m in r.metrics for r in results)]
    if missing and any(r.state == "done" for r in results):
        md += ["", f"Not in any run's metrics.json: {', '.join(missing)}."]
    head = [*columns, "jobs", *STAT_FIELDS]
    for m in metrics:
        table = metric_table(results, columns, m)
        rows = [[*t.group, t.jobs, *(getattr(t.stats, f) for f in STAT_FIELDS)] for t in table]
        _csv(folder / f"{m}.csv", head, rows)
        md += ["", f"## {m}", "", *_md(head, rows, len(columns)), "", f"![{m}]({m}.png)"]
        box_plot(
            [", ".join(t.group) or m for t in table],
            [[_value(r, m) for r in rs if r.state == "done"] for rs in _groups(results, columns).values()],
            m,
            folder / f"{m}.png",
        )
    comps = status.get("comparisons", [])
    if comps:
        crow: list[list[Any]] = []
        md += [
            "",
            "## Paired comparisons",
            "",
            "b against a over the seeds where both runs are done and have the metric; diff = b - a. Wilcoxon "
            "signed-rank test, two-sided, zero differences dropped; p exact for up to 50 non-zero differences "
            "without ties, else the normal approximation (method).",
        ]
        for c in comps:
            others = [x for x in columns if x != c["column"]]
            chead = ["metric", *others, "a", "b", *TEST_FIELDS]
            rows = []
            for m in metrics:
                for row in comparisons(results, columns, m, c["column"], c["a"], c["b"]):
                    rows.append([m, *row.group, c["a"], c["b"], *(getattr(row.test, f) for f in TEST_FIELDS)])
            for m in metrics:
                for row in comparisons(results, columns, m, c["column"], c["a"], c["b"]):
                    group = ", ".join(f"{k}={v}" for k, v in zip(others, row.group, strict=True))
                    crow.append([c["column"], m, group, c["a"], c["b"], *(getattr(row.test, f) for f in TEST_FIELDS)])
            md += ["", f"### {c['column']}: {c['b']} against {c['a']}", "", *_md(chead, rows, len(others) + 3)]
        _csv(folder / "compare.csv", ["axis", "metric", "group", "a", "b", *TEST_FIELDS], crow)
    failed = [r for r in results if r.state in ("failed", "interrupted")]
    if failed:
        md += ["", "## Not done", "", *(f"- {r.name}: {r.state}, {r.reason}" for r in failed)]
    path = folder / "summary.md"
    path.write_text("\n".join(md) + "\n")
    return path
