"""`bodies.npz`: the captured bodies of a session, WorldPose-style, keyed by track.

Arrays (K tracks in id order, T frames in time order, NaN where a track is absent):

    track_ids (K,) int64, timestamps_ns (T,) int64, joints (K, T, 24, 3), sparkle_joints
    (K, T, 24, 3), anchors (K, T, 32, 3), global_orient (K, T, 3), body_pose (K, T, 69), betas
    (K, 10), transl (K, T, 3), joint_confidence (K, T, 24); float32, venue frame, metres,
    axis-angle radians.

`joints` are the SMPL body's (its pose, shape and transl posed through the body model, as it was
emitted: the frame's betas, before the move to the final ones below); `sparkle_joints` and
`anchors` are the network's Sparkle, which the body is solved from. Files written before
sparkle_joints existed stored the network's skeleton as `joints` and are still read.

`betas` is a track's last finite estimate (the capture keeps a running mean per track, so the
last is the mean over the whole track). `transl` follows SMPL: pelvis = rest pelvis(betas) +
transl, with the file's betas: given the body model's `pelvis_dirs`, the writer moves each frame's
transl from the betas it was solved with to the track's final ones.

`BodiesWriter` streams: each frame's rows are appended to a hidden spool file beside the target
(a fixed-size record per track and frame) and the stamps to another; `close()` transposes the
spool into the (K, T, ...) arrays on disk, a block of tracks at a time (see `_assemble`), writes
the .npz under a temporary name and renames it onto the target. Memory stays flat however long
the session; disk needs the spool plus the dense arrays for a moment.
"""

from __future__ import annotations

import os
import shutil
import zipfile
from pathlib import Path

import numpy as np

from sportcap.atomic import check_shapes, read_npz
from sportcap.body.skeleton import NUM_BETAS, NUM_JOINTS
from sportcap.errors import InputError
from sportcap.export import AtomicFileWriter
from sportcap.records import Bodies, FrameResult

_PER_FRAME = {"joints": (NUM_JOINTS, 3), **{k: v for k, v in Bodies.SHAPES.items() if k != "betas"}}
_RECORD = np.dtype([("frame", "<i8"), ("track", "<i8"), ("betas", "<f4", (NUM_BETAS,))]
                   + [(k, "<f4", shape) for k, shape in _PER_FRAME.items()])
_OPTIONAL = {"sparkle_joints"}  # absent from files written before it existed
_CHUNK_ROWS = 4096  # spool rows read at a time on assembly
_BLOCK_BYTES = 32 << 20  # spool rows held at once on assembly (a block of tracks)
_OPEN_FILES = 128  # bucket files open at once on assembly


class BodiesFormatError(InputError):
    """A bodies.npz that cannot be used; the one-line message names the file."""


class BodiesWriter(AtomicFileWriter):
    """Streams the bodies of FrameResults into bodies.npz (layout in the module docstring).

    Frames without bodies (no pose) still count as frames, with every track absent.

        with BodiesWriter("out/bodies.npz") as w:
            for result in results:
                w.write(result)
    """

    def __init__(self, path, pelvis_dirs: np.ndarray | None = None):
        """pelvis_dirs (3, 10): the rest pelvis's change per unit of each beta (the body model's
        J0 shape directions); None stores transl as written."""
        super().__init__(path)
        self._pelvis_dirs = None if pelvis_dirs is None else np.asarray(pelvis_dirs, np.float64)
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
            _assemble(self._tmp, self._spool_path, self._stamps_path, np.array(sorted(self._tracks), np.int64), self._frames,
                      self._pelvis_dirs)
        finally:
            self._remove_scratch()

    def _discard(self) -> None:
        for f in (self._spool, self._stamps):
            if f is not None:
                try:
                    f.close()
                except OSError:  # the buffer's last write, on the way out of a failure (disk full)
                    pass
        self._remove_scratch()

    def _remove_scratch(self) -> None:
        for p in (self._spool_path, self._stamps_path):
            try:
                os.unlink(p)
            except FileNotFoundError:
                pass


def _assemble(target: str, spool: str, stamps: str, ids: np.ndarray, frames: int, pelvis_dirs: np.ndarray | None = None) -> None:
    """Dense (K, T, ...) arrays from the frame-ordered spool, written into the npz at target.

    The spool holds rows in frame order and the file wants them track by track, so the rows are
    transposed on disk in blocks of tracks (a block's rows about _BLOCK_BYTES): 1. the spool is
    split into one bucket file per block; 2. each block's dense rows are appended to a scratch
    file per array; 3. each scratch file is streamed into its zip member. Reads go through plain
    file reads, not memory maps, whose touched pages would count as resident: the process holds
    one block at a time however long the session (about one track's rows for very long ones).
    """
    K, tpb = len(ids), max(1, _BLOCK_BYTES // max(1, frames * _RECORD.itemsize))
    n_blocks = -(-K // tpb)
    buckets = [f"{target}.block{b}" for b in range(n_blocks)]
    scratch = {name: f"{target}.{name}" for name in _PER_FRAME}
    try:
        _split_by_block(spool, buckets, ids, tpb)
        betas = np.full((K, NUM_BETAS), np.nan, np.float32)
        outs = {name: open(p, "wb") for name, p in scratch.items()}
        try:
            for b, bucket in enumerate(buckets):
                rows = np.fromfile(bucket, _RECORD)
                os.unlink(bucket)
                k0, nk = b * tpb, min(tpb, K - b * tpb)
                k = np.searchsorted(ids, rows["track"]) - k0
                final = _last_finite(rows["betas"], k, nk)
                betas[k0:k0 + nk] = final
                if pelvis_dirs is not None:  # pelvis = J0(row betas) + transl = J0(final) + transl'
                    rows["transl"] += ((rows["betas"] - final[k]).astype(np.float64) @ pelvis_dirs.T).astype(np.float32)
                for name, shape in _PER_FRAME.items():
                    dense = np.full((nk, frames, *shape), np.nan, np.float32)
                    dense[k, rows["frame"]] = rows[name]
                    dense.tofile(outs[name])
        finally:
            for f in outs.values():
                f.close()
        with zipfile.ZipFile(target, "w", zipfile.ZIP_DEFLATED, allowZip64=True) as zf:
            for name, a in (("track_ids", ids), ("timestamps_ns", np.fromfile(stamps, "<i8")), ("betas", betas)):
                with zf.open(f"{name}.npy", "w", force_zip64=True) as out:
                    np.lib.format.write_array(out, a)
            for name, shape in _PER_FRAME.items():
                with zf.open(f"{name}.npy", "w", force_zip64=True) as out, open(scratch[name], "rb") as src:
                    header = {"descr": "<f4", "fortran_order": False, "shape": (K, frames, *shape)}
                    np.lib.format.write_array_header_1_0(out, header)
                    shutil.copyfileobj(src, out, 1 << 22)
    finally:
        for p in (*buckets, *scratch.values()):
            try:
                os.unlink(p)
            except FileNotFoundError:
                pass


def _last_finite(values: np.ndarray, k: np.ndarray, n: int) -> np.ndarray:
    """values (R, C) of rows in time order, k (R,) their track in [0, n) -> (n, C): each track's
    last row without NaN (NaN where it has none; a frame the network had no points for is NaN)."""
    out = np.full((n, values.shape[1]), np.nan, np.float32)
    ok = np.flatnonzero(np.isfinite(values).all(1))
    tracks, first_from_end = np.unique(k[ok][::-1], return_index=True)
    out[tracks] = values[ok[::-1][first_from_end]]
    return out


def _split_by_block(spool: str, buckets: list[str], ids: np.ndarray, tpb: int) -> None:
    """Append each spool row to its track block's bucket file, keeping the spool's order within a
    block; at most _OPEN_FILES buckets are open at once (one pass over the spool per group)."""
    for g in range(0, len(buckets), _OPEN_FILES):
        group = buckets[g:g + _OPEN_FILES]
        files = [open(p, "wb") for p in group]
        try:
            with open(spool, "rb") as f:
                while len(chunk := np.fromfile(f, _RECORD, _CHUNK_ROWS)):
                    block = np.searchsorted(ids, chunk["track"]) // tpb - g
                    for i, out in enumerate(files):
                        chunk[block == i].tofile(out)
        finally:
            for out in files:
                out.close()


def read_bodies(path: str | os.PathLike) -> dict[str, np.ndarray]:
    """bodies.npz's arrays, checked against the layout; a bad file raises BodiesFormatError naming it."""
    path = Path(path)
    data = read_npz(path, BodiesFormatError, "bodies file")
    missing = [k for k in ("track_ids", "timestamps_ns", "betas", *_PER_FRAME) if k not in data and k not in _OPTIONAL]
    if missing:
        raise BodiesFormatError(f"{path}: not a bodies file (missing {', '.join(missing)})")
    K, T = len(data["track_ids"]), len(data["timestamps_ns"])
    expected = {"track_ids": (K,), "timestamps_ns": (T,), "betas": (K, NUM_BETAS),
                **{k: (K, T, *shape) for k, shape in _PER_FRAME.items() if k in data}}
    check_shapes(data, expected, BodiesFormatError, path)
    return data
