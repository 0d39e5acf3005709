"""Ingest: stream a multi-LiDAR log as frames of all sensors' sweeps, in the venue frame.

Sensors are not synchronised, so a frame is a time slot of one nominal period (from the log's own
stamps) holding each sensor's sweep that started in it. Slots are emitted once every sensor has
moved past them (or a few slots later, for a sensor that went quiet), so memory holds a couple of
frames however long the log. Duplicated sweeps, sweeps older than an emitted slot and gaps are
reported, not fatal.
"""

from __future__ import annotations

import itertools
import os
from collections.abc import Callable, Iterable, Iterator

import numpy as np

from sportcap.formats import lidar_mcap
from sportcap.records import Frame, Scan, SensorFrame, SensorPose

_LAG_SLOTS = 3  # how long a slot waits for a silent sensor before it is emitted anyway


def to_venue(f: SensorFrame, pose: SensorPose) -> Scan:
    pts = f.points @ pose.rotation.T.astype(np.float32) + pose.translation.astype(np.float32)
    return Scan(
        f.sensor, f.stamp_ns, pts.astype(np.float32), f.points, f.ring,
        f.stamp_ns + f.time_offset_ns.astype(np.int64), f.intensity, f.labels,
    )


def read_calibration(path: str | os.PathLike) -> dict[str, SensorPose]:
    """Sensor poses from a calibration YAML: `sensors: {name: {translation: [x,y,z], rotation: 3x3 rows}}`."""
    import yaml

    with open(path) as fh:
        doc = yaml.safe_load(fh) or {}
    out = {}
    for name, p in (doc.get("sensors") or {}).items():
        try:
            out[name] = SensorPose(name, np.asarray(p["translation"], float), np.asarray(p["rotation"], float))
        except (KeyError, TypeError, ValueError) as e:
            raise ValueError(f"{path}: sensors.{name}: needs translation [x, y, z] and rotation (3 x 3 rows) ({e})") from None
    if not out:
        raise ValueError(f"{path}: no sensors in the calibration")
    return out


def frames(
    path: str | os.PathLike,
    poses: dict[str, SensorPose] | None = None,
    on_error: Callable[[str], None] | None = None,
    period_ns: int | None = None,
) -> Iterator[Frame]:
    """Frames of a LiDAR MCAP in time order (see the module docstring).

    poses: sensor poses (default: the log's /tf or metadata); period_ns: the slot length (default:
    learned from the first sweeps).
    """
    path = os.fspath(path)
    report = on_error or (lambda msg: None)
    if poses is None:
        poses = lidar_mcap.read_poses(path)
    yield from group(lidar_mcap.read(path, on_error=report), poses, period_ns, lambda m: report(f"{path}: {m}"))


def group(
    sweeps: Iterable[SensorFrame], poses: dict[str, SensorPose], period_ns: int | None = None, report: Callable[[str], None] = lambda m: None
) -> Iterator[Frame]:
    """Sweeps in log order to frames: time slots of period_ns (default: the median sweep interval
    of the first few sweeps per sensor), each with at most one sweep per sensor."""
    stream = iter(sweeps)
    head: list[SensorFrame] = []
    if period_ns is None:  # look ahead at a few sweeps to learn the rate
        for f in stream:
            head.append(f)
            if len(head) >= 4 * max(1, len(poses)) + 1:
                break
        period_ns = _period(head)
    slots: dict[int, dict[str, Scan]] = {}
    latest: dict[str, int] = {}
    t0 = None
    emitted = -1
    last_seen = -1
    unknown: set[str] = set()
    for f in itertools.chain(head, stream):
        if f.sensor not in poses:
            if f.sensor not in unknown:
                unknown.add(f.sensor)
                report(f"sensor {f.sensor!r} has no pose (no /tf, metadata or calibration entry); its sweeps are skipped")
            continue
        t0 = f.stamp_ns if t0 is None else t0
        k = (f.stamp_ns - t0) // period_ns
        if k <= emitted:
            report(f"{f.sensor} sweep at {f.stamp_ns} ns arrived after its frame was processed; skipped")
            continue
        slot = slots.setdefault(k, {})
        if f.sensor in slot:
            report(f"{f.sensor} has two sweeps in frame {k} (stamps {slot[f.sensor].stamp_ns}, {f.stamp_ns}); kept the first")
            continue
        slot[f.sensor] = to_venue(f, poses[f.sensor])
        latest[f.sensor] = max(latest.get(f.sensor, k), k)
        # a slot is complete once every sensor seen so far has moved past it, or has waited long enough
        ready = max(min(latest.values()) - 1, k - _LAG_SLOTS)
        for j in sorted(s for s in slots if s <= ready):
            emitted = j
            frame = _frame(j, t0, period_ns, slots.pop(j), last_seen)
            last_seen = frame.observed_ns
            yield frame
    for j in sorted(slots):
        frame = _frame(j, t0, period_ns, slots.pop(j), last_seen)
        last_seen = frame.observed_ns
        yield frame


def _frame(k: int, t0: int, period_ns: int, scans: dict[str, Scan], after_ns: int) -> Frame:
    ordered = tuple(scans[s] for s in sorted(scans))
    mid = [int(s.time_ns[len(s.time_ns) // 2]) if len(s.time_ns) else s.stamp_ns for s in ordered]
    observed = max(int(np.mean(mid)), after_ns + 1)  # strictly increasing, as trackers need
    return Frame(int(k), int(t0 + k * period_ns), ordered, observed)


def _period(head: list[SensorFrame]) -> int:
    by: dict[str, list[int]] = {}
    for f in head:
        by.setdefault(f.sensor, []).append(f.stamp_ns)
    diffs = np.concatenate([np.diff(sorted(v)) for v in by.values() if len(v) > 1] or [np.array([100_000_000])])  # 10 Hz if unknown
    diffs = diffs[diffs > 0]
    return int(np.median(diffs)) if len(diffs) else 100_000_000
