"""Ingest: multi-LiDAR logs to time-ordered frames in the venue frame."""

from sportcap.ingest.frames import Frame, Scan, frames, group, read_calibration

__all__ = ["Frame", "Scan", "frames", "group", "read_calibration"]
