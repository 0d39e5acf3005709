"""Ingest: multi-LiDAR logs to time-ordered frames in the venue frame."""

from sportcap.ingest.frames import (
    Frame,
    IngestCounts,
    Scan,
    SensorCounts,
    frames,
    group,
    place,
    read_calibration,
)

__all__ = ["Frame", "IngestCounts", "Scan", "SensorCounts", "frames", "group", "place", "read_calibration"]
