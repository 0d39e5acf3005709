"""`sportcap simulate`: a multi-LiDAR session of simulated play, with WorldPose-style ground truth.

The loop runs over body-pose samples at `sim_rate_hz` (50 Hz: five poses per 100 ms sweep). At
each sample every player is posed once, the body mesh refitted, and each sensor casts the rays it
fires within half a sample of that time, so motion during a sweep is real (a sprinter moves up to
0.9 m per sweep; the pose is at most 10 ms off, 9 cm at 9 m/s). Finished sweeps stream to MCAP;
nothing but the ground truth grows with the session.
"""

from __future__ import annotations

import contextlib
import json
import os
import platform
import time
from collections import deque
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch

from sportcap.atomic import atomic_path
from sportcap.body.model import BodyModel, load_body_model
from sportcap.errors import ConfigError, InputError
from sportcap.formats.lidar_mcap import LidarMcapWriter
from sportcap.motion import library
from sportcap.records import SensorFrame, SensorPose, Venue
from sportcap.sim.animate import (
    BodyMotion,
    ClipFeatures,
    animate,
    clip_features,
    select_clips,
)
from sportcap.sim.kit import body_reflectivity
from sportcap.sim.play import SPORT, simulate_play
from sportcap.sim.raycast import Hits, Raycaster
from sportcap.sim.samples import split_of
from sportcap.sim.sensors import Sensor, load_rig, scan_pattern
from sportcap.venue import load_venue

SIMULATOR_VERSION = 4  # raised whenever the same config simulates a different session (2: motion playback keeps feet planted; 3: players do not pass through each other; 4: open play starts from a kick-off, kit and skin reflect by team and player)


@dataclass(frozen=True)
class SimConfig:
    venue: str = "football"
    sensors: str = "football-4x-os1-128"  # a rig YAML, or a name in configs/sensors
    players: int = 22
    duration_s: float = 60.0
    seed: int = 0
    scenario: str = "open"
    motions: str | None = None  # library .npz or folder of BVH / DeepMimic; None = built-in CMU library
    motion_split: str | None = None  # "train" / "val": only clips whose trial is in that split (samples.split_of)
    sim_rate_hz: float = 50.0
    frame_rate_hz: float = 10.0  # ground-truth frames (the LiDARs' nominal rate)

    def __post_init__(self):  # every caller (simulate, demo, the benches) gets the same one-line errors
        if self.players < 1:
            raise ConfigError(f"--players must be at least 1, got {self.players}")
        if not self.duration_s > 0:
            raise ConfigError(f"--duration must be positive, got {self.duration_s}")


@dataclass(frozen=True)
class SimResult:
    frames: int
    sweeps: int
    points: int
    seconds: float
    files: dict[str, str]


def load_motions(path: str | None) -> list[library.MotionClip]:
    """The built-in library, a library file, or a folder / file of BVH or DeepMimic mocap."""
    if path is None:
        return library.read()
    p = Path(path)
    if p.is_file() and p.suffix == ".npz":
        clips = library.read(p)
    else:
        from sportcap.motion.importer import ImportFailure, import_paths

        clips = [c for c in import_paths([p]) if not isinstance(c, ImportFailure)]
    if not clips:
        raise InputError(f"{path}: no usable motion clip (need a sportcap library .npz or BVH / DeepMimic files)")
    return clips


def split_clips(clips: list[library.MotionClip], split: str | None) -> list[library.MotionClip]:
    """The clips whose trial is in `split` ("train" or "val", as Sparkle's training splits them);
    None: all. Held-out ("val") motion lets the pose evaluation run on trials never trained on."""
    if split is None:
        return clips
    if split not in ("train", "val"):
        raise ConfigError(f"motion split must be train or val, not {split!r}")
    kept = [c for c in clips if split_of(c.trial) == split]
    if not kept:
        raise InputError(f"no motion clip has its trial in the {split} split")
    return kept


def _legs(model: BodyModel, betas: np.ndarray) -> np.ndarray:
    """Standing pelvis height (pelvis to sole) of bodies with these betas: N."""
    with torch.no_grad():
        v = model.rest_vertices(torch.as_tensor(betas, dtype=torch.float32))
        j = model.rest_joints(torch.as_tensor(betas, dtype=torch.float32))
    return (j[:, 0, 1] - v[..., 1].min(1).values).numpy().astype(np.float64)


def features(model: BodyModel, clips: list[library.MotionClip]) -> list[ClipFeatures]:
    """What playback needs of each clip (sim.animate.clip_features), on its own body's shape."""
    betas = np.stack([c.betas for c in clips])
    with torch.no_grad():
        rest = model.rest_joints(torch.as_tensor(betas, dtype=torch.float32)).double().numpy()
    return [clip_features(c, leg, r) for c, leg, r in zip(clips, _legs(model, betas), rest)]


def plan(cfg: SimConfig, venue: Venue, model: BodyModel) -> tuple[BodyMotion, np.ndarray]:
    """Trajectories and body motion for the whole session: motion (P x S samples) and team (P)."""
    if SPORT.get(cfg.scenario, venue.sport) != venue.sport:
        raise ConfigError(f"scenario {cfg.scenario!r} is played on a {SPORT[cfg.scenario]} venue, not on {venue.name!r} (--venue)")
    rng = np.random.default_rng(cfg.seed)
    traj = simulate_play(
        cfg.scenario, cfg.players, cfg.duration_s, (venue.field_length_m, venue.field_width_m), cfg.seed, cfg.sim_rate_hz
    )
    clips = select_clips(split_clips(load_motions(cfg.motions), cfg.motion_split), venue.sport)
    feats = features(model, clips + [library.mirror(c) for c in clips if not c.mirrored])
    betas = np.clip(rng.normal(0.0, 0.8, (cfg.players, model.num_betas)), -2.0, 2.5)
    motion = animate(traj, feats, betas, _legs(model, betas), cfg.seed + 1)
    return motion, traj.team


def _pose(model: BodyModel, shaped, motion: BodyMotion, s: int, j0: torch.Tensor):
    """Vertices P x V x 3 and joints P x 24 x 3 of all players at sample s."""
    f = lambda a: torch.as_tensor(a, dtype=torch.float32)  # noqa: E731
    with torch.no_grad():
        out = model.forward_shaped(shaped, f(motion.global_orient[:, s]), f(motion.body_pose[:, s]), f(motion.transl[:, s]) - j0)
    return out.vertices.numpy(), out.joints.numpy()


class _Patterns:
    """Scan patterns and their venue-frame directions; a spinning sensor's is the same every sweep."""

    def __init__(self):
        self._cache: dict[str, tuple] = {}

    def get(self, sensor: Sensor, index: int):
        if sensor.spec.pattern != "spinning":
            p = scan_pattern(sensor.spec, index)
            return p, sensor.venue_directions(p)
        if sensor.name not in self._cache:
            p = scan_pattern(sensor.spec, 0)
            self._cache[sensor.name] = (p, sensor.venue_directions(p))
        return self._cache[sensor.name]


class _Sweep:
    """One sensor's sweep in progress: its rays grouped by pose sample, and the returns so far."""

    def __init__(self, sensor: Sensor, index: int, sample_ns: int, patterns: _Patterns):
        self.sensor, self.index = sensor, index
        self.stamp_ns = sensor.sweep_start_ns(index)
        self.pattern, self.dirs = patterns.get(sensor, index)
        t = self.stamp_ns + self.pattern.time_offset_ns
        self.sample = np.floor((t + sample_ns // 2) / sample_ns).astype(np.int64)  # nearest pose sample
        self.parts: list[tuple[np.ndarray, Hits]] = []

    @property
    def last_sample(self) -> int:
        return int(self.sample[-1])

    def cast(self, caster: Raycaster, s: int) -> None:
        idx = np.flatnonzero(self.sample == s)
        if len(idx):
            self.parts.append((idx, caster.cast(self.sensor.position, self.dirs[idx], self.sensor.spec.max_range_m)))

    def finish(self, venue: Venue, vertex_joints: np.ndarray, body_faces: np.ndarray, body_refl: np.ndarray, rng) -> SensorFrame:
        """Returns with noise, dropout and intensity (body_refl: P x 24 reflectivity of each
        player's parts, sim.kit), in the sensor frame, with labels."""
        spec = self.sensor.spec
        idx = np.concatenate([i for i, _ in self.parts]) if self.parts else np.zeros(0, np.int64)
        cat = lambda name: np.concatenate([getattr(h, name) for _, h in self.parts]) if self.parts else np.zeros(0)  # noqa: E731
        dist, body, face, bary, cos = (cat(n) for n in ("distance", "body", "face", "bary", "cos_incidence"))
        keep = np.isfinite(dist) & (dist >= spec.min_range_m) & (rng.random(len(dist)) >= spec.dropout)
        idx, dist, body, face, cos = idx[keep], dist[keep], body[keep], face[keep], cos[keep]
        bary = bary[keep].reshape(-1, 2)
        order = np.argsort(idx, kind="stable")  # back to firing order
        idx, dist, body, face, cos, bary = idx[order], dist[order], body[order], face[order], cos[order], bary[order]
        r = dist + rng.normal(0.0, spec.range_noise_m, len(dist))
        pts = self.pattern.directions[idx] * r[:, None]
        on_body = body >= 0
        labels = np.full((len(r), 2), -1, dtype=np.int16)
        if on_body.any():
            w = np.stack([1 - bary[:, 0] - bary[:, 1], bary[:, 0], bary[:, 1]], 1)[on_body]
            corner = body_faces[face[on_body], w.argmax(1)]  # the hit triangle's nearest vertex
            labels[on_body, 0] = body[on_body]
            labels[on_body, 1] = vertex_joints[corner]
        refl = venue.reflectivity[venue.face_material[np.where(on_body, 0, face)]]
        refl[on_body] = body_refl[labels[on_body, 0], labels[on_body, 1]]
        intensity = np.clip(255.0 * refl * (0.3 + 0.7 * cos) * rng.uniform(0.9, 1.1, len(r)), 0, 255)
        return SensorFrame(
            sensor=self.sensor.name, stamp_ns=int(self.stamp_ns), points=pts.astype(np.float32),
            intensity=intensity.astype(np.float32), time_offset_ns=self.pattern.time_offset_ns[idx].astype(np.uint32),
            ring=self.pattern.ring[idx].astype(np.uint16), labels=labels,
        )


@contextlib.contextmanager
def _one_torch_thread():
    """torch on one thread for the whole simulation, then the caller's count again. One thread:
    its worker thread and warp take the cores, and the session does not depend on the caller's
    count (float sums differ in the last bit between thread counts). Restored: the demo processes
    the session next in the same process, and a pose stage left on one thread ran at about 60 % of
    its speed."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(threads)


@_one_torch_thread()
def simulate(cfg: SimConfig, out_dir: str | os.PathLike, progress: bool = True) -> SimResult:
    """Write session.mcap, gt.npz, gt_tracks.txt and scene.json into out_dir."""
    from tqdm import tqdm

    t0 = time.time()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    venue = load_venue(cfg.venue)
    rig = load_rig(cfg.sensors)
    model = load_body_model()
    motion, team = plan(cfg, venue, model)
    body_refl = body_reflectivity(team, venue.sport, cfg.seed + 11)
    P, S = motion.transl.shape[:2]
    sample_ns = round(1e9 / cfg.sim_rate_hz)
    gt_every = int(round(cfg.sim_rate_hz / cfg.frame_rate_hz))
    n_frames = (S - 1) // gt_every + 1
    faces = model.faces.numpy().astype(np.int32)
    vertex_joints = model.data.sparkle.vertex_joints.astype(np.int16)
    caster = Raycaster(venue, faces, max_bodies=max(P, 1))
    shaped = model.shaped(torch.as_tensor(motion.betas, dtype=torch.float32))
    j0 = shaped[1][:, 0]
    rng = np.random.default_rng(cfg.seed + 7)
    end_ns = int(cfg.duration_s * 1e9)
    patterns = _Patterns()
    sweeps = {s.name: _Sweep(s, 0, sample_ns, patterns) for s in rig if s.sweep_start_ns(0) + s.spec.period_ns <= end_ns}
    gt_joints = np.full((P, n_frames, 24, 3), np.nan, dtype=np.float32)
    n_sweeps = n_points = 0
    poses = [SensorPose(s.name, s.position, s.rotation) for s in rig]
    meta = {"config": json.dumps(asdict(cfg)), "generator": "sportcap simulate"}
    mcap_path = out / "session.mcap"
    bar = tqdm(total=n_frames, unit="frame", desc="simulating", disable=not progress)
    # Pose the next samples in a worker thread while warp refits and casts this one: both release
    # the GIL, so the two cores overlap the skinning with the ray casting.
    pool = ThreadPoolExecutor(max_workers=1)
    with pool, LidarMcapWriter(mcap_path, poses, metadata=meta) as writer:
        ahead: deque = deque(pool.submit(_pose, model, shaped, motion, k, j0) for k in range(min(2, S)))
        for s in range(S):
            verts, joints = ahead.popleft().result()
            if s + 2 < S:
                ahead.append(pool.submit(_pose, model, shaped, motion, s + 2, j0))
            active = [w for w in sweeps.values() if w.sample[0] <= s <= w.last_sample]
            gt_frame = s % gt_every == 0
            if gt_frame:
                gt_joints[:, s // gt_every] = joints
                bar.update(1)
            if not active:
                continue
            caster.set_bodies(verts)
            for w in active:
                w.cast(caster, s)
                if s == w.last_sample:
                    frame = w.finish(venue, vertex_joints, faces, body_refl, rng)
                    writer.write(frame)
                    n_sweeps += 1
                    n_points += len(frame.points)
                    nxt = _Sweep(w.sensor, w.index + 1, sample_ns, patterns)
                    if nxt.stamp_ns + nxt.sensor.spec.period_ns <= end_ns:
                        sweeps[w.sensor.name] = nxt
                        nxt.cast(caster, s)  # its first rays share this pose sample
                    else:
                        del sweeps[w.sensor.name]
    bar.close()
    files = {"mcap": str(mcap_path)}
    files.update(_write_ground_truth(out, cfg, motion, team, gt_joints, gt_every, j0.numpy()))
    files["scene"] = str(_write_scene(out, cfg, model, n_frames, rig))
    return SimResult(n_frames, n_sweeps, n_points, time.time() - t0, files)


def _atomic(path: Path, write) -> Path:
    with atomic_path(path) as tmp:
        write(tmp)
    return path


def _write_ground_truth(out: Path, cfg: SimConfig, motion: BodyMotion, team, joints, every: int, j0) -> dict[str, str]:
    """gt.npz (WorldPose layout at the LiDAR frames) and gt_tracks.txt (MOTChallenge-3D, pelvis)."""
    sl = slice(0, None, every)
    T = joints.shape[1]
    ts = (np.arange(T) * (1e9 / cfg.frame_rate_hz)).astype(np.int64)
    arrays = dict(
        betas=motion.betas.astype(np.float32),
        global_orient=motion.global_orient[:, sl].astype(np.float32),
        body_pose=motion.body_pose[:, sl].astype(np.float32),
        transl=(motion.transl[:, sl] - j0[:, None]).astype(np.float32),
        joints=joints,
        timestamps_ns=ts,
        fps=np.array(cfg.frame_rate_hz),
        player_ids=np.arange(1, len(team) + 1),
        team=team.astype(np.int8),
    )

    def npz(tmp):
        with open(tmp, "wb") as f:
            np.savez_compressed(f, **arrays)

    def mot(tmp):
        pel = joints[:, :, 0]
        with open(tmp, "w") as f:
            for t in range(T):
                for p in range(len(team)):
                    if np.isfinite(pel[p, t]).all():
                        x, y, z = pel[p, t]
                        f.write(f"{t + 1},{p + 1},-1,-1,-1,-1,1,{x:.4f},{y:.4f},{z:.4f}\n")

    return {"gt": str(_atomic(out / "gt.npz", npz)), "gt_tracks": str(_atomic(out / "gt_tracks.txt", mot))}


def is_current(folder: str | os.PathLike) -> bool:
    """Whether the session in folder was simulated by this simulator version (scene.json says)."""
    try:
        scene = json.loads((Path(folder) / "scene.json").read_text())
    except (OSError, ValueError):
        return False
    return (Path(folder) / "gt.npz").is_file() and scene.get("versions", {}).get("simulator") == SIMULATOR_VERSION


def _write_scene(out: Path, cfg: SimConfig, model: BodyModel, n_frames: int, rig: list[Sensor]) -> Path:
    import warp

    import sportcap

    scene = {
        "config": asdict(cfg),
        "frames": n_frames,
        "versions": {
            "simulator": SIMULATOR_VERSION, "sportcap": sportcap.__version__, "python": platform.python_version(), "numpy": np.__version__,
            "torch": torch.__version__, "warp": warp.__version__,
        },
        "body_model": model.data.meta,
        "sensor_positions": {s.name: np.asarray(s.position, float).tolist() for s in rig},
        "regenerate": f"sportcap simulate --venue {cfg.venue} --players {cfg.players} --duration {cfg.duration_s:g} "
        f"--sensors {cfg.sensors} --seed {cfg.seed} --scenario {cfg.scenario}" + (f" --motions {cfg.motions}" if cfg.motions else "")
        + (f" --motion-split {cfg.motion_split}" if cfg.motion_split else ""),
    }
    return _atomic(out / "scene.json", lambda tmp: tmp.write_text(json.dumps(scene, indent=1, default=str)))
