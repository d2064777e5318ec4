"""Run folders: every command that runs something writes one.

A run folder holds ``config.yaml`` (the effective configuration, written first),
``metrics.json`` (flat keys with units in their names), figures, trajectories and
maps.  ``metrics.json`` is written even when the run is interrupted or crashes, with
``ended`` saying how it ended, so the folder stays consistent.
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path
from typing import Any


class RunDirError(ValueError):
    """A run folder that cannot be made: the path is a file, or not writable."""


def make_run_dir(command: str, out: str | Path | None) -> Path:
    """``out`` if given, else ``runs/<command>-<YYYYmmdd-HHMMSS>``; created if missing."""
    path = Path(out) if out is not None else Path("runs") / f"{command}-{time.strftime('%Y%m%d-%H%M%S')}"
    if path.exists() and not path.is_dir():
        raise RunDirError(f"--out {path}: exists and is not a folder")
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise RunDirError(f"--out {path}: cannot create the run folder ({e.strerror})") from None
    return path


def _clean(v: Any) -> Any:
    if isinstance(v, float) and not math.isfinite(v):
        return None
    if hasattr(v, "item") and callable(v.item):
        return _clean(v.item())
    return v


def write_metrics(run_dir: Path, metrics: dict[str, Any]) -> Path:
    """Write flat ``metrics.json`` (non-finite numbers become null), keys sorted."""
    flat = {k: _clean(v) for k, v in metrics.items()}
    for k, v in flat.items():
        if isinstance(v, (dict, list)):
            raise ValueError(f"metrics.json must be flat: key {k!r} holds a {type(v).__name__}")
    p = run_dir / "metrics.json"
    tmp = p.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(flat, indent=2, sort_keys=True) + "\n")
    tmp.replace(p)
    return p
