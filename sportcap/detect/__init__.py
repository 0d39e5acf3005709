"""Player detection: from one frame of all sensors to player candidates on the ground plane.

Stages (sportcap.detect.detector): crop to the venue's activity zone and a height band, drop
ground returns, keep what is closer than a background range image learned from the log itself
(sportcap.detect.background), cluster on a bird's-eye grid and split merged players by height
peaks or the tracker's predictions (sportcap.detect.cluster), reject what is not person-shaped.
"""

from sportcap.detect.detector import (
    Detector,
    DetectorConfig,
    DetectorOutput,
    find_players,
    score_frame,
)

__all__ = ["Detector", "DetectorConfig", "DetectorOutput", "find_players", "score_frame"]
