"""`sportcap convert`: any recording sportcap reads, written as the project's LiDAR MCAP.

The output is sportcap.formats.lidar_mcap's layout (a ROS 2 PointCloud2 per sweep in the sensor
frame, the poses on /tf as foxglove.FrameTransform), so Foxglove, rerun and ROS 2 tools open a
vendor pcap or a driver's bag as they open a simulated session. Every sensor needs a pose, from
the recording or --calibration, as `sportcap process` does. Stamps, per-point times, rings and
intensities are carried as read; the file is written under a temporary name and renamed when
complete.
"""

from __future__ import annotations

import os
import time
from pathlib import Path

from sportcap.atomic import check_not_inputs
from sportcap.errors import InputError
from sportcap.formats import open_log
from sportcap.formats.lidar_mcap import LidarMcapWriter
from sportcap.ingest.frames import IngestCounts, place


def convert(
    log: str | os.PathLike,
    out: str | os.PathLike,
    metadata: list[str] | None = None,
    calibration: str | os.PathLike | None = None,
    progress: bool = True,
    compression: str = "zstd",
) -> dict:
    """Write `log` as a LiDAR MCAP at `out`; returns a summary (sweeps, points, per-sensor counts,
    warnings). InputError when nothing could be read; OutputError when out is an input."""
    from tqdm import tqdm

    log, out = Path(log), Path(out)
    check_not_inputs([out], [log, calibration, *(metadata or ())])
    source = open_log(log, metadata)
    poses = place(source, calibration)
    warnings: list[str] = []
    counts = IngestCounts()
    refused: set[str] = set()
    t0 = time.perf_counter()
    meta = {"source": str(log), "source_kind": source.kind, "written_by": "sportcap convert"}
    bar = tqdm(total=source.sweep_count, unit="sweep", desc="converting", disable=not progress)
    n = points = 0
    with LidarMcapWriter(out, list(poses.values()), meta, compression=compression) as writer:
        for sweep in source.read(on_error=warnings.append):
            c = counts[sweep.sensor]
            c.sweeps_read += 1
            c.points_read += len(sweep.points)
            try:
                writer.write(sweep)
            except ValueError as e:  # a sensor without a pose, or its stamps going back
                reason = "no pose" if sweep.sensor not in poses else "stamp goes back"
                c.drop(reason)
                if (sweep.sensor, reason) not in refused:
                    refused.add((sweep.sensor, reason))
                    warnings.append(f"{log}: {e}; such sweeps are skipped")
                continue
            c.sweeps_used += 1
            n += 1
            points += len(sweep.points)
            bar.update(1)
        bar.close()
        if n == 0:  # raised inside the writer's block: it drops its temporary file, out stays as it was
            raise InputError(
                f"{log}: no sweep could be read ({source.kind}){': ' + warnings[0] if warnings else ''}"
            )
    seconds = time.perf_counter() - t0
    return {
        "log": str(log),
        "out": str(out),
        "input": source.kind,
        "sweeps": n,
        "points": points,
        "sensors": counts.to_json(),
        "seconds": round(seconds, 3),
        "sweeps_per_s": round(n / seconds, 2),
        "warnings": warnings,
    }
