"""The records passed between the pipeline's stages: small typed dataclasses every stage imports.

Data flows one way: a format reader yields `SensorFrame`s (one sweep, sensor frame) placed by
`SensorPose`s; ingest groups them into `Frame`s of `Scan`s (venue frame); detect hands
`Detections` to track; the pipeline's per-frame output is a `FrameResult`, with the captured
`Bodies` once the pose stage has run. `Venue` is the static scene every stage may consult; a
`Problem` is what a reader reports about damage in its input while it reads on.

Arrays are converted to the documented dtypes and their shapes checked on construction
(ValueError), so a stage never has to guess what it was given. eq=False everywhere: the generated
__eq__ would compare arrays and raise on truth-testing them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sportcap.body.skeleton import NUM_ANCHORS, NUM_BETAS, NUM_JOINTS


def _floats(a, shape: tuple[int, ...], what: str) -> np.ndarray:
    a = np.ascontiguousarray(a, dtype=np.float32)
    if a.ndim != len(shape) or any(s not in (-1, d) for s, d in zip(shape, a.shape)):
        raise ValueError(f"{what} must have shape {shape}, got {a.shape}")
    return a


def _ints(a, dtype, shape: tuple[int, ...], what: str) -> np.ndarray:
    a = np.asarray(a)
    if a.dtype != dtype:
        b = a.astype(dtype)
        if not np.array_equal(a, b):  # a cast that would wrap values is the caller's bug
            raise ValueError(f"{what} does not fit {np.dtype(dtype).name}")
        a = b
    a = np.ascontiguousarray(a)
    if a.ndim != len(shape) or any(s not in (-1, d) for s, d in zip(shape, a.shape)):
        raise ValueError(f"{what} must have shape {shape}, got {a.shape}")
    return a


@dataclass(frozen=True, eq=False)
class SensorFrame:
    """One sweep of one sensor. Arrays are converted to the dtypes below on construction.

    sensor: sensor name = frame id = topic component; stamp_ns: the sweep's stamp (its start).
    points (N, 3) float32 in the SENSOR frame; intensity (N,) float32; time_offset_ns (N,) uint32
    after stamp_ns; ring (N,) uint16 beam index; labels (N, 2) int16 ground truth (player index or
    -1 for background, SMPL joint part 0..23 or -1), only in simulated logs.
    """

    sensor: str
    stamp_ns: int
    points: np.ndarray
    intensity: np.ndarray
    time_offset_ns: np.ndarray
    ring: np.ndarray
    labels: np.ndarray | None = None

    def __post_init__(self):
        pts = _floats(self.points, (-1, 3), "points")
        n = len(pts)
        set_ = object.__setattr__
        set_(self, "stamp_ns", int(self.stamp_ns))
        set_(self, "points", pts)
        set_(self, "intensity", _floats(self.intensity, (n,), "intensity"))
        set_(self, "time_offset_ns", _ints(self.time_offset_ns, np.uint32, (n,), "time_offset_ns"))
        set_(self, "ring", _ints(self.ring, np.uint16, (n,), "ring"))
        if self.labels is not None:
            set_(self, "labels", _ints(self.labels, np.int16, (n, 2), "labels"))


@dataclass(frozen=True, eq=False)
class SensorPose:
    """A sensor's pose in the venue frame: p_venue = rotation @ p_sensor + translation.

    translation (3,) float64; rotation (3, 3) float64.
    """

    sensor: str
    translation: np.ndarray
    rotation: np.ndarray

    def __post_init__(self):
        t = np.asarray(self.translation, dtype=np.float64).reshape(3)
        r = np.asarray(self.rotation, dtype=np.float64).reshape(3, 3)
        object.__setattr__(self, "translation", t)
        object.__setattr__(self, "rotation", r)


@dataclass(frozen=True, eq=False)
class Scan:
    """One sensor's sweep in the venue frame.

    points (N, 3) float32 venue frame; sensor_points (N, 3) float32 in the sensor frame (range
    and azimuth for background models); ring (N,) uint16; time_ns (N,) int64 absolute time of each
    point; intensity (N,) float32; labels (N, 2) int16 ground truth or None.
    """

    sensor: str
    stamp_ns: int
    points: np.ndarray
    sensor_points: np.ndarray
    ring: np.ndarray
    time_ns: np.ndarray
    intensity: np.ndarray
    labels: np.ndarray | None


@dataclass(frozen=True, eq=False)
class Frame:
    """One time slot: each sensor's sweep that started in it.

    observed_ns is when the frame was seen: the mean of its sweeps' middle point times. Sweeps of
    unsynchronised sensors start up to a period apart and last a period, so a frame's points are
    on average most of a period later than stamp_ns; positions measured from them belong there.
    """

    index: int  # slot index from the log's first stamp
    stamp_ns: int  # slot start
    scans: tuple[Scan, ...]
    observed_ns: int

    @property
    def num_points(self) -> int:
        return sum(len(s.points) for s in self.scans)


@dataclass(frozen=True, eq=False)
class Detections:
    """One frame's player candidates (D of them), venue frame, metres: what detect hands to track.

    stamp_ns: frame time. position: (D, 3) float64, x, y = ground-plane centre of the cluster,
    z = its top height. size: (D, 3) length, width, height. n_points: (D,) int64.
    confidence: (D,) float64 in [0, 1]. time_ns: (D,) int64 when each detection was seen (the mean
    time of its points: unsynchronised sensors see a frame's players up to ~180 ms apart, and a
    sprinter moves 0.9 m in that time); None: all at stamp_ns. intensity: (D,) float64 median
    intensity (reflectivity) of each detection's points, what its kit and skin return; None:
    unknown (NaN for one detection). head_intensity: (D,) the same over the points near its top,
    the head's skin and hair (which tell team-mates in one kit apart); None: unknown. Arrays are
    converted to these dtypes and checked.
    """

    stamp_ns: int
    position: np.ndarray
    size: np.ndarray
    n_points: np.ndarray
    confidence: np.ndarray
    time_ns: np.ndarray | None = None
    intensity: np.ndarray | None = None
    head_intensity: np.ndarray | None = None

    def __post_init__(self):
        conf = np.asarray(self.confidence)
        d = conf.shape[0] if conf.ndim == 1 else -1
        for name, dtype, tail in (("confidence", np.float64, ()), ("n_points", np.int64, ()),
                                  ("position", np.float64, (3,)), ("size", np.float64, (3,))):
            a = np.asarray(getattr(self, name), dtype)
            a = a.reshape(0, *tail) if a.size == 0 == d else a  # np.zeros(0) is a fine empty frame
            if a.shape != (d, *tail) or not np.all(np.isfinite(a)):
                raise ValueError(f"Detections.{name}: expected finite values of shape (D, {', '.join(map(str, tail))})"
                                 .replace(", )", ")") + f" with D = len(confidence), got {a.shape}")
            object.__setattr__(self, name, a)
        if np.any((self.confidence < 0) | (self.confidence > 1)):
            raise ValueError("Detections.confidence: values must lie in [0, 1]")
        object.__setattr__(self, "stamp_ns", int(self.stamp_ns))
        t = np.full(d, self.stamp_ns, np.int64) if self.time_ns is None else np.asarray(self.time_ns, np.int64)
        if t.shape != (d,):
            raise ValueError(f"Detections.time_ns: expected shape (D,) with D = len(confidence), got {t.shape}")
        object.__setattr__(self, "time_ns", t)
        for name in ("intensity", "head_intensity"):
            v = getattr(self, name)
            i = np.full(d, np.nan) if v is None else np.asarray(v, np.float64).reshape(-1)
            if i.shape != (d,) or np.any(i < 0):
                raise ValueError(f"Detections.{name}: expected (D,) values >= 0 or NaN with D = len(confidence), got {i.shape}")
            object.__setattr__(self, name, i)

    @classmethod
    def empty(cls, stamp_ns: int) -> Detections:
        """A frame with no detections."""
        return cls(stamp_ns, np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0, np.int64), np.zeros(0))

    def __len__(self) -> int:
        return self.position.shape[0]



@dataclass(frozen=True)
class Venue:
    """A venue's static scene in the venue frame.

    activity_zone: (K, 2) counter-clockwise polygon (field plus a margin) where players can be.
    vertices (V, 3) float32, faces (F, 3) int32, face_material (F,) int8 index into `materials`;
    reflectivity: (len(materials),) in [0, 1].
    """

    name: str
    sport: str
    field_length_m: float
    field_width_m: float
    activity_zone: np.ndarray
    vertices: np.ndarray
    faces: np.ndarray
    face_material: np.ndarray
    materials: tuple[str, ...]
    reflectivity: np.ndarray


@dataclass(frozen=True, eq=False)
class Bodies:
    """One frame's captured bodies, a row per track of the frame (K), venue frame, SMPL format
    (the body's joints are FrameResult.skeletons); NaN rows for a track the network had no points of."""

    sparkle_joints: np.ndarray    # (K, 24, 3): the network's skeleton, which the body is solved from
    anchors: np.ndarray           # (K, 32, 3): the network's anchors, which go with sparkle_joints
    global_orient: np.ndarray     # (K, 3) axis-angle
    body_pose: np.ndarray         # (K, 69)
    betas: np.ndarray             # (K, 10)
    transl: np.ndarray            # (K, 3): pelvis = rest pelvis(betas) + transl
    joint_confidence: np.ndarray  # (K, 24) in [0, 1]

    SHAPES = {"sparkle_joints": (NUM_JOINTS, 3), "anchors": (NUM_ANCHORS, 3), "global_orient": (3,), "body_pose": (3 * (NUM_JOINTS - 1),),
              "betas": (NUM_BETAS,), "transl": (3,), "joint_confidence": (NUM_JOINTS,)}


@dataclass(frozen=True, eq=False)
class FrameResult:
    """One frame of pipeline output, in the venue frame (metres, z up, ground at z = 0).

    M moving points, K confirmed tracks. The shapes are checked on construction (ValueError).
    """

    frame: int                 # 0-based frame index
    stamp_ns: int
    moving_points: np.ndarray  # (M, 3) float32 venue frame (foreground after background removal)
    point_track: np.ndarray    # (M,) int32 track id each moving point belongs to, -1 = none
    track_ids: np.ndarray      # (K,) int64 confirmed tracks this frame
    position: np.ndarray       # (K, 3) x, y, z (z = top height; the box stands on the ground: centre z = height / 2)
    velocity: np.ndarray       # (K, 2)
    size: np.ndarray           # (K, 3) length, width, height
    n_points: np.ndarray       # (K,) int
    confidence: np.ndarray     # (K,)
    skeletons: np.ndarray | None = None   # (K, 24, 3) the captured SMPL body's joints per track (NaN rows: none), None without pose
    bodies: Bodies | None = None          # the rest of the captured bodies, with skeletons

    def __post_init__(self):
        m, k = len(self.moving_points), len(self.track_ids)
        expected = {
            "moving_points": (m, 3), "point_track": (m,), "track_ids": (k,), "position": (k, 3),
            "velocity": (k, 2), "size": (k, 3), "n_points": (k,), "confidence": (k,),
        }
        if self.skeletons is not None:
            expected["skeletons"] = (k, NUM_JOINTS, 3)
        if self.bodies is not None:
            expected.update({f"bodies.{n}": (k, *tail) for n, tail in Bodies.SHAPES.items()})
        for name, shape in expected.items():
            obj, _, attr = name.rpartition(".")
            got = np.shape(getattr(self.bodies if obj else self, attr))
            # An empty frame may come as np.zeros(0) for any field.
            if got != shape and not (got == (0,) and shape[0] == 0):
                raise ValueError(f"frame {self.frame}: {name} has shape {got}, expected {shape}")


@dataclass(frozen=True)
class Problem:
    """Something wrong with an input that reading went on past, as the readers report it.

    kind: what went wrong, a short fixed name (e.g. "truncated", "bad_chunk", "no_z_field"), for
    counting and tests; file: the input; message: one line, without the file; damaged: part of
    the input was lost (a run that met it exits non-zero), else it was handled and only noted.
    """

    kind: str
    file: str
    message: str
    damaged: bool = False

    def __str__(self) -> str:
        return f"{self.file}: {self.message}" if self.file else self.message
