"""Run a campaign: every job of a spec that has no finished run folder yet, on an executor.

The campaign folder ``DIR``::

    DIR/spec.yaml          the spec as run (the last call's)
    DIR/campaign.json      the status: every job's state, reason and attempts; one record per call
    DIR/<job>/             one run folder per job (config.yaml, metrics.json, ...), plus job.json
                           (what the job is) and job.log (its output)
    DIR/summary/           tables and plots (:mod:`hoverfly.campaign.summary`)

Resuming.  A job whose folder holds a ``metrics.json`` that ``ended`` in a finished state
(anything but "crashed" or "interrupted") and whose ``job.json`` has the job's fingerprint
(its effective configuration) is done and never rerun.  Any other job runs in a fresh folder.
A crashed, killed or interrupted job is recorded in ``campaign.json`` with its reason and runs
again on the next call; a job's failure never stops the others.  A done folder with another
fingerprint (the spec or a preset changed) is an error, not silently reused or overwritten.

Stopping.  SIGINT (Ctrl-C) or SIGTERM stops starting jobs and passes SIGINT to the running
ones, which write their folders as interrupted runs; after ``grace_s`` (or a second signal)
they are killed.  ``campaign.json`` is written after every event, atomically.

Exit code (:attr:`CampaignResult.exit_code`): 0 every job done, 1 some failed, 130 stopped by
SIGINT, 143 by SIGTERM (the CLI adds 2: a bad spec or an unusable folder).
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import math
import os
import shutil
import signal
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from types import FrameType
from typing import Any

import yaml

from hoverfly.campaign.executors import CampaignError, Executor, LocalExecutor, Outcome, RayExecutor, driver_env
from hoverfly.campaign.folders import finished, read_metrics
from hoverfly.campaign.jobs import Job, expand_jobs
from hoverfly.campaign.spec import CampaignSpec
from hoverfly.progress import Progress

STATUS = "campaign.json"


@dataclass(frozen=True)
class CampaignResult:
    """One call: ``jobs`` in the spec, ``skipped`` already done, then how the ones run this call ended."""

    out: Path
    jobs: int
    skipped: int
    done: int
    failed: int
    interrupted: int
    stopped_by: str | None
    wall_s: float

    @property
    def exit_code(self) -> int:
        if self.stopped_by is not None:
            return 143 if self.stopped_by == "SIGTERM" else 130
        return 1 if (self.failed or self.interrupted) else 0


def _write_json(path: Path, data: Any) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(data, indent=1, sort_keys=False) + "\n")
    tmp.replace(path)


def read_status(out: Path) -> dict[str, Any]:
    """``DIR/campaign.json`` (empty when there is none yet)."""
    try:
        data = json.loads((out / STATUS).read_text())
    except FileNotFoundError:
        return {}
    except ValueError as e:
        raise CampaignError(f"{out / STATUS}: not valid JSON ({e}); delete it to start the status afresh") from None
    return data if isinstance(data, dict) else {}


def _last_line(path: Path) -> str:
    try:
        lines = [ln.strip() for ln in path.read_text(errors="replace").splitlines() if ln.strip()]
    except OSError:
        return ""
    return lines[-1][:300] if lines else ""


def failure_reason(outcome: Outcome, metrics: dict[str, Any] | None, run_dir: Path) -> str:
    """One line on why a job did not finish: the signal that killed it, its exception's last line, how its
    metrics say it ended."""
    rc = outcome.returncode
    if rc is None:
        why = outcome.detail or "lost by the executor"
    elif rc < 0:
        try:
            name = signal.Signals(-rc).name
        except ValueError:
            name = str(-rc)
        why = f"killed by signal {name}" + (" (from outside, or out of memory)" if name == "SIGKILL" else "")
    else:
        why = f"exit code {rc}" + (f": {_last_line(run_dir / 'job.log')}" if _last_line(run_dir / "job.log") else "")
    if metrics is None:
        return f"{why}; no metrics.json"
    return f"{why}; metrics.json ended {metrics.get('ended')!r}"


def _diff(old: dict[str, Any], job: Job) -> str:
    if old.get("preset") != job.preset:
        return f"preset {old.get('preset')!r} -> {job.preset!r}"
    a, b = old.get("overrides") or {}, dict(job.overrides)
    keys = sorted(k for k in set(a) | set(b) if a.get(k, "<unset>") != b.get(k, "<unset>"))
    if keys:
        k = keys[0]
        return f"{k}: {a.get(k, '<unset>')!r} -> {b.get(k, '<unset>')!r}" + (
            f" (+{len(keys) - 1} more)" * (len(keys) > 1)
        )
    return "same overrides, but the defaults or a preset changed since"


def job_done(job: Job, run_dir: Path) -> bool:
    """Whether ``run_dir`` holds this job's finished run; a :class:`CampaignError` when it holds another's."""
    metrics = read_metrics(run_dir)
    if not finished(metrics):
        return False
    try:
        old = json.loads((run_dir / "job.json").read_text())
    except (OSError, ValueError):
        raise CampaignError(
            f"{run_dir}: a finished run folder that is not this campaign's (no job.json); move it away"
        ) from None
    if old.get("fingerprint") != job.fingerprint:
        raise CampaignError(
            f"{run_dir}: ran with another configuration than the spec's job {job.name} ({_diff(old, job)}); "
            "delete the folder to rerun it, or use another --out"
        )
    return True


@contextlib.contextmanager
def _lock(out: Path):  # type: ignore[no-untyped-def]
    f = open(out / ".lock", "a+")
    try:
        fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        f.seek(0)
        raise CampaignError(
            f"{out}: another campaign is running in this folder (pid {f.read().strip() or '?'})"
        ) from None
    f.seek(0)
    f.truncate()
    f.write(str(os.getpid()))
    f.flush()
    try:
        yield
    finally:
        fcntl.flock(f, fcntl.LOCK_UN)
        f.close()


class _Stop:
    """SIGINT / SIGTERM handlers that only note the signal (the loop stops the jobs)."""

    def __init__(self) -> None:
        self.signal: str | None = None
        self.count = 0
        self._old: dict[int, Any] = {}

    def _handler(self, signum: int, frame: FrameType | None) -> None:
        self.count += 1
        if self.signal is None:
            self.signal = signal.Signals(signum).name

    def __enter__(self) -> _Stop:
        if hasattr(signal, "pthread_sigmask") and _main_thread():
            for s in (signal.SIGINT, signal.SIGTERM):
                self._old[s] = signal.signal(s, self._handler)
        return self

    def __exit__(self, *exc: object) -> None:
        for s, h in self._old.items():
            signal.signal(s, h)


def _main_thread() -> bool:
    import threading

    return threading.current_thread() is threading.main_thread()


def _executor(jobs: int | None, ray: str | None) -> Executor:
    if ray is not None:
        return RayExecutor(ray, jobs)
    return LocalExecutor(jobs or 1)


def run_campaign(
    spec: CampaignSpec,
    out: Path,
    jobs: int | None = None,
    ray: str | None = None,
    quiet: bool = False,
    summary: bool = True,
    grace_s: float = 20.0,
) -> CampaignResult:
    """Run the jobs of ``spec`` not yet done under ``out`` (see the module docstring).

    ``jobs`` the number at a time (local default 1; with Ray default the cluster's CPUs); ``ray`` None for
    local processes, else "local", "auto" or a cluster address.  Writes the summary at the end (``summary``).
    """
    t0 = time.perf_counter()
    all_jobs = expand_jobs(spec)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    with _lock(out):
        status = read_status(out)
        old_records = {r["name"]: r for r in status.get("jobs", []) if isinstance(r, dict) and "name" in r}
        records: dict[str, dict[str, Any]] = {}
        todo: list[Job] = []
        for job in all_jobs:
            rec = dict(old_records.get(job.name, {}))
            rec.update({"name": job.name, "params": dict(job.params), "seed": job.seed, "fingerprint": job.fingerprint})
            rec.setdefault("attempts", 0)
            if job_done(job, out / job.name):
                metrics = read_metrics(out / job.name) or {}
                rec.update({"state": "done", "ended": metrics.get("ended"), "reason": ""})
            else:
                rec.update({"state": "pending", "pid": None})
                todo.append(job)
            records[job.name] = rec
        (out / "spec.yaml").write_text(yaml.safe_dump(dict(spec.raw), sort_keys=False))
        calls = list(status.get("calls", []))
        call: dict[str, Any] = {"started": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "to_run": len(todo)}

        def save() -> None:
            _write_json(
                out / STATUS,
                {
                    "name": spec.name,
                    "spec": spec.source,
                    "pipeline": spec.pipeline,
                    "columns": [a.column for a in spec.axes],
                    "group_columns": spec.group_columns(),
                    "metrics": list(spec.metrics),
                    "comparisons": [{"column": c.column, "a": c.a, "b": c.b} for c in spec.comparisons],
                    "jobs": list(records.values()),
                    "calls": [*calls, call],
                },
            )

        skipped = len(all_jobs) - len(todo)
        counts = {"done": 0, "failed": 0, "interrupted": 0}
        stopped: str | None = None
        save()
        if todo:
            executor = _executor(jobs, ray)
            call.update({"executor": executor.kind, "workers": executor.capacity})
            if not quiet:
                print(
                    f"hoverfly campaign {spec.name}: {len(all_jobs)} jobs, {skipped} already done, {len(todo)} to run "
                    f"on {executor.describe()} -> {out}",
                    file=sys.stderr,
                    flush=True,
                )
            stopped = _run(executor, todo, records, counts, out, save, quiet, grace_s)
        elif not quiet:
            print(f"hoverfly campaign {spec.name}: all {len(all_jobs)} jobs already done -> {out}", file=sys.stderr)
        wall = time.perf_counter() - t0
        call.update({**counts, "stopped_by": stopped, "wall_s": wall})
        save()
        result = CampaignResult(
            out, len(all_jobs), skipped, counts["done"], counts["failed"], counts["interrupted"], stopped, wall
        )
        if summary and stopped is None:
            from hoverfly.campaign.summary import summarize

            written = summarize(out)
            if not quiet:
                print(f"hoverfly campaign: summary in {written}", file=sys.stderr)
        if not quiet:
            print(
                f"hoverfly campaign {spec.name}: {skipped + counts['done']} of {len(all_jobs)} done "
                f"({counts['done']} this call, {counts['failed']} failed, {counts['interrupted']} interrupted) "
                f"in {wall:.0f} s" + (f"; stopped by {stopped}" if stopped else ""),
                file=sys.stderr,
            )
        return result


def _run(
    executor: Executor,
    todo: list[Job],
    records: dict[str, dict[str, Any]],
    counts: dict[str, int],
    out: Path,
    save: Any,
    quiet: bool,
    grace_s: float,
) -> str | None:
    """The loop: keep ``executor.capacity`` jobs running, record each as it ends; the signal that stopped it."""
    pending = list(todo)
    env = driver_env()
    bar = Progress(len(todo), "jobs", quiet=True)  # its line; printed here: once per job ended, or a minute
    shown = (-1, -math.inf)
    tty = sys.stderr.isatty()

    def show(final: bool = False) -> None:
        busy = min(executor.running() + (len(pending) if not final else 0), executor.capacity)
        bar.update(sum(counts.values()), f"{counts['done']} done, {counts['failed']} failed, {busy} running")
        if not quiet:
            end = "\n" if (final or not tty) else ""
            print(("\r" + bar.line() + "\x1b[K") if tty else bar.line(), end=end, file=sys.stderr, flush=True)

    started: dict[str, float] = {}
    stop_deadline = math.inf

    def record(o: Outcome, stopping: bool) -> None:
        run_dir = out / o.name
        rec = records[o.name]
        metrics = read_metrics(run_dir)
        rec.update({"pid": None, "node": o.node, "wall_s": time.perf_counter() - started.pop(o.name, math.nan)})
        rec["ended"] = None if metrics is None else metrics.get("ended")
        if o.returncode == 0 and finished(metrics):
            rec.update({"state": "done", "reason": ""})
            counts["done"] += 1
            return
        interrupted = stopping and (o.returncode in (130, None) or (o.returncode or 0) < 0)
        rec["state"] = "interrupted" if interrupted else "failed"
        rec["reason"] = ("campaign stopped: " if interrupted else "") + failure_reason(o, metrics, run_dir)
        counts["interrupted" if interrupted else "failed"] += 1
        if not quiet and not interrupted:
            print(f"\n  job {o.name} failed: {rec['reason']}", file=sys.stderr, flush=True)

    try:
        with _Stop() as stop:
            while pending or executor.running():
                if stop.signal is None:
                    while pending and executor.running() < executor.capacity:
                        job = pending.pop(0)
                        run_dir = out / job.name
                        shutil.rmtree(run_dir, ignore_errors=True)
                        run_dir.mkdir(parents=True)
                        (run_dir / "job.json").write_text(json.dumps(job.payload(), indent=2) + "\n")
                        executor.submit(job.name, job.payload(), run_dir, env)
                        started[job.name] = time.perf_counter()
                        rec = records[job.name]
                        rec.update({"state": "running", "attempts": rec.get("attempts", 0) + 1, "reason": ""})
                        rec["pid"] = executor.pid(job.name)
                        save()
                elif math.isinf(stop_deadline):
                    stop_deadline = time.monotonic() + grace_s
                    executor.interrupt()
                    for job in pending:
                        records[job.name]["reason"] = f"not started: campaign stopped by {stop.signal}"
                    pending.clear()
                if stop.signal is not None and (time.monotonic() > stop_deadline or stop.count > 1):
                    executor.kill()
                ended = executor.wait(0.2)
                for o in ended:
                    record(o, stop.signal is not None)
                if ended:
                    save()
                n = counts["done"] + counts["failed"] + counts["interrupted"]
                if n < len(todo) and (n != shown[0] or time.monotonic() - shown[1] > 60.0):
                    shown = (n, time.monotonic())
                    show()
            return stop.signal
    finally:
        show(final=True)
        executor.close()
        for rec in records.values():
            if rec.get("state") == "running":  # lost when the loop itself failed
                rec.update({"state": "interrupted", "pid": None, "reason": "the campaign process stopped"})
        save()
