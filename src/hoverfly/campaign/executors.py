"""Where a campaign's jobs run: local processes, or tasks on a Ray cluster.

Both run each job the same way, as its own process (``python -m hoverfly.campaign.worker``) with
the same environment (BLAS at one thread; the driver's ``NUMBA_NUM_THREADS``), so a job's metrics
do not depend on the executor or on how many jobs run beside it.  The job's output (stdout and
stderr) goes to ``RUN_DIR/job.log``.

* :class:`LocalExecutor`: up to ``workers`` child processes, each the leader of its own process
  group, so that stopping a job stops whatever it started (the SLAM worker of a mission).
* :class:`RayExecutor`: one Ray task (1 CPU) per job, on ``ray.init(address)``: ``"local"`` starts
  a private single-machine instance, ``"auto"`` joins the cluster of ``ray start``, or an address.
  The task runs the worker in a temporary folder on its node and returns the run folder as a
  tar archive, which the driver unpacks under the campaign folder: no shared file system needed,
  but every node needs hoverfly installed and the spec's input files at the same paths.

A worker started by either asks the kernel for SIGINT when its parent dies (Linux), so a
campaign killed outright leaves no orphan runs behind: they stop as after Ctrl-C.
"""

from __future__ import annotations

import contextlib
import io
import math
import os
import shutil
import signal
import socket
import subprocess
import sys
import tarfile
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

ENV_THREADS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")
PARENT_ENV = "HOVERFLY_CAMPAIGN_PARENT"


@dataclass(frozen=True)
class Outcome:
    """How a job's process ended: its exit status (negative: the signal that killed it; None: the executor
    lost it, ``detail`` says how) and the node it ran on."""

    name: str
    returncode: int | None
    detail: str = ""
    node: str = ""


class CampaignError(RuntimeError):
    """A campaign that cannot go on (its folder is in use or holds other runs, Ray is missing...)."""


def job_env(extra: dict[str, str]) -> dict[str, str]:
    """The environment of a job's process: this one's, BLAS at one thread, ``extra`` over it."""
    env = dict(os.environ)
    env.update({k: "1" for k in ENV_THREADS})
    env.update(extra)
    env[PARENT_ENV] = str(os.getpid())
    return env


def driver_env() -> dict[str, str]:
    """What the driver passes to every job wherever it runs: the thread settings that change results."""
    return {k: os.environ[k] for k in ("NUMBA_NUM_THREADS",) if k in os.environ}


def worker_command(run_dir: Path) -> list[str]:
    return [sys.executable, "-m", "hoverfly.campaign.worker", str(run_dir)]


def _signal_group(pid: int, sig: int) -> None:
    with contextlib.suppress(ProcessLookupError, PermissionError):
        os.killpg(pid, sig)


class LocalExecutor:
    """Up to ``workers`` jobs at a time, each a child process in a session of its own."""

    kind = "local"

    def __init__(self, workers: int) -> None:
        if workers < 1:
            raise CampaignError(f"--jobs {workers}: must be at least 1")
        self.capacity = workers
        self._procs: dict[str, tuple[subprocess.Popen[bytes], IO[bytes]]] = {}

    def describe(self) -> str:
        return f"{self.capacity} local process{'es' if self.capacity > 1 else ''}"

    def submit(self, name: str, payload: dict[str, Any], run_dir: Path, env: dict[str, str]) -> None:
        log = open(run_dir / "job.log", "wb")
        p = subprocess.Popen(
            worker_command(run_dir),
            stdout=log,
            stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL,
            env=job_env(env),
            start_new_session=True,
        )
        self._procs[name] = (p, log)

    def pid(self, name: str) -> int | None:
        entry = self._procs.get(name)
        return entry[0].pid if entry else None

    def running(self) -> int:
        return len(self._procs)

    def wait(self, timeout_s: float) -> list[Outcome]:
        """The jobs that ended, waiting up to ``timeout_s`` for one."""
        deadline = time.monotonic() + timeout_s
        while True:
            done = [n for n, (p, _) in self._procs.items() if p.poll() is not None]
            if done or time.monotonic() >= deadline or not self._procs:
                break
            time.sleep(0.05)
        out = []
        for n in done:
            p, log = self._procs.pop(n)
            _signal_group(p.pid, signal.SIGKILL)  # whatever the job left behind
            log.close()
            out.append(Outcome(n, p.returncode, node=socket.gethostname()))
        return out

    def interrupt(self) -> None:
        """Ask every running job to stop (SIGINT to its process group: the run writes its folder and ends)."""
        for p, _ in self._procs.values():
            _signal_group(p.pid, signal.SIGINT)

    def kill(self) -> None:
        for p, _ in self._procs.values():
            _signal_group(p.pid, signal.SIGKILL)

    def close(self) -> None:
        self.kill()
        for p, log in self._procs.values():
            p.wait()
            log.close()
        self._procs.clear()


def _pack(run_dir: Path) -> bytes:
    buf = io.BytesIO()
    with tarfile.open(fileobj=buf, mode="w:gz", compresslevel=1) as tar:
        tar.add(run_dir, arcname=".")
    return buf.getvalue()


def unpack(data: bytes, run_dir: Path) -> None:
    """Replace ``run_dir`` by the run folder archived in ``data`` (:func:`_pack`)."""
    shutil.rmtree(run_dir, ignore_errors=True)
    run_dir.mkdir(parents=True)
    with tarfile.open(fileobj=io.BytesIO(data), mode="r:gz") as tar:
        if hasattr(tarfile, "data_filter"):
            tar.extractall(run_dir, filter="data")
        else:  # Python < 3.12: the archive is our own worker's
            tar.extractall(run_dir)


class StopFlag:
    """A Ray actor the driver sets to stop the campaign; tasks poll it (``ray.cancel`` does not interrupt a task
    that waits on a child process)."""

    def __init__(self) -> None:
        self.stopped = False

    def set(self) -> None:
        self.stopped = True

    def get(self) -> bool:
        return self.stopped


def ray_job(payload: dict[str, Any], env: dict[str, str], stop: Any = None, grace_s: float = 20.0) -> dict[str, Any]:
    """A Ray task: run the job in a temporary folder on this node; its exit status and the folder as a tar.

    When the actor ``stop`` (:class:`StopFlag`) is set, the job gets SIGINT, as after Ctrl-C, and is killed
    if it has not ended ``grace_s`` later; its folder comes back all the same."""
    import json

    if stop is not None:
        import ray

        if ray.get(stop.get.remote()):
            return {"returncode": None, "tar": b"", "node": socket.gethostname()}
    tmp = Path(tempfile.mkdtemp(prefix="hoverfly-job-"))
    try:
        run_dir = tmp / "run"
        run_dir.mkdir()
        (run_dir / "job.json").write_text(json.dumps(payload, indent=2) + "\n")
        with open(run_dir / "job.log", "wb") as log:
            p = subprocess.Popen(
                worker_command(run_dir),
                stdout=log,
                stderr=subprocess.STDOUT,
                stdin=subprocess.DEVNULL,
                env=job_env(env),
            )
            deadline = math.inf
            next_check = time.monotonic() + 1.0
            try:
                while p.poll() is None:
                    time.sleep(0.1)
                    now = time.monotonic()
                    if stop is not None and math.isinf(deadline) and now >= next_check:
                        next_check = now + 1.0
                        if ray.get(stop.get.remote()):
                            p.send_signal(signal.SIGINT)
                            deadline = now + grace_s
                    if now > deadline:
                        p.kill()
            except KeyboardInterrupt:  # ray.cancel, where it interrupts a running task
                p.send_signal(signal.SIGINT)
                try:
                    p.wait(grace_s)
                except subprocess.TimeoutExpired:
                    p.kill()
                    p.wait()
                raise
            rc = p.returncode
        return {"returncode": rc, "tar": _pack(run_dir), "node": socket.gethostname()}
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


class RayExecutor:
    """One Ray task per job on the cluster at ``address`` ("local", "auto" or an address); at most ``workers``
    in flight (None: the cluster's CPUs)."""

    kind = "ray"

    def __init__(self, address: str, workers: int | None = None) -> None:
        try:
            import ray
        except ImportError:
            raise CampaignError("--ray needs Ray: pip install 'hoverfly[ray]' (or pip install 'ray>=2.9')") from None
        self._ray = ray
        kwargs: dict[str, Any] = {"log_to_driver": False, "include_dashboard": False}
        try:
            if address == "local":
                ray.init(address="local", num_cpus=workers or os.cpu_count() or 1, **kwargs)
            else:
                ray.init(address=address, **kwargs)
        except (ConnectionError, RuntimeError, ValueError) as e:
            raise CampaignError(f"--ray {address}: cannot connect: {str(e).splitlines()[0]}") from None
        self.address = address
        cpus = int(ray.cluster_resources().get("CPU", 1))
        self.capacity = workers or max(cpus, 1)
        self._task = ray.remote(num_cpus=1, max_retries=0)(ray_job)
        self._stop: Any = ray.remote(num_cpus=0)(StopFlag).remote()
        self._refs: dict[Any, tuple[str, Path]] = {}

    def describe(self) -> str:
        nodes = len([n for n in self._ray.nodes() if n.get("Alive")])
        cpus = int(self._ray.cluster_resources().get("CPU", 0))
        return f"Ray ({self.address}: {nodes} node{'s' if nodes != 1 else ''}, {cpus} CPUs), {self.capacity} in flight"

    def submit(self, name: str, payload: dict[str, Any], run_dir: Path, env: dict[str, str]) -> None:
        self._refs[self._task.remote(payload, env, self._stop)] = (name, run_dir)

    def pid(self, name: str) -> int | None:
        return None

    def running(self) -> int:
        return len(self._refs)

    def wait(self, timeout_s: float) -> list[Outcome]:
        if not self._refs:
            return []
        refs = list(self._refs)
        ready, _ = self._ray.wait(refs, num_returns=1, timeout=timeout_s)
        if ready:
            ready, _ = self._ray.wait(refs, num_returns=len(refs), timeout=0)
        out = []
        for ref in ready:
            name, run_dir = self._refs.pop(ref)
            try:
                res = self._ray.get(ref)
            except self._ray.exceptions.RayError as e:
                first = next((ln for ln in str(e).splitlines() if ln.strip()), type(e).__name__)
                out.append(Outcome(name, None, f"{type(e).__name__}: {first}"))
                continue
            if not res["tar"]:
                out.append(Outcome(name, None, "not started: the campaign was stopping"))
                continue
            unpack(res["tar"], run_dir)
            out.append(Outcome(name, int(res["returncode"]), node=str(res["node"])))
        return out

    def interrupt(self) -> None:
        """Every job gets SIGINT through the stop flag its task polls (a task not started yet then runs nothing)."""
        self._stop.set.remote()

    def kill(self) -> None:
        for ref in self._refs:
            self._ray.cancel(ref, force=True)

    def close(self) -> None:
        self.kill()
        self._refs.clear()
        self._ray.shutdown()


Executor = LocalExecutor | RayExecutor
