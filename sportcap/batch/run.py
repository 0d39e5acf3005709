"""`sportcap batch`: the driver. Checks the manifest, skips what an earlier run finished, hands the
rest to an engine, and reports every log."""

from __future__ import annotations

import dataclasses
import fcntl
import os
import shutil
from dataclasses import dataclass
from pathlib import Path

import sportcap
from sportcap.batch import engines
from sportcap.batch.job import STATE_DIR, Job, finished, staging_dirs
from sportcap.batch.manifest import Entry, load_manifest, resolve_default
from sportcap.batch.progress import Progress
from sportcap.errors import ConfigError, OutputError

ENGINES = ("local", "ray")


@dataclass(frozen=True)
class BatchOptions:
    """`sportcap batch`'s options. config, venue: the defaults of entries that name none;
    threads: per worker (None: the cores divided among the workers, or 1 per Ray task on a
    cluster); retries: further tries of a log whose worker died."""

    out: Path
    jobs: int = 1
    engine: str = "local"
    address: str | None = None
    config: str | None = None
    venue: str | None = None
    pose: bool = True
    checkpoint: str | None = None
    threads: int | None = None
    retries: int = 2
    progress: bool = True


def pipeline_config(entry: Entry, options: BatchOptions):
    """The PipelineConfig an entry runs with: its config (else the batch's), its venue (else the
    batch's, else the config's), the batch's --no-pose and --checkpoint."""
    from sportcap.pipeline import PipelineConfig

    return PipelineConfig.load(entry.config or options.config).with_overrides(
        entry.venue or options.venue, None if options.pose else False, options.checkpoint)


def run_batch(manifest: str | os.PathLike, options: BatchOptions) -> dict:
    """Run every log of `manifest` into options.out/<name>/; returns the report (batch.json)."""
    if options.engine not in ENGINES:
        raise ConfigError(f"--engine {options.engine}: expected one of {', '.join(ENGINES)}")
    if options.jobs < 1 or options.retries < 0 or (options.threads is not None and options.threads < 1):
        raise ConfigError("--jobs and --threads must be at least 1, --retries at least 0")
    if options.address and options.engine != "ray":
        raise ConfigError("--address is for --engine ray")
    options = dataclasses.replace(options, config=resolve_default("pipeline", options.config),
                                  venue=resolve_default("venues", options.venue))
    entries = load_manifest(manifest)
    configs = {e.name: pipeline_config(e, options) for e in entries}
    missing = sorted({str(c.pose.checkpoint_path) for c in configs.values() if c.pose.enabled and not c.pose.checkpoint_path.is_file()})
    if missing:
        raise ConfigError(f"{', '.join(missing)}: no Sparkle checkpoint (pass --checkpoint PATH, or --no-pose to track without body capture)")
    on_cluster = options.engine == "ray" and options.address
    threads = options.threads or (1 if on_cluster else max(1, engines.available_cores() // options.jobs))
    out = Path(options.out).resolve()
    ahead = on_cluster or options.jobs * threads < engines.available_cores()
    jobs = [Job(e.name, str(e.log), str(out), configs[e.name], str(e.calibration) if e.calibration else None, threads, ahead)
            for e in entries]
    with _lock(out):
        for d in staging_dirs(out):  # left by a killed run; no one else writes here while we hold the lock
            shutil.rmtree(d, ignore_errors=True)
        header = {"manifest": str(Path(manifest).resolve()), "out": str(out), "engine": options.engine,
                  "address": options.address, "jobs": options.jobs, "threads": threads, "retries": options.retries,
                  "sportcap": sportcap.__version__}
        progress = Progress(out, [j.name for j in jobs], header, options.progress)
        todo = []
        for job in jobs:
            earlier = finished(job)
            if earlier is None:
                todo.append(job)
            else:
                progress.done(earlier | {"reused": True})
        try:
            if todo:
                run = engines.run_local if options.engine == "local" else engines.run_ray
                extra = {"address": options.address} if options.engine == "ray" else {}
                run(todo, options.jobs, threads, options.retries, lambda job, rec: progress.done(rec | {"reused": False}), **extra)
        finally:
            for d in staging_dirs(out):
                shutil.rmtree(d, ignore_errors=True)
            report = progress.close()
    return report


class _lock:
    """DIR/.batch/lock, held (flock) for the run: a second batch into the same folder stops at once.
    The kernel drops it when the process dies, however it dies."""

    def __init__(self, out: Path):
        self.path = out / STATE_DIR / "lock"

    def __enter__(self):
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.f = open(self.path, "a+")
        try:
            fcntl.flock(self.f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            self.f.seek(0)
            pid = self.f.read().strip() or "?"
            self.f.close()
            raise OutputError(f"{self.path.parents[1]}: another batch (pid {pid}) is writing into this folder") from None
        self.f.truncate(0)
        self.f.write(str(os.getpid()))
        self.f.flush()
        return self

    def __exit__(self, *exc):
        self.f.close()


def summary_line(report: dict) -> str:
    """The batch's last line: what happened to the logs and what was written where."""
    c = report["counts"]
    failed = [r["name"] for r in report["logs"] if r["status"] == "failed"]
    damaged = [r["name"] for r in report["logs"] if r["status"] == "damaged"]
    parts = [f"{c['done']} done"]
    parts += [f"{len(damaged)} damaged ({', '.join(damaged)})"] if damaged else []
    parts += [f"{len(failed)} failed ({', '.join(failed)})"] if failed else []
    parts += [f"{c['reused']} of them finished by an earlier run"] if c["reused"] else []
    out = report["out"]
    return (f"batch: {len(report['logs'])} logs: {', '.join(parts)}; {report['frames']} frames processed in "
            f"{report['seconds']:.1f} s; wrote {out}/<name>/ per log, {out}/batch.json and {out}/batch.csv")


def main_batch(args) -> int:
    """`sportcap batch` from its parsed arguments; exit status 1 when any log failed or is damaged."""
    import sys

    from sportcap.batch.manifest import ManifestError

    options = BatchOptions(out=args.out, jobs=args.jobs, engine=args.engine, address=args.address, config=args.config,
                           venue=args.venue, pose=not args.no_pose, checkpoint=args.checkpoint, threads=args.threads,
                           retries=args.retries, progress=not args.quiet)
    try:
        report = run_batch(args.manifest, options)
    except ManifestError as e:
        for problem in e.problems:
            print(f"sportcap batch: {problem}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print(f"sportcap batch: interrupted; the logs finished are in {args.out} (see batch.json), a rerun does the rest",
              file=sys.stderr)
        return 130
    print(summary_line(report))
    return 1 if report["counts"]["failed"] or report["counts"]["damaged"] else 0
