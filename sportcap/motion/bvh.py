"""BVH reader and forward kinematics.

A BVH file is a HIERARCHY (joints with OFFSETs and CHANNELS, End Sites) followed by a MOTION
section of one row of channel values per frame. Euler channels compose in declared order as
intrinsic rotations, R = R_c1 @ R_c2 @ R_c3, in degrees. A position channel replaces that axis
of the joint's OFFSET (the common reading for roots: the channels are the root's position).
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass

import numpy as np

from sportcap.motion.sources import MotionFormatError

CHANNEL_NAMES = ("Xposition", "Yposition", "Zposition", "Xrotation", "Yrotation", "Zrotation")
_TOKEN = re.compile(r"\S+")


@dataclass(frozen=True)
class BvhData:
    """A parsed BVH file. J nodes (joints and End Sites, parents first), T frames, C channels."""

    path: str
    names: tuple[str, ...]              # J; an End Site is named "<parent>/End" (numbered if several)
    parents: np.ndarray                 # J int, -1 for a root
    offsets: np.ndarray                 # J x 3 rest offsets from the parent, file units
    channels: tuple[tuple[str, ...], ...]  # J; channel names in declared order (empty for End Sites)
    is_end_site: np.ndarray             # J bool
    frame_time: float                   # seconds per frame as the header says
    motion: np.ndarray                  # T x C channel values, in declaration order

    @property
    def num_frames(self) -> int:
        return int(self.motion.shape[0])

    def index(self, name: str) -> int:
        return self.names.index(name)


def _fail(path: str, msg: str, line: int | None = None) -> MotionFormatError:
    where = f" (line {line})" if line is not None else ""
    return MotionFormatError(f"{os.fspath(path)}{where}: {msg}")


def _tokens(lines: list[str], start: int, stop: int):
    """(token, 1-based line number) for lines[start:stop]."""
    for i in range(start, stop):
        for tok in _TOKEN.findall(lines[i]):
            yield tok, i + 1


def _parse_hierarchy(path: str, lines: list[str], motion_line: int):
    names: list[str] = []
    parents: list[int] = []
    offsets: list[list[float]] = []
    channels: list[tuple[str, ...]] = []
    ends: list[bool] = []
    toks = _tokens(lines, 0, motion_line)

    def nxt(what: str) -> tuple[str, int]:
        try:
            return next(toks)
        except StopIteration:
            raise _fail(path, f"HIERARCHY ends early, expected {what}", motion_line + 1) from None

    def number(tok: str, ln: int, what: str) -> float:
        try:
            v = float(tok)
        except ValueError:
            raise _fail(path, f"expected a number for {what}, got {tok!r}", ln) from None
        if not np.isfinite(v):
            raise _fail(path, f"non-finite {what} {tok!r}", ln)
        return v

    nxt("HIERARCHY")  # read() has checked it
    stack: list[int] = []      # open nodes
    pending: int | None = None  # node declared, its "{" not yet seen
    for tok, ln in toks:
        if tok in ("ROOT", "JOINT") or tok == "End":
            if pending is not None:
                raise _fail(path, f"expected '{{' after {names[pending]!r}", ln)
            if tok == "ROOT" and stack:
                raise _fail(path, "ROOT inside another joint", ln)
            if tok == "JOINT" and not stack:
                raise _fail(path, "JOINT outside any ROOT", ln)
            if tok == "End":
                site, _ = nxt("Site")
                if site != "Site" or not stack:
                    raise _fail(path, "malformed End Site", ln)
                base = f"{names[stack[-1]]}/End"
                name = base
                k = 1
                while name in names:
                    k += 1
                    name = f"{base}{k}"
            else:
                name, _ = nxt("a joint name")
            names.append(name)
            parents.append(stack[-1] if stack else -1)
            offsets.append([0.0, 0.0, 0.0])
            channels.append(())
            ends.append(tok == "End")
            pending = len(names) - 1
        elif tok == "{":
            if pending is None:
                raise _fail(path, "unexpected '{'", ln)
            stack.append(pending)
            pending = None
        elif tok == "}":
            if not stack:
                raise _fail(path, "unbalanced '}'", ln)
            stack.pop()
        elif tok == "OFFSET":
            if not stack:
                raise _fail(path, "OFFSET outside a joint", ln)
            offsets[stack[-1]] = [number(nxt("an OFFSET value")[0], ln, "OFFSET") for _ in range(3)]
        elif tok == "CHANNELS":
            if not stack or ends[stack[-1]]:
                raise _fail(path, "CHANNELS outside a joint", ln)
            n_tok, _ = nxt("a channel count")
            if not n_tok.isdigit():
                raise _fail(path, f"bad channel count {n_tok!r}", ln)
            chans = []
            for _ in range(int(n_tok)):
                c, cln = nxt("a channel name")
                if c not in CHANNEL_NAMES:
                    raise _fail(path, f"unknown channel name {c!r}", cln)
                chans.append(c)
            channels[stack[-1]] = tuple(chans)
        else:
            raise _fail(path, f"unexpected token {tok!r} in HIERARCHY", ln)
    if stack or pending is not None:
        raise _fail(path, "HIERARCHY has unclosed braces", motion_line + 1)
    if not names:
        raise _fail(path, "HIERARCHY declares no joints", motion_line + 1)
    if len(set(names)) != len(names):
        raise _fail(path, "duplicate joint names in HIERARCHY")
    return names, parents, offsets, channels, ends


def _header_value(path: str, line: str, ln: int, key: str) -> str:
    m = re.fullmatch(rf"\s*{key}\s*:?\s*(\S+)\s*", line)
    if m is None:
        raise _fail(path, f"expected '{key}:' in MOTION header", ln)
    return m.group(1)


def read(path: str | os.PathLike) -> BvhData:
    """Parse a BVH file (any line endings, tabs or spaces). Raises MotionFormatError."""
    path = os.fspath(path)
    try:
        with open(path, "rb") as f:
            raw = f.read()
    except OSError as e:
        raise _fail(path, f"cannot read file: {e.strerror}") from None
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError:
        raise _fail(path, "not a BVH file (not text)") from None
    lines = text.splitlines()
    first = next((i for i, ln in enumerate(lines) if ln.strip()), None)
    if first is None or lines[first].strip() != "HIERARCHY":
        raise _fail(path, "not a BVH file (no HIERARCHY at the start)", None if first is None else first + 1)
    motion_line = next((i for i, ln in enumerate(lines) if ln.strip() == "MOTION"), None)
    if motion_line is None:
        raise _fail(path, "no MOTION section")
    names, parents, offsets, channels, ends = _parse_hierarchy(path, lines, motion_line)

    # MOTION header: "Frames: N" and "Frame Time: dt" on the next non-empty lines.
    hdr = [i for i in range(motion_line + 1, len(lines)) if lines[i].strip()][:2]
    if len(hdr) < 2:
        raise _fail(path, "empty MOTION section (no Frames/Frame Time header)", motion_line + 1)
    n_tok = _header_value(path, lines[hdr[0]], hdr[0] + 1, "Frames")
    dt_tok = _header_value(path, lines[hdr[1]], hdr[1] + 1, "Frame Time")
    if not n_tok.isdigit():
        raise _fail(path, f"bad frame count {n_tok!r}", hdr[0] + 1)
    n_frames = int(n_tok)
    try:
        frame_time = float(dt_tok)
    except ValueError:
        raise _fail(path, f"bad frame time {dt_tok!r}", hdr[1] + 1) from None
    if not (np.isfinite(frame_time) and frame_time > 0):
        raise _fail(path, f"frame time must be positive, got {dt_tok!r}", hdr[1] + 1)
    if n_frames == 0:
        raise _fail(path, "empty MOTION section (Frames: 0)", hdr[0] + 1)

    n_chan = sum(len(c) for c in channels)
    row_idx = [i for i in range(hdr[1] + 1, len(lines)) if lines[i].strip()]
    if len(row_idx) < n_frames:
        raise _fail(path, f"truncated: {len(row_idx)} frame rows, header declares {n_frames}", len(lines))
    if len(row_idx) > n_frames:
        raise _fail(path, f"{len(row_idx)} frame rows, header declares {n_frames}", row_idx[n_frames] + 1)
    rows = [lines[i].split() for i in row_idx]
    counts = np.fromiter((len(r) for r in rows), dtype=np.int64, count=n_frames)
    bad = np.flatnonzero(counts != n_chan)
    if bad.size:
        k = int(bad[0])
        kind = "truncated row" if counts[k] < n_chan else "row too long"
        raise _fail(path, f"{kind}: {counts[k]} values, {n_chan} channels declared", row_idx[k] + 1)
    try:
        motion = np.array([v for r in rows for v in r], dtype=np.float64).reshape(n_frames, n_chan)
    except ValueError:
        for k, r in enumerate(rows):
            for v in r:
                try:
                    float(v)
                except ValueError:
                    raise _fail(path, f"non-numeric value {v!r}", row_idx[k] + 1) from None
        raise
    finite = np.isfinite(motion).all(axis=1)
    if not finite.all():
        k = int(np.flatnonzero(~finite)[0])
        raise _fail(path, "NaN or infinite channel value", row_idx[k] + 1)

    return BvhData(
        path=path,
        names=tuple(names),
        parents=np.asarray(parents, dtype=np.int64),
        offsets=np.asarray(offsets, dtype=np.float64),
        channels=tuple(channels),
        is_end_site=np.asarray(ends, dtype=bool),
        frame_time=frame_time,
        motion=motion,
    )


def axis_rotation(axis: str, degrees: np.ndarray) -> np.ndarray:
    """Rotation matrices about axis 'X', 'Y' or 'Z'. `...` angles in degrees -> `... x 3 x 3`."""
    a = np.deg2rad(degrees)
    c, s = np.cos(a), np.sin(a)
    one, zero = np.ones_like(a), np.zeros_like(a)
    if axis == "X":
        m = [one, zero, zero, zero, c, -s, zero, s, c]
    elif axis == "Y":
        m = [c, zero, s, zero, one, zero, -s, zero, c]
    elif axis == "Z":
        m = [c, -s, zero, s, c, zero, zero, zero, one]
    else:
        raise ValueError(f"axis must be X, Y or Z, got {axis!r}")
    return np.stack(m, axis=-1).reshape(a.shape + (3, 3))


def local_transforms(data: BvhData) -> tuple[np.ndarray, np.ndarray]:
    """Per-frame local rotations `T x J x 3 x 3` and translations `T x J x 3` (file units)."""
    T, J = data.num_frames, len(data.names)
    trans = np.broadcast_to(data.offsets, (T, J, 3)).copy()
    rots = np.broadcast_to(np.eye(3), (T, J, 3, 3)).copy()
    # Group joints by their rotation-channel order so each group is one vectorised composition.
    groups: dict[tuple[str, ...], tuple[list[int], list[list[int]]]] = {}
    col = 0
    for j, chans in enumerate(data.channels):
        order, cols = [], []
        for c in chans:
            if c.endswith("position"):
                trans[:, j, "XYZ".index(c[0])] = data.motion[:, col]
            else:
                order.append(c[0])
                cols.append(col)
            col += 1
        if order:
            js, cs = groups.setdefault(tuple(order), ([], []))
            js.append(j)
            cs.append(cols)
    for order, (js, cs) in groups.items():
        ang = data.motion[:, np.asarray(cs)]          # T x Jg x n
        r = axis_rotation(order[0], ang[..., 0])
        for k in range(1, len(order)):
            r = r @ axis_rotation(order[k], ang[..., k])
        rots[:, js] = r
    return rots, trans


def forward_kinematics(data: BvhData) -> tuple[np.ndarray, np.ndarray]:
    """Global positions `T x J x 3` (file units) and global rotations `T x J x 3 x 3` of every node."""
    local_r, local_t = local_transforms(data)
    T, J = local_t.shape[:2]
    glob_r = np.empty_like(local_r)
    glob_p = np.empty_like(local_t)
    for j, p in enumerate(data.parents):
        if p < 0:
            glob_r[:, j] = local_r[:, j]
            glob_p[:, j] = local_t[:, j]
        else:
            glob_r[:, j] = glob_r[:, p] @ local_r[:, j]
            glob_p[:, j] = glob_p[:, p] + np.einsum("tab,tb->ta", glob_r[:, p], local_t[:, j])
    return glob_p, glob_r
