"""`sportcap calibrate`: every sensor's pose from the log itself, from a rough start.

1. static scene: per sensor, the farthest stable return per beam over its first sweeps
   (sportcap.calibrate.static);
2. floor: a robust plane fit levels each sensor and sets its height (sportcap.calibrate.ground);
3. venue: each sensor's points above the floor registered to the venue's mesh (goals, flags,
   walls, hoops) on yaw, x and y (sportcap.calibrate.register);
4. pairs: each sensor's points registered to each other sensor's that overlap them;
5. marks: a user's marked points, if given;
6. the planar pose graph of 3-5 solved for all sensors at once (sportcap.calibrate.graph).

check() re-estimates each sensor with the others held at a given calibration, and reports how far
each given pose is from its estimate.
"""

from __future__ import annotations

import os
from collections.abc import Iterable
from dataclasses import dataclass, field

import numpy as np
import yaml
from scipy.spatial.transform import Rotation

from sportcap.atomic import atomic_path
from sportcap.calibrate.graph import PoseGraph
from sportcap.calibrate.ground import GroundFit, fit_ground, level
from sportcap.calibrate.marks import Mark
from sportcap.calibrate.register import (
    INLIER_M,
    Planar,
    Target,
    align_multistart,
    distances,
    facing,
    make_target,
    planar_align,
    sample_venue,
    structure,
)
from sportcap.calibrate.static import static_points
from sportcap.errors import InputError
from sportcap.records import SensorFrame, SensorPose, Venue

MIN_PAIR_INLIERS = 20  # static points two sensors must share for their registration to count


@dataclass
class SensorReport:
    """What constrained one sensor, and how well its estimate fits it."""

    static_points: int
    ground: GroundFit
    structure_points: int
    venue: Planar | None = None
    pairs: dict[str, Planar] = field(default_factory=dict)
    mark_errors_m: list[float] = field(default_factory=list)
    sigma: tuple[float, float, float] = (float("nan"),) * 3  # yaw deg, x cm, y cm

    def as_dict(self) -> dict:
        d = {
            "static_points": self.static_points,
            "ground_points": self.ground.inliers,
            "ground_rms_m": round(self.ground.rms, 4),
            "tilt_corrected_deg": round(self.ground.tilt_deg, 3),
            "height_m": round(self.ground.height, 4),
            "structure_points": self.structure_points,
            "sigma_yaw_deg": round(self.sigma[0], 4),
            "sigma_x_cm": round(self.sigma[1], 2),
            "sigma_y_cm": round(self.sigma[2], 2),
        }
        if self.venue is not None:
            d.update(venue_inliers=self.venue.inliers, venue_rms_m=_round(self.venue.rms))
        if self.pairs:
            d["pairs"] = {k: {"inliers": p.inliers, "rms_m": _round(p.rms)} for k, p in self.pairs.items()}
        if self.mark_errors_m:
            d["mark_errors_m"] = [round(e, 4) for e in self.mark_errors_m]
        return d


def _round(x: float) -> float | None:
    return round(float(x), 4) if np.isfinite(x) else None


@dataclass
class Calibration:
    poses: dict[str, SensorPose]
    reports: dict[str, SensorReport]


def _T(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, t
    return T


def _turn(R: np.ndarray, base: np.ndarray) -> float:
    """The angle about z of R relative to base (R = Rz(angle) base)."""
    D = R @ base.T
    return float(np.arctan2(D[1, 0], D[0, 0]))


class Rig:
    """The levelled sensors of one log and what registers them (steps 1-3 of the module)."""

    def __init__(
        self, static: dict[str, np.ndarray], start: dict[str, SensorPose], venue: Venue | None, min_static: int = 200
    ):
        if not start and len(static) == 1:  # one sensor alone: at the origin, levelled on its floor
            start = {s: SensorPose(s, np.zeros(3), np.eye(3)) for s in static}
        missing = sorted(set(static) - set(start))
        if missing:
            raise InputError(f"no starting pose for sensor(s) {', '.join(missing)} (give --calibration START.yaml)")
        self.names = sorted(static)
        for s in self.names:
            if len(static[s]) < min_static:
                raise InputError(
                    f"{s}: only {len(static[s])} static returns in its first sweeps: too few to calibrate it"
                )
        self.static, self.start = static, start
        zone = None if venue is None else np.asarray(venue.activity_zone, float)
        self.base: dict[str, tuple[np.ndarray, np.ndarray]] = {}
        self.reports: dict[str, SensorReport] = {}
        self.structure: dict[str, np.ndarray] = {}
        for s in self.names:
            p = start[s]
            g = fit_ground(static[s], p.rotation, p.translation, zone, sensor=s)
            self.base[s] = level(p.rotation, p.translation, g)
            self.structure[s] = structure(static[s], *self.base[s])
            self.reports[s] = SensorReport(len(static[s]), g, len(self.structure[s]))
        self.venue_fit: dict[str, Planar] = {}
        self._venue_target: dict[str, Target] = {}
        if venue is not None:
            samples = sample_venue(venue)
            for s in self.names:
                if len(self.structure[s]) >= 3:
                    target = self._venue_target[s] = facing(samples, self.base[s][1])
                    fit = align_multistart(target, self.structure[s], _T(*self.base[s]))
                    if fit is not None and fit.inliers >= 3:
                        self.venue_fit[s] = fit
                        self.reports[s].venue = fit

    def pose_of(self, s: str, p: np.ndarray) -> SensorPose:
        """The sensor pose of planar state p = (turn, x, y) from its levelled start."""
        R0, t0 = self.base[s]
        R = Rotation.from_euler("z", p[0]).as_matrix() @ R0
        return SensorPose(s, np.array([p[1], p[2], t0[2]]), R)

    def _planar(self, s: str, T: np.ndarray) -> np.ndarray:
        return np.array([_turn(T[:3, :3], self.base[s][0]), T[0, 3], T[1, 3]])

    def _pair(self, i: str, j: str, poses: dict[str, np.ndarray], search: bool) -> Planar | None:
        """i's structure registered to j's (at its pose in poses): None if they share too little."""
        if len(self.structure[i]) < MIN_PAIR_INLIERS or len(self.structure[j]) < MIN_PAIR_INLIERS:
            return None
        pj = self.pose_of(j, poses[j])
        target: Target = make_target(self.structure[j] @ pj.rotation.T + pj.translation)
        pi = self.pose_of(i, poses[i])
        T0 = _T(pi.rotation, pi.translation)
        fit = (
            align_multistart(target, self.structure[i], T0)
            if search
            else planar_align(target, self.structure[i], T0, (1.0, 0.3, 0.1))
        )
        return fit if fit is not None and fit.inliers >= MIN_PAIR_INLIERS else None

    def solve(
        self, marks: list[Mark] = (), mark_sigma_m: float = 0.05, hold: Iterable[str] = (), only: str | None = None
    ) -> dict[str, SensorPose]:
        """Steps 4-6: the pose graph over every sensor (or, with `only`, that sensor alone against
        the others held at their starts); held sensors stay at their start."""
        hold = set(hold)
        idx = {s: k for k, s in enumerate(self.names)}
        start = np.array([[0.0, *self.base[s][1][:2]] for s in self.names])
        sigma = np.tile([np.radians(5.0), 1.0], (len(self.names), 1))
        for s in hold:
            sigma[idx[s]] = (1e-9, 1e-9)
        graph = PoseGraph(start, sigma)
        current = {s: start[idx[s]].copy() for s in self.names}
        for s, fit in self.venue_fit.items():
            graph.unary(idx[s], self._planar(s, fit.T), fit.info)
            if s not in hold:
                current[s] = self._planar(s, fit.T)
        search = not self.venue_fit
        for a in self.names:
            for b in self.names:
                if a == b or (only is not None and a != only) or (only is None and b <= a) or a in hold:
                    continue
                fit = self._pair(a, b, current, search)
                if fit is None:
                    continue
                self.reports[a].pairs[b] = fit
                # the venue's exact geometry beats another sensor's view of it (thin posts seen
                # from two sides do not overlap): pairs solve only what the venue leaves open
                if a not in self.venue_fit or b not in self.venue_fit:
                    graph.pair(idx[a], idx[b], self._planar(a, fit.T), current[b], fit.info)
        for m in marks:
            if m.sensor not in idx:
                raise InputError(f"mark for sensor {m.sensor!r}: no such sensor in the log ({', '.join(self.names)})")
            R0 = self.base[m.sensor][0]
            graph.mark(idx[m.sensor], (R0 @ m.point)[:2], m.venue[:2], mark_sigma_m)
        solved, sd = graph.solve()
        poses = {s: self.pose_of(s, solved[idx[s]]) for s in self.names}
        for s in (s for s in self.names if s not in hold):
            self.reports[s].sigma = (
                float(np.degrees(sd[idx[s], 0])),
                float(sd[idx[s], 1] * 100),
                float(sd[idx[s], 2] * 100),
            )
            self.reports[s].mark_errors_m = [
                float(np.linalg.norm(poses[s].rotation @ m.point + poses[s].translation - m.venue))
                for m in marks
                if m.sensor == s
            ]
            self._refresh(s, poses)
        return poses

    def _refresh(self, s: str, poses: dict[str, SensorPose]) -> None:
        """The report's venue and pair fits re-scored at the solved poses."""
        p = poses[s]
        T = _T(p.rotation, p.translation)
        r = self.reports[s]
        if r.venue is not None:
            r.venue = _score(self._venue_target[s], self.structure[s], T, r.venue)
        for other, fit in list(r.pairs.items()):
            q = poses[other]
            r.pairs[other] = _score(
                make_target(self.structure[other] @ q.rotation.T + q.translation), self.structure[s], T, fit
            )


def _score(target: Target, src: np.ndarray, T: np.ndarray, fit: Planar) -> Planar:
    d = distances(target, src, T)
    on = d < INLIER_M
    return Planar(
        T, fit.info, int(on.sum()), len(src), float(np.sqrt(np.mean(d[on] ** 2))) if on.any() else float("nan")
    )


def calibrate(
    sweeps: Iterable[SensorFrame],
    start: dict[str, SensorPose],
    venue: Venue | None = None,
    marks: list[Mark] = (),
    mark_sigma_m: float = 0.05,
    n_sweeps: int = 20,
    progress: bool = False,
) -> Calibration:
    """Poses of every sensor in `sweeps` (a log's sweeps in order) from rough starting poses
    (none for a recording of one sensor: it starts at the origin, and with no venue or marks
    only its floor, tilt and height, is found)."""
    rig = Rig(static_points(sweeps, n_sweeps, progress=progress), start, venue)
    poses = rig.solve(marks, mark_sigma_m)
    return Calibration(poses, rig.reports)


@dataclass(frozen=True)
class Disagreement:
    sensor: str
    translation_cm: float
    rotation_deg: float
    ok: bool


def check(
    sweeps: Iterable[SensorFrame],
    given: dict[str, SensorPose],
    venue: Venue | None = None,
    marks: list[Mark] = (),
    mark_sigma_m: float = 0.05,
    n_sweeps: int = 20,
    tolerance_cm: float = 5.0,
    tolerance_deg: float = 0.3,
    progress: bool = False,
) -> tuple[list[Disagreement], Calibration]:
    """How far each sensor's given pose is from its estimate with every other sensor held at
    its given pose (and the venue and marks as in calibrate): one row per sensor, ok when
    within tolerance_cm and tolerance_deg."""
    rig = Rig(static_points(sweeps, n_sweeps, progress=progress), given, venue)
    rows, est = [], {}
    for s in rig.names:
        est[s] = rig.solve(marks, mark_sigma_m, hold=[o for o in rig.names if o != s], only=s)[s]
        dt = float(np.linalg.norm(est[s].translation - given[s].translation) * 100)
        dr = float(np.degrees(Rotation.from_matrix(est[s].rotation @ given[s].rotation.T).magnitude()))
        rows.append(Disagreement(s, dt, dr, dt <= tolerance_cm and dr <= tolerance_deg))
    return rows, Calibration(est, rig.reports)


def write_calibration(path: str | os.PathLike, cal: Calibration, header: str = "") -> None:
    """The calibration YAML (sportcap.ingest.read_calibration's format) with a residuals section."""
    doc = {
        "sensors": {
            s: {
                "translation": [round(float(v), 6) for v in p.translation],
                "rotation": [[round(float(v), 9) for v in row] for row in p.rotation],
            }
            for s, p in sorted(cal.poses.items())
        },
        "residuals": {s: r.as_dict() for s, r in sorted(cal.reports.items())},
    }
    text = "".join(f"# {line}\n" for line in header.splitlines()) + yaml.safe_dump(
        doc, sort_keys=False, default_flow_style=None
    )
    with atomic_path(path) as tmp:
        tmp.write_text(text)


def report_table(cal: Calibration) -> str:
    """One line per sensor: floor points and rms, venue inliers / points and rms, pairs, and the
    solved pose's standard deviations."""
    lines = [
        (
            f"{'sensor':20s} {'floor':>7s} {'rms cm':>6s} {'venue':>9s} {'rms cm':>6s} {'pairs':>5s} "
            f"{'sd yaw deg':>10s} {'sd x,y cm':>9s}"
        )
    ]
    for s, r in sorted(cal.reports.items()):
        v = f"{r.venue.inliers}/{r.venue.points}" if r.venue else "-"
        vr = f"{r.venue.rms * 100:.1f}" if r.venue and np.isfinite(r.venue.rms) else "-"
        lines.append(
            f"{s:20s} {r.ground.inliers:7d} {r.ground.rms * 100:6.1f} {v:>9s} {vr:>6s} {len(r.pairs):5d} "
            f"{r.sigma[0]:10.3f} {max(r.sigma[1:]):9.1f}"
        )
    return "\n".join(lines)
