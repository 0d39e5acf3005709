"""Motion clips on the body model, and the library file that holds many of them.

A clip is SMPL-format motion in a Z-up world (metres): per frame `global_orient (T,3)`,
`body_pose (T,69)`, `transl (T,3)`, plus the `betas (10,)` of the body it was retargeted to, so a
WorldPose-style consumer drives the body model with it directly.

The library file (`read`/`write`) is one compressed .npz: frames of all clips concatenated
(pose as float16, about 0.1 degree, to keep the CMU library near 5 MB), clip boundaries, and one
JSON document with every clip's metadata. No pickles.
"""

from __future__ import annotations

import json
import os
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from sportcap.atomic import atomic_path, read_npz
from sportcap.body.skeleton import MIRROR, NUM_JOINTS
from sportcap.errors import InputError

FORMAT_VERSION = 1
DEFAULT_LIBRARY = Path(__file__).parent / "assets" / "cmu_motions_v1.npz"


class LibraryError(InputError):
    """An unreadable or inconsistent library file; the message names it."""


@dataclass(frozen=True)
class MotionClip:
    name: str
    trial: str  # CMU subject_trial, e.g. "02_01" (train/validation splits go by trial)
    fps: float
    global_orient: np.ndarray  # T x 3 axis-angle, body frame -> Z-up world
    body_pose: np.ndarray  # T x 69
    transl: np.ndarray  # T x 3 metres
    betas: np.ndarray  # 10
    description: str = ""
    tags: tuple[str, ...] = ()
    source: str = ""  # file it was imported from
    family: str = ""  # source rig family
    retarget_error_mm: float = float("nan")  # mean joint position error of the retargeting
    mirrored: bool = False
    extra: dict = field(default_factory=dict)

    @property
    def frames(self) -> int:
        return int(self.transl.shape[0])

    @property
    def duration_s(self) -> float:
        return self.frames / self.fps

    def pose(self) -> np.ndarray:
        """T x 24 x 3 axis-angle, joint 0 = global orientation."""
        return np.concatenate([self.global_orient, self.body_pose], axis=1).reshape(-1, NUM_JOINTS, 3)

    def summary(self) -> dict:
        return {
            "name": self.name, "trial": self.trial, "tags": list(self.tags), "frames": self.frames,
            "fps": round(self.fps, 3), "duration_s": round(self.duration_s, 3),
            "retarget_error_mm": round(float(self.retarget_error_mm), 2), "family": self.family,
            "description": self.description, "source": self.source, "mirrored": self.mirrored,
        }


def resample(clip: MotionClip, fps: float) -> MotionClip:
    """The clip at another frame rate: slerp per joint rotation, linear translation."""
    t_old = np.arange(clip.frames) / clip.fps
    n_new = max(1, int(np.floor(t_old[-1] * fps + 1e-6)) + 1)
    t_new = np.arange(n_new) / fps
    pose = clip.pose()
    if clip.frames == 1:
        new_pose = np.repeat(pose, n_new, axis=0)
        transl = np.repeat(clip.transl, n_new, axis=0)
    else:
        new_pose = np.stack(
            [Slerp(t_old, Rotation.from_rotvec(pose[:, j]))(np.minimum(t_new, t_old[-1])).as_rotvec() for j in range(NUM_JOINTS)], axis=1
        )
        transl = np.stack([np.interp(t_new, t_old, clip.transl[:, k]) for k in range(3)], axis=1)
    return replace(
        clip, fps=float(fps), global_orient=new_pose[:, 0], body_pose=new_pose[:, 1:].reshape(n_new, -1), transl=transl
    )


_FLIP = np.diag([-1.0, 1.0, 1.0])  # x -> -x: in the body frame x is the subject's left


def mirror(clip: MotionClip, rest_pelvis: np.ndarray | None = None) -> MotionClip:
    """Left-right mirror image of a clip (reflected across the world plane x = 0).

    Assumes a left-right symmetric body (the default model is, to 0.3 mm). Local rotations of
    swapped joints are conjugated by the reflection (axis-angle (x, y, z) -> (x, -y, -z)); the
    global orientation becomes F R F; the pelvis position reflects.
    rest_pelvis: the body's zero-pose pelvis joint (3,), zero for the default model.
    """
    pose = clip.pose()
    local = pose[:, MIRROR[1:]] * np.array([1.0, -1.0, -1.0])
    R0 = Rotation.from_rotvec(pose[:, 0]).as_matrix()
    g = Rotation.from_matrix(_FLIP @ R0 @ _FLIP).as_rotvec()
    j0 = np.zeros(3) if rest_pelvis is None else rest_pelvis
    transl = (clip.transl + j0) @ _FLIP - j0
    return replace(
        clip, name=clip.name + "_mirror", global_orient=g, body_pose=local.reshape(clip.frames, -1), transl=transl,
        mirrored=not clip.mirrored,
    )


def write(path: str | os.PathLike, clips: list[MotionClip]) -> None:
    """Write a library atomically (temporary name, then rename)."""
    if not clips:
        raise LibraryError(f"{path}: refusing to write an empty library")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    pose = np.concatenate([c.pose().reshape(c.frames, -1) for c in clips])
    meta = []
    for c in clips:
        d = asdict(c)
        for k in ("global_orient", "body_pose", "transl", "betas"):
            d.pop(k)
        d["tags"] = list(c.tags)
        d["betas"] = [float(b) for b in c.betas]
        meta.append(d)
    with atomic_path(path) as tmp, open(tmp, "wb") as f:
        np.savez_compressed(
            f,
            format_version=np.array(FORMAT_VERSION),
            pose=pose.astype(np.float16),
            transl=np.concatenate([c.transl for c in clips]).astype(np.float32),
            offsets=np.cumsum([0] + [c.frames for c in clips]).astype(np.int64),
            meta_json=np.array(json.dumps(meta)),
        )


def read(path: str | os.PathLike = DEFAULT_LIBRARY) -> list[MotionClip]:
    """Read a library written by `write` (allow_pickle=False)."""
    path = Path(path)
    f = read_npz(path, LibraryError, "motion library")
    if int(f.get("format_version", -1)) != FORMAT_VERSION:
        raise LibraryError(f"{path}: not a sportcap motion library of format {FORMAT_VERSION}")
    try:
        meta = json.loads(str(f["meta_json"]))
        off, pose, transl = f["offsets"], f["pose"].astype(np.float64), f["transl"].astype(np.float64)
    except (KeyError, json.JSONDecodeError) as e:
        raise LibraryError(f"{path}: damaged library ({e})") from None
    if len(off) != len(meta) + 1 or off[-1] != len(pose) or len(pose) != len(transl):
        raise LibraryError(f"{path}: clip table does not match the frame arrays")
    clips = []
    for i, m in enumerate(meta):
        p = pose[off[i] : off[i + 1]]
        m = dict(m)
        betas = np.asarray(m.pop("betas"), dtype=np.float64)
        m["tags"] = tuple(m.get("tags", ()))
        clips.append(
            MotionClip(global_orient=p[:, :3], body_pose=p[:, 3:], transl=transl[off[i] : off[i + 1]], betas=betas, **m)
        )
    return clips
