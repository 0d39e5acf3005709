"""Training samples for Sparkle, simulated on the fly and streamed to torch (no files).

A sample is a window of T frames of one person seen by 1 to max_views LiDARs: the points on the
person (and whatever occludes it or lies around it), where the sensor that saw each point stands,
per-point body-part and anchor labels, and the person's joints, anchors and SMPL parameters.
Each window draws a library clip (split by CMU trial), a body shape, 0-3 occluding players
between a sensor and the person or in contact with it, and its views, then casts only the rays
aimed near the person (exactly, against the posed meshes and the ground), which is what makes a
few hundred person-frames a second possible on a CPU.

The views come one of two ways. Random (the default): a sensor preset, a distance of 5-60 m and a
height, plus up to max_views - 1 more sensors around the person, each pitched at the person.
Rig (`rigs` set): a rig from configs/sensors with its fixed poses, the person anywhere on its
venue's field and every sensor in range seeing it, so a player near a pole is cut by that pole's
field of view and a player mid-field is seen from all sides, as in a recorded session. With
`rig_near_m` the person stands within that distance of one of the rig's sensors: drawn anywhere,
about 3 % of rig windows are the football poles' close views (the legs below the field of view,
or only the far sensors seeing the player), which are 8-10 % of a session's player-frames within
30 m of a sensor.

The pose is held for the whole sweep (10 Hz frames): within-sweep motion, which the session
simulator models, matters little for a single-person crop and would cost a pose per column group.
"""

from __future__ import annotations

import zlib
from dataclasses import dataclass, replace

import numpy as np
import torch
from scipy.spatial.transform import Rotation

from sportcap.body.model import BodyModel, load_body_model
from sportcap.errors import ConfigError
from sportcap.motion import library
from sportcap.records import Venue
from sportcap.sim.raycast import Raycaster
from sportcap.sim.sensors import SensorSpec, load_rig, presets, scan_pattern
from sportcap.venue import load_venue

BACKGROUND = 24  # part label of points not on the person


def split_of(trial: str, val_fraction: float = 0.15) -> str:
    """'train' or 'val' for a CMU trial, fixed by a hash of the trial id.

    Every conversion of one trial (the CMU set appears in several rig families) lands in the same
    split, so validation motion is never seen in training. By trial, not subject: the shared data
    has 22 subjects, too few to hold some out and keep the variety.
    """
    return "val" if zlib.crc32(trial.encode()) % 1000 < val_fraction * 1000 else "train"


@dataclass(frozen=True)
class SampleConfig:
    window: int = 8
    frame_rate_hz: float = 10.0
    max_points: int = 512  # per frame, padded; the model samples 256 of them
    distance_m: tuple[float, float] = (5.0, 60.0)
    sensor_height_m: tuple[float, float] = (1.5, 8.0)
    sensors: tuple[str, ...] = ("os1-128-1024", "os1-128-2048", "os1-64-1024", "vlp-16", "livox-avia-like")
    max_occluders: int = 3
    max_views: int = 3  # sensors seeing the person (1 to this many, uniformly)
    rigs: tuple[tuple[str, str], ...] = ()  # (rig, venue) names: rig views instead of random ones
    rig_near_m: float = 0.0  # > 0: rig windows put the person this close (ground plane) to one of the rig's sensors
    split: str = "train"
    seed: int = 0
    mirror: bool = True


def ground_venue(size: float = 200.0) -> Venue:
    """A flat ground and nothing else, for single-person scenes."""
    h = size / 2
    v = np.array([[-h, -h, 0], [h, -h, 0], [h, h, 0], [-h, h, 0]], dtype=np.float32)
    return Venue("ground", "none", size, size, v[:, :2].copy(), v, np.array([[0, 1, 2], [0, 2, 3]], np.int32),
                 np.zeros(2, np.int8), ("ground",), np.array([0.25], np.float32))


def anchor_labels(model: BodyModel) -> np.ndarray:
    """V anchor label per vertex: the nearest anchor among those of the vertex's own joint (rest mesh).

    The paper's joint-localised matching: a point is never matched to an anchor of another part.
    Vertices of joints without anchors take their nearest anchor overall.
    """
    s = model.data.sparkle
    v = model.data.v_template
    A = v[s.anchor_vertices]
    d = np.linalg.norm(v[:, None] - A[None], axis=-1)  # V x K
    same = s.vertex_joints[:, None] == s.anchor_joints[None]
    has = same.any(1)
    d_own = np.where(same, d, np.inf)
    return np.where(has, d_own.argmin(1), d.argmin(1)).astype(np.int64)


class PersonWindows(torch.utils.data.IterableDataset):
    """Endless stream of samples (dicts of tensors); each worker draws its own seeds."""

    def __init__(self, config: SampleConfig = SampleConfig(), clips: list[library.MotionClip] | None = None, model: BodyModel | None = None):
        self.cfg = config
        clips = library.read() if clips is None else clips
        self.clips = [c for c in clips if not c.mirrored and split_of(c.trial) == config.split]
        if not self.clips:
            raise ConfigError(f"no library clips in the {config.split!r} split")
        self.model = model or load_body_model()
        self.anchor_of_vertex = anchor_labels(self.model)
        self._patterns = {}
        self.rigs = []  # per rig: a fixed view per sensor and the field's length and width
        for rig, venue in config.rigs:
            v = load_venue(venue)
            views = []
            for sensor in load_rig(rig):
                if sensor.spec.model not in config.sensors:
                    raise ConfigError(f"rig {rig!r}: sensor preset {sensor.spec.model!r} is not in sensors {list(config.sensors)}")
                d = sensor.venue_directions(scan_pattern(sensor.spec, 0))
                views.append(_View(sensor.spec, sensor.position, d, *_azimuth_elevation(d)))
            self.rigs.append((views, np.array([v.field_length_m, v.field_width_m])))

    def __iter__(self):
        info = torch.utils.data.get_worker_info()
        worker = info.id if info is not None else 0
        rng = np.random.default_rng([self.cfg.seed, worker])
        # one caster per body count: refitting is the main cost, so never refit empty slots
        faces = self.model.faces.numpy().astype(np.int32)
        casters = [Raycaster(ground_venue(), faces, n) for n in range(1, self.cfg.max_occluders + 2)]
        while True:
            yield self.sample(rng, casters)

    def _pattern(self, name: str):
        """Rays of a preset and their azimuth / elevation (radians), cached."""
        if name not in self._patterns:
            spec = presets()[name]
            p = scan_pattern(spec, 0)
            self._patterns[name] = (spec, p, *_azimuth_elevation(p.directions))
        return self._patterns[name]

    def _motion(self, rng, T: int):
        """A random window of a random clip: pose T x 72 and transl T x 3 (clip frame)."""
        clip = self.clips[rng.integers(len(self.clips))]
        step = clip.fps / self.cfg.frame_rate_hz
        span = int(np.ceil(step * (T - 1))) + 1
        start = int(rng.integers(0, max(1, clip.frames - span + 1)))
        idx = np.minimum(start + np.round(np.arange(T) * step).astype(int), clip.frames - 1)
        window = replace(clip, global_orient=clip.global_orient[idx], body_pose=clip.body_pose[idx], transl=clip.transl[idx])
        if self.cfg.mirror and rng.random() < 0.5:
            window = library.mirror(window)
        return window.pose().reshape(T, -1), window.transl.copy(), window

    def _random_views(self, rng, spec, pattern, az, el, h: float, target: np.ndarray) -> list[_View]:
        """This sensor at the origin, and up to max_views - 1 more of the same kind around the person
        (rigs surround the pitch; the pipeline merges every sensor's points), each pitched so that
        the person sits inside its vertical field of view."""
        cfg = self.cfg
        origins = [np.array([0.0, 0.0, h])]
        for _ in range(int(rng.integers(1, cfg.max_views + 1)) - 1):
            dv = float(np.exp(rng.uniform(np.log(cfg.distance_m[0]), np.log(cfg.distance_m[1]))))
            psi = rng.uniform(-np.pi, np.pi)
            origins.append(np.array([target[0] + dv * np.cos(psi), target[1] + dv * np.sin(psi), rng.uniform(*cfg.sensor_height_m)]))
        return [_View(spec, o, pattern.directions, az, el, np.arctan2(1.0 - o[2], np.linalg.norm(target - o[:2])) + rng.normal(0, np.radians(3)))
                for o in origins]

    def _rig_scene(self, rng) -> tuple[list[_View], np.ndarray, float, str, np.ndarray]:
        """A rig's views of a person anywhere on its field: the sensors in range, the person's xy,
        the distance to the nearest sensor and its preset, and the xy of one of them (to put
        occluders in front of)."""
        views, field = self.rigs[rng.integers(len(self.rigs))]
        target = self._near_sensor(rng, views, field) if self.cfg.rig_near_m > 0 else rng.uniform(-0.5, 0.5, 2) * field
        d = np.array([np.linalg.norm(v.origin[:2] - target) for v in views])
        nearest = views[int(d.argmin())]
        seen = [v for v, dv in zip(views, d) if dv < v.spec.max_range_m] or [nearest]
        front = seen[rng.integers(len(seen))].origin[:2]
        return seen, target, float(d.min()), nearest.spec.model, front

    def _near_sensor(self, rng, views: list[_View], field: np.ndarray) -> np.ndarray:
        """A place on the field (xy) within rig_near_m of one of the sensors, uniform over the
        disc's part on the field (rejection: the poles stand behind the lines)."""
        r = self.cfg.rig_near_m
        for _ in range(1000):
            xy = views[rng.integers(len(views))].origin[:2] + r * np.sqrt(rng.random()) * _unit(rng.normal(size=2))
            if np.all(np.abs(xy) <= 0.5 * field):
                return xy
        raise ConfigError(f"rig_near_m {r:g}: no place on the {field[0]:g} x {field[1]:g} m field that close to a sensor")

    def _near_rays(self, view: _View, target: np.ndarray) -> np.ndarray:
        """Directions (R x 3) of the rays of `view` aimed near a person standing at `target` (xy):
        a 1.2 m-radius cylinder, ground to 2.5 m."""
        origin = view.origin
        h = float(origin[2])
        rel = np.asarray(target, np.float64) - origin[:2]
        d, phi = max(float(np.linalg.norm(rel)), 0.5), float(np.arctan2(rel[1], rel[0]))
        az = view.az
        el = view.el if view.tilt is None else view.el + view.tilt
        near_d = max(d - 1.5, 0.5)
        half = np.arctan2(1.2, max(d - 1.2, 0.5))
        d_az = np.abs(np.angle(np.exp(1j * (az - phi))))
        el_lo, el_hi = np.arctan2(-h, near_d), np.arctan2(2.5 - h, near_d if h < 2.5 else d + 1.5)
        rays = np.flatnonzero((d_az <= half) & (el >= el_lo) & (el <= el_hi))
        return view.directions[rays] if view.tilt is None else _tilted(view.directions[rays], az[rays], view.tilt)

    def _hits(self, caster, spec, origin, dirs, target, rng):
        """Cast one view: points kept (M x 3), whether each is on the person, its nearest vertex.

        Kept: what hit the person, plus what landed within 1.2 m of it above the ground cut a
        detector makes (occluders in contact, clutter): the crops the pipeline will feed.
        """
        origin = origin.astype(np.float32)
        hits = caster.cast(origin, dirs, spec.max_range_m)
        ok = np.isfinite(hits.distance) & (hits.distance >= spec.min_range_m) & (rng.random(len(dirs)) >= spec.dropout)
        r = np.where(ok, hits.distance, 0.0) + rng.normal(0, spec.range_noise_m, len(dirs))  # misses are inf
        p = origin + dirs.astype(np.float64) * r[:, None]
        near = ok & (np.linalg.norm(p[:, :2] - target, axis=1) < 1.2) & (p[:, 2] > 0.1)
        keep = np.flatnonzero((ok & (hits.body == 0)) | near)
        on = hits.body[keep] == 0
        b = hits.bary[keep]
        w = np.stack([1 - b[:, 0] - b[:, 1], b[:, 0], b[:, 1]], 1)
        vert = self.model.faces.numpy()[np.where(on, hits.face[keep], 0), w.argmax(1)]
        return p[keep], on, vert

    def sample(self, rng, casters: list[Raycaster]) -> dict[str, torch.Tensor]:
        cfg, T = self.cfg, self.cfg.window
        if self.rigs:
            views, target, d, name, front = self._rig_scene(rng)
        else:
            name = cfg.sensors[rng.integers(len(cfg.sensors))]
            spec, pattern, az, el = self._pattern(name)
            h = rng.uniform(*cfg.sensor_height_m)
            d = float(np.exp(rng.uniform(np.log(cfg.distance_m[0]), np.log(cfg.distance_m[1]))))
            phi = rng.uniform(-0.5, 0.5) if spec.pattern == "livox" else rng.uniform(-np.pi, np.pi)
            target = np.array([d * np.cos(phi), d * np.sin(phi)])
            front = np.zeros(2)  # the sensor
        # 1. the person and its occluders: motions moved so each starts at its place, random heading
        k = int(rng.integers(0, cfg.max_occluders + 1))
        caster = casters[k]
        bodies = []
        for b in range(1 + k):
            pose, transl, clip = self._motion(rng, T)
            if b == 0:
                place = target
            elif rng.random() < 0.5:  # in between
                f = rng.uniform(0.3, 0.9)
                place = front + (target - front) * f + rng.normal(0, 0.6, 2)
            else:  # in contact
                place = target + rng.normal(0, 0.5, 2) + 0.6 * _unit(rng.normal(size=2))
            yaw = rng.uniform(-np.pi, np.pi)
            pose, transl = _place(pose, transl, place, yaw)
            betas = np.clip(rng.normal(0, 0.9, self.model.num_betas), -2.5, 2.5)
            bodies.append((pose, transl, betas))
        f32 = lambda a: torch.as_tensor(np.asarray(a), dtype=torch.float32)  # noqa: E731
        pose = np.concatenate([b[0] for b in bodies])  # (1+k)*T x 72
        with torch.no_grad():
            betas = f32(np.repeat(np.stack([b[2] for b in bodies]), T, axis=0))
            out = self.model(f32(pose[:, :3]), f32(pose[:, 3:]), betas, f32(np.concatenate([b[1] for b in bodies])))
        verts = out.vertices.numpy().reshape(1 + k, T, -1, 3)
        # 2. the views (random ones drawn after the bodies: the rng's order fixes the cached windows)
        if not self.rigs:
            views = self._random_views(rng, spec, pattern, az, el, h, target)
        # the person moves (a run covers 3 m in a window): rays and crop follow its pelvis each frame
        track = out.joints.numpy().reshape(1 + k, T, 24, 3)[0, :, 0, :2].astype(np.float64)
        pts = np.zeros((T, cfg.max_points, 3), np.float32)
        part = np.full((T, cfg.max_points), BACKGROUND, np.int64)
        anchor = np.full((T, cfg.max_points), -1, np.int64)
        mask = np.zeros((T, cfg.max_points), bool)
        sensor_xy = np.zeros((T, cfg.max_points, 2), np.float32)
        for t in range(T):
            caster.set_bodies(verts[:, t])
            got = [self._hits(caster, v.spec, v.origin, self._near_rays(v, track[t]), track[t], rng) for v in views]
            p = np.concatenate([g[0] for g in got])
            seen_from = np.concatenate([np.repeat(v.origin[None, :2], len(g[0]), 0) for v, g in zip(views, got)])
            body_hit = np.concatenate([g[1] for g in got])
            vert = np.concatenate([g[2] for g in got])
            keep = np.arange(len(p))
            if len(keep) > cfg.max_points:
                keep = np.sort(rng.choice(keep, cfg.max_points, replace=False))
            n = len(keep)
            pts[t, :n] = p[keep]
            mask[t, :n] = True
            sensor_xy[t, :n] = seen_from[keep]
            part[t, :n] = np.where(body_hit[keep], self.model.data.sparkle.vertex_joints[vert[keep]], BACKGROUND)
            anchor[t, :n] = np.where(body_hit[keep], self.anchor_of_vertex[vert[keep]], -1)
        s = self.model.data.sparkle
        J = out.joints.numpy().reshape(1 + k, T, 24, 3)[0]
        A = verts[0][:, s.anchor_vertices]
        return {
            "points": torch.from_numpy(pts), "mask": torch.from_numpy(mask), "part": torch.from_numpy(part),
            "anchor": torch.from_numpy(anchor), "sensor_xy": torch.from_numpy(sensor_xy), "joints": f32(J), "anchors": f32(A),
            "global_orient": f32(pose[:T, :3]), "body_pose": f32(pose[:T, 3:]),
            "betas": f32(bodies[0][2]), "transl": f32(bodies[0][1]),
            "distance": torch.tensor(d, dtype=torch.float32), "occluders": torch.tensor(k),
            "sensor": torch.tensor(cfg.sensors.index(name)), "views": torch.tensor(len(views)),
        }


@dataclass(frozen=True)
class _View:
    """One sensor seeing the window: its rays (N x 3, with azimuth and elevation, radians) from
    `origin`, either pitched up by `tilt` about each ray's azimuth (a random view aimed at the
    person) or, with tilt None, already in the venue frame (a rig's fixed pose)."""

    spec: SensorSpec
    origin: np.ndarray
    directions: np.ndarray
    az: np.ndarray
    el: np.ndarray
    tilt: float | None = None


def _azimuth_elevation(dirs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Azimuth and elevation (N each, radians, float64) of N x 3 unit ray directions."""
    d = dirs.astype(np.float64)
    return np.arctan2(d[:, 1], d[:, 0]), np.arcsin(np.clip(d[:, 2], -1, 1))


def _tilted(dirs: np.ndarray, az: np.ndarray, tilt: float) -> np.ndarray:
    """Ray directions (N x 3) raised by `tilt` radians in elevation, each about its own azimuth.

    Near the person (a narrow azimuth window) this equals pitching the sensor towards it.
    """
    el = np.arcsin(np.clip(dirs[:, 2], -1, 1)) + tilt
    return np.stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)], 1).astype(np.float32)


def _unit(v: np.ndarray) -> np.ndarray:
    return v / max(float(np.linalg.norm(v)), 1e-9)


def _place(pose: np.ndarray, transl: np.ndarray, xy: np.ndarray, yaw: float) -> tuple[np.ndarray, np.ndarray]:
    """Rotate a motion about z by yaw and move its first frame's pelvis over xy."""
    Rz = Rotation.from_rotvec([0.0, 0.0, yaw])
    pose = pose.copy()
    pose[:, :3] = (Rz * Rotation.from_rotvec(pose[:, :3])).as_rotvec()
    t = Rz.apply(transl - np.array([transl[0, 0], transl[0, 1], 0.0]))
    t[:, :2] += xy
    return pose, t
