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

import math
import time
from collections.abc import Iterable
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from matplotlib.path import Path as PolygonPath
from scipy.optimize import linear_sum_assignment

from sportcap.config import check_bounds, setting
from sportcap.detect.background import RangeBackground
from sportcap.detect.cluster import ClusterShape, cluster, shapes
from sportcap.detect.ground import GroundGrid
from sportcap.records import Detections, Frame, Venue


@dataclass(frozen=True)
class DetectorConfig:
    """Detector settings: the `detector` section of a pipeline config (sportcap.config's
    from_mapping checks a YAML's overrides against these fields and their bounds). Metres,
    seconds, venue frame (ground at z = 0)."""

    # 1. Crop: inside the venue's activity zone (field plus margin) and this height band.
    z_min_m: float = -0.3
    z_max_m: float = 2.6
    # 2. Ground: drop returns at most this high above the ground. The background model already
    # drops the grass, so this is low and costs only the soles of the shoes (a 0.2 m cut would lose
    # ankles and shins). The ground is the floor (z = 0) but where the lowest static returns of a
    # ground_cell_m square of the zone lie more than ground_raise_m above it (a bank, a ramp): there
    # heights are taken from them.
    ground_z_m: float = 0.08
    ground_cell_m: float = setting(1.0, 0.05, 100.0)
    ground_raise_m: float = setting(0.15, 0.0, math.inf)
    # 3. Background: per sensor, a range image of the farthest surface each beam keeps seeing,
    # learned from the log (no empty-scene capture). Moving = closer than it by margin_m. A cell with
    # no return for sky_s gets an infinite background (sky); one whose returns stay closer for
    # adopt_s takes the closer range (something static was put there), but not while its return
    # lies within hold_m of where the tracker expects a player: a player who stands still (in a
    # free-kick wall, waiting for a throw-in) stays foreground while he is tracked, up to
    # hold_max_s past adopt_s (a mannequin put down and tracked is adopted then, not kept as a
    # track for good; a player who stands two minutes is found again, on a new track, when he
    # moves).
    background_margin_m: float = setting(0.3, 0.0, math.inf)
    background_adopt_s: float = setting(20.0, 0.0, math.inf)
    background_hold_m: float = setting(0.6, 0.0, math.inf)
    background_hold_max_s: float = setting(120.0, 0.0, math.inf)
    background_sky_s: float = setting(0.5, 0.0, math.inf)
    # Columns of a spinning sensor's range image: 0 = learn from its first sweep (and each ring's
    # azimuth offset); non-spinning scanners get a grid of background_bin_deg over elevation x azimuth.
    background_columns: int = setting(0, 0, 1048576)
    background_bin_deg: float = setting(0.35, 0.01, 10.0)
    # Learned from the log's first warmup_s before its first frame is detected, so players standing
    # in view at the start are found once they have moved within it.
    background_warmup_s: float = setting(5.0, 0.0, math.inf)
    # A cell whose return, after showing its background, keeps coming back to the nearer surface it
    # showed before (a branch swaying in and out of a beam, a flag, a half-covered edge) flickers:
    # such returns are counted with decay over flicker_tau_s, and a cell above flicker_max gives no
    # foreground.
    background_flicker_tau_s: float = setting(30.0, 0.01, math.inf)
    background_flicker_max: float = setting(2.5, 0.0, math.inf)
    # A sensor that sees beyond its background (by the margin) with more than motion_far_share of
    # its returns (and a tenth of those off it either way) in motion_sweeps sweeps running is judged
    # moving (a vehicle, a swaying or knocked pole): from then on its returns give no foreground. A
    # still one sees beyond it only where a player it had taken for background stepped away.
    motion_far_share: float = setting(0.01, 0.0, 1.0)
    motion_sweeps: int = setting(1, 1, math.inf)
    # 4. Clustering on a bird's-eye grid: cell size, and dilation that links cells up to 2 x link_m
    # apart (a far player is a few scan lines 0.2-0.4 m apart).
    cell_m: float = setting(0.1, 0.01, 1.0)
    link_m: float = setting(0.2, 0.0, 2.0)
    # Splitting players in contact by height peaks: a peak is the highest cell within peak_radius_m
    # and at least peak_min_z_m high (crouching players count); two peaks are two players if they
    # are peak_min_sep_m apart and one sensor sees a dip of peak_min_dip_m between them (heads within
    # head_radius_m), or sees each head with peak_gap_points points and no points over peak_gap_m
    # between them (two bodies that arms or shoulders link: in the first frames of a corner, before
    # any track predicts them, such pairs were born as one track). Only clusters that one sensor
    # sees with split_min_points points are split; each part keeps part_min_fraction of the points
    # and one below part_max_bottom_m (legs: a part without is an arm or a shoulder). The search is
    # bounded (a vegetated slope is one cluster of thousands of points and hundreds of peaks): a
    # cluster offers its split_max_peaks highest peaks, peaks more than split_max_pair_m apart need
    # no dip (one body reaches less far), and a frame evaluates at most split_max_pairs pairs, the
    # smallest clusters first (22 players in a corner need at most about 25); a cluster beyond that
    # budget is not split by its peaks.
    peak_split: bool = True
    peak_radius_m: float = setting(0.25, 0.01, 2.0)
    peak_min_z_m: float = setting(0.7, 0.0, math.inf)
    peak_min_sep_m: float = setting(0.35, 0.0, math.inf)
    peak_min_dip_m: float = setting(0.15, 0.0, math.inf)
    head_radius_m: float = setting(0.15, 0.01, 1.0)
    peak_gap_m: float = setting(0.2, 0.0, math.inf)
    peak_gap_points: int = setting(8, 1, math.inf)
    split_min_points: int = setting(30, 0, math.inf)
    split_max_peaks: int = setting(24, 2, math.inf)
    split_max_pairs: int = setting(200, 0, math.inf)
    split_max_pair_m: float = setting(1.5, 0.0, math.inf)
    part_min_fraction: float = setting(0.2, 0.0, 0.5)
    part_max_bottom_m: float = 0.5
    # Tracker predictions within this distance of a cluster count as inside it; a cluster holding
    # two or more, and at least as many as its height peaks gave parts, is split by the nearest
    # prediction (a hand held out beside the head passes for a second head). Such a part needs only
    # predicted_part_min_points points and one below predicted_part_max_bottom_m: a player hidden
    # behind his partner shows a few points of his head and shoulders. The cluster must reach
    # predicted_min_extent_m along the line through the predictions: one body is about 0.5 m across,
    # and two tracks on one player would otherwise keep splitting him between them.
    predicted_radius_m: float = setting(0.3, 0.0, 5.0)
    predicted_part_min_points: int = setting(3, 1, math.inf)
    predicted_part_max_bottom_m: float = setting(1.0, 0.0, math.inf)
    predicted_min_extent_m: float = setting(0.7, 0.0, math.inf)
    # The predictions lag players who accelerate in contact, and a cut halfway between them gives
    # the front player's part the back of his partner: its detection, and the next prediction,
    # move onto him, and the tracks trade players. So the predictions are first moved by up to
    # predicted_refine k-means steps over the cluster's points above predicted_refine_min_z_m
    # (trunks and heads; legs stride and arms reach); 0 steps cuts between the predictions.
    predicted_refine: int = setting(10, 0, 100)
    predicted_refine_min_z_m: float = setting(1.0, 0.0, math.inf)
    # 5. Rejection: fewer than min_points points; top outside [min_top_m, max_top_m] (only with
    # reliable_points or more: a far player's few returns may all be below the chest; the low bound
    # keeps fallen and sliding players); wider than max_width_m across its principal axis or longer
    # than max_length_m along it (unsynchronised sensors see a runner up to 0.9 m apart in a frame);
    # long and thin (a crossbar, a net's edge). A keeper in his goal, below the near sensor's
    # view, shows 2-6 points; a 2-point cluster's confidence (at most 0.28) only lets it extend a
    # track. Four VLP-16 round a pitch see most players with 1-4 points: configs/pipeline/sparse.yaml
    # takes single points and weighs them (confidence at most 0.39 for one, 0.63 for two).
    min_points: int = setting(2, 1, math.inf)
    reliable_points: int = setting(10, 0, math.inf)
    min_top_m: float = 0.5
    max_top_m: float = 2.4
    max_width_m: float = setting(1.4, 0.0, math.inf)
    max_length_m: float = setting(2.5, 0.0, math.inf)
    thin_min_length_m: float = setting(1.0, 0.0, math.inf)
    thin_max_width_m: float = setting(0.15, 0.0, math.inf)
    # Confidence = (1 - exp(-points / confidence_points)) x height score x footprint score, in [0, 1].
    confidence_points: float = setting(6.0, 0.001, math.inf)
    # 6. Looks: each detection's median intensity, over all its points (the kit) and over those
    # within head_band_m of its top (the head: skin and hair, which differ between team-mates;
    # unknown with fewer than head_min_points there, a median of two or three being mostly noise).
    # A scan whose intensities are all 0 (a sensor or driver that reports none) counts as unknown,
    # not dark: in a mixed rig its zeros were most of a cluster's points and made its medians 0.
    head_band_m: float = setting(0.15, 0.01, math.inf)
    head_min_points: int = setting(5, 1, math.inf)


    def __post_init__(self):
        check_bounds(self, "detector")
        if self.z_min_m >= self.z_max_m:
            raise ValueError(f"z_max_m: must be above z_min_m ({self.z_min_m:g}), got {self.z_max_m:g}")


_INF = float("inf")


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
    points' intensities, whose median per cluster becomes its detection's (None: unknown; NaN:
    unknown for that point, as the points of a sensor that reports none).
    """
    t = time.perf_counter()
    label, n = cluster(
        points[:, :2].astype(np.float64), points[:, 2], sensor, cell_m=cfg.cell_m, link_m=cfg.link_m,
        peak_split=cfg.peak_split, peak_radius_m=cfg.peak_radius_m, peak_min_z_m=cfg.peak_min_z_m,
        peak_min_sep_m=cfg.peak_min_sep_m, peak_min_dip_m=cfg.peak_min_dip_m, head_radius_m=cfg.head_radius_m,
        peak_gap_m=cfg.peak_gap_m, peak_gap_points=cfg.peak_gap_points,
        split_min_points=cfg.split_min_points, split_max_peaks=cfg.split_max_peaks,
        split_max_pairs=cfg.split_max_pairs, split_max_pair_m=cfg.split_max_pair_m, part_min_fraction=cfg.part_min_fraction,
        part_max_bottom_m=cfg.part_max_bottom_m, predicted=predicted,
        predicted_radius_m=cfg.predicted_radius_m, predicted_part_min_points=cfg.predicted_part_min_points,
        predicted_part_max_bottom_m=cfg.predicted_part_max_bottom_m, predicted_min_extent_m=cfg.predicted_min_extent_m,
        predicted_refine=cfg.predicted_refine, predicted_refine_min_z_m=cfg.predicted_refine_min_z_m,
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
        head_intensity=None if intensity is None else _head_median(points[:, 2], intensity, label, n, s.top, cfg.head_band_m,
                                                                   cfg.head_min_points)[ok],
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


def _scan_intensity(scans) -> np.ndarray:
    """(N,) the frame's points' intensities, NaN for those of a scan whose intensities are all 0:
    a sensor (or driver) that reports none, whose zeros would drag a mixed rig's medians down."""
    return np.concatenate([s.intensity if len(s.intensity) and s.intensity.max() > 0
                           else np.full(len(s.intensity), np.nan, np.float32) for s in scans])


def _head_median(z: np.ndarray, values: np.ndarray, label: np.ndarray, n: int, top: np.ndarray, band_m: float,
                 min_points: int) -> np.ndarray:
    """(n,) median of (M,) values over the points of each label (M,) within band_m of its top
    (n,), heights z (M,), NaN values skipped; NaN for a label with fewer than min_points values
    there."""
    near = (z >= top[label] - band_m) & np.isfinite(values)
    out = median_by_label(values[near], label[near], n)
    return np.where(np.bincount(label[near], minlength=n) >= min_points, out, np.nan)


def median_by_label(values: np.ndarray, label: np.ndarray, n: int) -> np.ndarray:
    """(n,) median of (M,) values per label (M,) in 0..n-1, NaN values skipped (NaN for a label
    without any; the upper middle value of an even count)."""
    out = np.full(n, np.nan)
    ok = np.isfinite(values)
    values, label = values[ok], label[ok]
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
                                          c.background_flicker_max, c.motion_far_share, c.motion_sweeps,
                                          c.background_hold_m, c.background_hold_max_s)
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

    def _background(self, scans, players: np.ndarray | None = None) -> np.ndarray:
        """Moving mask of a frame's returns; players: (K, 2) where the tracker expects them."""
        return np.concatenate([self.background.apply(s.sensor, s.stamp_ns, s.sensor_points, s.ring, s.points, players)
                               for s in scans]) if scans else np.zeros(0, bool)

    def _learn_ground(self, scans, moving: np.ndarray) -> None:
        """The ground grid lowered to the static returns in the zone of the sensors judged still."""
        if not scans:
            return
        pts = np.concatenate([s.points for s in scans])
        still = np.repeat([not self.background.moving_sensor(s.sensor) for s in scans], [len(s.points) for s in scans])
        self.ground.learn(pts, still & ~moving & crop_mask(pts, self._zone, -_INF, _INF))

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
        # heights above the ground: z itself on the floor, z less the ground grid on a bank. A
        # return no higher than ground_z_m is ground wherever it is (the grid never lies below the
        # floor), so only those above are looked up: a few per cent of a sweep.
        rel = pts
        if not self.ground.flat:
            up = np.flatnonzero(pts[:, 2] > c.ground_z_m)
            rel = pts.copy()
            rel[up, 2] -= self.ground.height(pts[up])
        crop = crop_mask(rel, self._zone, c.z_min_m, c.z_max_m)
        t = _lap(ms, "crop", t)
        ground = crop & (rel[:, 2] <= c.ground_z_m)
        t = _lap(ms, "ground", t)
        moving = self._background(scans, predicted)
        if self._frames % self.GROUND_EVERY == 0:
            self._learn_ground(scans, moving)
        self._frames += 1
        index = np.flatnonzero(crop & ~ground & moving)
        mp = pts[index]
        _lap(ms, "background", t)
        split: dict = {}
        intensity = _scan_intensity(scans)[index] if scans else None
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
    """score_frame's result: true positives, false positives, misses, the (tp,) ground-plane
    distances (m) of the matched detections to their players, and (P,) bool: which players were
    present, and which of them matched."""

    tp: int
    fp: int
    fn: int
    error: np.ndarray
    present: np.ndarray
    matched: np.ndarray


def score_frame(out: DetectorOutput, pelvis: np.ndarray, stamps_ns: np.ndarray, gate_m: float = 1.0) -> FrameScore:
    """One frame's detections against ground-truth pelvis positions (P, T, 2) at (T,) stamps:
    Hungarian matching within `gate_m`, each detection against the truth at its own mean point
    time (a runner moves 0.9 m in a sweep). Players count where their truth is finite at the
    frame's stamp."""
    present = np.isfinite(truth_at(pelvis, stamps_ns, np.array([out.detections.stamp_ns]))[0]).all(1)
    det = out.detections.position[:, :2]
    matched = np.zeros(len(present), bool)
    if len(det) == 0 or not present.any():
        return FrameScore(0, len(det), int(present.sum()), np.zeros(0), present, matched)
    d = np.linalg.norm(det[:, None, :] - truth_at(pelvis, stamps_ns, out.detections.time_ns)[:, present], axis=-1)
    d = np.where(np.isfinite(d), d, np.inf)
    i, j = linear_sum_assignment(np.where(d <= gate_m, d, 1e6))
    ok = d[i, j] <= gate_m
    matched[np.flatnonzero(present)[j[ok]]] = True
    err = d[i, j][ok]
    return FrameScore(len(err), len(det) - len(err), int(present.sum()) - len(err), err, present, matched)
