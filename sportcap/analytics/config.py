"""The analytics configuration: settings dataclasses whose fields give each value's type, default
and bounds (sportcap.config.setting); a YAML file in configs/analytics/ holds only the keys it
changes, checked on load with one-line errors naming the file and key. docs/analytics.md defines
every metric."""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from itertools import pairwise

from sportcap.config import (
    check_bounds,
    display_path,
    find_config,
    from_mapping,
    read_mapping,
    setting,
)

DEFAULT_CONFIG = "default"
_BIG = 1e6


@dataclass(frozen=True)
class KinematicsConfig:
    # How speed is derived from the tracks: savgol (Savitzky-Golay fit of a polynomial of degree
    # polyorder to window_s of positions, differentiated), rts (constant-velocity Kalman filter and
    # Rauch-Tung-Striebel smoother, filterpy; accel_sigma_mps2 and pos_sigma_m), tracker (the
    # tracker's own filtered velocities) or raw (central differences). savgol 0.9 s / 2: within
    # 1 % of the best speed RMSE against the simulator's true speed, with lower distance and
    # top-speed errors than the others that close (docs/analytics.md, tools/kinematics_study.py).
    filter: str = setting("savgol", choices=("savgol", "rts", "tracker", "raw"))
    window_s: float = setting(0.9, 0.05, 10.0)
    polyorder: int = setting(2, 1, 5)
    accel_sigma_mps2: float = setting(3.0, 1e-6, _BIG)
    pos_sigma_m: float = setting(0.1, 1e-6, _BIG)
    # A track's rows further apart than this split it into segments: gaps up to it are bridged by
    # a straight line, longer ones count no time and no distance.
    max_gap_s: float = setting(1.0, 0.0, _BIG)
    # Artefacts: speeds above max_speed_mps (36 km/h) and accelerations beyond max_accel_mps2 are
    # capped to them and counted (speed_spikes, accel_spikes).
    max_speed_mps: float = setting(10.0, 1e-6, _BIG)
    max_accel_mps2: float = setting(9.0, 1e-6, _BIG)

    def __post_init__(self):
        check_bounds(self, "kinematics")


@dataclass(frozen=True)
class PhysicalConfig:
    # Lower edges of the speed bands (km/h); the last band is open. players.csv: band1_m ... bandN_m.
    speed_bands_kmh: tuple[float, ...] = setting((0.0, 7.0, 15.0, 20.0, 25.0), 0.0, 200.0)
    # A sprint: speed at least sprint_kmh held at least sprint_min_s.
    sprint_kmh: float = setting(25.0, 1e-6, _BIG)
    sprint_min_s: float = setting(1.0, 0.0, _BIG)
    # A high-intensity acceleration (deceleration): at least accel_mps2 (at most -accel_mps2)
    # held at least accel_min_s.
    accel_mps2: float = setting(3.0, 1e-6, _BIG)
    accel_min_s: float = setting(0.5, 0.0, _BIG)
    # Distance covered above this metabolic power (di Prampero) is high_power_distance_m.
    high_power_wkg: float = setting(20.0, 1e-6, _BIG)

    def __post_init__(self):
        check_bounds(self, "physical")
        b = self.speed_bands_kmh
        if not b or b[0] != 0 or any(hi <= lo for lo, hi in pairwise(b)):
            raise ValueError(f"speed_bands_kmh: expected increasing lower edges from 0, got {list(b)}")


@dataclass(frozen=True)
class BodyConfig:
    # A step: the ankles' separation along the body's forward axis changes sign, past
    # step_hysteresis_m either side. Cadence and stride use steps at most max_step_interval_s apart.
    step_hysteresis_m: float = setting(0.08, 1e-6, _BIG)
    max_step_interval_s: float = setting(1.0, 1e-6, _BIG)
    # A jump: the lower foot at least jump_clearance_m above its ground level for jump_min_s,
    # the pelvis rising at least jump_min_height_m.
    jump_clearance_m: float = setting(0.15, 1e-6, _BIG)
    jump_min_s: float = setting(0.2, 0.0, 10.0)
    jump_min_height_m: float = setting(0.1, 0.0, 10.0)
    # Body lean is averaged over the frames at this speed or faster (sprints).
    lean_min_kmh: float = setting(25.0, 1e-6, _BIG)

    def __post_init__(self):
        check_bounds(self, "body")


@dataclass(frozen=True)
class TeamsConfig:
    # The team standing in this half (left: -x) at the first kick-off formation is home.
    home_side: str = setting("left", choices=("left", "right"))
    players_per_team: int = setting(11, 1, 100)
    # A kick-off formation: at least kickoff_min_tracks tracks, kickoff_still_fraction of them
    # under kickoff_max_speed_mps, for kickoff_hold_s; each half holds at most players_per_team
    # + 1 (a referee) of those on the pitch (tracks outside the touchlines are officials: other).
    kickoff_min_tracks: int = setting(10, 1, 1000)
    kickoff_still_fraction: float = setting(0.8, 0.0, 1.0)
    kickoff_max_speed_mps: float = setting(1.0, 1e-6, _BIG)
    kickoff_hold_s: float = setting(0.5, 0.0, 1e3)
    # A track first seen at most this long after a formation, continuing no other, counts as in
    # it, in the half where it was first seen (the tracker confirms far players late).
    kickoff_grace_s: float = setting(3.0, 0.0, 1e3)
    # A track born later inherits the team, jersey and name of a track that ended at most
    # inherit_max_gap_s before, within inherit_radius_m + inherit_speed_mps x the gap of its
    # birth place (the nearest such); one that continues none joins the team with fewer than
    # players_per_team tracks on the pitch then (both: the team of the nearest ended track).
    inherit_max_gap_s: float = setting(10.0, 0.0, _BIG)
    inherit_radius_m: float = setting(2.0, 0.0, 1e3)
    inherit_speed_mps: float = setting(6.0, 0.0, 100.0)

    def __post_init__(self):
        check_bounds(self, "teams")


@dataclass(frozen=True)
class ShapeConfig:
    # Shape values leave the keeper out (a team's player nearest its own goal); the outfield
    # players sorted from the back form lines in these proportions (4-4-2).
    exclude_keeper: bool = True
    lines: tuple[int, ...] = setting((4, 4, 2), 1, 100)

    def __post_init__(self):
        if not self.lines:
            raise ValueError("lines: expected at least one line")


@dataclass(frozen=True)
class ReportConfig:
    # Heatmap cells along the pitch's length and width; players drawn: at most max_players, each
    # on the pitch at least min_time_s.
    heatmap_bins: tuple[int, int] = setting((21, 14), 1, 500)
    max_players: int = setting(40, 0, 10_000)
    min_time_s: float = setting(10.0, 0.0, _BIG)

    def __post_init__(self):
        check_bounds(self, "report")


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
        """configs/analytics/<name>.yaml or a YAML path (None: the default) over the defaults; a
        bad file or key is a one-line ConfigError."""
        file = find_config("analytics", path or DEFAULT_CONFIG)
        return from_mapping(AnalyticsConfig, read_mapping(file), display_path(file))
