"""Training data for Sparkle: simulated windows cached to disk once, augmented on every read.

Simulating a window costs ~0.1 s of CPU (posing meshes, casting rays), a training step on it
~5 ms, so the trainer does not simulate on the fly: `build` writes shards of windows (points
farthest-point sampled to 256 and normalised, so float16 keeps millimetres, and the azimuth the
window is seen from) and `Windows` serves them with a rotation about the vertical and point
dropout each time. The rotation is random (exact for this data: a person seen from another
azimuth, which multiplies the variety of a small cache) or, for a view-aligned model, the one that
puts the seeing sensors on the +x side, jittered a little.
"""

from __future__ import annotations

import hashlib
import json
import os
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

from sportcap.atomic import NPZ_ERRORS, atomic_path, read_npz
from sportcap.body.asset import DEFAULT_ASSET
from sportcap.body.lbs import batch_rodrigues, matrix_to_axis_angle
from sportcap.config import find_config
from sportcap.errors import ConfigError, InputError
from sportcap.motion.library import DEFAULT_LIBRARY
from sportcap.sim.samples import PersonWindows, SampleConfig
from sportcap.sparkle.estimate import NUM_POINTS
from sportcap.sparkle.points import (
    farthest_point_sample,
    gather_points,
    normalise,
    turn,
    view_azimuth,
    yaw_matrix,
)

# Changed whenever what a shard stores changes, so a shard of another version is refused: version 4
# holds the view azimuth, the anchor labels of the current anchor set, and the settings and source
# files the shard was simulated from.
DATA_VERSION = "sportcap-windows-4"
KEYS_F16 = ("points",)
KEYS_F32 = ("joints", "anchors", "global_orient", "body_pose", "betas", "distance", "view")
VIEW_JITTER = np.radians(10.0)  # aligned training: the view direction is exact in the pipeline, so only a little
KEYS_INT = ("part", "anchor", "occluders", "views", "sensor")


class DataError(InputError):
    pass


def build(cfg: SampleConfig, windows: int, path: str | os.PathLike, progress: bool = True) -> Path:
    """Simulate `windows` samples of `cfg` into one .npz shard (atomic)."""
    it = iter(PersonWindows(cfg))
    cols: dict[str, list] = {k: [] for k in (*KEYS_F16, *KEYS_F32, *KEYS_INT, "mask")}
    t0 = time.monotonic()
    for i in range(windows):
        s = next(it)
        idx, valid = farthest_point_sample(s["points"], s["mask"], NUM_POINTS)
        pts = gather_points(s["points"], idx)
        cols["view"].append(view_azimuth(pts[None], gather_points(s["sensor_xy"], idx)[None], valid[None])[0].numpy())
        pts, centre = normalise(pts[None], valid[None])
        cols["points"].append(pts[0].numpy().astype(np.float16))
        cols["mask"].append(valid.numpy())
        cols["part"].append(np.where(valid, gather_points(s["part"], idx), -1).astype(np.int8))
        cols["anchor"].append(np.where(valid, gather_points(s["anchor"], idx), -1).astype(np.int8))
        c = centre[0].numpy()
        cols["joints"].append(s["joints"].numpy() - c)
        cols["anchors"].append(s["anchors"].numpy() - c)
        for k in ("global_orient", "body_pose", "betas", "distance"):
            cols[k].append(s[k].numpy())
        for k in ("occluders", "views", "sensor"):
            cols[k].append(s[k].numpy().astype(np.int16))
        if progress and (i + 1) % 200 == 0:
            rate = (i + 1) / (time.monotonic() - t0)
            print(f"  {path}: {i + 1}/{windows} windows, {rate:.1f}/s, {(windows - i - 1) / rate / 60:.1f} min left", flush=True)
    arrays = {k: np.stack(v) for k, v in cols.items()}
    arrays["version"] = np.array(DATA_VERSION)
    arrays["recipe"] = np.array(json.dumps(recipe(cfg, windows), sort_keys=True))
    arrays["split"] = np.array(cfg.split)
    arrays["seed"] = np.array(cfg.seed)
    with atomic_path(path) as tmp:
        np.savez(tmp, **arrays)
    return Path(path)


def _settings(cfg: SampleConfig) -> dict:
    """Every SampleConfig field of cfg, as JSON values."""
    return json.loads(json.dumps({k: getattr(cfg, k) for k in SampleConfig.__dataclass_fields__}))


def recipe(cfg: SampleConfig, windows: int) -> dict:
    """What a shard is simulated from, as JSON values: every SampleConfig field, the window count
    and a content hash of each file the windows come from beside the code (the body asset, the
    motion library, each rig's sensor and venue config), so editing one invalidates a cache."""
    files = {"body asset": DEFAULT_ASSET, "motion library": DEFAULT_LIBRARY}
    for rig, venue in cfg.rigs:
        files[f"rig {rig}"], files[f"venue {venue}"] = find_config("sensors", rig), find_config("venues", venue)
    digest = {f"sha256 of {k}": hashlib.sha256(Path(p).read_bytes()).hexdigest()[:16] for k, p in files.items()}
    return {**_settings(cfg), "windows": windows, **digest}


def check(path: str | os.PathLike, cfg: SampleConfig, windows: int) -> None:
    """Raise DataError naming the shard at path and the first setting it was simulated with other
    than `cfg` and `windows` ask: a cache is shared between runs only when their data agrees. A
    SampleConfig field the stored recipe lacks was added after the shard was simulated, which then
    had the field's default (a new field's default keeps the windows as they were)."""
    try:
        with np.load(path, allow_pickle=False) as z:
            version = str(z["version"]) if "version" in z.files else "none"
            stored = json.loads(str(z["recipe"])) if "recipe" in z.files else None
    except NPZ_ERRORS as e:  # only two small members: read_npz would load all of a 157 MB shard
        raise DataError(f"{path}: not a readable window shard ({e})") from None
    if version != DATA_VERSION or stored is None:
        raise DataError(f"{path}: not a {DATA_VERSION} shard (version {version}); delete it to simulate it again")
    want = recipe(cfg, windows)
    stored = {**_settings(SampleConfig()), **stored}
    for k in sorted(set(want) | set(stored)):
        if stored.get(k) != want.get(k):
            raise DataError(f"{path}: simulated with {k}={stored.get(k)}, this run asks for {k}={want.get(k)}; "
                            "give the run its own --data directory")


def read(paths: list[str | os.PathLike]) -> dict[str, np.ndarray]:
    """Concatenate shards; a foreign or mixed-split shard raises DataError naming it."""
    if not paths:
        raise DataError("no data shards given")
    shards = [read_npz(p, DataError, "window shard") for p in paths]
    for p, s in zip(paths, shards):
        if str(s.get("version")) != DATA_VERSION:
            raise DataError(f"{p}: not a {DATA_VERSION} shard (version {s.get('version')})")
    splits = {str(s["split"]) for s in shards}
    if len(splits) > 1:
        raise DataError(f"{paths[0]}...: shards mix splits {sorted(splits)}")
    return {k: np.concatenate([s[k] for s in shards]) for k in shards[0] if shards[0][k].ndim > 0}


class Windows(torch.utils.data.Dataset):
    """Cached windows as training batches (dicts of tensors, the keys `sparkle.model.losses` reads)."""

    def __init__(self, arrays: dict[str, np.ndarray], augment: bool, drop_max: float = 0.3):
        self.a = arrays
        self.augment = augment
        self.drop_max = drop_max

    def __len__(self) -> int:
        return len(self.a["points"])

    def batch(self, index: np.ndarray, rng: np.random.Generator | None = None, align: bool = False) -> dict[str, torch.Tensor]:
        """Windows `index` as one batch. With augment: a yaw and point dropout per window, the yaw
        random, or with align the view-aligning one plus up to VIEW_JITTER. Without augment: the
        stored frame, or with align exactly the view-aligned one (as the pipeline feeds it)."""
        a, B = self.a, len(index)
        f = lambda x: torch.from_numpy(np.ascontiguousarray(x)).float()  # noqa: E731
        pts, J, A = f(a["points"][index]), f(a["joints"][index]), f(a["anchors"][index])
        mask = torch.from_numpy(a["mask"][index])
        go = f(a["global_orient"][index])
        yaw = None
        if align:
            yaw = -f(a["view"][index])
            if self.augment:
                yaw = yaw + torch.from_numpy(rng.uniform(-VIEW_JITTER, VIEW_JITTER, B)).float()
        elif self.augment:
            yaw = torch.from_numpy(rng.uniform(-np.pi, np.pi, B)).float()
        if yaw is not None:
            Rz = yaw_matrix(yaw)
            pts, J, A = turn(Rz, pts), turn(Rz, J), turn(Rz, A)
            T = go.shape[1]
            G = batch_rodrigues(go.reshape(-1, 3)).reshape(B, T, 3, 3)
            go = matrix_to_axis_angle((Rz[:, None] @ G).reshape(-1, 3, 3)).reshape(B, T, 3)
        if self.augment:
            drop = torch.from_numpy(rng.uniform(0, self.drop_max, (B, 1, 1))).float()
            mask = mask & (torch.from_numpy(rng.random(mask.shape)).float() >= drop)
            pts = pts * mask[..., None]
        part = torch.from_numpy(a["part"][index].astype(np.int64))
        anchor = torch.from_numpy(a["anchor"][index].astype(np.int64))
        return {
            "points": pts, "mask": mask, "part": part.clamp_min(0), "anchor": anchor, "joints": J, "anchors": A,
            "global_orient": go, "body_pose": f(a["body_pose"][index]), "betas": f(a["betas"][index]),
            "distance": f(a["distance"][index]), "occluders": torch.from_numpy(a["occluders"][index].astype(np.int64)),
        }


RIG_KEYS = ("rigs", "rig_train_windows", "rig_val_windows", "near_m", "near_train_windows", "near_val_windows")
CACHE_KEYS = ("train_windows", "val_windows", "shards", "seed")  # how much to simulate and from which seed
# The views of a shard (random ones, a rig's, a rig's with the person near a sensor): its file
# name's infix and its simulation seed's offset
KINDS = {"random": ("", 0), "rig": ("rig_", 200), "near": ("near_", 300)}


def sample_config(d: dict, split: str, seed: int, kind: str = "random") -> SampleConfig:
    """SampleConfig from a config's `data` section (keys validated: an unknown key names itself)
    for windows of one of KINDS: random views, or seen by the section's `rigs` ({sensors, venue}
    each), with kind "near" the person within `near_m` of one of the rig's sensors."""
    names = set(SampleConfig.__dataclass_fields__) - {"split", "seed", "rigs", "rig_near_m"}
    bad = sorted(set(d) - names - set(CACHE_KEYS) - set(RIG_KEYS))
    if bad:
        raise ConfigError(f"data: unknown key {bad[0]!r} (known: {', '.join(sorted(names | set(CACHE_KEYS) | set(RIG_KEYS)))})")
    if kind not in KINDS:
        raise ConfigError(f"window kind {kind!r} is not one of {tuple(KINDS)}")
    kw = {k: tuple(v) if isinstance(v, list) else v for k, v in d.items() if k in names}
    rigs = tuple((r["sensors"], r["venue"]) for r in d.get("rigs") or ()) if kind != "random" else ()
    if kind != "random" and not rigs:
        raise ConfigError(f"data: {kind} windows asked for but no rigs given")
    near = float(d.get("near_m", 0.0)) if kind == "near" else 0.0
    if kind == "near" and near <= 0:
        raise ConfigError("data: near windows asked for but near_m is not set")
    return replace(SampleConfig(**kw), split=split, seed=seed, rigs=rigs, rig_near_m=near)
