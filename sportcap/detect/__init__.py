"""Player detection: from one frame of all sensors to player candidates on the ground plane.

Stages (sportcap.detect.detector): crop to the venue's activity zone and a height band, drop
ground returns, keep what is closer than a background range image learned from the log itself
(sportcap.detect.background), cluster on a bird's-eye grid and split merged players by height
peaks or the tracker's predictions (sportcap.detect.cluster), reject what is not person-shaped.
"""

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Detections:
    """One frame's player candidates, venue frame, metres.

    position (D, 3) float64: x, y = ground-plane centre of the cluster, z = its top height;
    size (D, 3): length, width (footprint along and across its principal axis), height (top minus
    lowest point); n_points (D,) int; confidence (D,) in [0, 1].
    """

    stamp_ns: int
    position: np.ndarray
    size: np.ndarray
    n_points: np.ndarray
    confidence: np.ndarray


from sportcap.detect.detector import Detector, DetectorConfig, DetectorOutput, find_players, score_frame  # noqa: E402

__all__ = ["Detections", "Detector", "DetectorConfig", "DetectorOutput", "find_players", "score_frame"]
