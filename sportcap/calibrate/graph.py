"""The rig's planar pose graph: each levelled sensor's yaw, x and y from all its constraints at once.

Unknowns: per sensor s, (yaw_s, x_s, y_s), the turn about the vertical through the sensor from
its levelled start and its venue position. Factors, each a residual r weighted by the Cholesky
factor of its information matrix (so the cost is sum r' A r):

- venue: the sensor's own fit to the venue mesh, (yaw, x, y) - its fit's (yaw, x, y);
- pair: sensor i's fit to sensor j's static points, as i's pose in j's frame;
- mark: a user's marked point, sensor-frame point placed in the venue minus its venue xy;
- prior: the starting pose, with the starting uncertainty (5 degrees, 1 m), so that a sensor
  nothing else constrains keeps its start and the rig without a venue keeps the start's place.

scipy's least_squares solves it; the inverse of J'J at the solution gives each sensor's
uncertainty.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import least_squares


def _wrap(a):
    return (a + np.pi) % (2 * np.pi) - np.pi


def _rot2(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s], [s, c]])


@dataclass
class PoseGraph:
    """start: (S, 3) (yaw, x, y) of each sensor's levelled starting pose (yaw 0: as it started);
    prior_sigma: (S, 2) the start's uncertainty (yaw rad, position m) per sensor (default 5
    degrees and 1 m for all; a tiny one holds a sensor where it is)."""

    start: np.ndarray
    prior_sigma: np.ndarray | None = None
    _factors: list = field(default_factory=list)

    def __post_init__(self):
        self.start = np.asarray(self.start, float).reshape(-1, 3)
        if self.prior_sigma is None:
            self.prior_sigma = np.tile([np.radians(5.0), 1.0], (len(self.start), 1))

    def unary(self, s: int, pose: np.ndarray, info: np.ndarray) -> None:
        """Sensor s measured at (yaw, x, y) with (3, 3) information."""
        self._factors.append(("unary", s, np.asarray(pose, float), _sqrt_info(info)))

    def pair(self, i: int, j: int, pose_i: np.ndarray, pose_j: np.ndarray, info: np.ndarray) -> None:
        """Sensor i measured at pose_i while j was at pose_j (both (yaw, x, y)); info (3, 3) of
        i's (yaw, x, y) in the venue frame."""
        rel_t = _rot2(-pose_j[0]) @ (pose_i[1:] - pose_j[1:])
        M = np.eye(3)
        M[1:, 1:] = _rot2(pose_j[0])  # world perturbation of i = M x perturbation in j's frame
        self._factors.append(("pair", (i, j), np.array([pose_i[0] - pose_j[0], *rel_t]), _sqrt_info(M.T @ info @ M)))

    def mark(self, s: int, xy_levelled: np.ndarray, xy_venue: np.ndarray, sigma_m: float) -> None:
        """A marked point of sensor s: (2,) its levelled start-pose venue xy relative to the
        sensor's start position, and (2,) where it is in the venue."""
        self._factors.append(("mark", s, (np.asarray(xy_levelled, float), np.asarray(xy_venue, float)), 1.0 / sigma_m))

    def _residuals(self, flat: np.ndarray) -> np.ndarray:
        p = flat.reshape(-1, 3)
        out = []
        for s, (ps, pt) in enumerate(self.prior_sigma):
            d = p[s] - self.start[s]
            out.append([_wrap(d[0]) / ps, d[1] / pt, d[2] / pt])
        for kind, who, z, w in self._factors:
            if kind == "unary":
                d = p[who] - z
                out.append(w @ np.array([_wrap(d[0]), d[1], d[2]]))
            elif kind == "pair":
                i, j = who
                rel = _rot2(-p[j][0]) @ (p[i][1:] - p[j][1:])
                out.append(w @ np.array([_wrap(p[i][0] - p[j][0] - z[0]), *(rel - z[1:])]))
            else:
                rel, venue = z
                pos = _rot2(p[who][0] - self.start[who][0]) @ rel + p[who][1:]
                out.append(w * (pos - venue))
        return np.concatenate([np.ravel(o) for o in out])

    def solve(self) -> tuple[np.ndarray, np.ndarray]:
        """(S, 3) solved (yaw, x, y) and (S, 3) their standard deviations."""
        x0 = self.start.ravel().astype(float)
        r = least_squares(self._residuals, x0, method="lm", xtol=1e-12, ftol=1e-12)
        J = r.jac
        cov = np.linalg.pinv(J.T @ J)
        return r.x.reshape(-1, 3), np.sqrt(np.clip(np.diag(cov), 0, None)).reshape(-1, 3)


def _sqrt_info(info: np.ndarray) -> np.ndarray:
    """W with W' W = info (info symmetric positive semi-definite)."""
    vals, vecs = np.linalg.eigh(0.5 * (info + info.T))
    return (vecs * np.sqrt(np.clip(vals, 0, None))).T
