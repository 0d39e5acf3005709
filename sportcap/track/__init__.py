"""Multi-object tracking of players on the ground plane, and the naive baseline it is measured against.

`Tracker` (tracker.py) turns per-frame `Detections` into `TrackState`s with persistent ids;
`kalman` holds its filter pieces; `baseline` is DBSCAN clustering plus frame-to-frame matching
(scikit-learn is imported only when `dbscan_detections` runs).
"""

from sportcap.track.baseline import BaselineTracker, dbscan_detections
from sportcap.track.tracker import Tracker, TrackerConfig, TrackState

__all__ = ["BaselineTracker", "TrackState", "Tracker", "TrackerConfig", "dbscan_detections"]
