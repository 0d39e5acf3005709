"""The analytics configuration (configs/analytics/*.yaml), validated on load with one-line errors."""

from __future__ import annotations

import os
from dataclasses import dataclass, field, fields
from itertools import pairwise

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

DEFAULT_CONFIG = "default"


@dataclass(frozen=True)
class KinematicsConfig:
    filter: str = "savgol"
    window_s: float = 0.9
    polyorder: int = 2
    accel_sigma_mps2: float = 3.0
    pos_sigma_m: float = 0.1
    max_gap_s: float = 1.0
    max_speed_mps: float = 10.0
    max_accel_mps2: float = 9.0


@dataclass(frozen=True)
class PhysicalConfig:
    speed_bands_kmh: tuple[float, ...] = (0.0, 7.0, 15.0, 20.0, 25.0)
    sprint_kmh: float = 25.0
    sprint_min_s: float = 1.0
    accel_mps2: float = 3.0
    accel_min_s: float = 0.5
    high_power_wkg: float = 20.0


@dataclass(frozen=True)
class BodyConfig:
    step_hysteresis_m: float = 0.08
    max_step_interval_s: float = 1.0
    jump_clearance_m: float = 0.15
    jump_min_s: float = 0.2
    jump_min_height_m: float = 0.1
    lean_min_kmh: float = 25.0


@dataclass(frozen=True)
class TeamsConfig:
    home_side: str = "left"
    players_per_team: int = 11
    kickoff_min_tracks: int = 10
    kickoff_still_fraction: float = 0.8
    kickoff_max_speed_mps: float = 1.0
    kickoff_hold_s: float = 0.5
    kickoff_grace_s: float = 3.0
    inherit_max_gap_s: float = 10.0
    inherit_radius_m: float = 2.0
    inherit_speed_mps: float = 6.0


@dataclass(frozen=True)
class ShapeConfig:
    exclude_keeper: bool = True
    lines: tuple[int, ...] = (4, 4, 2)


@dataclass(frozen=True)
class ReportConfig:
    heatmap_bins: tuple[int, int] = (21, 14)
    max_players: int = 40
    min_time_s: float = 10.0


@dataclass(frozen=True)
class AnalyticsConfig:
    kinematics: KinematicsConfig = field(default_factory=KinematicsConfig)
    physical: PhysicalConfig = field(default_factory=PhysicalConfig)
    body: BodyConfig = field(default_factory=BodyConfig)
    teams: TeamsConfig = field(default_factory=TeamsConfig)
    shape: ShapeConfig = field(default_factory=ShapeConfig)
    report: ReportConfig = field(default_factory=ReportConfig)

    @staticmethod
    def load(path: str | os.PathLike | None = None) -> AnalyticsConfig:
        """configs/analytics/<name>.yaml or a YAML path; a bad file or key is a one-line ConfigError."""
        file = find_config("analytics", path or DEFAULT_CONFIG)
        doc = load_yaml(file, _SCHEMA)
        bands = (doc.get("physical") or {}).get("speed_bands_kmh")
        if bands is not None and (bands[0] != 0 or any(b <= a for a, b in pairwise(bands))):
            raise error(
                display_path(file), "physical.speed_bands_kmh", f"expected increasing lower edges from 0, got {bands}"
            )
        bins = (doc.get("report") or {}).get("heatmap_bins")
        if bins is not None and len(bins) != 2:
            raise error(
                display_path(file), "report.heatmap_bins", f"expected two numbers (along, across), got {len(bins)}"
            )
        sections = {}
        for f in fields(AnalyticsConfig):
            kind = f.default_factory
            values = {k: tuple(v) if isinstance(v, list) else v for k, v in (doc.get(f.name) or {}).items()}
            sections[f.name] = kind(**values)
        return AnalyticsConfig(**sections)


_POS = Number(1e-6, 1e6)
_SCHEMA = {
    "kinematics": Optional(
        {
            "filter": Optional(Choice(("savgol", "rts", "tracker", "raw"))),
            "window_s": Optional(Number(0.05, 10.0)),
            "polyorder": Optional(Number(1, 5, integer=True)),
            "accel_sigma_mps2": Optional(_POS),
            "pos_sigma_m": Optional(_POS),
            "max_gap_s": Optional(Number(0.0, 1e6)),
            "max_speed_mps": Optional(_POS),
            "max_accel_mps2": Optional(_POS),
        }
    ),
    "physical": Optional(
        {
            "speed_bands_kmh": Optional(ListOf(Number(0.0, 200.0), 1)),
            "sprint_kmh": Optional(_POS),
            "sprint_min_s": Optional(Number(0.0, 1e6)),
            "accel_mps2": Optional(_POS),
            "accel_min_s": Optional(Number(0.0, 1e6)),
            "high_power_wkg": Optional(_POS),
        }
    ),
    "body": Optional(
        {
            "step_hysteresis_m": Optional(_POS),
            "max_step_interval_s": Optional(_POS),
            "jump_clearance_m": Optional(_POS),
            "jump_min_s": Optional(Number(0.0, 10.0)),
            "jump_min_height_m": Optional(Number(0.0, 10.0)),
            "lean_min_kmh": Optional(_POS),
        }
    ),
    "teams": Optional(
        {
            "home_side": Optional(Choice(("left", "right"))),
            "players_per_team": Optional(Number(1, 100, integer=True)),
            "kickoff_min_tracks": Optional(Number(1, 1000, integer=True)),
            "kickoff_still_fraction": Optional(Number(0.0, 1.0)),
            "kickoff_max_speed_mps": Optional(_POS),
            "kickoff_hold_s": Optional(Number(0.0, 1e3)),
            "kickoff_grace_s": Optional(Number(0.0, 1e3)),
            "inherit_max_gap_s": Optional(Number(0.0, 1e6)),
            "inherit_radius_m": Optional(Number(0.0, 1e3)),
            "inherit_speed_mps": Optional(Number(0.0, 100.0)),
        }
    ),
    "shape": Optional(
        {
            "exclude_keeper": Optional(bool),
            "lines": Optional(ListOf(Number(1, 100, integer=True), 1)),
        }
    ),
    "report": Optional(
        {
            "heatmap_bins": Optional(ListOf(Number(1, 500, integer=True), 2)),
            "max_players": Optional(Number(0, 10_000, integer=True)),
            "min_time_s": Optional(Number(0.0, 1e6)),
        }
    ),
}
