"""DeepMimic motion reader and forward kinematics.

A motion file is JSON: {"Loop": ..., "Frames": [[dt, root xyz, root quat wxyz, then per joint of the
character in ID order: a quaternion (spherical) or an angle about the joint's z axis (revolute);
fixed joints take no values], ...]}. Joint offsets come from the character file (Skeleton.Joints,
AttachX/Y/Z relative to the parent joint); BodyDefs give the body shapes. Y-up, metres.
"""

from __future__ import annotations

import json
import os
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sportcap.motion.sources import MotionFormatError

_DOFS = {"none": 0, "spherical": 4, "revolute": 1, "fixed": 0}
_FRAME_ROW = re.compile(r"^\s*\[\s*[^\s\[\]]")


@dataclass(frozen=True)
class DeepMimicData:
    """A motion and its character. J joints (parents first), T frames."""

    path: str
    character_path: str
    names: tuple[str, ...]          # J joint names, "root" first
    parents: np.ndarray             # J int, -1 for the root
    types: tuple[str, ...]          # J: none / spherical / revolute / fixed
    offsets: np.ndarray             # J x 3 joint position in the parent's frame, metres
    bodies: dict[str, dict]         # body name -> {"shape", "attach" (3,), "params" (3,)}
    frame_times: np.ndarray         # T seconds each frame lasts
    root_pos: np.ndarray            # T x 3
    local_rot: np.ndarray           # T x J x 3 x 3 joint rotations (root: global)

    @property
    def num_frames(self) -> int:
        return int(self.root_pos.shape[0])

    def index(self, name: str) -> int:
        return self.names.index(name)


def _fail(path: str, msg: str, line: int | None = None) -> MotionFormatError:
    where = f" (line {line})" if line is not None else ""
    return MotionFormatError(f"{os.fspath(path)}{where}: {msg}")


def _load_json(path: str, what: str):
    try:
        with open(path, "rb") as f:
            text = f.read().decode("utf-8-sig")
    except OSError as e:
        raise _fail(path, f"cannot read file: {e.strerror}") from None
    except UnicodeDecodeError:
        raise _fail(path, f"not a {what} (not text)") from None
    if not text.lstrip().startswith("{"):
        raise _fail(path, f"not a {what} (not JSON)")
    try:
        return json.loads(text), text
    except json.JSONDecodeError as e:
        unclosed = text.count("[") > text.count("]") or text.count("{") > text.count("}")
        kind = "truncated" if unclosed else "malformed JSON"
        raise _fail(path, f"{kind}: {e.msg}", e.lineno) from None


def find_character(motion_path: str | os.PathLike) -> str:
    """The humanoid character file for a motion: `_character/` or `characters/` in an ancestor folder."""
    for folder in Path(motion_path).resolve().parents:
        for sub in ("_character", "characters"):
            found = sorted((folder / sub).glob("humanoid3d*.txt"))
            if found:
                return str(found[0])
    raise _fail(os.fspath(motion_path), "no DeepMimic character file (_character/humanoid3d*.txt) found")


def read_character(path: str | os.PathLike):
    """Joint names, parents, types, offsets `J x 3` and bodies of a DeepMimic character file."""
    path = os.fspath(path)
    doc, _ = _load_json(path, "DeepMimic character file")
    try:
        joints = sorted(doc["Skeleton"]["Joints"], key=lambda j: int(j["ID"]))
        names = tuple(str(j["Name"]) for j in joints)
        parents = np.array([int(j["Parent"]) for j in joints], dtype=np.int64)
        types = tuple(str(j["Type"]) for j in joints)
        offsets = np.array([[float(j[f"Attach{a}"]) for a in "XYZ"] for j in joints])
        thetas = np.array([[float(j.get(f"AttachTheta{a}", 0.0)) for a in "XYZ"] for j in joints])
        bodies = {
            str(b["Name"]): {
                "shape": str(b["Shape"]),
                "attach": np.array([float(b[f"Attach{a}"]) for a in "XYZ"]),
                "params": np.array([float(b[f"Param{k}"]) for k in range(3)]),
            }
            for b in doc.get("BodyDefs", [])
        }
    except (KeyError, TypeError, ValueError) as e:
        raise _fail(path, f"not a DeepMimic character file (bad Skeleton/BodyDefs: {e!r})") from None
    if [int(j["ID"]) for j in joints] != list(range(len(joints))) or not all(p < i for i, p in enumerate(parents)):
        raise _fail(path, "joint IDs must be 0..J-1 with every parent before its child")
    bad = [t for t in types if t not in _DOFS]
    if bad:
        raise _fail(path, f"unsupported joint type {bad[0]!r}")
    # Non-zero attach angles would rotate joint frames; none of the humanoid characters use them.
    if np.abs(thetas).max(initial=0.0) > 0:
        raise _fail(path, "non-zero AttachTheta is not supported")
    if not np.isfinite(offsets).all():
        raise _fail(path, "non-finite joint offsets")
    return names, parents, types, offsets, bodies


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """Unit quaternions `... x 4` (w, x, y, z) -> rotation matrices `... x 3 x 3`."""
    w, x, y, z = np.moveaxis(q, -1, 0)
    m = [
        1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
        2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
        2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y),
    ]
    return np.stack(m, axis=-1).reshape(q.shape[:-1] + (3, 3))


def read(path: str | os.PathLike, character: str | os.PathLike | None = None) -> DeepMimicData:
    """Parse a DeepMimic motion; the character defaults to find_character(path). Raises MotionFormatError."""
    path = os.fspath(path)
    doc, text = _load_json(path, "DeepMimic motion file")
    if not isinstance(doc, dict) or not isinstance(doc.get("Frames"), list):
        raise _fail(path, "not a DeepMimic motion file (no \"Frames\" list)")
    frames = doc["Frames"]
    if not frames:
        raise _fail(path, "empty \"Frames\" list")
    char_path = os.fspath(character) if character is not None else find_character(path)
    names, parents, types, offsets, bodies = read_character(char_path)
    width = 1 + 3 + 4 + sum(_DOFS[t] for t in types[1:])

    # Frame rows are usually one per line; use that to point errors at a line.
    rows = [i + 1 for i, ln in enumerate(text.splitlines()) if _FRAME_ROW.match(ln)]
    line_of = (lambda k: rows[k]) if len(rows) == len(frames) else (lambda k: None)
    for k, f in enumerate(frames):
        if not isinstance(f, list) or len(f) != width:
            n = len(f) if isinstance(f, list) else "no"
            raise _fail(path, f"frame {k} has {n} values, expected {width}", line_of(k))
    try:
        arr = np.array(frames, dtype=np.float64)
    except (TypeError, ValueError):
        raise _fail(path, "non-numeric frame values") from None
    finite = np.isfinite(arr).all(axis=1)
    if not finite.all():
        k = int(np.flatnonzero(~finite)[0])
        raise _fail(path, f"NaN or infinite value in frame {k}", line_of(k))

    T, J = arr.shape[0], len(names)
    local = np.broadcast_to(np.eye(3), (T, J, 3, 3)).copy()
    col = 4
    for j, t in enumerate(types):
        if j == 0 or t == "spherical":
            q = arr[:, col:col + 4]
            norm = np.linalg.norm(q, axis=1, keepdims=True)
            if (norm < 1e-6).any():
                k = int(np.flatnonzero(norm[:, 0] < 1e-6)[0])
                raise _fail(path, f"zero quaternion for joint {names[j]!r} in frame {k}", line_of(k))
            local[:, j] = quat_to_matrix(q / norm)
            col += 4
        elif t == "revolute":
            # DeepMimic revolute joints turn about their local z axis.
            a = arr[:, col]
            c, s = np.cos(a), np.sin(a)
            local[:, j, 0, 0], local[:, j, 0, 1] = c, -s
            local[:, j, 1, 0], local[:, j, 1, 1] = s, c
            col += 1
    return DeepMimicData(
        path=path,
        character_path=char_path,
        names=names,
        parents=parents,
        types=types,
        offsets=offsets,
        bodies=bodies,
        frame_times=arr[:, 0].copy(),
        root_pos=arr[:, 1:4].copy(),
        local_rot=local,
    )


def forward_kinematics(data: DeepMimicData) -> tuple[np.ndarray, np.ndarray]:
    """Global joint positions `T x J x 3` (metres) and rotations `T x J x 3 x 3`."""
    T, J = data.local_rot.shape[:2]
    pos = np.empty((T, J, 3))
    rot = np.empty((T, J, 3, 3))
    for j, p in enumerate(data.parents):
        if p < 0:
            rot[:, j] = data.local_rot[:, j]
            pos[:, j] = data.root_pos + data.offsets[j]
        else:
            rot[:, j] = rot[:, p] @ data.local_rot[:, j]
            pos[:, j] = pos[:, p] + rot[:, p] @ data.offsets[j]
    return pos, rot


def rest_pose(data: DeepMimicData) -> tuple[np.ndarray, np.ndarray]:
    """Joint positions `J x 3` and rotations `J x 3 x 3` with identity joint rotations, root at the origin."""
    pos = np.zeros((len(data.names), 3))
    for j, p in enumerate(data.parents):
        pos[j] = data.offsets[j] + (pos[p] if p >= 0 else 0.0)
    return pos, np.broadcast_to(np.eye(3), (len(data.names), 3, 3)).copy()
