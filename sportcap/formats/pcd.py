"""PCD point clouds: one .pcd file (one sweep) or a folder of per-frame .pcd files, through pypcd4.

Any PCD encoding pypcd4 reads (ascii, binary, binary_compressed) and any fields; the fields are
taken by the drivers' names (sportcap.formats.source.columns_frame): x y z, intensity, the
point's time (t, time_stamp, time, timestamp, offset_time) and beam (ring, channel, line). The
Autoware nebula driver's PCDs (x y z intensity return_type channel azimuth elevation distance
time_stamp) read with their channel as the ring and time_stamp (ns) as the point time.

Frames are in file-name order (the number in the name, numerically). A frame's stamp is, in
order of preference: the poses file's timestamp for its frame number; the number in its file
name when that is a time (19 digits: ns since the epoch, as nebula names them; or seconds with
a fraction, `1673400472.138.pcd`); else its index times the period (100 ms unless given).

Poses, in order of preference: a poses file (`--metadata PATH`, or `lidar_trajectory.txt` in the
folder or its parent, SLOPER4D's layout: each line `frame X Y Z qx qy qz qw timestamp`), whose
frames hold points in the WORLD frame (SLOPER4D's lidar_frames_rot): each frame is brought back
to the sensor frame with its own pose, and the first pose is the sensor's (sportcap's sensors
are fixed; how far the poses move is reported); else the PCD's VIEWPOINT where it is not the
identity. The sensor is named after the files' name prefix (`vlp16_1673400472138016708.pcd` ->
`vlp16`), else the folder's name.
"""

from __future__ import annotations

import os
import re
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from sportcap.errors import InputError
from sportcap.formats.source import (
    LogSource,
    Report,
    columns_frame,
    pose_from_quaternion,
    reporter,
    sensor_name,
)
from sportcap.records import SensorFrame, SensorPose

TRAJECTORY = "lidar_trajectory.txt"
_NUMBER = re.compile(r"(\d+(?:\.\d+)?)")
_TRAILING_NUMBER = re.compile(r"[_\-. ]*\d+(?:\.\d+)?$")
_DEFAULT_PERIOD_NS = 100_000_000
_MOVES_M, _MOVES_DEG = 0.05, 1.0  # poses moving more than this are reported


def _number(path: Path) -> float | None:
    m = _NUMBER.findall(path.stem)
    return float(m[-1]) if m else None


def _stamp_from_name(path: Path) -> int | None:
    m = _NUMBER.findall(path.stem)
    if not m:
        return None
    text = m[-1]
    if "." in text and float(text) > 1e8:
        return round(float(text) * 1e9)
    if len(text) == 19:
        return int(text)
    return None


def files(path: Path) -> list[Path]:
    """The frames of a PCD folder (or the one file), in file-name number order."""
    if path.is_file():
        return [path]
    found = [p for p in path.iterdir() if p.suffix.lower() == ".pcd" and p.is_file()]
    return sorted(found, key=lambda p: (_number(p) is None, _number(p) or 0.0, p.name))


def find_trajectory(path: Path) -> Path | None:
    folder = path if path.is_dir() else path.parent
    for p in (folder / TRAJECTORY, folder.parent / TRAJECTORY):
        if p.is_file():
            return p
    return None


def read_trajectory(path: Path) -> dict[int, tuple[np.ndarray, np.ndarray, float]]:
    """frame number -> (translation (3,), quaternion xyzw (4,), timestamp s) of a SLOPER4D
    trajectory (`frame X Y Z qx qy qz qw timestamp` per line; '#' comments)."""
    try:
        rows = np.loadtxt(path, comments="#", ndmin=2)
    except (OSError, ValueError) as e:
        raise InputError(f"{path}: not a poses file of 'frame X Y Z qx qy qz qw timestamp' lines ({e})") from None
    if rows.shape[1] != 9 or not np.isfinite(rows).all():
        raise InputError(
            f"{path}: expected 9 numbers a line (frame X Y Z qx qy qz qw timestamp), got {rows.shape[1]}"
        )
    return {int(r[0]): (r[1:4], r[4:8], float(r[8])) for r in rows}


def _name(frames: list[Path], path: Path) -> str:
    prefix = os.path.commonprefix([_TRAILING_NUMBER.sub("", p.stem) for p in frames]).strip("_-. ")
    return sensor_name(prefix or (path.name if path.is_dir() else path.stem))


def _read_pcd(path: Path):
    from pypcd4 import PointCloud

    try:
        return PointCloud.from_path(path)
    except (ValueError, KeyError, IndexError, TypeError, OSError, EOFError) as e:
        if hasattr(e, "errors"):  # pydantic's validation of the header: name the fields
            why = "its header lacks or mangles " + ", ".join(".".join(map(str, d["loc"])) for d in e.errors())
        else:
            why = " ".join(str(e).split())
        raise InputError(f"{path}: not a readable PCD file ({why})") from None


def _viewpoint(sensor: str, pc) -> SensorPose | None:
    vp = tuple(pc.metadata.viewpoint)  # tx ty tz qw qx qy qz
    if vp == (0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0):
        return None
    return pose_from_quaternion(sensor, vp[:3], (vp[4], vp[5], vp[6], vp[3]))


def _motion(trajectory: dict) -> tuple[float, float]:
    """How far (m) and how much (degrees) the trajectory's poses stray from the first."""
    from scipy.spatial.transform import Rotation

    poses = list(trajectory.values())
    t = np.array([p[0] for p in poses])
    r = Rotation.from_quat(np.array([p[1] for p in poses]))
    return float(np.linalg.norm(t - t[0], axis=1).max()), float(np.degrees((r[0].inv() * r).magnitude()).max())


def sweeps(
    path: Path, trajectory_path: Path | None, period_ns: int, on_error: Report | None = None
) -> Iterator[SensorFrame]:
    """Stream the frames of a PCD file or folder (see the module docstring)."""
    from scipy.spatial.transform import Rotation

    report = reporter(os.fspath(path), on_error)
    frames = files(path)
    name = _name(frames, path)
    trajectory = read_trajectory(trajectory_path) if trajectory_path else {}
    unstamped = 0
    for i, f in enumerate(frames):
        try:
            pc = _read_pcd(f)
        except InputError as e:
            report("undecodable", f"{f.name}: skipped ({str(e).split(': ', 1)[-1]})")
            continue
        data = pc.pc_data
        cols = {k: data[k] for k in data.dtype.names}
        number = _number(f)
        pose = trajectory.get(int(number)) if number is not None and trajectory else None
        if pose is not None:
            stamp = round(pose[2] * 1e9)
        else:
            stamp = _stamp_from_name(f)
            if stamp is None:
                unstamped += 1
                stamp = i * period_ns
        if pose is not None and {"x", "y", "z"} <= set(cols):  # world -> this frame's sensor frame
            xyz = np.stack([cols[c] for c in "xyz"], axis=1).astype(np.float64)
            local = Rotation.from_quat(pose[1]).inv().apply(xyz - pose[0])
            cols.update(x=local[:, 0], y=local[:, 1], z=local[:, 2])
        elif trajectory:
            report("no_pose", f"{f.name}: no pose in {trajectory_path.name} for frame {number}; skipped")
            continue
        try:
            yield columns_frame(name, stamp, cols)
        except ValueError as e:
            report("undecodable", f"{f.name}: skipped ({e})")
    if unstamped:
        report(
            "unstamped",
            f"{unstamped} of {len(frames)} frames have no time in their name or a poses file; "
            f"spaced at {period_ns / 1e6:g} ms",
        )


def open_log(
    path: str | os.PathLike, metadata: list[str] | None = None, period_ns: int | None = None
) -> LogSource:
    """A PCD file or folder; metadata: [a poses file] (default: a lidar_trajectory.txt found)."""
    path = Path(path)
    frames = files(path)
    if not frames:
        raise InputError(f"{path}: a folder without .pcd files")
    name = _name(frames, path)
    trajectory_path = Path(metadata[0]) if metadata else find_trajectory(path)
    poses: dict[str, SensorPose] = {}
    notes = []
    if trajectory_path is not None:
        trajectory = read_trajectory(trajectory_path)
        first = trajectory[min(trajectory)]
        poses[name] = pose_from_quaternion(name, first[0], first[1])
        moved, turned = _motion(trajectory)
        if moved > _MOVES_M or turned > _MOVES_DEG:
            notes.append(
                f"the poses in {trajectory_path.name} move the sensor by up to {moved:.2f} m "
                f"and {turned:.1f} degrees; "
                "sportcap places every frame with the first pose"
            )
    else:
        vp = _viewpoint(name, _read_pcd(frames[0]))
        if vp is not None:
            poses[name] = vp
    period = period_ns or _DEFAULT_PERIOD_NS
    kind = "PCD file" if path.is_file() else f"PCD folder ({len(frames)} frames)"

    def reader(on_error):
        for note in notes:
            reporter(os.fspath(path), on_error)("moving_poses", note)
        yield from sweeps(path, trajectory_path, period, on_error)

    return LogSource(os.fspath(path), kind, reader, (name,), poses, None, len(frames))
