"""Player detection: from one frame of all sensors to player candidates on the ground plane.

Stages (sportcap.detect.detector): crop to the venue's activity zone and a height band, drop
ground returns, keep what is closer than a background range image learned from the log itself
(sportcap.detect.background), cluster on a bird's-eye grid and split merged players by height
peaks or the tracker's predictions (sportcap.detect.cluster), reject what is not person-shaped.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True, eq=False)  # arrays: compare fields explicitly
class Detections:
    """One frame's player candidates (D of them), venue frame, metres: what detect hands to track.

    stamp_ns: frame time. position: (D, 3) float64, x, y = ground-plane centre of the cluster,
    z = its top height. size: (D, 3) length, width, height. n_points: (D,) int64.
    confidence: (D,) float64 in [0, 1]. time_ns: (D,) int64 when each detection was seen (the mean
    time of its points: unsynchronised sensors see a frame's players up to ~180 ms apart, and a
    sprinter moves 0.9 m in that time); None: all at stamp_ns. Arrays are converted to these
    dtypes and checked.
    """

    stamp_ns: int
    position: np.ndarray
    size: np.ndarray
    n_points: np.ndarray
    confidence: np.ndarray
    time_ns: np.ndarray | None = None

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

    @classmethod
    def empty(cls, stamp_ns: int) -> Detections:
        """A frame with no detections."""
        return cls(stamp_ns, np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0, np.int64), np.zeros(0))

    def __len__(self) -> int:
        return self.position.shape[0]



from sportcap.detect.detector import Detector, DetectorConfig, DetectorOutput, find_players, score_frame  # noqa: E402

__all__ = ["Detections", "Detector", "DetectorConfig", "DetectorOutput", "find_players", "score_frame"]
