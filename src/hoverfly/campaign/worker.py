"""One campaign job in this process: ``python -m hoverfly.campaign.worker RUN_DIR``.

``RUN_DIR/job.json`` (:meth:`hoverfly.campaign.jobs.Job.payload`) says what to run; the config is
built as the CLI builds it (defaults, preset, overrides) and the pipeline writes its run folder
into ``RUN_DIR``.  Exit status: 0 when the run ended in a finished state (its ``metrics.json``
``ended`` is neither "crashed" nor "interrupted"), 130 when interrupted (SIGINT), 1 otherwise (the
traceback on stderr).  Each job runs in a process of its own, so a crash or a memory blow-up
stays with its job.
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import sys
from pathlib import Path
from typing import Any

from hoverfly import signals
from hoverfly.campaign.folders import finished


def run_job(payload: dict[str, Any], out: Path) -> dict[str, Any]:
    """Run the job ``payload`` into run folder ``out``; the pipeline's metrics."""
    from hoverfly.config import build_config

    cfg = build_config(payload["preset"], (), payload["overrides"])
    pipeline = payload["pipeline"]
    r = cfg.run
    if pipeline in ("replay", "scanmatch"):
        if r.log is None:
            raise ValueError(f"pipeline {pipeline}: no log (give a logs axis or run.log)")
        if pipeline == "replay":
            from hoverfly.pipelines.replay import run_replay

            return run_replay(r.log, out, cfg, quiet=True)
        from hoverfly.pipelines.scanmatch import run_scanmatch

        return run_scanmatch(r.log, out, cfg, quiet=True)
    if pipeline == "sysid":
        from hoverfly.pipelines.sysid import run_sysid

        return run_sysid(out, cfg, quiet=True)
    if pipeline == "faults":
        from hoverfly.pipelines.faults import run_faults_job

        return run_faults_job(out, cfg)
    from hoverfly.control.model import load_model
    from hoverfly.world.resolve import resolve_world

    default_world = {"fly": "room"}.get(pipeline, "hallways")
    world = resolve_world(r.world or default_world, resolution_m_per_px=r.resolution_m_per_px)
    model = load_model(r.model) if r.model is not None else None
    if pipeline == "simulate":
        from hoverfly.pipelines.simulate import run_scripted_flight

        return run_scripted_flight(world, out, cfg, quiet=True)
    if pipeline == "explore" or r.goals:
        from hoverfly.pipelines.explore import run_explore

        return run_explore(world, out, cfg, model=model, quiet=True)
    from hoverfly.pipelines.fly import run_fly

    return run_fly(world, out, cfg, model=model, quiet=True)


def _stop_with_parent() -> None:
    """Ask Linux for SIGINT when the campaign that started this job dies (the run then stops as after Ctrl-C)."""
    parent = os.environ.get("HOVERFLY_CAMPAIGN_PARENT")
    if parent is None or not sys.platform.startswith("linux"):
        return
    import ctypes

    pr_set_pdeathsig = 1
    with contextlib.suppress(OSError, AttributeError):
        ctypes.CDLL(None, use_errno=True).prctl(pr_set_pdeathsig, int(signal.SIGINT), 0, 0, 0)
    if str(os.getppid()) != parent:  # it died before the request
        raise KeyboardInterrupt


def main(argv: list[str]) -> int:
    if len(argv) != 2:
        print("usage: python -m hoverfly.campaign.worker RUN_DIR", file=sys.stderr)
        return 2
    # SIGINT is how a campaign stops a job; a parent that blocks or ignores it (a Ray worker blocks it, a
    # background shell job ignores it) passes that on to its children.
    signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})
    # A stop request, taken at the pipelines' next checkpoint: a KeyboardInterrupt raised inside a numba
    # kernel comes out as a SystemError and the job ended "failed" (corridor-901 of the corpus campaign,
    # and the Ray Ctrl-C test under load), where it was interrupted.
    signals.install()
    try:
        _stop_with_parent()
    except KeyboardInterrupt:
        return 130
    out = Path(argv[1])
    payload = json.loads((out / "job.json").read_text())
    try:
        metrics = run_job(payload, out)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    if finished(metrics):
        return 0
    ended = metrics.get("ended")
    print(f"the run ended {ended!r}", file=sys.stderr)
    return signals.EXIT_CODES.get(str(ended), 1)


if __name__ == "__main__":
    sys.exit(main(sys.argv))
