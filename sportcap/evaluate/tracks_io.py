"""Track files in, `TrackSet` out: MOTChallenge text, sportcap `tracks.csv`, WorldPose-style `.npz`.

Also the time alignment of a prediction against ground truth recorded at another rate.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sportcap.atomic import read_npz
from sportcap.errors import InputError

KINDS = ("points", "boxes")
MOT_COLUMNS = 10  # frame, id, bb_left, bb_top, bb_width, bb_height, conf, x, y, z
CSV_REQUIRED = ("frame", "timestamp_ns", "track_id", "x", "y", "z")
WORLDPOSE_FPS = 50.0  # WorldPose video rate, for .npz files with neither timestamps_ns nor fps


class TrackFormatError(InputError):
    """A track file that cannot be used; the one-line message names the file and the problem."""


@dataclass(frozen=True)
class TrackSet:
    """One sequence of tracked objects.

    timestamps_ns: (T,) int64, strictly increasing frame times.
    frame_ids: per frame, (n_t,) int64 object ids, unique within the frame.
    positions: per frame, (n_t, 3) float64 venue-frame x, y, z in metres ("points"), or
        (n_t, 4) left, top, width, height ("boxes", 2D MOT).
    kind: "points" (scored by ground-plane distance) or "boxes" (scored by IoU).
    """

    timestamps_ns: np.ndarray
    frame_ids: list[np.ndarray]
    positions: list[np.ndarray]
    kind: str

    @property
    def num_frames(self) -> int:
        return int(self.timestamps_ns.shape[0])


def read(path: str | os.PathLike, kind: str | None = None, fps: float = 10.0,
         body_model: str | os.PathLike | None = None) -> TrackSet:
    """Read a track file, choosing the reader by extension and content.

    The kind comes from the content (`file_kind`), not the name. A zip of arrays: WorldPose-style
    ground truth (always "points"). A text file whose first line is not all numbers: `tracks.csv`
    with a header (always "points"). Otherwise MOTChallenge text, where
    `kind` picks the x, y, z columns ("points") or the box ("boxes"); None means "points" if any
    row has x, y, z other than the -1 placeholders. `fps` gives MOTChallenge frames their
    timestamps, (frame - 1) * 1e9 / fps, since that format carries none. `body_model`: the model
    whose rest pelvis J0(betas) places an `.npz` without joints (`load_body_model` path; the default
    asset has its pelvis at the origin, so WorldPose's SMPL betas need the official SMPL file).
    """
    path = Path(path)
    if kind is not None and kind not in KINDS:
        raise ValueError(f"kind must be one of {KINDS}, not {kind!r}")
    if file_kind(path) == "npz":
        ts = _read_npz(path, body_model)
    else:
        try:
            lines = path.read_text().splitlines()
        except (OSError, UnicodeDecodeError) as e:
            raise TrackFormatError(f"{path}: cannot read as text ({e})") from None
        head = next((n for n, ln in enumerate(lines) if ln.strip()), None)
        if head is not None and not all(_is_float(f) for f in lines[head].split(",")):
            ts = _read_csv(path, lines, head)
        else:
            ts = _read_mot(path, lines, kind, fps)
    if kind is not None and ts.kind != kind:
        raise TrackFormatError(f"{path}: holds {ts.kind}, not {kind}")
    return ts


def file_kind(path: str | os.PathLike) -> str:
    """What a track file holds, by its content whatever its name: "npz" (WorldPose-style ground
    truth, or sportcap's bodies.npz: a zip of arrays; also a file named .npz, so that a broken one
    is reported as such), "tracks.csv" (a header line) or "mot" (MOTChallenge rows).
    TrackFormatError for a file that is missing or unreadable."""
    path = Path(path)
    try:
        with open(path, "rb") as f:
            head = f.read(4096)
    except FileNotFoundError:
        raise TrackFormatError(f"{path}: no such file") from None
    except OSError as e:
        raise TrackFormatError(f"{path}: cannot be read ({e.strerror or e})") from None
    if head.startswith((b"PK\x03\x04", b"PK\x05\x06")) or path.suffix.lower() == ".npz":  # a broken .npz says so
        return "npz"
    first = next((ln for ln in head.decode("utf-8", "replace").splitlines() if ln.strip()), "")
    return "mot" if not first or all(_is_float(f) for f in first.split(",")) else "tracks.csv"


def check_roles(gt: str | os.PathLike, pred: str | os.PathLike) -> None:
    """Refuse a prediction that is ground truth by content (a .npz of people's bodies, which no
    tracker writes), saying so when the two look swapped."""
    if file_kind(pred) != "npz":
        return
    other = file_kind(gt)
    swapped = f"; {gt} holds predicted tracks ({other}): are --gt and --pred swapped?" if other != "npz" else ""
    raise TrackFormatError(f"{pred}: holds ground truth (a .npz of bodies), not predicted tracks (MOTChallenge text or "
                           f"tracks.csv){swapped}")


def _read_mot(path: Path, lines: list[str], kind: str | None, fps: float) -> TrackSet:
    if not (np.isfinite(fps) and fps > 0):
        raise ValueError(f"fps must be positive, not {fps}")
    rows, line_no = [], []
    for n, ln in enumerate(lines, 1):
        if not ln.strip():
            continue
        fields = ln.split(",")
        if len(fields) != MOT_COLUMNS:
            raise TrackFormatError(f"{path}:{n}: {len(fields)} columns, MOTChallenge needs {MOT_COLUMNS}")
        rows.append(_floats(path, n, fields))
        line_no.append(n)
    if not rows:
        raise TrackFormatError(f"{path}: no tracks")
    a = np.array(rows)
    line_no = np.array(line_no)
    for col, what, lowest in ((0, "frame", 1), (1, "id", -np.inf)):
        bad = np.flatnonzero((a[:, col] != np.round(a[:, col])) | (a[:, col] < lowest))
        if bad.size:
            raise TrackFormatError(f"{path}:{line_no[bad[0]]}: {what} {a[bad[0], col]:g} is not a valid {what} number")
    no_xyz = np.all(a[:, 7:10] == -1, axis=1)  # MOTChallenge writes -1 where there is no 3D position
    kind = kind or ("boxes" if no_xyz.all() else "points")
    if kind == "points":
        if no_xyz.any():
            raise TrackFormatError(f"{path}:{line_no[np.argmax(no_xyz)]}: no x, y, z (all -1) in a file read as points")
        pos = a[:, 7:10]
    else:
        bad = np.flatnonzero((a[:, 4] < 0) | (a[:, 5] < 0))
        if bad.size:
            raise TrackFormatError(f"{path}:{line_no[bad[0]]}: negative box width or height")
        pos = a[:, 2:6]
    frame = a[:, 0].astype(np.int64)
    ids = a[:, 1].astype(np.int64)
    # A MOTChallenge file covers every frame up to its last one, with or without objects.
    num_frames = int(frame.max())
    timestamps = np.round(np.arange(num_frames) * (1e9 / fps)).astype(np.int64)
    return _group(path, frame - 1, ids, pos, line_no, timestamps, kind)


def _read_csv(path: Path, lines: list[str], head: int) -> TrackSet:
    header = [h.strip() for h in lines[head].split(",")]
    missing = [c for c in CSV_REQUIRED if c not in header]
    if len(missing) == len(CSV_REQUIRED):
        raise TrackFormatError(f"{path}:{head + 1}: non-numeric, neither a MOTChallenge row nor a tracks.csv header")
    if missing:
        raise TrackFormatError(f"{path}:{head + 1}: tracks.csv header lacks {', '.join(missing)}")
    col = {c: header.index(c) for c in CSV_REQUIRED}
    frame_ts: dict[int, int] = {}
    frames, ids, pos, line_no = [], [], [], []
    last_ts = None
    for n, ln in enumerate(lines[head + 1:], head + 2):
        if not ln.strip():
            continue
        fields = ln.split(",")
        if len(fields) != len(header):
            raise TrackFormatError(f"{path}:{n}: {len(fields)} columns, the header has {len(header)}")
        f, ts, tid = (_int(path, n, fields[col[c]], c) for c in ("frame", "timestamp_ns", "track_id"))
        xyz = _floats(path, n, [fields[col[c]] for c in ("x", "y", "z")])
        if last_ts is not None and ts < last_ts:
            raise TrackFormatError(f"{path}:{n}: timestamp {ts} ns is before the previous row's {last_ts} ns")
        if f in frame_ts and frame_ts[f] != ts:
            raise TrackFormatError(f"{path}:{n}: frame {f} has timestamp {ts} ns here but {frame_ts[f]} ns earlier")
        if f not in frame_ts and ts == last_ts:
            raise TrackFormatError(f"{path}:{n}: frame {f} has the same timestamp as the frame before it")
        frame_ts[f] = last_ts = ts
        frames.append(f)
        ids.append(tid)
        pos.append(xyz)
        line_no.append(n)
    if not frames:
        raise TrackFormatError(f"{path}: no tracks")
    order = {f: i for i, f in enumerate(frame_ts)}  # frames in time order
    timestamps = np.array(list(frame_ts.values()), dtype=np.int64)
    index = np.array([order[f] for f in frames])
    return _group(path, index, np.array(ids, np.int64), np.array(pos), np.array(line_no), timestamps, "points")


def _read_npz(path: Path, body_model) -> TrackSet:
    data = read_npz(path, TrackFormatError, ".npz")
    if "joints" in data:
        joints = np.asarray(data["joints"], dtype=np.float64)
        if joints.ndim != 4 or joints.shape[3] != 3:
            raise TrackFormatError(f"{path}: joints has shape {joints.shape}, expected (N, T, J, 3)")
        pos = joints[:, :, 0]  # the pelvis
    else:
        missing = [k for k in ("betas", "transl") if k not in data]
        if missing:
            raise TrackFormatError(f"{path}: missing {', '.join(missing)} (and no joints)")
        pos = _pelvis_from_body_model(path, data["betas"], data["transl"], body_model)
    num_t = pos.shape[1]
    if "timestamps_ns" in data:
        timestamps = np.asarray(data["timestamps_ns"])
        if timestamps.shape != (num_t,) or not np.issubdtype(timestamps.dtype, np.integer):
            raise TrackFormatError(f"{path}: timestamps_ns must be ({num_t},) integers, got {timestamps.shape} {timestamps.dtype}")
        timestamps = timestamps.astype(np.int64)
        bad = np.flatnonzero(np.diff(timestamps) <= 0)
        if bad.size:
            raise TrackFormatError(f"{path}: timestamps_ns do not increase at frame {bad[0] + 1}")
    else:
        fps = float(data["fps"]) if "fps" in data and np.size(data["fps"]) == 1 else WORLDPOSE_FPS
        if not (np.isfinite(fps) and fps > 0):
            raise TrackFormatError(f"{path}: fps {fps} is not a positive number")
        timestamps = np.round(np.arange(num_t) * (1e9 / fps)).astype(np.int64)
    present = np.isfinite(pos).all(axis=2)  # (N, T)
    return TrackSet(
        timestamps_ns=timestamps,
        frame_ids=[np.flatnonzero(present[:, t]).astype(np.int64) for t in range(num_t)],
        positions=[pos[present[:, t], t] for t in range(num_t)],
        kind="points",
    )


def _pelvis_from_body_model(path: Path, betas: np.ndarray, transl: np.ndarray, body_model) -> np.ndarray:
    """(N, S) betas, (N, T, 3) transl -> (N, T, 3) pelvis: J0(betas) + transl.

    The root rotation turns the body about the pelvis, so global_orient and body_pose do not move it.
    """
    betas = np.asarray(betas, dtype=np.float64)
    transl = np.asarray(transl, dtype=np.float64)
    if transl.ndim != 3 or transl.shape[2] != 3:
        raise TrackFormatError(f"{path}: transl has shape {transl.shape}, expected (N, T, 3)")
    if betas.ndim != 2 or betas.shape[0] != transl.shape[0]:
        raise TrackFormatError(f"{path}: betas has shape {betas.shape}, expected ({transl.shape[0]}, S)")
    seen = np.isfinite(transl).all(axis=2).any(axis=1)
    bad = np.flatnonzero(seen & ~np.isfinite(betas).all(axis=1))
    if bad.size:
        raise TrackFormatError(f"{path}: betas of identity {bad[0]} are not finite but it has positions")
    import torch  # here, not at the top: only this reader needs the body model

    from sportcap.body.model import load_body_model

    with torch.no_grad():
        j0 = load_body_model(body_model).double().rest_joints(torch.as_tensor(np.nan_to_num(betas)))[:, 0].numpy()
    return j0[:, None, :] + transl


def _floats(path: Path, n: int, fields: list[str]) -> list[float]:
    try:
        v = [float(s) for s in fields]
    except ValueError:
        bad = next(s for s in fields if not _is_float(s))
        raise TrackFormatError(f"{path}:{n}: non-numeric value {bad.strip()!r}") from None
    if not all(np.isfinite(v)):
        raise TrackFormatError(f"{path}:{n}: NaN or infinite value")
    return v


def _int(path: Path, n: int, s: str, name: str) -> int:
    try:
        return int(s)
    except ValueError:
        raise TrackFormatError(f"{path}:{n}: {name} {s.strip()!r} is not an integer") from None


def _is_float(s: str) -> bool:
    try:
        float(s)
        return True
    except ValueError:
        return False


def _group(path, index, ids, pos, line_no, timestamps, kind) -> TrackSet:
    """Rows (frame index, id, position, source line) -> TrackSet over `timestamps`."""
    order = np.lexsort((ids, index))
    index, ids, pos, line_no = index[order], ids[order], pos[order], line_no[order]
    dup = np.flatnonzero((np.diff(index) == 0) & (np.diff(ids) == 0))
    if dup.size:
        raise TrackFormatError(f"{path}:{line_no[dup[0] + 1]}: id {ids[dup[0]]} appears twice in one frame")
    bounds = np.searchsorted(index, np.arange(len(timestamps) + 1))
    return TrackSet(
        timestamps_ns=timestamps,
        frame_ids=[ids[a:b] for a, b in zip(bounds[:-1], bounds[1:])],
        positions=[pos[a:b] for a, b in zip(bounds[:-1], bounds[1:])],
        kind=kind,
    )


def align(gt: TrackSet, pred: TrackSet, tolerance_ns: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Pair each prediction frame with the ground-truth frame nearest in time.

    Returns (gt_frames, pred_frames), (K,) int64 indices, both increasing. The default tolerance is
    half the median prediction frame interval (so 50 fps ground truth against 10 fps predictions
    keeps every fifth ground-truth frame). Prediction frames with no ground truth within tolerance
    are left out; ground-truth frames on the prediction's frame grid that no prediction frame
    picked (the tracker reported nothing then) get pred index -1: scored against no prediction.
    """
    if tolerance_ns is None:
        steps = np.diff(pred.timestamps_ns) if pred.num_frames > 1 else np.diff(gt.timestamps_ns)
        tolerance_ns = int(np.median(steps)) // 2 if steps.size else 0
    g, p = gt.timestamps_ns, pred.timestamps_ns
    if g.size == 0 or p.size == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    right = np.minimum(np.searchsorted(g, p), g.size - 1)
    left = np.maximum(right - 1, 0)
    nearest = np.where(np.abs(p - g[left]) <= np.abs(g[right] - p), left, right)
    dt = np.abs(p - g[nearest])
    keep = np.flatnonzero(dt <= tolerance_ns)
    # Two prediction frames may land on one ground-truth frame; score only the closer one.
    by_gt = keep[np.lexsort((dt[keep], nearest[keep]))]
    first = np.ones(by_gt.size, bool)
    first[1:] = nearest[by_gt][1:] != nearest[by_gt][:-1]
    pred_frames = np.sort(by_gt[first])
    gt_frames = nearest[pred_frames]
    # A frame where the tracker reported nothing has no rows in tracks.csv or MOT text, so it is
    # missing from the prediction; as in MOTChallenge, those ground-truth frames still count. On
    # the prediction's time grid from the start of the ground truth to the prediction's last frame
    # (a tracker's warm-up is its own cost; after its last frame the log may simply have ended),
    # each ground-truth frame no prediction frame took is scored against nothing (pred index -1).
    step = int(np.median(np.diff(p))) if p.size > 1 else (int(np.median(np.diff(g))) if g.size > 1 else 0)
    if step > 0:
        grid = p[0] + step * np.arange(int(np.floor((g[0] - p[0]) / step)), int(round((p[-1] - p[0]) / step)) + 1)
        r = np.minimum(np.searchsorted(g, grid), g.size - 1)
        left = np.maximum(r - 1, 0)
        near = np.where(np.abs(grid - g[left]) <= np.abs(g[r] - grid), left, r)
        near = near[np.abs(grid - g[near]) <= tolerance_ns]
        extra = np.setdiff1d(np.unique(near), gt_frames)
        if extra.size:
            gt_frames = np.concatenate([gt_frames, extra])
            pred_frames = np.concatenate([pred_frames, np.full(extra.size, -1)])
            order = np.argsort(gt_frames, kind="stable")
            gt_frames, pred_frames = gt_frames[order], pred_frames[order]
    return gt_frames.astype(np.int64), pred_frames.astype(np.int64)
