"""Ouster recordings: a pcap of the sensor's UDP packets with its metadata JSON, or an OSF file.

Decoding is ouster-sdk's (its pcap and OSF frame-set sources, `XYZLut` and `destagger`), for every UDP profile it
knows (LEGACY, RNG19_RFL8_SIG16_NIR16 with or without DUAL, the low-bandwidth RNG15_RFL8_NIR8)
and for current and legacy (firmware 2.0 / 2.1) metadata. A pcap's JSON is the file beside it with
the same stem (`x.pcap` -> `x.json`) unless given; an OSF carries its own.

Each sweep becomes one SensorFrame per sensor, named `os_<serial number>`:

- points: the first return of every pixel with a range, in the SENSOR frame (Ouster's sensor
  coordinate frame: the lidar-to-sensor transform applied, extrinsics not), metres, float32;
  pixels with range 0 (no return) are dropped. Second returns (DUAL profiles) are not read.
- order: the destaggered image row by row, as ouster-ros publishes it.
- ring: the image row (beam 0 is the top beam).
- intensity: SIGNAL (photons), or REFLECTIVITY where the profile has no SIGNAL (low-bandwidth).
- stamp_ns: the earliest valid column's timestamp (the sensor's clock: time since boot, or PTP /
  GPS time when the sensor was synchronised); time_offset_ns: each point's column timestamp after it.

Poses: the metadata's extrinsic where it is not the identity; the venue pose otherwise comes from
a calibration file. The period is the lidar mode's (1024x10: 100 ms).
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from sportcap.errors import InputError
from sportcap.formats.source import (
    LogSource,
    Report,
    capture_damage,
    is_identity,
    pose_from_matrix,
    reporter,
)
from sportcap.records import SensorFrame

_FIRST_VALID = 1  # bit 0 of a column's status: the column holds a measurement


def _sdk():
    try:
        from ouster.sdk import core, osf, pcap
    except ImportError as e:
        raise InputError(
            f"reading Ouster recordings needs ouster-sdk ({e}); install it with "
            "`pip install --no-deps ouster-sdk==1.0.1` (see pyproject.toml)"
        ) from None
    return core, pcap, osf


def _source(path: str, metadata: list[str] | None):
    """The SDK's frame-set source of a pcap (with its JSONs) or, metadata None, an OSF. Its classes
    rather than open_source, which picks the reader by file extension where we go by content."""
    _core, pcap, osf = _sdk()
    return pcap.PcapFrameSetSource(path, meta=metadata) if metadata else osf.OsfFrameSetSource(path)


def metadata_beside(path: str | os.PathLike) -> Path | None:
    """The metadata JSON a pcap is saved with: same folder, same stem, .json."""
    p = Path(path).with_suffix(".json")
    return p if p.is_file() else None


def _check_json(path: Path) -> None:
    try:
        doc = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, ValueError) as e:
        raise InputError(f"{path}: not a readable Ouster metadata JSON ({e})") from None
    if not isinstance(doc, dict) or not (
        {"sensor_info", "beam_intrinsics", "lidar_mode", "config_params"} & set(doc)
    ):
        raise InputError(
            f"{path}: a JSON file, but not Ouster sensor metadata (no sensor_info, lidar_mode or config_params)"
        )


def _info(path: Path):
    try:
        return _sdk()[0].SensorInfo(path.read_text())
    except (RuntimeError, ValueError) as e:
        raise InputError(f"{path}: not usable Ouster metadata ({' '.join(str(e).split())})") from None


class _Tables:
    """Per-sensor lookup tables, computed once: pixel order, rings, ray directions and offsets.

    The tables are in the published (destaggered) pixel order; np.take gathers from them (several
    times faster than fancy indexing on 100k-row arrays). float32 directions keep 6 um at 100 m.
    """

    def __init__(self, core, info):
        h, w = info.format.pixels_per_column, info.format.columns_per_frame
        lut = core.XYZLut(info, use_extrinsics=False)
        # destagger of the pixel indices: for each pixel of the published image, its raw index
        self.order = core.destagger(info, np.arange(h * w, dtype=np.uint32).reshape(h, w)).ravel().astype(np.intp)
        self.ring = (self.order // w).astype(np.uint16)
        self.column = self.order % w
        # xyz = direction * range + offset, direction already in metres per range unit (mm)
        self.direction = np.take(np.asarray(lut.direction, np.float32).reshape(h * w, 3), self.order, axis=0)
        self.offset = np.take(np.asarray(lut.offset, np.float32).reshape(h * w, 3), self.order, axis=0)


def _frame(core, sensor: str, scan, t: _Tables) -> SensorFrame | None:
    ts = np.asarray(scan.timestamp, np.int64)
    valid_cols = ((np.asarray(scan.status) & _FIRST_VALID) != 0) & (ts > 0)
    if not valid_cols.any():
        return None
    stamp = int(ts[valid_cols].min())
    rng = np.take(scan.field(core.ChanField.RANGE).ravel(), t.order)
    keep = np.flatnonzero(rng)
    xyz = np.take(t.direction, keep, axis=0)
    xyz *= np.take(rng, keep).astype(np.float32)[:, None]
    xyz += np.take(t.offset, keep, axis=0)
    name = core.ChanField.SIGNAL if scan.has_field(core.ChanField.SIGNAL) else core.ChanField.REFLECTIVITY
    intensity = np.take(scan.field(name).ravel(), np.take(t.order, keep)).astype(np.float32)
    offsets = np.take(np.clip(ts - stamp, 0, None).astype(np.uint32), np.take(t.column, keep))
    return SensorFrame(sensor, stamp, xyz, intensity, offsets, np.take(t.ring, keep))


def sweeps(path: str, metadata: list[str] | None, on_error: Report | None = None) -> Iterator[SensorFrame]:
    """Stream the sweeps of an Ouster pcap (with its metadata JSONs) or OSF, in file order."""
    core = _sdk()[0]
    report = reporter(path, on_error)
    try:
        src = _source(path, metadata)
    except (RuntimeError, ValueError) as e:
        raise InputError(f"{path}: ouster-sdk cannot open it ({' '.join(str(e).split())})") from None
    infos = list(src.sensor_info)
    names = [f"os_{info.sn}" for info in infos]
    tables = [_Tables(core, info) for info in infos]
    n = 0
    try:
        for scans in src:
            for i, scan in enumerate(scans):
                if scan is None:
                    continue
                frame = _frame(core, names[i], scan, tables[i])
                if frame is not None:
                    n += 1
                    yield frame
    except RuntimeError as e:  # the SDK's error for a damaged or cut pcap / OSF
        report("truncated", f"truncated after {n} sweeps ({e})")
    finally:
        src.close()
    damage = capture_damage(path) if metadata else None
    if damage:
        report("truncated", damage)
    if n == 0:
        report(
            "no_sweeps",
            "no Ouster sweep decoded: do the packets match the metadata (serial number, UDP profile, ports)?",
        )


def open_log(path: str | os.PathLike, metadata: list[str] | None = None, osf: bool = False) -> LogSource:
    """An Ouster pcap (its JSON beside it unless `metadata` names it) or OSF (osf=True)."""
    path = os.fspath(path)
    if osf:
        metadata = None
    else:
        metadata = [os.fspath(m) for m in metadata] if metadata else None
        if not metadata:
            beside = metadata_beside(path)
            if beside is None:
                raise InputError(
                    f"{path}: an Ouster pcap needs its metadata JSON: none at {Path(path).with_suffix('.json')}; "
                    "pass --metadata PATH"
                )
            metadata = [os.fspath(beside)]
        for m in metadata:
            _check_json(Path(m))
    if metadata:  # the JSON alone tells the sensors (the SDK's LUT is built when reading)
        infos = [_info(Path(m)) for m in metadata]
    else:
        try:
            src = _source(path, None)
        except (RuntimeError, ValueError) as e:
            raise InputError(f"{path}: ouster-sdk cannot open it ({' '.join(str(e).split())})") from None
        infos = list(src.sensor_info)
        src.close()
    names = tuple(f"os_{info.sn}" for info in infos)
    poses = {}
    for name, info in zip(names, infos):
        pose = pose_from_matrix(name, np.asarray(info.sensor_to_body))
        if not is_identity(pose):
            poses[name] = pose
    fps = {info.format.fps for info in infos}
    period = round(1e9 / fps.pop()) if len(fps) == 1 and 0 not in fps else None
    return LogSource(
        path,
        "Ouster OSF" if osf else "Ouster pcap",
        lambda on_error: sweeps(path, metadata, on_error),
        names,
        poses,
        period,
        None,
    )
