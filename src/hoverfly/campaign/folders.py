"""A job's run folder as the campaign reads it: its metrics, and whether the run finished."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

UNFINISHED = ("crashed", "interrupted")
# Parts of the metric names that measure the machine (wall time, compute time, memory), not the run:
# they differ between two runs of the same job.
TIMING_MARKERS = ("wall", "realtime", "compute", "_wait_s", "ms_per", "_ms", "memory_mb", "cpu_")


def is_timing_key(key: str) -> bool:
    """Whether metric ``key`` measures the machine rather than the run (see :data:`TIMING_MARKERS`)."""
    return any(m in key for m in TIMING_MARKERS)


def finished(metrics: dict[str, Any] | None) -> bool:
    """Whether a run's metrics say it ran to an end of its own (complete, timeout, collision, lost...)."""
    ended = None if metrics is None else metrics.get("ended")
    return isinstance(ended, str) and ended not in ("", *UNFINISHED)


def read_metrics(run_dir: Path) -> dict[str, Any] | None:
    """``run_dir/metrics.json``, or None when it is missing or not whole."""
    try:
        data = json.loads((run_dir / "metrics.json").read_text())
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) else None
