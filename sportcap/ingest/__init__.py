"""Ingest: multi-LiDAR logs to time-ordered frames in the venue frame."""

from sportcap.ingest.frames import Frame, Scan, frames, read_calibration

__all__ = ["Frame", "Scan", "frames", "read_calibration"]
