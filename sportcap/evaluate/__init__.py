"""Tracking evaluation: read ground truth and predictions, score them (CLEAR MOT, IDF1, HOTA), report."""

from sportcap.evaluate.cli import main_eval
from sportcap.evaluate.mot import evaluate
from sportcap.evaluate.report import summary_json, write_report
from sportcap.evaluate.tracks_io import TrackFormatError, TrackSet, align, read

__all__ = ["TrackFormatError", "TrackSet", "align", "evaluate", "main_eval", "read", "summary_json", "write_report"]
