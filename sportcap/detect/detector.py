"""The player detector: one frame of all sensors in, player candidates out.

1. crop: inside the venue's activity zone and a height band;
2. ground: drop returns at most `ground_z_m` above the ground: z = 0 (the floor sportcap
   calibrate levels the sensors on), or where a bank or ramp rises above it, the ground grid
   learned from the static returns (sportcap.detect.ground); heights (crop, cut, the players'
   tops) are taken from it. The cut takes the grass cheaply, but the background model would drop
   it anyway (grass returns match their cells' background), so it can be low and cost only the
   soles of the shoes: 0.08 m keeps the ankles and shins, which a 0.2 m cut or occupancy grid loses;
3. background: keep returns more than `background_margin_m` closer than the sensor's background
   range image (sportcap.detect.background); it learns from every return, inside the crop or not,
   masks flickering vegetation, and gives nothing of a sensor judged moving. `warm_up` learns it
   from a log's first seconds before the first frame;
4. cluster on a bird's-eye grid and split merged players (sportcap.detect.cluster);
5. reject what is not a person (too few points, too low or tall, too wide, long and thin) and
   score the rest.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import time
from collections.abc import Iterable
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from matplotlib.path import Path as PolygonPath
from scipy.optimize import linear_sum_assignment

from sportcap.detect.background import RangeBackground
from sportcap.detect.cluster import ClusterShape, cluster, shapes
from sportcap.detect.ground import GroundGrid
from sportcap.errors import ConfigError
from sportcap.records import Detections, Frame, Venue


@dataclass(frozen=True)
class DetectorConfig:
    """Detector settings (configs/pipeline/detector.yaml documents each). Metres, seconds."""

    z_min_m: float = -0.3
    z_max_m: float = 2.6
    ground_z_m: float = 0.08
    background_margin_m: float = 0.3
    background_adopt_s: float = 20.0
    background_sky_s: float = 0.5
    background_columns: int = 0
    background_bin_deg: float = 0.35
    background_warmup_s: float = 5.0
    background_flicker_tau_s: float = 30.0
    background_flicker_max: float = 2.5
    motion_far_share: float = 0.01
    motion_sweeps: int = 1
    ground_cell_m: float = 1.0
    ground_raise_m: float = 0.15
    cell_m: float = 0.1
    link_m: float = 0.2
    peak_split: bool = True
    peak_radius_m: float = 0.25
    peak_min_z_m: float = 0.7
    peak_min_sep_m: float = 0.35
    peak_min_dip_m: float = 0.15
    head_radius_m: float = 0.15
    split_min_points: int = 30
    split_max_peaks: int = 24
    split_max_pairs: int = 200
    split_max_pair_m: float = 1.5
    part_min_fraction: float = 0.2
    part_max_bottom_m: float = 0.5
    predicted_radius_m: float = 0.3
    predicted_part_min_points: int = 3
    predicted_part_max_bottom_m: float = 1.0
    predicted_min_extent_m: float = 0.7
    min_points: int = 1
    reliable_points: int = 10
    min_top_m: float = 0.5
    max_top_m: float = 2.4
    max_width_m: float = 1.4
    max_length_m: float = 2.5
    thin_min_length_m: float = 1.0
    thin_max_width_m: float = 0.15
    confidence_points: float = 2.0

    def __post_init__(self):
        self.check("DetectorConfig")

    def check(self, source: str) -> None:
        """Raise ConfigError naming `source` and the key for a value out of its range."""
        for key, (lo, hi) in _BOUNDS.items():
            v = getattr(self, key)
            if not lo <= v <= hi:
                raise ConfigError(f"{source}: detector.{key}: expected a value in [{lo:g}, {hi:g}], got {v:g}")
        if self.z_min_m >= self.z_max_m:
            raise ConfigError(f"{source}: detector.z_max_m: must be above z_min_m ({self.z_min_m:g}), "
                             f"got {self.z_max_m:g}")

    @classmethod
    def from_dict(cls, d: dict | None, source: str = "detector config") -> DetectorConfig:
        """A config from a mapping of overrides (the `detector` section of a pipeline YAML)."""
        if d is None:
            return cls()
        if not isinstance(d, dict):
            raise ConfigError(f"{source}: detector: expected a mapping, got {type(d).__name__}")
        fields = {f.name: f.default for f in dataclasses.fields(cls)}
        values = {}
        for key, v in d.items():
            if key not in fields:
                close = difflib.get_close_matches(str(key), list(fields), n=1)
                hint = f"did you mean '{close[0]}'?" if close else "see configs/pipeline/detector.yaml"
                raise ConfigError(f"{source}: detector.{key}: unknown key ({hint})")
            kind = type(fields[key])
            if kind is bool:
                ok, what = isinstance(v, bool), "true or false"
            elif kind is int:
                ok, what = isinstance(v, int) and not isinstance(v, bool), "an integer"
            else:
                ok, what = isinstance(v, (int, float)) and not isinstance(v, bool), "a number"
                if ok and not math.isfinite(v):  # YAML's .nan and .inf: NaN fails no range check
                    ok, what = False, "a finite number"
            if not ok:
                raise ConfigError(f"{source}: detector.{key}: expected {what}, got {v!r}")
            values[key] = float(v) if kind is float else v
        try:
            return cls(**{**fields, **values})
        except ValueError as e:
            raise ConfigError(str(e).replace("DetectorConfig:", f"{source}:", 1)) from None


_INF = float("inf")
_BOUNDS = {  # keys whose values must lie in [lo, hi]; the others may be any number
    "background_margin_m": (0.0, _INF), "background_adopt_s": (0.0, _INF), "background_sky_s": (0.0, _INF),
    "background_columns": (0, 1 << 20), "background_bin_deg": (0.01, 10.0), "cell_m": (0.01, 1.0),
    "background_warmup_s": (0.0, _INF), "background_flicker_tau_s": (0.01, _INF), "background_flicker_max": (0.0, _INF),
    "motion_far_share": (0.0, 1.0), "motion_sweeps": (1, _INF), "ground_cell_m": (0.05, 100.0), "ground_raise_m": (0.0, _INF),
    "link_m": (0.0, 2.0), "peak_radius_m": (0.01, 2.0), "peak_min_z_m": (0.0, _INF), "peak_min_sep_m": (0.0, _INF),
    "peak_min_dip_m": (0.0, _INF), "head_radius_m": (0.01, 1.0), "split_min_points": (0, _INF),
    "split_max_peaks": (2, _INF), "split_max_pairs": (0, _INF), "split_max_pair_m": (0.0, _INF),
    "part_min_fraction": (0.0, 0.5), "predicted_radius_m": (0.0, 5.0),
    "predicted_part_min_points": (1, _INF), "predicted_part_max_bottom_m": (0.0, _INF),
    "predicted_min_extent_m": (0.0, _INF), "min_points": (1, _INF),
    "reliable_points": (0, _INF), "max_width_m": (0.0, _INF), "max_length_m": (0.0, _INF),
    "thin_min_length_m": (0.0, _INF), "thin_max_width_m": (0.0, _INF), "confidence_points": (1e-3, _INF),
}


@dataclass(frozen=True)
class DetectorOutput:
    """detections; moving_points (M, 3) float32 venue frame: foreground after crop, ground and
    background; moving_index (M,) int64: their indices in the frame's scans concatenated in order
    (for labels, intensity, times); moving_scan (M,) int64: which of the frame's scans each came
    from (for its sensor); point_cluster (M,) int32 detection index per moving point (-1: in none);
    stats: counts per stage and ms per stage. detections.time_ns is each detection's mean point
    time (the sensors are not synchronised: a frame's points span about two sweep periods)."""

    detections: Detections
    moving_points: np.ndarray
    moving_index: np.ndarray
    moving_scan: np.ndarray
    point_cluster: np.ndarray
    stats: dict


def crop_mask(points: np.ndarray, zone: np.ndarray, z_min: float, z_max: float) -> np.ndarray:
    """(N,) bool: (N, 3) points inside the (K, 2) zone polygon and z_min <= z <= z_max."""
    x, y, z = np.ascontiguousarray(points.T)  # strided columns are 2-3x slower
    lo, hi = zone.min(0), zone.max(0)
    m = (x >= lo[0]) & (x <= hi[0]) & (y >= lo[1]) & (y <= hi[1]) & (z >= z_min) & (z <= z_max)
    if not _is_box(zone):
        idx = np.flatnonzero(m)
        m[idx] = PolygonPath(zone).contains_points(points[idx, :2])
    return m


def _is_box(zone: np.ndarray) -> bool:
    """Whether a (K, 2) polygon fills its axis-aligned bounding box (then that box test suffices)."""
    x, y = zone[:, 0], zone[:, 1]
    area = 0.5 * abs(float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))))
    return bool(np.isclose(area, float(np.prod(zone.max(0) - zone.min(0)))))


def judge(s: ClusterShape, cfg: DetectorConfig) -> tuple[np.ndarray, np.ndarray]:
    """Which clusters are persons (D,) bool, and a smooth confidence (D,) in [0, 1].

    Height is only held against a cluster with `reliable_points` or more points: a far player's
    few returns may all be below the chest. The top may be low (`min_top_m`): a fallen or sliding
    player is still a player, with a low confidence. Width (across the principal axis) bounds a
    group that was not split; length is looser, because unsynchronised sensors see a runner at
    places up to 0.9 m apart within one frame. Long and thin is a crossbar or a net's edge.
    """
    n = s.n_points
    reliable = n >= cfg.reliable_points
    tall_ok = (s.top >= cfg.min_top_m) & (s.top <= cfg.max_top_m)
    thin = (s.length >= cfg.thin_min_length_m) & (s.width <= cfg.thin_max_width_m)
    keep = (n >= cfg.min_points) & (tall_ok | ~reliable) & (s.width <= cfg.max_width_m) \
        & (s.length <= cfg.max_length_m) & ~thin
    s_points = 1.0 - np.exp(-n / cfg.confidence_points)
    lo, hi = cfg.min_top_m, cfg.max_top_m
    s_height = _ramp(s.top, lo, max(lo + 0.1, 1.3)) * (1.0 - _ramp(s.top, hi - 0.3, hi))  # full from 1.3 m
    s_height = np.where(reliable, s_height, 0.5 + 0.5 * s_height)
    s_foot = (1.0 - _ramp(s.width, 0.7 * cfg.max_width_m, cfg.max_width_m)) \
        * (1.0 - _ramp(s.length, 0.7 * cfg.max_length_m, cfg.max_length_m))
    return keep, np.clip(s_points * s_height * s_foot, 0.0, 1.0)


def _ramp(x: np.ndarray, a: float, b: float) -> np.ndarray:
    """Smoothstep from 0 at a to 1 at b."""
    t = np.clip((x - a) / max(b - a, 1e-9), 0.0, 1.0)
    return t * t * (3 - 2 * t)


class Players(NamedTuple):
    """find_players' result: detections, point_cluster (M,) int32 detection index per
    point (-1: in none), clusters: how many clusters were judged (detections + rejected)."""

    detections: Detections
    point_cluster: np.ndarray
    clusters: int


def find_players(points: np.ndarray, cfg: DetectorConfig, sensor: np.ndarray | None = None,
                 predicted: np.ndarray | None = None, ms: dict | None = None,
                 time_ns: np.ndarray | None = None, stamp_ns: int = 0, counts: dict | None = None,
                 intensity: np.ndarray | None = None) -> Players:
    """Stages 4-5 on (M, 3) moving points from sensors (M,) (None: one): cluster, split, judge.

    predicted: (K, 2) tracker positions that may split merged clusters; ms: filled with the
    milliseconds of "cluster" and "reject"; time_ns: (M,) the points' times, whose mean per
    cluster becomes its detection's time_ns (None: all at stamp_ns, the detections' stamp);
    counts: filled with the head-peak split's work (cluster.split_seeds); intensity: (M,) the
    points' intensities, whose median per cluster becomes its detection's (None: unknown).
    """
    t = time.perf_counter()
    label, n = cluster(
        points[:, :2].astype(np.float64), points[:, 2], sensor, cell_m=cfg.cell_m, link_m=cfg.link_m,
        peak_split=cfg.peak_split, peak_radius_m=cfg.peak_radius_m, peak_min_z_m=cfg.peak_min_z_m,
        peak_min_sep_m=cfg.peak_min_sep_m, peak_min_dip_m=cfg.peak_min_dip_m, head_radius_m=cfg.head_radius_m,
        split_min_points=cfg.split_min_points, split_max_peaks=cfg.split_max_peaks,
        split_max_pairs=cfg.split_max_pairs, split_max_pair_m=cfg.split_max_pair_m, part_min_fraction=cfg.part_min_fraction,
        part_max_bottom_m=cfg.part_max_bottom_m, predicted=predicted,
        predicted_radius_m=cfg.predicted_radius_m, predicted_part_min_points=cfg.predicted_part_min_points,
        predicted_part_max_bottom_m=cfg.predicted_part_max_bottom_m, predicted_min_extent_m=cfg.predicted_min_extent_m,
        counts=counts,
    )
    t = _lap(ms, "cluster", t)
    s = shapes(points, label, n)
    ok, conf = judge(s, cfg)
    renum = np.where(ok, np.cumsum(ok) - 1, -1).astype(np.int32)
    det = Detections(
        stamp_ns=stamp_ns,
        position=np.column_stack([s.centre[ok], s.top[ok]]).reshape(-1, 3),
        size=np.column_stack([s.length[ok], s.width[ok], (s.top - s.bottom)[ok]]).reshape(-1, 3),
        n_points=s.n_points[ok],
        confidence=conf[ok],
        time_ns=None if time_ns is None else mean_times(time_ns, label, n)[ok],
        intensity=None if intensity is None else median_by_label(intensity, label, n)[ok],
    )
    _lap(ms, "reject", t)
    return Players(det, renum[label], n)


def mean_times(time_ns: np.ndarray, label: np.ndarray, n: int) -> np.ndarray:
    """(n,) int64 mean of (M,) int64 times per label (M,) in 0..n-1 (0 for an empty label), exact
    to the nanosecond: the times are taken relative to their minimum before averaging."""
    if len(time_ns) == 0:
        return np.zeros(n, np.int64)
    t0 = int(time_ns.min())
    s = np.bincount(label, (time_ns - t0).astype(np.float64), n) / np.maximum(np.bincount(label, minlength=n), 1)
    return t0 + np.rint(s).astype(np.int64)


def median_by_label(values: np.ndarray, label: np.ndarray, n: int) -> np.ndarray:
    """(n,) median of (M,) values per label (M,) in 0..n-1 (NaN for an empty label; the upper
    middle value of an even count)."""
    out = np.full(n, np.nan)
    if len(values) == 0:
        return out
    order = np.lexsort((values, label))
    count = np.bincount(label, minlength=n)
    start = np.cumsum(count) - count
    has = count > 0
    out[has] = values[order][start[has] + count[has] // 2]
    return out


class Detector:
    """Stateful only in its background model and ground grid: feed it every frame of a log, in order
    (after `warm_up` on the log's first frames, if it is to find players standing at the start)."""

    GROUND_EVERY = 10  # frames between updates of the ground grid (a bank does not move)

    def __init__(self, venue: Venue, config: DetectorConfig | None = None):
        self.venue = venue
        self.config = config or DetectorConfig()
        c = self.config
        self.background = RangeBackground(c.background_margin_m, c.background_adopt_s, c.background_sky_s,
                                          c.background_columns, c.background_bin_deg, c.background_flicker_tau_s,
                                          c.background_flicker_max, c.motion_far_share, c.motion_sweeps)
        self._zone = np.asarray(venue.activity_zone, np.float64)
        self.ground = GroundGrid(self._zone, c.ground_cell_m, c.ground_raise_m)
        self._frames = 0

    def warm_up(self, frames: Iterable[Frame], seconds: float | None = None) -> int:
        """Learn the background and the ground from the first `seconds` (default: the config's
        background_warmup_s) of frames, then start the clocks over for the log's first frame:
        players who move within them are found from that frame on. Returns the frames used."""
        seconds = self.config.background_warmup_s if seconds is None else seconds
        n, t0 = 0, None
        for frame in frames:
            t0 = frame.observed_ns if t0 is None else t0
            if frame.observed_ns - t0 > seconds * 1e9:
                break
            moving = self._background(frame.scans)
            if n % self.GROUND_EVERY == 0:
                self._learn_ground(frame.scans, moving)
            n += 1
        self.background.restart()
        return n

    def judgements(self) -> dict[str, dict]:
        """Per sensor, whether it was judged static (RangeBackground.judgements)."""
        return self.background.judgements()

    def _background(self, scans) -> np.ndarray:
        return np.concatenate([self.background.apply(s.sensor, s.stamp_ns, s.sensor_points, s.ring) for s in scans]) \
            if scans else np.zeros(0, bool)

    def _learn_ground(self, scans, moving: np.ndarray) -> None:
        """The ground grid lowered to the static returns in the zone of the sensors judged still."""
        if not scans:
            return
        pts = np.concatenate([s.points for s in scans])
        still = np.repeat([not self.background.moving_sensor(s.sensor) for s in scans], [len(s.points) for s in scans])
        keep = still & ~moving & crop_mask(pts, self._zone, -_INF, _INF)
        self.ground.learn(pts[keep])

    def detect(self, frame: Frame, predicted: np.ndarray | None = None) -> DetectorOutput:
        """Detections of one frame; predicted: (K, 2) tracker positions that may split merged clusters."""
        c = self.config
        ms: dict[str, float] = {}
        t = time.perf_counter()
        scans = frame.scans
        pts = np.concatenate([s.points for s in scans]) if scans else np.zeros((0, 3), np.float32)
        times = np.concatenate([s.time_ns for s in scans]) if scans else np.zeros(0, np.int64)
        sensor = np.repeat(np.arange(len(scans)), [len(s.points) for s in scans])
        t = _lap(ms, "gather", t)
        # heights above the ground: z itself on the floor, z less the ground grid on a bank
        rel = pts if self.ground.flat else np.column_stack([pts[:, :2], pts[:, 2] - self.ground.height(pts)])
        crop = crop_mask(rel, self._zone, c.z_min_m, c.z_max_m)
        t = _lap(ms, "crop", t)
        ground = crop & (rel[:, 2] <= c.ground_z_m)
        t = _lap(ms, "ground", t)
        moving = self._background(scans)
        if self._frames % self.GROUND_EVERY == 0:
            self._learn_ground(scans, moving)
        self._frames += 1
        index = np.flatnonzero(crop & ~ground & moving)
        mp = pts[index]
        _lap(ms, "background", t)
        split: dict = {}
        intensity = np.concatenate([s.intensity for s in scans])[index] if scans else None
        found = find_players(rel[index], c, sensor[index], predicted, ms, times[index], int(frame.observed_ns), split,
                             intensity)
        D = len(found.detections)
        stats = {
            "points_in": len(pts), "cropped": int((~crop).sum()), "ground": int(ground.sum()),
            "background": int((crop & ~ground & ~moving).sum()), "moving": len(mp), "clusters": found.clusters,
            "rejected": found.clusters - D, "detections": D, "ms": ms, "ms_total": float(sum(ms.values())),
            "split_pairs": split.get("split_pairs", 0), "split_unsearched": split.get("split_unsearched", 0),
        }
        return DetectorOutput(found.detections, mp, index, sensor[index], found.point_cluster, stats)


def _lap(ms: dict | None, name: str, t: float) -> float:
    now = time.perf_counter()
    if ms is not None:
        ms[name] = (now - t) * 1e3
    return now


def truth_at(pelvis: np.ndarray, stamps_ns: np.ndarray, t_ns: np.ndarray) -> np.ndarray:
    """Ground-truth (P, T, 2) positions at (T,) stamps, linearly interpolated to times (D,): (D, P, 2)."""
    dt = np.diff(stamps_ns).mean() if len(stamps_ns) > 1 else 1.0
    f = (np.asarray(t_ns, np.float64) - stamps_ns[0]) / dt
    k = np.clip(np.floor(f).astype(np.int64), 0, max(len(stamps_ns) - 2, 0))
    a = np.clip(f - k, 0.0, 1.0)[:, None, None]
    k1 = np.minimum(k + 1, len(stamps_ns) - 1)
    return (1 - a) * pelvis[:, k].transpose(1, 0, 2) + a * pelvis[:, k1].transpose(1, 0, 2)


class FrameScore(NamedTuple):
    """score_frame's result: true positives, false positives, misses, and the (tp,) ground-plane
    distances (m) of the matched detections to their players."""

    tp: int
    fp: int
    fn: int
    error: np.ndarray


def score_frame(out: DetectorOutput, pelvis: np.ndarray, stamps_ns: np.ndarray, gate_m: float = 1.0) -> FrameScore:
    """One frame's detections against ground-truth pelvis positions (P, T, 2) at (T,) stamps:
    Hungarian matching within `gate_m`, each detection against the truth at its own mean point
    time (a runner moves 0.9 m in a sweep). Players count where their truth is finite at the
    frame's stamp."""
    present = np.isfinite(truth_at(pelvis, stamps_ns, np.array([out.detections.stamp_ns]))[0]).all(1)
    det = out.detections.position[:, :2]
    if len(det) == 0 or not present.any():
        return FrameScore(0, len(det), int(present.sum()), np.zeros(0))
    d = np.linalg.norm(det[:, None, :] - truth_at(pelvis, stamps_ns, out.detections.time_ns)[:, present], axis=-1)
    d = np.where(np.isfinite(d), d, np.inf)
    i, j = linear_sum_assignment(np.where(d <= gate_m, d, 1e6))
    err = d[i, j][d[i, j] <= gate_m]
    return FrameScore(len(err), len(det) - len(err), int(present.sum()) - len(err), err)
