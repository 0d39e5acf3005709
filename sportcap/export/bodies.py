"""`bodies.npz`: the captured bodies of a session, WorldPose-style, keyed by track.

Arrays (K tracks in id order, T frames in time order, NaN where a track is absent):

    track_ids (K,) int64, timestamps_ns (T,) int64, joints (K, T, 24, 3), anchors (K, T, 32, 3),
    global_orient (K, T, 3), body_pose (K, T, 69), betas (K, 10), transl (K, T, 3),
    joint_confidence (K, T, 24); float32, venue frame, metres, axis-angle radians.

`betas` is a track's last estimate (the capture keeps a running mean per track, so the last is
the mean over the whole track). `transl` follows SMPL: pelvis = rest pelvis(betas) + transl.

`BodiesWriter` streams: each frame's rows are appended to a hidden spool file beside the target
(a fixed-size record per track and frame) and the stamps to another; `close()` assembles the
(K, T, ...) arrays in memory-mapped scratch files from the spool, writes the .npz under a
temporary name and renames it onto the target. Memory stays flat however long the session; disk
needs the spool plus the dense arrays for a moment.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from sportcap.atomic import check_shapes, read_npz
from sportcap.body.skeleton import NUM_BETAS, NUM_JOINTS
from sportcap.export import AtomicFileWriter, Bodies, FrameResult

_PER_FRAME = {"joints": (NUM_JOINTS, 3), **{k: v for k, v in Bodies.SHAPES.items() if k != "betas"}}
_RECORD = np.dtype([("frame", "<i8"), ("track", "<i8"), ("betas", "<f4", (NUM_BETAS,))]
                   + [(k, "<f4", shape) for k, shape in _PER_FRAME.items()])
_CHUNK_ROWS = 4096  # spool rows read at a time on assembly


class BodiesFormatError(ValueError):
    """A bodies.npz that cannot be used; the one-line message names the file."""


class BodiesWriter(AtomicFileWriter):
    """Streams the bodies of FrameResults into bodies.npz (layout in the module docstring).

    Frames without bodies (no pose) still count as frames, with every track absent.

        with BodiesWriter("out/bodies.npz") as w:
            for result in results:
                w.write(result)
    """

    def __init__(self, path):
        super().__init__(path)
        self._spool_path, self._stamps_path = self._tmp + ".rows", self._tmp + ".stamps"
        self._spool = self._stamps = None
        try:
            self._spool, self._stamps = open(self._spool_path, "wb"), open(self._stamps_path, "wb")
        except BaseException:
            self.abort()
            raise
        self._frames = 0
        self._last_stamp: int | None = None
        self._tracks: set[int] = set()

    def write(self, result: FrameResult) -> None:
        """Append one frame's bodies."""
        self._check_open()
        stamp = int(result.stamp_ns)
        if self._last_stamp is not None and stamp <= self._last_stamp:
            raise ValueError(f"{self.path}: frame {result.frame} stamp {stamp} is not after the previous {self._last_stamp}")
        self._last_stamp = stamp
        np.array([stamp], "<i8").tofile(self._stamps)
        if result.bodies is not None and result.skeletons is not None and len(result.track_ids):
            ids = np.asarray(result.track_ids, np.int64)
            rec = np.zeros(len(ids), _RECORD)
            rec["frame"], rec["track"] = self._frames, ids
            rec["joints"] = result.skeletons
            for name in Bodies.SHAPES:
                rec[name] = getattr(result.bodies, name)
            rec.tofile(self._spool)
            self._tracks.update(ids.tolist())
        self._frames += 1

    def _finish(self) -> None:
        self._spool.close()
        self._stamps.close()
        try:
            _assemble(self._tmp, self._spool_path, self._stamps_path, np.array(sorted(self._tracks), np.int64), self._frames)
        finally:
            self._remove_scratch()

    def _discard(self) -> None:
        for f in (self._spool, self._stamps):
            if f is not None:
                f.close()
        self._remove_scratch()

    def _remove_scratch(self) -> None:
        for p in (self._spool_path, self._stamps_path):
            try:
                os.unlink(p)
            except FileNotFoundError:
                pass


def _assemble(target: str, spool: str, stamps: str, ids: np.ndarray, frames: int) -> None:
    """Dense (K, T, ...) arrays from the spool, through memory-mapped scratch files, into target."""
    K = len(ids)
    scratch = {name: f"{target}.{name}" for name in (*_PER_FRAME, "betas")}
    try:
        dense = {name: _nan_array(scratch[name], (K, frames, *shape)) for name, shape in _PER_FRAME.items()}
        dense["betas"] = _nan_array(scratch["betas"], (K, NUM_BETAS))
        rows = np.memmap(spool, _RECORD, "r") if os.path.getsize(spool) else np.zeros(0, _RECORD)
        for start in range(0, len(rows), _CHUNK_ROWS):
            chunk = np.asarray(rows[start:start + _CHUNK_ROWS])
            k = np.searchsorted(ids, chunk["track"])
            for name in _PER_FRAME:
                dense[name][k, chunk["frame"]] = chunk[name]
            dense["betas"][k] = chunk["betas"]  # rows in time order: the last one stays
        del rows
        with open(target, "wb") as f:
            np.savez_compressed(f, track_ids=ids, timestamps_ns=np.fromfile(stamps, "<i8"), **dense)
        del dense
    finally:
        for p in scratch.values():
            try:
                os.unlink(p)
            except FileNotFoundError:
                pass


def _nan_array(path: str, shape: tuple[int, ...]) -> np.ndarray:
    """A float32 array of NaN, memory-mapped from a scratch file at path (in memory when empty)."""
    if not np.prod(shape):
        return np.full(shape, np.nan, np.float32)
    a = np.lib.format.open_memmap(path, "w+", np.float32, shape)
    a[...] = np.nan
    return a


def read_bodies(path: str | os.PathLike) -> dict[str, np.ndarray]:
    """bodies.npz's arrays, checked against the layout; a bad file raises BodiesFormatError naming it."""
    path = Path(path)
    data = read_npz(path, BodiesFormatError, "bodies file")
    missing = [k for k in ("track_ids", "timestamps_ns", "betas", *_PER_FRAME) if k not in data]
    if missing:
        raise BodiesFormatError(f"{path}: not a bodies file (missing {', '.join(missing)})")
    K, T = len(data["track_ids"]), len(data["timestamps_ns"])
    expected = {"track_ids": (K,), "timestamps_ns": (T,), "betas": (K, NUM_BETAS),
                **{k: (K, T, *shape) for k, shape in _PER_FRAME.items()}}
    check_shapes(data, expected, BodiesFormatError, path)
    return data
