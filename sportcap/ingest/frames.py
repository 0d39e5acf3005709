"""Ingest: stream a multi-LiDAR log as frames of all sensors' sweeps, in the venue frame.

Sensors are not synchronised, so a frame is a time slot of one period holding at most one sweep
of each sensor. The period is, in order: the one given (`ingest.period_ms`), the one the file's
metadata states (an Ouster lidar mode), else the median interval of the first sweeps.

Slots follow each sensor's own sweeps: a sweep goes `round(interval / period)` slots (at least
one) after its sensor's previous one, so sweeps arriving at slightly irregular periods (99.95 ms
after the previous against a 99.98 ms median) never collide in a slot, and the slot count does
not drift over a long log. A frame holds the pacing sensor's sweep (at first, the first sensor's)
and each other sensor's sweep that started in the period after it. Free-running clocks drift
apart: a sensor that has fallen a quarter period behind that window skips a slot (a gap in its
sweeps, none lost); one that has run a quarter period ahead of it cannot go back a slot without
losing a sweep, so it becomes the pacing sensor. Pairs thus stay within 1.25 periods, and edge
jitter never flips a pairing back and forth. A sweep less than half a
period after its sensor's previous one is a duplicate (the same sweep logged twice, or a sensor
faster than the period) and is dropped; one whose slot has been emitted is late and dropped.

A sensor's clock jumping back by more than a few periods (a PTP or GPS time source taking over,
a recorder restarted) is a discontinuity, not a flood of late sweeps: it is reported once, a new
segment starts, and the sensor's stamps are shifted from then on to continue one period after
its last sweep, so frames keep increasing observed times and the tracker keeps its identities.

Slots are emitted once every sensor has moved past them (or a few slots later, for a sensor that
went quiet), so memory holds a few frames however long the log. Per-sensor counts (sweeps and
points read, sweeps dropped and why, clock jumps) go to an `IngestCounts` for summary.json.
"""

from __future__ import annotations

import itertools
import os
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field

import numpy as np

from sportcap.errors import InputError
from sportcap.formats.source import LogSource
from sportcap.records import Frame, Scan, SensorFrame, SensorPose

_LAG_SLOTS = 3  # how long a slot waits for a silent sensor before it is emitted anyway
_JUMP_SLOTS = _LAG_SLOTS + 1  # a sweep further back than this (in periods) is a clock jump
_REPAIR = 0.25  # periods a sensor may drift out of its pairing window before the pairing changes
_DEFAULT_PERIOD_NS = 100_000_000  # 10 Hz when nothing tells


def to_venue(f: SensorFrame, pose: SensorPose, shift_ns: int = 0) -> Scan:
    """A sweep in the venue frame; shift_ns moves its times (a clock jump's segment shift)."""
    pts = f.points @ pose.rotation.T.astype(np.float32) + pose.translation.astype(np.float32)
    stamp = f.stamp_ns + shift_ns
    return Scan(
        f.sensor,
        stamp,
        pts.astype(np.float32),
        f.points,
        f.ring,
        stamp + f.time_offset_ns.astype(np.int64),
        f.intensity,
        f.labels,
    )


def read_calibration(path: str | os.PathLike) -> dict[str, SensorPose]:
    """Sensor poses from a calibration YAML: `sensors: {name: {translation: [x,y,z], rotation: 3x3 rows}}`."""
    import yaml

    from sportcap.config import parse_yaml, yaml_problem

    try:
        with open(path) as fh:
            doc = parse_yaml(fh.read()) or {}
    except OSError as e:
        raise InputError(f"{path}: cannot read the calibration ({e.strerror or e})") from None
    except yaml.YAMLError as e:
        raise InputError(f"{path}: not valid YAML ({yaml_problem(e)})") from None
    sensors = doc.get("sensors") if isinstance(doc, dict) else None
    if not isinstance(sensors, dict) or not sensors:
        raise InputError(
            f"{path}: no sensors in the calibration (expected sensors: {{name: {{translation, rotation}}}})"
        )
    out = {}
    for name, p in sensors.items():
        try:
            pose = SensorPose(str(name), np.asarray(p["translation"], float), np.asarray(p["rotation"], float))
        except (KeyError, TypeError, ValueError) as e:
            raise InputError(
                f"{path}: sensors.{name}: needs translation [x, y, z] and rotation (3 x 3 rows) ({e})"
            ) from None
        r = pose.rotation
        if not (
            np.isfinite(r).all()
            and np.isfinite(pose.translation).all()
            and np.allclose(r.T @ r, np.eye(3), atol=1e-4)
            and np.linalg.det(r) > 0
        ):
            raise InputError(
                f"{path}: sensors.{name}.rotation: not a rotation matrix (orthonormal, determinant +1)"
            )
        out[str(name)] = pose
    return out


def place(source: LogSource, calibration: str | os.PathLike | None = None) -> dict[str, SensorPose]:
    """Every sensor's venue pose: the calibration file's, else the recording's own (tf, metadata,
    a poses file). A sensor the recording names that neither places is an InputError naming it
    (its points would go nowhere); so is a recording with no pose at all."""
    poses = dict(source.poses)
    if calibration is not None:
        poses.update(read_calibration(calibration))
    missing = [s for s in source.sensors if s not in poses]
    if missing or not poses:
        names = f"sensor {', '.join(missing)}" if missing else "any sensor"
        where = f"neither in the file nor in {calibration}" if calibration else "none in the file's tf or metadata"
        example = missing[0] if missing else "NAME"
        raise InputError(
            f"{source.path}: no pose for {names}: {where}; pass --calibration with "
            f"sensors: {{{example}: {{translation: [x, y, z], rotation: [[1, 0, 0], [0, 1, 0], [0, 0, 1]]}}}}"
        )
    return poses


@dataclass
class SensorCounts:
    """What ingest did with one sensor's sweeps."""

    sweeps_read: int = 0
    points_read: int = 0
    sweeps_used: int = 0
    dropped: dict[str, int] = field(default_factory=dict)  # reason -> sweeps
    clock_jumps: list[dict] = field(default_factory=list)  # per jump: its stamp, and the shift from then on

    def drop(self, reason: str) -> None:
        self.dropped[reason] = self.dropped.get(reason, 0) + 1

    def to_json(self) -> dict:
        return {
            "sweeps_read": self.sweeps_read,
            "points_read": self.points_read,
            "sweeps_used": self.sweeps_used,
            "sweeps_dropped": sum(self.dropped.values()),
            "dropped_by_reason": dict(sorted(self.dropped.items())),
            "clock_jumps": self.clock_jumps,
        }


class IngestCounts(dict):
    """sensor name -> SensorCounts, filled while frames are read."""

    def __missing__(self, sensor: str) -> SensorCounts:
        c = self[sensor] = SensorCounts()
        return c

    def to_json(self) -> dict:
        return {s: c.to_json() for s, c in sorted(self.items())}


def frames(
    log: str | os.PathLike | LogSource,
    poses: dict[str, SensorPose] | None = None,
    on_error: Callable[[str], None] | None = None,
    period_ns: int | None = None,
    counts: IngestCounts | None = None,
) -> Iterator[Frame]:
    """Frames of any recording sportcap reads (a path, opened by content, or a LogSource), in time
    order (see the module docstring).

    poses: sensor poses (default: the file's); period_ns: the slot length (default: the file's
    metadata, else learned from the first sweeps); counts: filled with per-sensor counts.
    """
    from sportcap.formats import open_log

    source = log if isinstance(log, LogSource) else open_log(log)
    report = on_error or (lambda msg: None)
    yield from group(
        source.read(on_error=report),
        source.poses if poses is None else poses,
        period_ns or source.period_ns,
        lambda m: report(f"{source.path}: {m}"),
        counts,
    )


@dataclass
class _Track:
    """Where a sensor's sweeps are: its last (shifted) stamp and slot, and its clock shift."""

    stamp: int
    slot: int
    shift: int = 0


def group(
    sweeps: Iterable[SensorFrame],
    poses: dict[str, SensorPose],
    period_ns: int | None = None,
    report: Callable[[str], None] = lambda m: None,
    counts: IngestCounts | None = None,
) -> Iterator[Frame]:
    """Sweeps in log order to frames: time slots of period_ns (default: the median sweep interval
    of the first few sweeps per sensor), each with at most one sweep per sensor."""
    counts = IngestCounts() if counts is None else counts
    stream = iter(sweeps)
    head: list[SensorFrame] = []
    if period_ns is None:  # look ahead at a few sweeps to learn the rate
        for f in stream:
            head.append(f)
            if len(head) >= 4 * max(1, len(poses)) + 1:
                break
        period_ns = _period(head)
    P = int(period_ns)
    slots: dict[int, dict[str, Scan]] = {}
    tracks: dict[str, _Track] = {}
    ref: str | None = None  # the pacing sensor: the others are paired with its sweeps
    t0 = 0
    latest: dict[str, int] = {}
    emitted = -1
    last_seen = -1
    warned: set[tuple[str, str]] = set()

    def once(sensor: str, what: str, text: str) -> None:
        if (sensor, what) not in warned:
            warned.add((sensor, what))
            report(text)

    for f in itertools.chain(head, stream):
        c = counts[f.sensor]
        c.sweeps_read += 1
        c.points_read += len(f.points)
        if f.sensor not in poses:
            c.drop("no pose")
            once(
                f.sensor,
                "pose",
                f"sensor {f.sensor!r} has no pose (no /tf, metadata or calibration entry); its sweeps are skipped",
            )
            continue
        tr = tracks.get(f.sensor)
        if tr is None:
            stamp = f.stamp_ns
            if ref is None:
                ref, t0, k = f.sensor, stamp, 0
            else:
                r = tracks[ref]
                k = r.slot + int(np.floor((stamp - r.stamp) / P))
            if k <= emitted:
                k = emitted + 1  # a sensor starting late joins the next open slot
            tr = tracks[f.sensor] = _Track(stamp, k)
        else:
            stamp = f.stamp_ns + tr.shift
            dt = stamp - tr.stamp
            if dt < -_JUMP_SLOTS * P:  # the clock jumped back: a new segment continuing the old one
                shift = tr.stamp + P - f.stamp_ns  # how far back the clock went, from where it should be
                c.clock_jumps.append({"at_ns": int(f.stamp_ns), "shift_ns": int(shift)})
                once(
                    f.sensor,
                    "jump",
                    f"sensor {f.sensor}: its clock jumps back by {(shift - tr.shift) / 1e9:.3f} s "
                    f"at stamp {f.stamp_ns}; "
                    "a new segment starts, its stamps shifted to continue from the previous sweep",
                )
                tr.shift, stamp, dt = shift, tr.stamp + P, P
            if 0 <= dt < P // 2:
                c.drop("duplicate")
                once(
                    f.sensor,
                    "duplicate",
                    f"{f.sensor} has two sweeps in frame {tr.slot} (stamps {tr.stamp}, {stamp}: "
                    f"{dt / 1e6:.2f} ms apart, under half the {P / 1e6:.2f} ms period); kept the first",
                )
                continue
            if dt < 0:  # out of order, within a few periods
                k = tr.slot + _round(dt / P)
            else:
                k = tr.slot + max(1, _round(dt / P))
                if f.sensor != ref:  # clock drift: re-pair with the pacing sensor, or pace the slots
                    r = tracks[ref]
                    frac = (stamp - r.stamp) / P - (k - r.slot)  # [0, 1) while paired as at the start
                    if frac >= 1 + _REPAIR:  # slower than the pacer: skip a slot (a gap, no loss)
                        k += int(np.floor(frac))
                    elif frac < -_REPAIR:  # faster: it cannot go back a slot without a loss, so it paces
                        ref = f.sensor
            if k <= emitted:
                c.drop("late")
                once(
                    f.sensor,
                    "late",
                    f"{f.sensor} sweep at {f.stamp_ns} ns arrived after its frame was processed; skipped",
                )
                continue
            if dt > 0:
                tr.stamp, tr.slot = stamp, k
        slot = slots.setdefault(k, {})
        if f.sensor in slot:
            c.drop("duplicate")
            once(
                f.sensor,
                "duplicate",
                f"{f.sensor} has two sweeps in frame {k} (stamps {slot[f.sensor].stamp_ns}, {stamp}); "
                "kept the first",
            )
            continue
        slot[f.sensor] = to_venue(f, poses[f.sensor], tr.shift)
        c.sweeps_used += 1
        latest[f.sensor] = max(latest.get(f.sensor, k), k)
        # a slot is complete once every sensor seen so far has moved past it, or has waited long enough
        ready = max(min(latest.values()) - 1, max(latest.values()) - _LAG_SLOTS)
        for j in sorted(s for s in slots if s <= ready):
            emitted = j
            frame = _frame(j, t0, P, slots.pop(j), last_seen)
            last_seen = frame.observed_ns
            yield frame
    for j in sorted(slots):
        frame = _frame(j, t0, P, slots.pop(j), last_seen)
        last_seen = frame.observed_ns
        yield frame


def _round(x: float) -> int:
    """Nearest integer, halves up (not to even: the same rule at every slot)."""
    return int(np.floor(x + 0.5))


def _frame(k: int, t0: int, period_ns: int, scans: dict[str, Scan], after_ns: int) -> Frame:
    ordered = tuple(scans[s] for s in sorted(scans))
    mid = [int(s.time_ns[len(s.time_ns) // 2]) if len(s.time_ns) else s.stamp_ns for s in ordered]
    observed = max(int(np.mean(mid)), after_ns + 1)  # strictly increasing, as trackers need
    return Frame(int(k), int(t0 + k * period_ns), ordered, observed)


def _period(head: list[SensorFrame]) -> int:
    by: dict[str, list[int]] = {}
    for f in head:
        by.setdefault(f.sensor, []).append(f.stamp_ns)
    diffs = np.concatenate([np.diff(sorted(v)) for v in by.values() if len(v) > 1] or [np.zeros(0, np.int64)])
    diffs = diffs[diffs > 0]
    return int(np.median(diffs)) if len(diffs) else _DEFAULT_PERIOD_NS
