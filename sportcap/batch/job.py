"""One log of a batch, as a worker runs it: process into a staging folder, then rename it into place.

`run_job` is what both engines run (a ProcessPoolExecutor worker or a Ray task). The log is
processed by `sportcap.pipeline.process` into `DIR/.<name>.tmp-<host>-<pid>/`; only when it has
finished is that folder renamed to `DIR/<name>/`, so an output folder is always complete, and a
worker killed mid-log leaves only its staging folder (removed by the next run). Then the log's
record, with the key it was run under, goes to `DIR/.batch/<name>.json`; a later run skips the
log while that key still holds (`finished`).

The key: the SHA-256 of the log's bytes, of the calibration file's, of the pipeline config as
run (every field, after the batch's and the entry's overrides), of the venue file and of the
pose checkpoint (when pose runs), and the sportcap version. The record also holds the SHA-256 of
the folder's summary.json, which binds it to that folder: a folder replaced by any other run no
longer matches, and is run again.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import shutil
import socket
import time
import traceback
from dataclasses import dataclass
from pathlib import Path

import sportcap
from sportcap.atomic import atomic_path
from sportcap.errors import InputError, SportcapError

STATE_DIR = ".batch"  # DIR/.batch/<name>.json: each finished log's record and key
_BLOCK = 1 << 20


@dataclass(frozen=True)
class Job:
    """What a worker needs for one log: config is the PipelineConfig as it will run."""

    name: str
    log: str
    out_dir: str
    config: object
    calibration: str | None = None
    threads: int = 1
    # the log decoded in a thread beside the pipeline (ingest.read_ahead): off when the workers
    # already fill the cores, where that thread only competes with them. The outputs are the same
    # either way, so it is not part of the key.
    read_ahead: bool = True

    @property
    def final(self) -> Path:
        return Path(self.out_dir) / self.name

    @property
    def state(self) -> Path:
        return Path(self.out_dir) / STATE_DIR / f"{self.name}.json"


def staging_dirs(out_dir: str | os.PathLike, name: str | None = None) -> list[Path]:
    """Staging folders of killed workers (and of the one writing now) in out_dir, for `name` or all."""
    return sorted(Path(out_dir).glob(f".{name or '*'}.tmp-*"))


def sha256(path: str | os.PathLike) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        while block := f.read(_BLOCK):
            h.update(block)
    return h.hexdigest()


def job_key(job: Job, log_sha256: str | None = None) -> dict:
    """The key a finished log is skipped by (module docstring); log_sha256: the log's, if known."""
    from sportcap.config import find_config

    cfg = job.config
    config_json = json.dumps(dataclasses.asdict(cfg), sort_keys=True, default=str)
    key = {
        "log_sha256": log_sha256 or sha256(job.log),
        "calibration_sha256": sha256(job.calibration) if job.calibration else None,
        "config_sha256": hashlib.sha256(config_json.encode()).hexdigest(),
        "venue_sha256": sha256(find_config("venues", cfg.venue)),
        "checkpoint_sha256": sha256(cfg.pose.checkpoint_path) if cfg.pose.enabled and cfg.pose.checkpoint_path.is_file() else None,
        "sportcap": sportcap.__version__,
    }
    return key


def finished(job: Job) -> dict | None:
    """The record of an earlier run of this log still valid under the same key, else None.

    The log's hash is reused from the record while the log's size and modification time are the
    ones it was hashed at (as git's index does), so a rerun over a season does not read every log
    again; anything else is hashed afresh."""
    try:
        state = json.loads(job.state.read_text())
        summary = job.final / "summary.json"
        if state["summary_sha256"] != sha256(summary):
            return None
        outputs = json.loads(summary.read_text())["outputs"]
    except (OSError, ValueError, KeyError, TypeError):
        return None
    if not all((job.final / name).is_file() for name in outputs):
        return None
    st = os.stat(job.log)
    known = state["key"]["log_sha256"] if state.get("log_stat") == [st.st_size, st.st_mtime_ns] else None
    return state["record"] if job_key(job, known) == state["key"] else None


def run_job(job: Job) -> dict:
    """Process one log into DIR/<name>/ (module docstring); returns its record. A log that cannot
    be processed is a "failed" record with the error, never an exception, so the batch goes on."""
    from sportcap.allocator import keep_freed_memory

    keep_freed_memory()
    _set_threads(job.threads)
    started = time.time()
    worker = f"{socket.gethostname()}:{os.getpid()}"
    record = {"name": job.name, "log": job.log, "out": str(job.final), "worker": worker, "started_at": round(started, 3)}
    if _INTERRUPTED:
        return record | {"status": "failed", "error": "the batch was interrupted before this log began", "seconds": 0.0}
    staging = Path(job.out_dir) / f".{job.name}.tmp-{socket.gethostname()}-{os.getpid()}"
    global _STAGING
    _STAGING = staging
    try:
        shutil.rmtree(staging, ignore_errors=True)
        staging.mkdir(parents=True)
        st = os.stat(job.log)
        key = job_key(job)
        summary = _process(job, staging)
        if summary.get("interrupted"):  # stopped by a signal: part of the log, never a finished result
            raise InputError(f"{job.log}: interrupted ({summary['interrupted']}) after {summary['frames']} frames")
        record.update(status="damaged" if summary["damaged"] else "done", error=None, **_from_summary(summary))
        record.update(seconds=round(time.time() - started, 3), peak_rss_mb=_peak_rss_mb())
        _commit(staging, job.final)
        state = {"key": key, "log_stat": [st.st_size, st.st_mtime_ns], "summary_sha256": sha256(job.final / "summary.json"),
                 "record": record}
        with atomic_path(job.state) as tmp:
            tmp.write_text(json.dumps(state, indent=1))
    except Exception as e:  # noqa: BLE001 - any failure of one log is that log's, reported by name
        expected = isinstance(e, (SportcapError, ValueError, OSError))
        record.update(status="failed", error=str(e).splitlines()[0] if expected and str(e) else f"{type(e).__name__}: {e}",
                      seconds=round(time.time() - started, 3))
        if not expected:
            record["traceback"] = traceback.format_exc()
    finally:
        _STAGING = None
        shutil.rmtree(staging, ignore_errors=True)
    return record


def _process(job: Job, staging: Path) -> dict:
    from sportcap.pipeline import process

    cfg = job.config
    if not job.read_ahead:
        cfg = dataclasses.replace(cfg, ingest=dataclasses.replace(cfg.ingest, read_ahead=0))
    return process(job.log, staging, cfg, calibration=job.calibration, progress=False)


def _from_summary(s: dict) -> dict:
    return {"frames": s["frames"], "tracks": s["tracks"], "process_seconds": s["seconds"], "frames_per_s": s["frames_per_s"],
            "warnings": s["warnings"], "outputs": s["outputs"]}


def _commit(staging: Path, final: Path) -> None:
    """Rename the finished staging folder to `final`; an older folder there is moved aside first
    (a directory cannot be renamed over a non-empty one) and removed after."""
    old = final.with_name(f".{final.name}.tmp-old-{os.getpid()}")
    if final.exists():
        os.replace(final, old)
    os.replace(staging, final)
    shutil.rmtree(old, ignore_errors=True)


def _set_threads(n: int) -> None:
    import torch

    if torch.get_num_threads() != n:
        torch.set_num_threads(n)


def _peak_rss_mb() -> float:
    import resource

    return round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1)  # kB on Linux


_STAGING: Path | None = None  # the staging folder of the log this process is running, for on_terminate
_INTERRUPTED = False  # a pool worker had SIGINT: it runs no further log


def on_terminate(signum, frame) -> None:
    """SIGTERM in a pool worker: the executor stops the healthy workers when another died. The
    staging folder is renamed "-stopped", telling the batch this log was not the one that killed
    its worker (so it is run again without counting an attempt); then the process exits."""
    if _STAGING is not None and _STAGING.exists():
        try:
            os.replace(_STAGING, _STAGING.with_name(_STAGING.name + "-stopped"))
        except OSError:
            pass
    os._exit(128 + signum)


def on_interrupt(signum, frame) -> None:
    """SIGINT (Ctrl-C) in a pool worker: stop the log now, writing nothing of it (the batch runs
    it again next time), and run no other; not process()'s own handling, which would write the
    frames done so far as a result marked interrupted."""
    global _INTERRUPTED
    _INTERRUPTED = True
    raise KeyboardInterrupt
