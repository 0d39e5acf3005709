"""Where a batch's jobs run: a process pool on this machine, or Ray tasks on a cluster.

Both call `on_done(job, record)` in the calling thread as each log finishes, in completion order,
and give a log whose worker died `retries` more tries before recording it as failed.

local: `concurrent.futures.ProcessPoolExecutor` (spawn) with `workers` processes, each with
`threads` torch / BLAS threads. A worker that dies (killed, out of memory) breaks the whole pool
(BrokenProcessPool) and the pool stops the other workers; the logs not finished are then run
again in a fresh pool. Only the log whose worker died counts a try: the stopped workers rename
their staging folders "-stopped" on their way out (job.on_terminate), the dead one cannot. The
workers die with the batch (PR_SET_PDEATHSIG), so a killed batch leaves no worker writing.

ray: each log is a Ray task (`num_cpus=threads`, `max_retries=retries`): Ray itself runs a task
again when its worker or node dies. `address` joins an existing cluster (every node must see
the logs and DIR at the same paths, and have sportcap installed); without one a local Ray is
started for the run with `workers * threads` CPUs, listening on 127.0.0.1 only.
"""

from __future__ import annotations

import multiprocessing
import os
import shutil
import signal
import tempfile
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool

from sportcap.batch.job import Job, run_job, staging_dirs

OnDone = Callable[[Job, dict], None]
_PR_SET_PDEATHSIG = 1  # linux/prctl.h


def available_cores() -> int:
    """CPU cores this process may run on (its affinity mask, which containers and taskset set)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


def lost_record(job: Job, tries: int, how: str) -> dict:
    return {"name": job.name, "log": job.log, "out": str(job.final), "status": "failed", "attempts": tries,
            "error": f"{how} {tries} time{'s' if tries > 1 else ''} while processing this log (killed, or out of memory?)"}


def run_local(jobs: list[Job], workers: int, threads: int, retries: int, on_done: OnDone) -> None:
    """The jobs on a pool of `workers` spawned processes (module docstring)."""
    tries = {job.name: 0 for job in jobs}
    pending = list(jobs)
    while pending:
        lost = []
        context = multiprocessing.get_context("spawn")
        with ProcessPoolExecutor(min(workers, len(pending)), mp_context=context, initializer=_init_worker,
                                 initargs=(threads,)) as pool:
            futures = {pool.submit(run_job, job): job for job in pending}
            try:
                for future in as_completed(futures):
                    job = futures[future]
                    try:
                        record = future.result()
                    except BrokenProcessPool:
                        lost.append(job)
                        continue
                    on_done(job, record | {"attempts": tries[job.name] + 1})
            except BaseException:  # Ctrl-C: the logs not begun are not begun at all
                pool.shutdown(wait=True, cancel_futures=True)
                raise
        pending = []
        for job in lost:  # the pool is shut down: every staging folder left is a lost try's
            left = staging_dirs(job.out_dir, job.name)
            if any(not d.name.endswith("-stopped") for d in left):
                tries[job.name] += 1
            for d in left:
                shutil.rmtree(d, ignore_errors=True)
            if tries[job.name] > retries:
                on_done(job, lost_record(job, tries[job.name], "its worker process died"))
            else:
                pending.append(job)


def _init_worker(threads: int) -> None:
    """A pool worker's start: its thread counts, its death with the batch, its SIGTERM handler."""
    for var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
        os.environ[var] = str(threads)
    try:
        import ctypes

        ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGKILL)
    except (OSError, AttributeError):  # not Linux: a killed batch's workers finish their log and exit
        pass
    from sportcap.batch.job import on_interrupt, on_terminate

    signal.signal(signal.SIGTERM, on_terminate)
    signal.signal(signal.SIGINT, on_interrupt)
    import torch

    torch.set_num_threads(threads)


def run_ray(jobs: list[Job], workers: int, threads: int, retries: int, on_done: OnDone, address: str | None = None) -> None:
    """The jobs as Ray tasks (module docstring)."""
    try:
        import ray
    except ImportError:
        from sportcap.errors import ConfigError

        raise ConfigError("--engine ray: Ray is not installed (pip install -e '.[ray]')") from None
    temp = None
    if address:
        ray.init(address=address, configure_logging=False, log_to_driver=False)
    else:
        temp = tempfile.mkdtemp(prefix="sportcap-ray-", dir="/tmp")  # short: Ray's socket paths must fit 107 bytes
        ray.init(num_cpus=workers * threads, include_dashboard=False, _temp_dir=temp, _node_ip_address="127.0.0.1",
                 configure_logging=False, log_to_driver=False)
    try:
        task = ray.remote(run_job).options(num_cpus=threads, max_retries=retries, retry_exceptions=False)
        refs = {task.remote(job): job for job in jobs}
        while refs:
            done, _ = ray.wait(list(refs), num_returns=1)
            job = refs.pop(done[0])
            try:
                record = ray.get(done[0])
            except (ray.exceptions.WorkerCrashedError, ray.exceptions.NodeDiedError, ray.exceptions.OutOfMemoryError):
                record = lost_record(job, retries + 1, "its Ray worker died")
            else:
                # a try whose worker died leaves its staging folder (a retried task cannot tell)
                record["attempts"] = 1 + sum(not d.name.startswith(f".{job.name}.tmp-old-") for d in staging_dirs(job.out_dir, job.name))
            on_done(job, record)
    finally:
        ray.shutdown()
        if temp:
            shutil.rmtree(temp, ignore_errors=True)
