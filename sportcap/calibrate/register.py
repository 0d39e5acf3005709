"""Registration of a levelled sensor's static points to the venue's mesh or to another sensor's
points, on the three degrees of freedom the floor leaves open: yaw, x and y.

small_gicp (point-to-plane ICP: its correspondence search, rejection and per-point factors) gives
the Gauss-Newton system H, b of the 6-DOF pose at each step; the step is solved on the subspace of
a turn about the vertical through the sensor and a horizontal move, so the roll, pitch and
height set by the floor stay as they are. small_gicp has no constrained solve of its own, and in a
free 6-DOF fit the floor's many points outweigh the few on posts and walls that fix yaw, x and y.

A sensor a few degrees off its start may fall into a wrong minimum, so the venue fit starts at
several yaws around the starting one with a wide correspondence gate, narrowing it as it goes,
and keeps the start that ends with the most points on the venue.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import small_gicp
from scipy.spatial.transform import Rotation

from sportcap.records import Venue

GATES = (4.0, 2.0, 1.0, 0.3, 0.1)  # correspondence gates (m), wide to narrow
INLIER_M = 0.1  # a static point this close to the target counts as on it


@dataclass(frozen=True)
class Target:
    """A registration target: a small_gicp cloud with normals and its KD-tree (venue frame);
    points (N, 3) and normals (N, 3) as arrays for scoring."""

    cloud: small_gicp.PointCloud
    tree: small_gicp.KdTree
    points: np.ndarray
    normals: np.ndarray


@dataclass(frozen=True)
class Planar:
    """A planar registration's result: T (4, 4) sensor -> venue; info (3, 3) information of
    (yaw rad, x m, y m) (H / sigma^2 on the subspace); inliers: source points within INLIER_M of
    the target; points: source points; rms (m) of the inliers' distances."""

    T: np.ndarray
    info: np.ndarray
    inliers: int
    points: int
    rms: float


def make_target(points: np.ndarray, neighbours: int = 10) -> Target:
    """A target from (N, 3) venue-frame points: normals from each point's neighbours."""
    cloud = small_gicp.PointCloud(np.ascontiguousarray(points, np.float64))
    tree = small_gicp.KdTree(cloud)
    small_gicp.estimate_normals(cloud, tree, num_neighbors=neighbours)
    return Target(cloud, tree, cloud.points()[:, :3], cloud.normals()[:, :3])


def facing(samples: tuple[np.ndarray, np.ndarray], position: np.ndarray) -> Target:
    """The target of the venue surfaces a sensor at `position` (3,) can see: the samples
    (points (N, 3), outward normals (N, 3)) whose face turns towards it. Without this the
    returns off the front of a 12 cm goal post fit its back as well, a wrong minimum 9 cm
    behind the right one."""
    pts, nrm = samples
    front = np.einsum("ij,ij->i", position - pts, nrm) > 0
    return make_target(pts[front])


def sample_venue(venue: Venue, seed: int = 0, max_spacing_m: float = 0.1) -> tuple[np.ndarray, np.ndarray]:
    """(N, 3) points on the venue's surfaces other than the ground (goals, flags, walls, hoops),
    and (N, 3) their faces' outward normals.

    Each triangle gets area / s^2 uniform samples with s half its narrowest width (at most
    max_spacing_m, at least 1 cm), so a 3 cm flag pole is sampled around its circumference as
    densely as a wall is across; the normals estimated from these neighbours are the surface's.
    """
    ground = [i for i, m in enumerate(venue.materials) if m == "ground"]
    keep = ~np.isin(venue.face_material, ground)
    v = venue.vertices.astype(np.float64)
    a, b, c = (v[venue.faces[keep][:, i]] for i in range(3))
    area = 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)
    longest = np.max([np.linalg.norm(b - a, axis=1), np.linalg.norm(c - b, axis=1), np.linalg.norm(a - c, axis=1)], 0)
    s = np.clip(area / np.maximum(longest, 1e-9), 0.01, max_spacing_m)  # half the triangle's height
    n = np.maximum(1, np.ceil(area / s**2)).astype(np.int64)
    idx = np.repeat(np.arange(len(a)), n)
    u = np.random.default_rng(seed).random((len(idx), 2))
    flip = u.sum(1) > 1
    u[flip] = 1 - u[flip]
    normal = np.cross(b - a, c - a)
    normal /= np.maximum(np.linalg.norm(normal, axis=1, keepdims=True), 1e-12)
    return a[idx] + u[:, :1] * (b - a)[idx] + u[:, 1:] * (c - a)[idx], normal[idx]


def _subspace(R: np.ndarray) -> np.ndarray:
    """(6, 3) body-frame twists [rotation; translation] of a turn about the venue's vertical
    through the sensor and moves along venue x and y (small_gicp updates T <- T exp(delta))."""
    B = np.zeros((6, 3))
    B[:3, 0] = R.T[:, 2]
    B[3:, 1] = R.T[:, 0]
    B[3:, 2] = R.T[:, 1]
    return B


def _step(T: np.ndarray, delta: np.ndarray) -> np.ndarray:
    D = np.eye(4)
    D[:3, :3] = Rotation.from_rotvec(delta[:3]).as_matrix()
    D[:3, 3] = delta[3:]
    return T @ D


def distances(target: Target, src: np.ndarray, T: np.ndarray) -> np.ndarray:
    """(N,) distance of each (N, 3) sensor-frame point under T to the target's surface: along the
    nearest target point's normal (its distance where the normal is unknown)."""
    p = src @ T[:3, :3].T + T[:3, 3]
    k, d2 = target.tree.batch_nearest_neighbor_search(p)
    k = np.asarray(k, np.int64)
    n = target.normals[k]
    along = np.abs(np.einsum("ij,ij->i", p - target.points[k], n))
    return np.where(np.linalg.norm(n, axis=1) > 0.5, along, np.sqrt(np.asarray(d2, np.float64)))


def _thin(points: np.ndarray, most: int) -> np.ndarray:
    """At most `most` of (N, 3) points, evenly through the array."""
    return points if len(points) <= most else points[np.linspace(0, len(points) - 1, most).astype(np.int64)]


_FACTOR = small_gicp.PointToPlaneICPFactor()


def _system(
    target: Target, cloud: small_gicp.PointCloud, T: np.ndarray, gate: float
) -> tuple[np.ndarray, np.ndarray, int]:
    """small_gicp's point-to-plane H (6, 6), b (6,) and inlier count at T. align() with one
    iteration returns them; at 10 points or fewer it warns on stderr for every call, so there
    the same per-point factors are summed here."""
    if cloud.size() > 10:
        r = small_gicp.align(
            target.cloud,
            cloud,
            target.tree,
            T,
            registration_type="PLANE_ICP",
            max_correspondence_distance=gate,
            max_iterations=1,
        )
        return r.H, r.b.ravel(), r.num_inliers
    rejector = small_gicp.DistanceRejector()
    rejector.set_max_distance(gate)
    H, b, n = np.zeros((6, 6)), np.zeros(6), 0
    for i in range(cloud.size()):
        ok, Hi, bi, _ = _FACTOR.linearize(target.cloud, cloud, target.tree, T, i, rejector)
        if ok:
            H, b, n = H + Hi, b + bi.ravel(), n + 1
    return H, b, n


def planar_align(target: Target, source: np.ndarray, T0: np.ndarray, gates=GATES, iterations: int = 30) -> Planar:
    """Register (N, 3) sensor-frame points to the target from T0 (4, 4), on yaw, x and y.

    For each gate: up to `iterations` Gauss-Newton steps, each from small_gicp's H, b at the
    current pose (PLANE_ICP, one iteration, max correspondence distance = the gate) projected on
    the planar subspace B: theta = -(B' H B)^-1 B' b.
    """
    src = np.ascontiguousarray(source, np.float64)
    cloud = small_gicp.PointCloud(src)
    T = np.asarray(T0, np.float64).copy()
    A = np.zeros((3, 3))
    for gate in gates:
        for _ in range(iterations):
            H, b, n = _system(target, cloud, T, gate)
            if n < 3:
                break
            B = _subspace(T[:3, :3])
            A = B.T @ H @ B
            theta = -np.linalg.solve(A + 1e-9 * np.eye(3), B.T @ b)
            T = _step(T, B @ theta)
            if abs(theta[0]) < 1e-6 and np.abs(theta[1:]).max() < 1e-5:
                break
    d = distances(target, src, T) if len(src) else np.zeros(0)
    on = d < INLIER_M
    rms = float(np.sqrt(np.mean(d[on] ** 2))) if on.any() else float("nan")
    sigma2 = max(rms if on.any() else 1.0, 0.01) ** 2
    return Planar(T, A / sigma2, int(on.sum()), len(src), rms)


def yawed(T: np.ndarray, yaw_rad: float) -> np.ndarray:
    """T turned by yaw_rad about the venue's vertical through the sensor."""
    out = T.copy()
    out[:3, :3] = Rotation.from_euler("z", yaw_rad).as_matrix() @ T[:3, :3]
    return out


def align_multistart(
    target: Target,
    source: np.ndarray,
    T0: np.ndarray,
    span_deg: float = 7.5,
    step_deg: float = 1.5,
    keep: int = 3,
    max_shift_m: float = 2.0,
) -> Planar | None:
    """planar_align from yaws T0 +- span_deg every step_deg: the wide gates from each, the narrow
    ones from the `keep` best (most points within 0.3 m), the one with the most inliers (then the
    lowest rms) returned. The wide gates see at most 1,000 of the points, the narrow ones 10,000.

    A fit that ends farther from T0 than the search (span_deg + step_deg, max_shift_m) is
    dropped: a few static points (a player standing through the first sweeps) can find
    surfaces within a gate of them anywhere in a goal's frame. None when no fit stays near."""
    wide, narrow = GATES[:3], GATES[3:]
    coarse, fine = _thin(np.asarray(source, np.float64), 1000), _thin(np.asarray(source, np.float64), 10000)

    def near(p: Planar) -> bool:
        turn = np.degrees(abs(np.arctan2(*(p.T[:3, :3] @ T0[:3, :3].T)[[1, 0], 0])))
        return turn <= span_deg + step_deg and np.linalg.norm(p.T[:2, 3] - T0[:2, 3]) <= max_shift_m

    starts = []
    for off in np.radians(np.arange(-span_deg, span_deg + 1e-9, step_deg)):
        p = planar_align(target, coarse, yawed(T0, off), wide, iterations=10)
        if near(p):
            starts.append((int((distances(target, coarse, p.T) < 0.3).sum()), p))
    starts.sort(key=lambda s: -s[0])
    done = [f for f in (planar_align(target, fine, p.T, narrow) for _, p in starts[:keep]) if near(f)]
    if not done:
        return None
    return max(done, key=lambda p: (p.inliers, -p.rms if np.isfinite(p.rms) else -np.inf))


def structure(
    points: np.ndarray, R: np.ndarray, t: np.ndarray, min_height_m: float = 0.2, voxel_m: float = 0.05
) -> np.ndarray:
    """The (M, 3) sensor-frame static points that stand above the floor (min_height_m) under a
    levelled pose (R, t), thinned to one per voxel_m cube (small_gicp's voxel grid)."""
    h = (points @ R.T + t)[:, 2]
    up = points[h > min_height_m]
    if len(up) == 0:
        return np.zeros((0, 3))
    return small_gicp.voxelgrid_sampling(small_gicp.PointCloud(np.ascontiguousarray(up, np.float64)), voxel_m).points()[
        :, :3
    ]
