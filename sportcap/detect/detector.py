"""The player detector: one frame of all sensors in, player candidates out.

1. crop: inside the venue's activity zone and a height band;
2. ground: drop returns at most `ground_z_m` above z = 0. It takes the grass cheaply, but the
   background model would drop it anyway (grass returns match their cells' background), so the
   cut can be low and cost only the soles of the shoes: 0.08 m keeps the ankles and shins, which
   a 0.2 m cut or occupancy grid loses. The venue frame must put the ground at z = 0; a crowned
   or sloped pitch needs a higher cut or a ground model;
3. background: keep returns more than `background_margin_m` closer than the sensor's background
   range image (sportcap.detect.background); it learns from every return, inside the crop or not;
4. cluster on a bird's-eye grid and split merged players (sportcap.detect.cluster);
5. reject what is not a person (too few points, too low or tall, too wide, long and thin) and
   score the rest.
"""

from __future__ import annotations

import dataclasses
import difflib
import time
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from matplotlib.path import Path as PolygonPath
from scipy.optimize import linear_sum_assignment

from sportcap.detect.background import RangeBackground
from sportcap.detect.cluster import ClusterShape, cluster, shapes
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
    cell_m: float = 0.1
    link_m: float = 0.2
    peak_split: bool = True
    peak_radius_m: float = 0.25
    peak_min_z_m: float = 0.7
    peak_min_sep_m: float = 0.35
    peak_min_dip_m: float = 0.15
    head_radius_m: float = 0.15
    split_min_points: int = 30
    part_min_fraction: float = 0.2
    part_max_bottom_m: float = 0.5
    predicted_radius_m: float = 0.3
    predicted_part_min_points: int = 3
    predicted_part_max_bottom_m: float = 1.0
    predicted_min_extent_m: float = 0.7
    min_points: int = 2
    reliable_points: int = 10
    min_top_m: float = 0.5
    max_top_m: float = 2.4
    max_width_m: float = 1.4
    max_length_m: float = 2.5
    thin_min_length_m: float = 1.0
    thin_max_width_m: float = 0.15
    confidence_points: float = 6.0

    def __post_init__(self):
        self.check("DetectorConfig")

    def check(self, source: str) -> None:
        """Raise ValueError naming `source` and the key for a value out of its range."""
        for key, (lo, hi) in _BOUNDS.items():
            v = getattr(self, key)
            if not lo <= v <= hi:
                raise ValueError(f"{source}: detector.{key}: expected a value in [{lo:g}, {hi:g}], got {v:g}")
        if self.z_min_m >= self.z_max_m:
            raise ValueError(f"{source}: detector.z_max_m: must be above z_min_m ({self.z_min_m:g}), "
                             f"got {self.z_max_m:g}")

    @classmethod
    def from_dict(cls, d: dict | None, source: str = "detector config") -> DetectorConfig:
        """A config from a mapping of overrides (the `detector` section of a pipeline YAML)."""
        if d is None:
            return cls()
        if not isinstance(d, dict):
            raise ValueError(f"{source}: detector: expected a mapping, got {type(d).__name__}")
        fields = {f.name: f.default for f in dataclasses.fields(cls)}
        values = {}
        for key, v in d.items():
            if key not in fields:
                close = difflib.get_close_matches(str(key), list(fields), n=1)
                hint = f"did you mean '{close[0]}'?" if close else "see configs/pipeline/detector.yaml"
                raise ValueError(f"{source}: detector.{key}: unknown key ({hint})")
            kind = type(fields[key])
            if kind is bool:
                ok, what = isinstance(v, bool), "true or false"
            elif kind is int:
                ok, what = isinstance(v, int) and not isinstance(v, bool), "an integer"
            else:
                ok, what = isinstance(v, (int, float)) and not isinstance(v, bool), "a number"
            if not ok:
                raise ValueError(f"{source}: detector.{key}: expected {what}, got {v!r}")
            values[key] = float(v) if kind is float else v
        try:
            return cls(**{**fields, **values})
        except ValueError as e:
            raise ValueError(str(e).replace("DetectorConfig:", f"{source}:", 1)) from None


_INF = float("inf")
_BOUNDS = {  # keys whose values must lie in [lo, hi]; the others may be any number
    "background_margin_m": (0.0, _INF), "background_adopt_s": (0.0, _INF), "background_sky_s": (0.0, _INF),
    "background_columns": (0, 1 << 20), "background_bin_deg": (0.01, 10.0), "cell_m": (0.01, 1.0),
    "link_m": (0.0, 2.0), "peak_radius_m": (0.01, 2.0), "peak_min_z_m": (0.0, _INF), "peak_min_sep_m": (0.0, _INF),
    "peak_min_dip_m": (0.0, _INF), "head_radius_m": (0.01, 1.0), "split_min_points": (0, _INF),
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
                 time_ns: np.ndarray | None = None, stamp_ns: int = 0) -> Players:
    """Stages 4-5 on (M, 3) moving points from sensors (M,) (None: one): cluster, split, judge.

    predicted: (K, 2) tracker positions that may split merged clusters; ms: filled with the
    milliseconds of "cluster" and "reject"; time_ns: (M,) the points' times, whose mean per
    cluster becomes its detection's time_ns (None: all at stamp_ns, the detections' stamp).
    """
    t = time.perf_counter()
    label, n = cluster(
        points[:, :2].astype(np.float64), points[:, 2], sensor, cell_m=cfg.cell_m, link_m=cfg.link_m,
        peak_split=cfg.peak_split, peak_radius_m=cfg.peak_radius_m, peak_min_z_m=cfg.peak_min_z_m,
        peak_min_sep_m=cfg.peak_min_sep_m, peak_min_dip_m=cfg.peak_min_dip_m, head_radius_m=cfg.head_radius_m,
        split_min_points=cfg.split_min_points, part_min_fraction=cfg.part_min_fraction,
        part_max_bottom_m=cfg.part_max_bottom_m, predicted=predicted,
        predicted_radius_m=cfg.predicted_radius_m, predicted_part_min_points=cfg.predicted_part_min_points,
        predicted_part_max_bottom_m=cfg.predicted_part_max_bottom_m, predicted_min_extent_m=cfg.predicted_min_extent_m,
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


class Detector:
    """Stateful only in its background model: feed it every frame of a log, in order."""

    def __init__(self, venue: Venue, config: DetectorConfig | None = None):
        self.venue = venue
        self.config = config or DetectorConfig()
        c = self.config
        self.background = RangeBackground(c.background_margin_m, c.background_adopt_s, c.background_sky_s,
                                          c.background_columns, c.background_bin_deg)
        self._zone = np.asarray(venue.activity_zone, np.float64)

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
        crop = crop_mask(pts, self._zone, c.z_min_m, c.z_max_m)
        t = _lap(ms, "crop", t)
        ground = crop & (pts[:, 2] <= c.ground_z_m)
        t = _lap(ms, "ground", t)
        moving = np.concatenate([self.background.apply(s.sensor, s.stamp_ns, s.sensor_points, s.ring) for s in scans]) \
            if scans else np.zeros(0, bool)
        index = np.flatnonzero(crop & ~ground & moving)
        mp = pts[index]
        _lap(ms, "background", t)
        found = find_players(mp, c, sensor[index], predicted, ms, times[index], int(frame.observed_ns))
        D = len(found.detections)
        stats = {
            "points_in": len(pts), "cropped": int((~crop).sum()), "ground": int(ground.sum()),
            "background": int((crop & ~ground & ~moving).sum()), "moving": len(mp), "clusters": found.clusters,
            "rejected": found.clusters - D, "detections": D, "ms": ms, "ms_total": float(sum(ms.values())),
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
