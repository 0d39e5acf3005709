"""Multi-object tracking of players on the ground plane.

A SORT-family tracker: one constant-velocity Kalman filter per player (`kalman`), association
gated by the Mahalanobis distance (chi-square) and a hard distance gate and costed by the Gaussian
negative log-likelihood, Hungarian assignment in two passes (confirmed and lost tracks together,
then tentative ones; low-confidence detections, as in ByteTrack, only extend tracks matched in the
previous frame), a tentative / confirmed / lost life cycle that keeps identities through
occlusions of up to `max_lost_s` (`hidden_max_lost_s` for a track last seen beside a tracked
player, in whose cluster he is likely hidden), and OC-SORT's re-update of a track found again
after a gap.

Time: each detection is costed and filtered at its own observation time (`Detections.time_ns`,
the mean time of its points: unsynchronised sensors see one frame's players up to ~180 ms apart),
so every track's filter holds its state at its last detection's time and is predicted from there.
Height: the cluster top (a player's stature, give or take a crouch) is filtered slowly and its
negative log-likelihood, capped for jumps and missing heads, is added to the ground-plane cost:
it tells apart players in contact whom position alone cannot. So is each detection's confidence
(-weight ln c), which lets tracks take high- and low-confidence detections in one assignment.

Reporting: `Tracker.update` returns the confirmed tracks matched in that frame, predicted to the
frame's stamp. Lost (coasting)
tracks are reported too, with state "lost", while they have gone without a detection for at most
`report_lost_s` (0: never). Tentative tracks are never reported. Each state names its
detection and the fragments cut off its player (`clusters`): their points are his.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from filterpy.kalman import KalmanFilter
from scipy.optimize import linear_sum_assignment

from sportcap.config import check_bounds, setting
from sportcap.records import Detections
from sportcap.track import kalman

TENTATIVE, CONFIRMED, LOST = "tentative", "confirmed", "lost"


@dataclass(frozen=True, eq=False)
class TrackState:
    """One track in one frame: filtered (3,) position x, y, height; (2,) velocity vx, vy (m/s);
    smoothed (3,) size; the last matched detection's n_points and confidence; life-cycle state
    ("tentative" | "confirmed" | "lost"); frames since birth (birth frame = 1); frames matched;
    seconds since the last matched detection (0 when matched this frame); that detection's top,
    median intensity and head's median intensity when matched this frame (NaN otherwise: what the
    offline pass compares).
    track_id is 1-based and never reused."""

    track_id: int
    position: np.ndarray
    velocity: np.ndarray
    size: np.ndarray
    n_points: int
    confidence: float
    state: str
    age_frames: int
    hits: int
    time_since_update_s: float
    detection: int = -1  # index of the detection matched this frame, -1 when coasting
    fragments: tuple[int, ...] = ()  # detections cut off this player this frame (see update)
    top: float = float("nan")  # this frame's detection's top (m), median intensities; NaN coasting
    intensity: float = float("nan")
    head_intensity: float = float("nan")

    @property
    def clusters(self) -> tuple[int, ...]:
        """The detections whose points are this player's this frame: his own and its fragments."""
        return (self.detection, *self.fragments) if self.detection >= 0 else ()


@dataclass(frozen=True)
class TrackerConfig:
    """Tracker settings: the `tracker` section of a pipeline config (sportcap.config's from_mapping
    checks a YAML's overrides against these fields and their bounds). Metres, seconds, venue frame."""

    # Detection confidence: >= high_thresh can start, extend and re-find tracks; [low_thresh, high_thresh)
    # only extends tracks matched in the previous frame or lost for at most lost_low_s (a sparse
    # rig, four VLP-16 round a pitch, sees most players with 1-4 points, some frames none:
    # configs/pipeline/sparse.yaml lowers high_thresh for it); below is ignored. Confirmed and lost tracks
    # take both kinds in one assignment (not ByteTrack's cascade of passes), whose cost adds
    # confidence_weight x -ln(confidence): a track must not lose its own detection, a point short of
    # high_thresh, to a neighbour that takes it for the high-confidence one between them, nor a
    # runner's lost track his reappearing detection to the active track of the player he passed.
    high_thresh: float = setting(0.5, 0.0, 1.0)
    low_thresh: float = setting(0.1, 0.0, 1.0)
    confidence_weight: float = setting(3.0, 0.0, math.inf)
    # Gates: squared Mahalanobis distance on x, y with the innovation covariance (11.83 = 99.73%
    # for 2 dof; at 9.21 = 99% the 1% of true detections left out, mostly while a player
    # accelerates hard, cost identities), and a hard distance gate that widens by
    # lost_gate_growth_mps per second a track has coasted (a hidden player may stop or turn), up to
    # lost_gate_max_m. The coasted covariance already widens the chi-square gate; at 4 m/s a track
    # lost for 0.7 s in a corner's box took a player 4.9 m from where it was last seen.
    chi2_gate: float = setting(11.83, 0.001, math.inf)
    gate_m: float = setting(2.5, 0.001, math.inf)
    lost_gate_growth_mps: float = setting(1.0, 0.0, math.inf)
    lost_gate_max_m: float = setting(10.0, 0.001, math.inf)
    # Life cycle: a new track is confirmed after min_hits matched frames within its first
    # confirm_window frames and deleted as soon as that is out of reach (confirm_window = min_hits:
    # deleted on its first miss). A confirmed track that misses a frame is lost; it coasts and can
    # be re-found while it has gone no more than max_lost_s without a detection.
    min_hits: int = setting(3, 1, 1000)
    confirm_window: int = setting(4, 1, 1000)
    # Or after weak_min_hits matched frames of any confidence (low_thresh or more) within its first
    # weak_window frames (weak_min_hits 0: off): a keeper crouched in his goal mouth, whom the far
    # sensors see with 2-7 points (confidence 0.23-0.69), seldom gave three of high_thresh in four
    # frames and went untracked for half a session. Static clutter gives as many weak hits, but a
    # log longer than background_warmup_s has learned it as background; a 4-frame recording has
    # not, and three weak hits confirmed clutter there (tests/test_background.py's real static
    # scenes). configs/pipeline/sparse.yaml turns it off: single points of clutter kept tentative
    # tracks going there.
    weak_min_hits: int = setting(8, 0, 1000)
    weak_window: int = setting(9, 1, 1000)
    max_lost_s: float = setting(2.0, 0.0, math.inf)
    # A lost track last seen within hidden_m of a detection matched this frame is kept up to
    # hidden_max_lost_s: a player crouched beside the taller one he guards is one cluster with him
    # for seconds, and is found again when they part. While lost, a track's predicted velocity
    # decays with time constant lost_velocity_tau_s (a hidden player does not run on in a straight
    # line for seconds; at constant velocity the defender's track was predicted 5 m off): each
    # detection is costed against the nearer of that and the constant-velocity guess (a runner
    # behind an occluder runs on). 0: constant velocity only.
    hidden_max_lost_s: float = setting(4.0, 0.0, math.inf)
    hidden_m: float = setting(1.0, 0.0, math.inf)
    lost_velocity_tau_s: float = setting(1.0, 0.0, math.inf)
    lost_low_s: float = setting(1.0, 0.0, math.inf)
    # Motion and measurement model: white acceleration (players accelerate at 4-6 m/s^2; at 4 the
    # filter lags behind hard accelerations enough to lose some), cluster
    # centre noise meas_sigma_m at meas_ref_points points or more (larger for sparser clusters, as
    # 1/sqrt(n)), velocity unknown at birth.
    accel_sigma_mps2: float = setting(5.0, 0.001, math.inf)
    meas_sigma_m: float = setting(0.12, 0.0001, math.inf)
    meas_ref_points: float = setting(5.0, 1.0, math.inf)
    init_velocity_sigma_mps: float = setting(5.0, 0.001, math.inf)
    # Two bodies do not pass through each other: two tracks matched in the previous frame, each
    # with body_sep_min_points points or more (a sparser cluster's centre is too noisy to say
    # which side of the other he is on), are predicted no closer along the line between them than
    # body_sep_m (two torsos touch at about 0.3-0.35 m) or than they are, pushed apart half each
    # (keep_apart); 0 turns it off. A runner who meets a team-mate head on and slows was otherwise
    # predicted through him, onto the team-mate's detection, and the two traded tracks.
    body_sep_m: float = setting(0.3, 0.0, math.inf)
    body_sep_min_points: int = setting(40, 0, math.inf)
    # Height (top of the cluster, a player's stature): measurement noise at meas_ref_points points
    # or more (larger for sparser clusters, whose head may fall between scan lines) and a slow
    # random-walk rate (m per sqrt(s)). Its negative log-likelihood is added to the association
    # cost, the squared standardised difference capped at height_chi2_cap (a jump, a crouch, a
    # missing head): players in contact differ in height more often than in position.
    height_sigma_m: float = setting(0.1, 0.0001, math.inf)
    height_rate_sigma: float = setting(0.05, 0.0, math.inf)
    height_chi2_cap: float = setting(9.0, 0.0, math.inf)
    # Kit and skin: each track's log median intensity (reflectivity), learned slowly (exponential
    # smoothing intensity_smoothing) from detections of its own, not while another track is within
    # appearance_min_sep_m of it (players in contact mix their kits, in one cluster or split).
    # The squared difference over its spread plus intensity_sigma^2, capped at
    # intensity_chi2_cap, is added to the cost: opponents in contact wear different kits. The cap
    # (5 sigma) bounds what a part that mixes two kits costs; a 3-sigma cap (9), as for the
    # height, lets position outweigh the kit when opponents' detections fall nearer each other's
    # tracks.
    intensity_sigma: float = setting(0.1, 0.0001, math.inf)
    intensity_chi2_cap: float = setting(25.0, 0.0, math.inf)
    intensity_smoothing: float = setting(0.1, 0.001, 1.0)
    appearance_min_sep_m: float = setting(1.0, 0.0, math.inf)
    # A runner seen by two sensors far apart in time can give two clusters up to a metre apart: an
    # unmatched detection inside the gates of a track matched in the frame, seen at least this much
    # earlier or later than that track's detection, starts no new track.
    duplicate_min_dt_s: float = setting(0.03, 0.0, math.inf)
    # A detection closer than this to the detection of a confirmed or lost track matched in the
    # frame is a fragment of that player (an arm held out or raised, a leg mid-stride, cut off by
    # the head-peak split): it starts no track and feeds no tentative one. Over corner seeds
    # 101-103 and open play seed 102, 134 of 137 such would-be births within 0.55 m had the same
    # nearest player as their neighbour; a new player beside a tracked one waits until they are
    # this far apart.
    birth_min_sep_m: float = setting(0.55, 0.0, math.inf)
    # Weight of a new detection in the exponentially smoothed size.
    size_smoothing: float = setting(0.3, 0.001, 1.0)
    # OC-SORT: on re-finding a track, re-run its filter along the straight line from its last
    # detection, so it does not keep the velocity it had before the gap.
    oc_reupdate: bool = True
    # Also report lost tracks (state "lost", predicted position) for this long without a detection
    # (a sparse rig misses a far player in one frame in eight); 0 reports only tracks matched in the
    # frame.
    report_lost_s: float = setting(0.7, 0.0, math.inf)
    # The offline pass (sportcap.track.offline; `sportcap process --offline`): the output held
    # offline_lag_s back; a spell of contact between two tracks exchanges their identities when
    # their looks (median log intensity, sigma offline_intensity_sigma; that of the head, sigma
    # offline_head_sigma; top, sigma offline_height_sigma_m; over offline_window_s each side, from
    # frames where no other track is within offline_clean_m: at 1 m a basketball player was rarely
    # clean; a look missing before is taken from as far back as offline_window_max_s, or
    # offline_history_s where the one look after contradicts its own track's past) fit each
    # other's better than their own by offline_margin (chi-square), compared on what all four
    # windows show, and the exchange fits within offline_swap_fit (16.8: 99 % for six degrees of
    # freedom, three looks of two tracks; where neither fits, a third player was in it); each
    # sigma is the look's 99th-percentile step between one player's consecutive windows over
    # sqrt(6), so that such a drift costs a track 3, less than offline_margin
    # (tools/look_drift.py on the dev corners and basketball: steps of 0.25, 0.34 and 0.26; at
    # 0.08 a team-mate whose kit median moved 0.37 outweighed two statures). A track born within
    # offline_takeover_m of where another was in the offline_window_s before, looking as it did
    # while it no longer does, takes over its identity (a track that drifts off its player can
    # be metres from where he is found again: 1.75 m on corner 519; at 1 m corners 510, 519 and
    # 523 keep swaps that 3 m undoes, docs/tracking.md); a track that ended continues as one
    # started at most offline_link_max_s later, within a metre plus offline_link_speed_mps x the
    # gap, that looks like it. Decisions see offline_history_s of frames, those given out too (a
    # spell longer than the lag is decided on the looks from before it).
    offline: bool = False
    offline_lag_s: float = setting(12.0, 0.001, math.inf)
    offline_history_s: float = setting(30.0, 0.0, math.inf)
    offline_window_s: float = setting(3.0, 0.001, math.inf)
    offline_window_max_s: float = setting(6.0, 0.001, math.inf)
    offline_contact_m: float = setting(1.0, 0.001, math.inf)
    offline_clean_m: float = setting(0.7, 0.0, math.inf)
    offline_takeover_m: float = setting(3.0, 0.0, math.inf)
    offline_margin: float = setting(5.0, 0.0, math.inf)
    offline_swap_fit: float = setting(16.8, 0.0, math.inf)
    offline_intensity_sigma: float = setting(0.10, 0.0001, math.inf)
    offline_head_sigma: float = setting(0.15, 0.0001, math.inf)
    offline_height_sigma_m: float = setting(0.1, 0.0001, math.inf)
    offline_link_max_s: float = setting(8.0, 0.0, math.inf)
    offline_link_speed_mps: float = setting(7.0, 0.0, math.inf)


    def __post_init__(self):
        check_bounds(self, "tracker")
        for key, ok, what in (
            ("low_thresh", self.low_thresh <= self.high_thresh, f"must be at most high_thresh ({self.high_thresh:g})"),
            ("lost_gate_max_m", self.lost_gate_max_m >= self.gate_m, f"must be at least gate_m ({self.gate_m:g})"),
            ("confirm_window", self.confirm_window >= self.min_hits, f"must be at least min_hits ({self.min_hits})"),
            ("weak_window", self.weak_window >= self.weak_min_hits, f"must be at least weak_min_hits ({self.weak_min_hits})"),
            ("offline_window_max_s", self.offline_window_max_s >= self.offline_window_s,
             f"must be at least offline_window_s ({self.offline_window_s:g})"),
            ("offline_lag_s", self.offline_lag_s >= 2 * self.offline_window_s,
             f"must be at least 2 x offline_window_s ({2 * self.offline_window_s:g})"),
        ):
            if not ok:
                raise ValueError(f"{key}: {what}, got {getattr(self, key)!r}")


@dataclass(eq=False)
class _Track:
    track_id: int
    kf: KalmanFilter            # ground plane [x, y, vx, vy] at time t_ns
    hkf: KalmanFilter           # height, at t_ns too
    t_ns: int                   # time of the filters' state: the last matched detection's
    size: np.ndarray            # (3,)
    n_points: int
    confidence: float
    obs_stamp: int              # time of the last matched detection
    obs_xy: np.ndarray          # (2,) that detection's position
    obs_x: np.ndarray           # (4, 1), (4, 4): the filter right after it, for the re-update
    obs_p: np.ndarray
    state: str = TENTATIVE
    age: int = 1
    hits: int = 1
    strong: int = 1  # hits of high_thresh
    missed: list[int] = field(default_factory=list)  # stamps of the frames coasted since
    detection: int = -1  # this frame's matched detection
    fragments: tuple[int, ...] = ()  # this frame's detections beside it that are pieces of it
    intensity: kalman.Appearance = field(default_factory=kalman.Appearance)  # log median intensity
    seen: tuple[float, float, float] = (float("nan"),) * 3  # this frame's detection's top, intensities


class Tracker:
    """Ground-plane multi-player tracker; feed frames in time order to `update`."""

    def __init__(self, config: TrackerConfig | None = None):
        self.config = config or TrackerConfig()
        self._tracks: list[_Track] = []  # in id order, which keeps every pass deterministic
        self._next_id = 1
        self._stamp: int | None = None

    def update(self, det: Detections) -> list[TrackState]:
        """Advance to det.stamp_ns (after the previous frame), associate, run the life cycle.

        Returns, in id order, the confirmed tracks matched in this frame plus the lost tracks that
        have gone at most report_lost_s without a detection (state "lost"), all predicted to
        det.stamp_ns.
        """
        cfg = self.config
        self._advance(det.stamp_ns)
        r2 = kalman.measurement_var(det.n_points, cfg.meas_sigma_m, cfg.meas_ref_points)
        usable = np.flatnonzero(det.confidence >= cfg.low_thresh)
        active, lost, tentative = ([t for t in self._tracks if t.state == s] for s in (CONFIRMED, LOST, TENTATIVE))
        # Confirmed and lost tracks in one assignment over detections of high and low confidence,
        # its cost holding each detection's confidence (not ByteTrack's cascade of passes: there a
        # neighbour took a track's detection because the track's own was a point short of
        # high_thresh, or an active track took a runner's reappearing detection before the
        # runner's lost track was asked). Low-confidence detections (often clutter) only extend
        # tracks matched in the previous frame; tentative tracks get the rest (the low ones count
        # towards weak_min_hits only).
        m_known, unmatched, rest = _match(active + lost, det, r2, usable, cfg)
        # A head-peak split that cuts off a raised arm or a striding leg leaves a second cluster
        # beside the player: within birth_min_sep_m of a known track's detection it is a fragment,
        # his points (for body capture), which neither starts a track nor feeds a tentative one
        # (fed, it was confirmed in three frames on a player reaching overhead, then took him over).
        known = np.array([j for _, j in m_known], np.int64)
        free = np.setdiff1d(np.arange(len(det)), known)
        owner = _nearest_beside(det.position[:, :2], known, free, cfg.birth_min_sep_m)
        for trk in self._tracks:
            trk.fragments = ()
        for k, (trk, _) in enumerate(m_known):
            trk.fragments = tuple(int(j) for j in free[owner == k])
        cand = rest[~np.isin(rest, free[owner >= 0])]
        if not cfg.weak_min_hits:  # no weak path: tentative tracks take only what could start one
            cand = cand[det.confidence[cand] >= cfg.high_thresh]
        m_tent, tentative, left = _match(tentative, det, r2, cand, cfg)
        high = left[det.confidence[left] >= cfg.high_thresh]
        matched = m_known + m_tent
        for trk, j in matched:
            _correct(trk, det, j, r2[j], cfg)
        # What a track looks like is learned from a detection of his own: not while another track
        # is within appearance_min_sep_m of it. One cluster of two players in contact mixes their
        # kits, and a split of it gives each part some of the other's: over a 6 s post-up a
        # track's kit drifted towards his opponent's and lost him when they parted.
        mine = np.array([j for _, j in matched], np.int64)
        where = np.concatenate([det.position[mine, :2], np.array([t.kf.x[:2, 0] for t in unmatched]).reshape(-1, 2)])
        crowded = (np.linalg.norm(where[:len(mine), None] - where[None], axis=-1) < cfg.appearance_min_sep_m).sum(1) > 1
        seen = log_intensity(det.intensity[mine])
        for (trk, _), x, c in zip(matched, seen.tolist(), crowded.tolist()):
            if not c:
                trk.intensity.update(x, cfg.intensity_smoothing)
        # A runner that two sensors see far apart in time gives two clusters up to a metre apart:
        # the one a confirmed track explains at its own time starts no second track.
        confirmed = [t for t, _ in matched if t.state == CONFIRMED]
        high = high[~_seen_twice(confirmed, det, r2, high, cfg)]
        for trk in unmatched + tentative:
            trk.missed.append(det.stamp_ns)
            trk.detection = -1
            trk.state = LOST if trk.state == CONFIRMED else trk.state
        hidden = _hidden(self._tracks, det.position[mine, :2], det.stamp_ns, cfg)
        self._tracks = [t for t, h in zip(self._tracks, hidden) if h or _alive(t, det.stamp_ns, cfg)]
        self._tracks += [self._birth(det, j, r2[j]) for j in high]
        return [_state(t, det.stamp_ns) for t in self._tracks if _reported(t, det.stamp_ns, cfg)]

    def predict(self, stamp_ns: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Where the confirmed and lost tracks will be at stamp_ns (not before the last frame),
        without changing the tracker: (K,) int64 ids, (K, 2) x, y, (K, 2, 2) their covariances."""
        tracks = [t for t in self._tracks if t.state != TENTATIVE]
        if not tracks:
            return np.zeros(0, np.int64), np.zeros((0, 2)), np.zeros((0, 2, 2))
        if int(stamp_ns) < self._stamp:
            raise ValueError(f"predict: stamp_ns {stamp_ns} is before the last frame {self._stamp}")
        x, p = kalman.predicted_xy(np.array([t.kf.x[:, 0] for t in tracks]), np.array([t.kf.P for t in tracks]),
                                   (int(stamp_ns) - np.array([[t.t_ns] for t in tracks])) * 1e-9,
                                   self.config.accel_sigma_mps2)
        return np.array([t.track_id for t in tracks], np.int64), x[:, 0], p[:, 0]

    def _advance(self, stamp_ns: int) -> None:
        """Check that stamp_ns is after the previous frame and age every track by one frame (the
        filters stay at their own times; they are predicted to each detection's)."""
        if self._stamp is not None and stamp_ns <= self._stamp:
            raise ValueError(f"update: stamp_ns {stamp_ns} is not after the previous frame {self._stamp}")
        for trk in self._tracks:
            trk.age += 1
        self._stamp = stamp_ns

    def _birth(self, det: Detections, j: int, r2: float) -> _Track:
        """A tentative track on detection j, confirmed at once when min_hits is 1."""
        cfg = self.config
        kf = kalman.new_ground_filter(det.position[j, :2], r2, cfg.init_velocity_sigma_mps)
        t = int(det.time_ns[j])
        trk = _Track(self._next_id, kf, kalman.new_height_filter(det.position[j, 2], cfg.height_sigma_m), t,
                     det.size[j].copy(), int(det.n_points[j]), float(det.confidence[j]), t,
                     det.position[j, :2].copy(), kf.x.copy(), kf.P.copy(),
                     state=CONFIRMED if cfg.min_hits <= 1 else TENTATIVE, detection=j,
                     seen=_seen(det, j))
        self._next_id += 1
        return trk


def gated_cost(mean: np.ndarray, cov: np.ndarray, gate_m: np.ndarray, z: np.ndarray, r2: np.ndarray,
               chi2_gate: float) -> np.ndarray:
    """(T, D) association costs of detections to tracks predicted to each detection's time, inf
    outside the gates.

    mean: (T, D, 2) predicted x, y; cov: (T, D, 2, 2) their covariances; gate_m: (T,) hard distance
    gates; z: (D, 2) detected x, y; r2: (D,) their per-axis variances. With the innovation
    covariance S = cov + r2 * I and d the innovation, a pair passes when d^T S^-1 d <= chi2_gate
    and |d| <= gate_m. The cost is the Gaussian negative log-likelihood d^T S^-1 d + ln det S: the
    Mahalanobis distance alone would let a long-lost track, whose S is wide, take the detection
    of a nearby well-tracked player.
    """
    dx = z[None, :, 0] - mean[..., 0]
    dy = z[None, :, 1] - mean[..., 1]
    a = cov[..., 0, 0] + r2[None, :]
    b = cov[..., 0, 1]
    c = cov[..., 1, 1] + r2[None, :]
    det = a * c - b * b
    m2 = (c * dx * dx - 2 * b * dx * dy + a * dy * dy) / det
    ok = (m2 <= chi2_gate) & (dx * dx + dy * dy <= gate_m[:, None] ** 2)
    return np.where(ok, m2 + np.log(det), np.inf)


def decayed_time(dt: np.ndarray, tau: float) -> np.ndarray:
    """(...) seconds a velocity decaying with time constant tau carries a position over (...) dt
    (either sign): tau (1 - exp(-|dt| / tau)) sign(dt), dt itself for small |dt|, at most tau."""
    return tau * -np.expm1(-np.abs(dt) / tau) * np.sign(dt)


def keep_apart(mean: np.ndarray, ref: np.ndarray, active: np.ndarray, sep_m: float) -> np.ndarray:
    """(T, D, 2) predicted positions mean of T tracks (at D detections' times) with every pair of
    `active` (T,) tracks kept from passing through each other.

    ref: (T, 2) the tracks' last filtered positions. For a pair i, j with u the unit vector from
    ref_j to ref_i, the predicted separation along u, (mean_i - mean_j) . u, is raised to at least
    min(sep_m, |ref_i - ref_j|), half of the deficit moving each (a contact projection, as in
    position-based dynamics, in one sweep).
    """
    i, j = np.triu_indices(len(ref), 1)
    keep = active[i] & active[j]
    i, j = i[keep], j[keep]
    if not len(i):
        return mean
    d = ref[i] - ref[j]  # (P, 2)
    dist = np.linalg.norm(d, axis=1)
    ok = dist > 1e-6
    i, j, d, dist = i[ok], j[ok], d[ok], dist[ok]
    u = d / dist[:, None]
    along = np.einsum("pdk,pk->pd", mean[i] - mean[j], u)  # (P, D)
    deficit = np.maximum(np.minimum(sep_m, dist)[:, None] - along, 0.0)
    if not deficit.any():
        return mean
    out = mean.copy()
    push = 0.5 * deficit[..., None] * u[:, None, :]  # (P, D, 2)
    np.add.at(out, i, push)
    np.add.at(out, j, -push)
    return out


def height_cost(h: np.ndarray, h_var: np.ndarray, z: np.ndarray, r2: np.ndarray, chi2_cap: float) -> np.ndarray:
    """(T, D) negative log-likelihood of detected tops z (D,), variances r2 (D,), under track
    heights h (T, D) with variances h_var (T, D): min(dz^2 / S, chi2_cap) + ln S, S = h_var + r2.

    The cap bounds what a jump, a crouch or a cluster missing its head costs: height then only
    breaks near-ties of position, as between players in contact.
    """
    var = h_var + r2[None, :]
    return np.minimum((z[None, :] - h) ** 2 / var, chi2_cap) + np.log(var)


def confidence_cost(confidence: np.ndarray, weight: float) -> np.ndarray:
    """(D,) cost of taking detections of (D,) confidences in [0, 1]: -weight * ln(confidence), the
    negative log-likelihood that the detection is a player, scaled (0 at confidence 1; a confidence
    of 0 counts as 1e-6, a finite cost)."""
    return -weight * np.log(np.maximum(confidence, 1e-6))


def assign(cost: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Minimum-cost matching of a (T, D) cost with inf = forbidden: (P,) rows, (P,) cols.

    Forbidden pairs get a cost above any difference of sums of allowed ones, so the assignment
    first maximises the number of allowed pairs, then drops the forbidden pairs it had to make.
    """
    allowed = np.isfinite(cost)
    if not allowed.any():
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    big = 2.0 * (np.abs(cost[allowed]).max() + 1.0) * (min(cost.shape) + 1)
    rows, cols = linear_sum_assignment(np.where(allowed, cost, big))
    keep = allowed[rows, cols]
    return rows[keep], cols[keep]


def _match(tracks: list[_Track], det: Detections, r2: np.ndarray, idx: np.ndarray, cfg: TrackerConfig
           ) -> tuple[list[tuple[_Track, int]], list[_Track], np.ndarray]:
    """Assign detections det[idx] to tracks: (pairs (track, detection index), unmatched tracks,
    unmatched detection indices)."""
    if not tracks or idx.size == 0:
        return [], tracks, idx
    rows, cols = assign(_cost(tracks, det, r2, idx, cfg))
    matched = set(rows.tolist())
    return ([(tracks[r], int(idx[c])) for r, c in zip(rows, cols)],
            [t for i, t in enumerate(tracks) if i not in matched], np.delete(idx, cols))


def _cost(tracks: list[_Track], det: Detections, r2: np.ndarray, idx: np.ndarray, cfg: TrackerConfig) -> np.ndarray:
    """(T, len(idx)) costs: each track predicted to each detection's own time, ground plane
    (gated_cost) plus height (height_cost) plus the detection's confidence (confidence_cost); inf
    for a lost track and a detection below high_thresh."""
    dt = (det.time_ns[idx][None, :] - np.array([[t.t_ns] for t in tracks])) * 1e-9  # (T, D)
    x = np.array([t.kf.x[:, 0] for t in tracks])
    mean, cov = kalman.predicted_xy(x, np.array([t.kf.P for t in tracks]), dt, cfg.accel_sigma_mps2)
    lost = np.array([bool(t.missed) for t in tracks])
    if cfg.body_sep_m > 0:
        solid = ~lost & (np.array([t.n_points for t in tracks]) >= cfg.body_sep_min_points)
        mean = keep_apart(mean, x[:, :2], solid, cfg.body_sep_m)
    # The hard gate widens with the time a track has coasted: a hidden player may have turned.
    coast = np.array([(t.missed[-1] - t.obs_stamp) * 1e-9 if t.missed else 0.0 for t in tracks])
    gate = np.minimum(cfg.gate_m + cfg.lost_gate_growth_mps * coast, cfg.lost_gate_max_m)
    z = det.position[idx, :2]
    ground = gated_cost(mean, cov, gate, z, r2[idx], cfg.chi2_gate)
    if cfg.lost_velocity_tau_s > 0 and lost.any():
        # A lost track is two guesses: he ran on (behind an occluder) or he slowed (hidden in
        # another's cluster, his velocity decaying); each detection is costed by the nearer.
        slowed = x[lost, None, :2] + x[lost, None, 2:] * decayed_time(dt[lost], cfg.lost_velocity_tau_s)[..., None]
        ground[lost] = np.minimum(ground[lost], gated_cost(slowed, cov[lost], gate[lost], z, r2[idx], cfg.chi2_gate))
    h = np.array([[t.hkf.x[0, 0], t.hkf.P[0, 0]] for t in tracks])
    # Only tracks matched in the previous frame take low-confidence detections.
    low_ok = np.array([t.state != LOST or 0 < c <= cfg.lost_low_s for t, c in zip(tracks, coast)])[:, None] \
        | (det.confidence[idx] >= cfg.high_thresh)[None, :]
    return np.where(low_ok, 0.0, np.inf) + ground \
        + height_cost(np.broadcast_to(h[:, :1], dt.shape), h[:, 1:] + cfg.height_rate_sigma**2 * np.abs(dt),
                      det.position[idx, 2], _height_var(det.n_points[idx], cfg), cfg.height_chi2_cap) \
        + confidence_cost(det.confidence[idx], cfg.confidence_weight)[None, :] \
        + kalman.appearance_cost(np.array([t.intensity.mean for t in tracks]), np.array([t.intensity.var for t in tracks]),
                                 log_intensity(det.intensity[idx]), cfg.intensity_sigma, cfg.intensity_chi2_cap)


def _seen_twice(tracks: list[_Track], det: Detections, r2: np.ndarray, idx: np.ndarray, cfg: TrackerConfig
                ) -> np.ndarray:
    """(len(idx),) bool: detections det[idx] inside the gates of a confirmed track just corrected
    with a detection seen at least duplicate_min_dt_s earlier or later (so by another sensor's
    sweep). A tentative track's velocity is too uncertain to tell a second player from a runner."""
    if not tracks or idx.size == 0:
        return np.zeros(idx.size, bool)
    dt = (det.time_ns[idx][None, :] - np.array([[t.t_ns] for t in tracks])) * 1e-9
    mean, cov = kalman.predicted_xy(np.array([t.kf.x[:, 0] for t in tracks]), np.array([t.kf.P for t in tracks]),
                                    dt, cfg.accel_sigma_mps2)
    inside = np.isfinite(gated_cost(mean, cov, np.full(len(tracks), cfg.gate_m), det.position[idx, :2], r2[idx],
                                    cfg.chi2_gate))
    return (inside & (np.abs(dt) >= cfg.duplicate_min_dt_s)).any(0)


def _nearest_beside(xy: np.ndarray, taken: np.ndarray, idx: np.ndarray, min_sep_m: float) -> np.ndarray:
    """(len(idx),) int64: for detections idx (of all (D, 2) positions xy), which of the detections
    `taken` (indices into xy) is the nearest one closer than min_sep_m, as a position in `taken`;
    -1 where none is."""
    if taken.size == 0 or idx.size == 0:
        return np.full(idx.size, -1, np.int64)
    d = np.linalg.norm(xy[idx, None] - xy[None, taken], axis=-1)
    return np.where(d.min(1) < min_sep_m, d.argmin(1), -1)


def log_intensity(intensity: np.ndarray) -> np.ndarray:
    """(D,) log of detections' median intensities (D,): the cue compares ratios, whatever the
    sensor's scale; NaN stays NaN (unknown: detect gives it where no sensor reports intensity),
    a median of 0 becomes ln 1e-3."""
    return np.log(np.maximum(intensity, 1e-3))


def _height_var(n_points: np.ndarray, cfg: TrackerConfig) -> np.ndarray:
    """(D,) variance of detected tops from (D,) point counts: height_sigma_m, larger for sparse
    clusters (whose head may be between scan lines) as measurement_var."""
    return kalman.measurement_var(n_points, cfg.height_sigma_m, cfg.meas_ref_points)


def _correct(trk: _Track, det: Detections, j: int, r2: float, cfg: TrackerConfig) -> None:
    """Update trk with detection j (its position variance r2) at its time and run its life cycle
    forward."""
    z, t = det.position[j, :2], int(det.time_ns[j])
    dt = (t - trk.t_ns) * 1e-9
    if trk.missed and cfg.oc_reupdate:
        _reupdate(trk, z, t, r2, cfg)
    else:
        kalman.predict_ground(trk.kf, kalman.transition(dt), kalman.process_noise(dt, cfg.accel_sigma_mps2))
    kalman.update_ground(trk.kf, z, r2)
    kalman.predict_height(trk.hkf, dt, cfg.height_rate_sigma)
    kalman.update_height(trk.hkf, det.position[j, 2], float(_height_var(det.n_points[j:j + 1], cfg)[0]))
    trk.size = trk.size + cfg.size_smoothing * (det.size[j] - trk.size)
    trk.n_points, trk.confidence = int(det.n_points[j]), float(det.confidence[j])
    trk.hits += 1
    trk.strong += int(det.confidence[j] >= cfg.high_thresh)
    trk.t_ns = t
    trk.obs_stamp, trk.obs_xy, trk.obs_x, trk.obs_p = t, z.copy(), trk.kf.x.copy(), trk.kf.P.copy()
    trk.missed = []
    trk.detection = j
    trk.seen = _seen(det, j)
    if trk.state == LOST or trk.strong >= cfg.min_hits or 0 < cfg.weak_min_hits <= trk.hits:
        trk.state = CONFIRMED


def _seen(det: Detections, j: int) -> tuple[float, float, float]:
    """Detection j's top, median intensity and head's median intensity."""
    return float(det.position[j, 2]), float(det.intensity[j]), float(det.head_intensity[j])


def _reupdate(trk: _Track, z: np.ndarray, t_ns: int, r2: float, cfg: TrackerConfig) -> None:
    """OC-SORT: rewind the ground filter to the last observation and run it along the straight
    line from there to z, one virtual observation (variance r2) per coasted frame, then predict to
    t_ns, ready for the real update.

    After a long coast the covariance has grown so that one real update turns the whole position
    jump into velocity and overshoots a turn; the virtual path spreads it over the gap.
    """
    trk.kf.x, trk.kf.P = trk.obs_x.copy(), trk.obs_p.copy()
    t_prev, span = trk.obs_stamp, t_ns - trk.obs_stamp
    for t in [m for m in trk.missed if trk.obs_stamp < m < t_ns] + [t_ns]:
        dt = (t - t_prev) * 1e-9
        kalman.predict_ground(trk.kf, kalman.transition(dt), kalman.process_noise(dt, cfg.accel_sigma_mps2))
        if t != t_ns:
            kalman.update_ground(trk.kf, trk.obs_xy + (z - trk.obs_xy) * ((t - trk.obs_stamp) / span), r2)
        t_prev = t


def _hidden(tracks: list[_Track], seen_xy: np.ndarray, stamp_ns: int, cfg: TrackerConfig) -> np.ndarray:
    """(T,) bool: lost tracks gone at most hidden_max_lost_s and last seen within hidden_m of one
    of the (M, 2) detections matched this frame."""
    out = np.zeros(len(tracks), bool)
    if not len(seen_xy):
        return out
    for i, t in enumerate(tracks):
        if t.state == LOST and (stamp_ns - t.obs_stamp) * 1e-9 <= cfg.hidden_max_lost_s:
            out[i] = bool((np.linalg.norm(seen_xy - t.obs_xy, axis=1) < cfg.hidden_m).any())
    return out


def _alive(trk: _Track, stamp_ns: int, cfg: TrackerConfig) -> bool:
    """Keep a track matched this frame, a tentative one that can still reach min_hits within its
    first confirm_window frames (or weak_min_hits within weak_window), a lost one that has gone
    at most max_lost_s without a detection (it can still be re-found in the next frame)."""
    if trk.detection >= 0:
        return True
    if trk.state == TENTATIVE:
        return (trk.strong + cfg.confirm_window - trk.age >= cfg.min_hits
                or 0 < cfg.weak_min_hits <= trk.hits + cfg.weak_window - trk.age)
    return (stamp_ns - trk.obs_stamp) * 1e-9 <= cfg.max_lost_s


def _reported(trk: _Track, stamp_ns: int, cfg: TrackerConfig) -> bool:
    if trk.state == CONFIRMED:
        return trk.detection >= 0
    return trk.state == LOST and (stamp_ns - trk.obs_stamp) * 1e-9 <= cfg.report_lost_s


def _state(trk: _Track, stamp_ns: int) -> TrackState:
    """The track as reported for the frame at stamp_ns: its filter predicted there."""
    x = kalman.transition((stamp_ns - trk.t_ns) * 1e-9) @ trk.kf.x[:, 0]
    since = 0.0 if trk.detection >= 0 else (stamp_ns - trk.obs_stamp) * 1e-9
    return TrackState(trk.track_id, np.array([x[0], x[1], trk.hkf.x[0, 0]]), x[2:4].copy(), trk.size.copy(),
                      trk.n_points, trk.confidence, trk.state, trk.age, trk.hits, since, trk.detection,
                      trk.fragments, *(trk.seen if trk.detection >= 0 else (float("nan"),) * 3))
