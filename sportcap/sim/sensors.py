"""LiDAR sensor models, their scan patterns, and rigs of posed sensors read from YAML.

Sensor frame: x forward, y left, z up (ROS REP-103). A sensor's pose maps it to the venue frame:
p_venue = rotation @ p_sensor + position, rotation = Rz(yaw) Ry(pitch) Rx(roll), so a positive
pitch tilts the x axis down towards the ground.

Spinning sensors fire every beam once per column; columns sweep clockwise seen from above (as
Ouster and Velodyne units turn) starting at +x, evenly in time over one revolution. Per-beam
azimuth offsets (Ouster's beam_azimuth_angles, Velodyne's firing sequence) are ignored: each
column's beams share one azimuth and one timestamp. Ring r is elevations_deg[r] (Ouster: ring 0 is
the top beam; VLP-16: ring 0 is the bottom beam, as their drivers number them).

The Livox-like pattern is a rosette from a pair of counter-rotating Risley prisms with
incommensurate speeds, continued across sweeps so that coverage grows with time; six emitters
(rings 0-5, like the Avia's six lines) fire in turn, offset from each other across the field of view.
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass, replace

import numpy as np

from sportcap.config import (
    Choice,
    ListOf,
    Number,
    Optional,
    display_path,
    error,
    find_config,
    load_yaml,
)

LIVOX_FOV_DEG = 70.4  # circular field of view of the Avia's non-repetitive mode
LIVOX_LINES = 6
_LIVOX_LINE_SPACING_DEG = 0.3
# Prism speeds (revolutions per second); irrational ratio so the rosette never closes.
_PRISM_HZ = (100 * np.sqrt(5.37), 100 * np.sqrt(3.97))


@dataclass(frozen=True)
class SensorSpec:
    """Intrinsic model of a LiDAR.

    elevations_deg: (R,) beam elevations of a spinning sensor (empty for livox).
    columns: azimuth steps per revolution (spinning; 0 for livox).
    points_per_frame: shots per sweep (livox only; 0 for spinning).
    range_noise_m: 1-sigma range noise; dropout: probability that a return is lost.
    """

    model: str
    pattern: str
    elevations_deg: np.ndarray
    columns: int
    rate_hz: float
    min_range_m: float
    max_range_m: float
    range_noise_m: float
    dropout: float
    points_per_frame: int = 0

    @property
    def period_ns(self) -> int:
        """Duration of one sweep in nanoseconds."""
        return round(1e9 / self.rate_hz)

    @property
    def points_per_sweep(self) -> int:
        """Number of rays in one sweep (R * columns for spinning sensors)."""
        return self.points_per_frame if self.pattern == "livox" else len(self.elevations_deg) * self.columns


@dataclass(frozen=True)
class Sensor:
    """A posed sensor: `name` is its topic and frame id; position (3,) and rotation (3, 3) sensor ->
    venue; sweep k starts at phase_ns + k * spec.period_ns (sensors are not synchronised)."""

    name: str
    spec: SensorSpec
    position: np.ndarray
    rotation: np.ndarray
    phase_ns: int

    def sweep_start_ns(self, sweep_index: int) -> int:
        return self.phase_ns + sweep_index * self.spec.period_ns

    def venue_directions(self, pattern: Pattern) -> np.ndarray:
        """(N, 3) float32 ray directions of `pattern` in the venue frame (rays start at `position`)."""
        return (pattern.directions @ self.rotation.T).astype(np.float32)


@dataclass(frozen=True)
class Pattern:
    """One sweep's rays in the sensor frame, in firing order.

    directions (N, 3) float32 unit vectors; time_offset_ns (N,) int64 from the sweep start;
    ring (N,) uint16 beam / emitter; column (N,) uint32 azimuth step (livox: shot index on its ring).
    """

    directions: np.ndarray
    time_offset_ns: np.ndarray
    ring: np.ndarray
    column: np.ndarray


def presets() -> dict[str, SensorSpec]:
    """The shipped sensor models by name. Noise and dropout are simulation defaults, not datasheet values."""
    os1_128 = np.linspace(22.5, -22.5, 128)  # 45 degrees, evenly spaced, top beam first
    os1_64 = np.linspace(22.5, -22.5, 64)
    out = {}
    for beams, elev in ((128, os1_128), (64, os1_64)):
        for cols in (1024, 2048):
            name = f"os1-{beams}-{cols}"
            out[name] = SensorSpec(name, "spinning", _ro(elev), cols, 10.0, 0.3, 120.0, 0.02, 0.01)
    out["vlp-16"] = SensorSpec("vlp-16", "spinning", _ro(np.arange(-15.0, 15.1, 2.0)), 1800, 10.0, 0.5, 100.0,
                               0.03, 0.01)
    out["livox-avia-like"] = SensorSpec("livox-avia-like", "livox", _ro(np.zeros(0)), 0, 10.0, 1.0, 190.0, 0.02,
                                        0.01, points_per_frame=24000)
    return out


def scan_pattern(spec: SensorSpec, sweep_index: int) -> Pattern:
    """The rays of sweep `sweep_index` (spinning patterns are the same every sweep)."""
    if spec.pattern == "spinning":
        return _spinning(spec)
    return _livox(spec, sweep_index)


def _spinning(spec: SensorSpec) -> Pattern:
    R, C = len(spec.elevations_deg), spec.columns
    col = np.repeat(np.arange(C, dtype=np.int64), R)
    ring = np.tile(np.arange(R), C)
    az = -2 * np.pi * col / C
    el = np.radians(spec.elevations_deg)[ring]
    d = np.stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)], axis=1)
    return Pattern(d.astype(np.float32), col * spec.period_ns // C, ring.astype(np.uint16), col.astype(np.uint32))


def _livox(spec: SensorSpec, sweep_index: int) -> Pattern:
    n = spec.points_per_frame
    k = np.arange(n, dtype=np.int64)
    shot = sweep_index * n + k  # global shot count: the rosette continues from the last sweep
    t = shot / (n * spec.rate_hz)
    line = k % LIVOX_LINES
    spacing = np.radians(_LIVOX_LINE_SPACING_DEG)
    offset = (line - (LIVOX_LINES - 1) / 2) * spacing
    a = (np.radians(LIVOX_FOV_DEG / 2) - np.abs(offset).max()) / 2  # keeps every line inside the field of view
    th1 = 2 * np.pi * np.mod(_PRISM_HZ[0] * t, 1.0)
    th2 = -2 * np.pi * np.mod(_PRISM_HZ[1] * t, 1.0)
    dy = a * (np.cos(th1) + np.cos(th2)) + offset
    dz = a * (np.sin(th1) + np.sin(th2))
    rho = np.hypot(dy, dz)  # off-axis angle; (dy, dz) / rho is its direction around the x axis
    s = np.sinc(rho / np.pi)  # sin(rho) / rho, finite at 0
    d = np.stack([np.cos(rho), s * dy, s * dz], axis=1)
    return Pattern(d.astype(np.float32), k * spec.period_ns // n, line.astype(np.uint16),
                   (k // LIVOX_LINES).astype(np.uint32))


def rotation_from_ypr(yaw_deg: float, pitch_deg: float, roll_deg: float) -> np.ndarray:
    """(3, 3) sensor -> venue rotation Rz(yaw) Ry(pitch) Rx(roll); positive pitch points x downwards."""
    y, p, r = np.radians([yaw_deg, pitch_deg, roll_deg])
    Rz = np.array([[np.cos(y), -np.sin(y), 0], [np.sin(y), np.cos(y), 0], [0, 0, 1]])
    Ry = np.array([[np.cos(p), 0, np.sin(p)], [0, 1, 0], [-np.sin(p), 0, np.cos(p)]])
    Rx = np.array([[1, 0, 0], [0, np.cos(r), -np.sin(r)], [0, np.sin(r), np.cos(r)]])
    return Rz @ Ry @ Rx


_range = Number(lo=0.0)
_OVERRIDES = {
    "elevations_deg": Optional(ListOf(Number(-90.0, 90.0), 1)),
    "columns": Optional(Number(1, 1 << 20, integer=True)),
    "rate_hz": Optional(Number(0.1, 100.0)),
    "min_range_m": Optional(_range),
    "max_range_m": Optional(_range),
    "range_noise_m": Optional(_range),
    "dropout": Optional(Number(0.0, 1.0)),
    "points_per_frame": Optional(Number(1, 1 << 24, integer=True)),
}
_POSE = {
    "x": float, "y": float, "z": float,
    "yaw_deg": float, "pitch_deg": Optional(float, 0.0), "roll_deg": Optional(float, 0.0),
}


def rig_schema() -> dict:
    """Schema of a rig YAML: `sensors:` a list of {name, preset, overrides?, pose, phase_ns?}."""
    return {"sensors": ListOf({
        "name": str,
        "preset": Choice(tuple(presets())),
        "overrides": Optional(_OVERRIDES, {}),
        "pose": _POSE,
        "phase_ns": Optional(Number(0, 1 << 62, integer=True)),
    }, min_len=1)}


def load_rig(path: str | os.PathLike) -> list[Sensor]:
    """The sensors of a rig YAML (a path, or a name in configs/sensors/).

    phase_ns defaults to spreading the sensors' sweep starts evenly over one period.
    """
    file = find_config("sensors", path)
    cfg = load_yaml(file, rig_schema())
    source = display_path(file)
    entries, library, sensors = cfg["sensors"], presets(), []
    for i, s in enumerate(entries):
        at = f"sensors[{i}]"
        if not re.fullmatch(r"[A-Za-z][A-Za-z0-9_]*", s["name"]):
            raise error(source, f"{at}.name", f"'{s['name']}' is not a topic / frame name (letters, digits, _)")
        if s["name"] in [e["name"] for e in entries[:i]]:
            raise error(source, f"{at}.name", f"duplicate sensor name '{s['name']}'")
        spec = library[s["preset"]]
        ov = dict(s["overrides"])
        if "points_per_frame" in ov and spec.pattern != "livox":
            raise error(source, f"{at}.overrides.points_per_frame", "applies to livox sensors only")
        if ("elevations_deg" in ov or "columns" in ov) and spec.pattern == "livox":
            key = "elevations_deg" if "elevations_deg" in ov else "columns"
            raise error(source, f"{at}.overrides.{key}", "applies to spinning sensors only")
        if "elevations_deg" in ov:
            ov["elevations_deg"] = _ro(np.array(ov["elevations_deg"]))
        spec = replace(spec, **ov)
        if spec.min_range_m >= spec.max_range_m:
            raise error(source, f"{at}.overrides",
                        f"min_range_m {spec.min_range_m:g} >= max_range_m {spec.max_range_m:g}")
        p = s["pose"]
        phase = s.get("phase_ns", i * spec.period_ns // len(entries))
        sensors.append(Sensor(
            name=s["name"], spec=spec,
            position=_ro(np.array([p["x"], p["y"], p["z"]])),
            rotation=_ro(rotation_from_ypr(p["yaw_deg"], p["pitch_deg"], p["roll_deg"])),
            phase_ns=phase,
        ))
    return sensors


def _ro(a: np.ndarray) -> np.ndarray:
    a = np.asarray(a, dtype=np.float64)
    a.setflags(write=False)
    return a
